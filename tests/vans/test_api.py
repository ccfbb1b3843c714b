"""The coupling API: fields settable each step without re-compiling, forms compiled once, outputs."""

import numpy as np
import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401
from dolfinx import fem  # noqa: E402
from mpi4py import MPI  # noqa: E402

import vansfem.vans.solver as vans  # noqa: E402
from meshes.box import box_mesh  # noqa: E402
from vansfem.vans.boundary import NoSlip, Pressure  # noqa: E402
from vansfem.vans.solver import VANSSolver  # noqa: E402


def test_steps_never_recompile(monkeypatch):
    tm = box_mesh(MPI.COMM_WORLD, [6, 6])
    s = VANSSolver(tm, [NoSlip(k) for k in ("left", "right", "bottom")] + [Pressure("top")],
                   rho=1000.0, eta=1e-3, gravity=(0.0, -9.81), convection="extrapolated")
    calls = {"form": 0, "expr": 0}
    real_form, real_expr = fem.form, fem.Expression

    def count_form(*a, **k):
        calls["form"] += 1
        return real_form(*a, **k)

    def count_expr(*a, **k):
        calls["expr"] += 1
        return real_expr(*a, **k)

    monkeypatch.setattr(vans.fem, "form", count_form)
    monkeypatch.setattr(vans.fem, "Expression", count_expr)
    E = fem.functionspace(tm.mesh, ("Lagrange", 1))
    eps_ext = fem.Function(E)
    s.initialise(eps=0.9)
    dts = [1e-3, 1e-3, 5e-4, 2e-3]  # variable steps: BDF2 coefficients are Constants too
    for k, dt in enumerate(dts):
        eps_ext.interpolate(lambda x, k=k: 0.9 - 0.3 * np.exp(-((x[0] - 0.5) ** 2 + (x[1] - 0.6 + 0.1 * k)
                                                                 ** 2) / 0.02))
        s.set_particle_fields(eps=eps_ext, beta=lambda x: 1e4 * (1.1 - x[1]), vp=(0.0, -0.01))
        info = s.step(dt)
        assert abs(info.mass.residual) <= 1e-10 * max(abs(info.mass.storage), 1e-300)
    assert calls == {"form": 0, "expr": 0}
    assert s.n_steps == 4 and s.t == pytest.approx(sum(dts))
    # u and p are plain Functions the coupling can evaluate; the force terms are UFL
    assert s.u.function_space is s.V and s.p.function_space is s.Q
    terms = s.force_density_terms()
    assert set(terms) >= {"grad_p", "div_tau", "per_volume", "drag_coefficient", "drag_density_on_fluid"}
    ff = s.force_fields()
    assert ff["grad_p"].x.array.size == 2 * tm.mesh.topology.index_map(2).size_local + 2 * (
        tm.mesh.topology.index_map(2).num_ghosts)


def test_owned_array_assignment_and_variable_step_bdf2_coefficients():
    tm = box_mesh(MPI.COMM_WORLD, [4, 4])
    s = VANSSolver(tm, [NoSlip(k) for k in ("left", "right", "bottom", "top")], rho=1.0, eta=1.0)
    n = s.E.dofmap.index_map.size_local
    s.set_particle_fields(eps=np.full(n, 0.6))
    assert np.allclose(s.eps.x.array, 0.6)
    s.initialise()
    s.step(0.1)
    assert (s._a0.value, s._a1.value, s._a2.value) == (1.0, -1.0, 0.0)  # BDF1 start
    s.step(0.05)  # ω = 1/2: a = ((1+2ω)/(1+ω), −(1+ω), ω²/(1+ω)) (variable-step BDF2)
    w = 0.5
    np.testing.assert_allclose([s._a0.value, s._a1.value, s._a2.value],
                               [(1 + 2 * w) / (1 + w), -(1 + w), w * w / (1 + w)], rtol=1e-15)
    # the coefficients differentiate exactly a quadratic in time: Σ a_i t_i² /dt = 2 t_{n+1}
    t = np.array([0.15, 0.1, 0.0])
    a = np.array([s._a0.value, s._a1.value, s._a2.value], dtype=float)
    assert a @ t**2 / 0.05 == pytest.approx(2 * 0.15, rel=1e-13)
    assert a @ t / 0.05 == pytest.approx(1.0, rel=1e-13) and abs(a.sum()) < 1e-15
