"""The adaptive fluid step (vansfem.vans.timestep): CFL on known fields, the caps, and BDF2 order 2 with
the variable steps it chooses (manufactured solution of vansfem.vans.mms)."""

import math

import numpy as np
import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401
import ufl  # noqa: E402
from dolfinx import fem  # noqa: E402
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from meshes.box import box_mesh  # noqa: E402
from vansfem.vans.boundary import Velocity  # noqa: E402
from vansfem.vans.closures import ViscosityLaw  # noqa: E402
from vansfem.vans.mms import manufactured_solution  # noqa: E402
from vansfem.vans.solver import VANSSolver  # noqa: E402
from vansfem.vans.timestep import CFLController, cell_diameters, cfl_number  # noqa: E402

N = 8


def velocity(field):
    tm = box_mesh(MPI.COMM_WORLD, [N, N])
    V = fem.functionspace(tm.mesh, ("Lagrange", 2, (2,)))
    u = fem.Function(V)
    u.interpolate(field)
    return u


def test_cfl_of_known_fields():
    # uniform u = (U, 0): every cell has |u|_K = U and, on the box's "crossed" triangles (each square cut
    # by both diagonals), h_K = the side 1/N, so CFL = Δt U N
    U = 3.0
    u = velocity(lambda x: np.vstack([U + 0 * x[0], 0 * x[0]]))
    h = cell_diameters(u.function_space.mesh)
    assert np.allclose(h, 1.0 / N)
    assert cfl_number(u, 0.01) == pytest.approx(0.01 * U * N, rel=1e-12)
    # rigid rotation ω(−y, x): the fastest node is the corner (1, 1), |u| = ω√2, in cells of h = 1/N
    w = 2.0
    u = velocity(lambda x: np.vstack([-w * x[1], w * x[0]]))
    assert cfl_number(u, 1.0) == pytest.approx(w * math.sqrt(2) * N, rel=1e-12)


def test_controller_hits_the_target_and_the_caps():
    U = 2.0
    u = velocity(lambda x: np.vstack([U + 0 * x[0], 0 * x[0]]))
    dt_cfl = 0.5 * (1.0 / N) / U
    c = CFLController(cfl=0.5, dt_max=1.0)
    dt = c.next_step(u, 0.0)
    assert dt == pytest.approx(dt_cfl, rel=1e-12) and c.history[-1].limit == "cfl"
    assert cfl_number(u, dt) == pytest.approx(0.5, rel=1e-12)
    # dt_max binds
    c = CFLController(cfl=0.5, dt_max=0.3 * dt_cfl)
    assert c.next_step(u, 0.0) == pytest.approx(0.3 * dt_cfl) and c.history[-1].limit == "dt_max"
    # growth: after a small first step (dt_initial) the next is at most 1.25 times it
    c = CFLController(cfl=0.5, dt_max=1.0, dt_initial=0.1 * dt_cfl)
    d0 = c.next_step(u, 0.0)
    d1 = c.next_step(u, d0)
    assert d0 == pytest.approx(0.1 * dt_cfl) and d1 == pytest.approx(1.25 * d0)
    assert c.history[-1].limit == "growth"
    # an output 1.5 steps ahead is reached in two equal steps, exactly (no sliver step)
    c = CFLController(cfl=0.5, dt_max=1.0)
    t_out = 1.5 * dt_cfl
    d0 = c.next_step(u, 0.0, t_next_output=t_out)
    d1 = c.next_step(u, d0, t_next_output=t_out)
    assert d0 == pytest.approx(0.75 * dt_cfl) and d0 + d1 == pytest.approx(t_out, abs=1e-15)
    s = c.summary(full=True)
    assert s["n_steps"] == 2 and s["limited_by"]["output"] == 2 and s["cfl_max"] <= 0.5 + 1e-12
    assert len(s["dt"]) == 2


