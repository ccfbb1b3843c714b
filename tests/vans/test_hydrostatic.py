"""Hydrostatic balance with a spatially varying ε: no spurious velocity, p = ρ_f g·x exactly.

Model A: −ε∇p + ερ_f g = 0 is solved by p = ρ_f g·x (+ c), which lies in the P1 pressure space, so the
discrete solution is u = 0 to round-off for any ε (P1 or DG0), β and mesh. Model B: −∇p + ρ_f g = 0,
same p. The velocity scale of a spurious flow would be ρ_f g L²/η = 1e7 m/s here; we require 1e-10.
"""

import numpy as np
import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401
from mpi4py import MPI  # noqa: E402

from meshes.box import box_mesh  # noqa: E402
from vansfem.vans.boundary import FreeSlip, NoSlip, Pressure  # noqa: E402
from vansfem.vans.solver import VANSSolver  # noqa: E402

RHO, ETA, G = 1000.0, 1e-3, 9.81


def _fields(solver, rng_seed=3):
    """ε ∈ [0.4, 0.9] and β > 0, smooth (P1) or cellwise random (DG0)."""
    if solver.E.element.basix_element.discontinuous:
        imap = solver.E.dofmap.index_map
        gidx = imap.local_to_global(np.arange(imap.size_local + imap.num_ghosts, dtype=np.int32))
        r = np.random.default_rng(rng_seed)
        table = r.uniform(0.4, 0.9, imap.size_global)
        eps = table[gidx]
        beta = 1e4 * (1.0 + table[gidx])
    else:
        def eps(x):
            return 0.65 + 0.25 * np.sin(7 * x[0] + 1) * np.cos(5 * x[1])

        def beta(x):
            return 1e4 * (1 + x[0] * x[1])
    return eps, beta


def _max_u(solver):
    local = float(np.max(np.abs(solver.u.x.array))) if solver.u.x.array.size else 0.0
    return solver.comm.allreduce(local, op=MPI.MAX)


@pytest.mark.parametrize("model", ["A", "B"])
@pytest.mark.parametrize("element", [("Lagrange", 1), ("DG", 0)])
def test_closed_box_transient(model, element):
    tm = box_mesh(MPI.COMM_WORLD, [12, 10], upper=[1.0, 0.8], diagonal="right")
    s = VANSSolver(tm, [NoSlip(k) for k in ("left", "right", "bottom", "top")], rho=RHO, eta=ETA,
                   gravity=(0.0, -G), model=model, particle_element=element)
    eps, beta = _fields(s)
    s.initialise(eps=eps)
    s.set_particle_fields(beta=beta, vp=0.0)
    for _ in range(3):  # BDF1 then BDF2
        s.step(1e-3)
    assert _max_u(s) < 1e-10
    # p = −ρ g y + c with the mean fixed to 0: p(y) − p(0.4) = −ρ g (y − 0.4)
    pts = np.array([[0.1, 0.05, 0.0], [0.7, 0.4, 0.0], [0.35, 0.77, 0.0]])
    p = s.pressure_at(pts)
    np.testing.assert_allclose(p - p[1], -RHO * G * (pts[:, 1] - 0.4), rtol=0, atol=1e-9 * RHO * G)


@pytest.mark.parametrize("model", ["A", "B"])
def test_open_top_steady_newton(model):
    # p = 0 on the top: p = ρ_f g (L_y − y) exactly; free-slip sides, no-slip floor.
    tm = box_mesh(MPI.COMM_WORLD, [8, 8], upper=[0.5, 1.0])
    s = VANSSolver(tm, [FreeSlip("left"), FreeSlip("right"), NoSlip("bottom"), Pressure("top", 0.0)],
                   rho=RHO, eta=ETA, gravity=(0.0, -G), model=model, convection="newton")
    eps, beta = _fields(s)
    s.set_particle_fields(eps=eps, beta=beta, vp=0.0)
    s.solve_steady()
    assert _max_u(s) < 1e-10
    pts = np.array([[0.25, 0.0, 0.0], [0.1, 0.5, 0.0], [0.4, 0.9, 0.0]])
    np.testing.assert_allclose(s.pressure_at(pts), RHO * G * (1.0 - pts[:, 1]), rtol=1e-12,
                               atol=1e-9 * RHO * G)


def test_closed_box_3d_dg0():
    tm = box_mesh(MPI.COMM_WORLD, [3, 4, 2])
    s = VANSSolver(tm, [NoSlip(k) for k in ("left", "right", "bottom", "top", "back", "front")],
                   rho=RHO, eta=ETA, gravity=(0.0, -G, 0.0), particle_element=("DG", 0))
    eps, beta = _fields(s)
    s.initialise(eps=eps)
    s.set_particle_fields(beta=beta)
    s.step(1e-3)
    s.step(1e-3)
    assert _max_u(s) < 1e-10
    p = s.pressure_at(np.array([[0.5, 0.2, 0.5], [0.3, 0.9, 0.1]]))
    assert p[1] - p[0] == pytest.approx(-RHO * G * 0.7, rel=1e-11)


def test_force_density_is_buoyancy_at_rest():
    # At rest the force per unit grain volume is the buoyancy −ρ_f g in both models
    # (A: −∇p + ∇·τ with ∇p = ρ_f g; B: by definition). docs/design.md §4.
    for model in ("A", "B"):
        tm = box_mesh(MPI.COMM_WORLD, [6, 6])
        s = VANSSolver(tm, [NoSlip(k) for k in ("left", "right", "bottom", "top")], rho=RHO,
                       eta=ETA, gravity=(0.0, -G), model=model)
        eps, beta = _fields(s)
        s.set_particle_fields(eps=eps, beta=beta)
        s.solve_steady()
        f = s.force_fields(("DG", 0))["per_volume"].x.array.reshape(-1, 2)
        np.testing.assert_allclose(f[:, 0], 0.0, atol=1e-8)
        np.testing.assert_allclose(f[:, 1], RHO * G, rtol=1e-10)