def test_controller_bad_input():
    for kw in ({"cfl": 0.0, "dt_max": 1.0}, {"cfl": 1.0, "dt_max": -1.0},
               {"cfl": 1.0, "dt_max": 1.0, "max_growth": 3.0},
               {"cfl": 1.0, "dt_max": 1.0, "dt_min": 2.0}):
        with pytest.raises(ValueError):
            CFLController(**kw)
    u = velocity(lambda x: np.vstack([100.0 + 0 * x[0], 0 * x[0]]))
    c = CFLController(cfl=0.5, dt_max=1.0, dt_min=1e-2)
    with pytest.raises(RuntimeError, match="dt_min"):
        c.next_step(u, 0.0)
    with pytest.raises(ValueError, match="t_next_output"):
        CFLController(cfl=0.5, dt_max=1.0).next_step(u, 1.0, t_next_output=0.5)


def mms_cfl_run(cfl, n=24, t_end=0.5):
    """Transient MMS (model A, ε(x, t), semi-implicit convection) stepped by a CFLController to t_end."""
    tm = box_mesh(MPI.COMM_WORLD, [n, n])
    msh = tm.mesh
    tc = fem.Constant(msh, PETSc.ScalarType(0.0))
    ms = manufactured_solution(msh, tc, model="A", transient=True)
    u_bc = fem.Function(fem.functionspace(msh, ("Lagrange", 2, (2,))))
    s = VANSSolver(tm, [Velocity(k, u_bc) for k in ("left", "right", "bottom", "top")], rho=1.0, eta=1.0,
                   gravity=(0.0, -1.0), viscosity=ViscosityLaw("series", order=3),
                   particle_element=("Lagrange", 3))
    ex = {k: fem.Expression(getattr(ms, k), sp.element.interpolation_points)
          for k, sp in (("eps", s.E), ("beta", s.E), ("vp", s.EV), ("f", s.EV), ("u", s.V), ("p", s.Q))}

    def set_fields(t):
        tc.value = t
        for name, fn in (("eps", s.eps), ("beta", s.beta), ("vp", s.vp), ("f", s.force), ("u", u_bc)):
            fn.interpolate(ex[name])
        s.fields_updated()

    set_fields(0.0)
    u0, p0 = fem.Function(s.V), fem.Function(s.Q)
    u0.interpolate(ex["u"])
    p0.interpolate(ex["p"])
    s.initialise(u=u0, p=p0)
    ctrl = CFLController(cfl=cfl, dt_max=1.0)
    while s.t < t_end - 1e-12:
        dt = ctrl.next_step(s.u, s.t, t_next_output=t_end)
        set_fields(s.t + dt)
        s.step(dt)
    tc.value = s.t
    dxe = ufl.dx(domain=msh, metadata={"quadrature_degree": 8})
    e = s.u - ms.u
    err = math.sqrt(s.comm.allreduce(fem.assemble_scalar(fem.form(ufl.inner(e, e) * dxe)), op=MPI.SUM))
    dts = np.array([r.dt for r in ctrl.history])
    s.destroy()
    return err, dts, s.t


def test_bdf2_order_with_cfl_steps():
    # The CFL steps vary with the manufactured speed (b(t) = 1 + ½ sin(2πt + 0.3)) and end exactly on
    # t_end; halving the target halves every step, and BDF2 with the variable-step coefficients keeps
    # order 2 (required ≥ 1.8, as the fixed-step test in test_mms.py). n = 16 (spatial error ≈ 1e-4, below
    # the temporal one) with the CFL targets of n = 24 scaled by 16/24, so the same steps: measured 1.95,
    # errors 6.1e-3, 1.75e-3, 4.1e-4 (n = 24: 1.96; 6.1e-3, 1.75e-3, 4.0e-4), at 0.57 of the CPU time.
    # CFL up to 4.3: the semi-implicit scheme needs no CFL bound for stability.
    # mean Δt = 0.05, 0.025, 0.0125
    runs = [mms_cfl_run(c, n=16) for c in (6.4 * 2 / 3, 3.2 * 2 / 3, 1.6 * 2 / 3)]
    for _, _, t in runs:
        assert t == pytest.approx(0.5, abs=1e-12)
    ratios = [dts[1:] / dts[:-1] for _, dts, _ in runs]
    assert max(float(np.max(np.abs(r - 1.0))) for r in ratios) > 0.02    # the steps do vary
    mean_dt = [float(np.mean(d)) for _, d, _ in runs]
    rate = np.polyfit(np.log(mean_dt), np.log([r[0] for r in runs]), 1)[0]
    assert rate >= 1.8, (rate, [r[0] for r in runs], mean_dt)
