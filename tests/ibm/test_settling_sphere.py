"""vansfem.ibm.axisym: the axisymmetric penalised fluid and a sphere settling in a closed cylinder.

References (sources in vansfem/ibm/axisym.py):
- manufactured solution of the steady axisymmetric Oseen problem: P2 velocity error O(h³);
- Haberman & Sayre (1958) wall factor K(λ = 0.1) = 1.2633 for a sphere translating on the axis of a
  long cylinder in Stokes flow, cross-checked against Bohlin's (1960) series (Faxén's extended);
- Schiller & Naumann (1933) drag, combined with K as F = 3πηdU (1 + 0.15 Re^0.687) K(λ);
- the grain's equation m_g dV/dt = F + m_g g of the monolithic coupling, with F of (1.4) re-evaluated
  from the assembled ∫ f (must hold to round-off);
- the steady Navier–Stokes drag in the sphere's frame (no time stepping, no coupling) at the settling
  run's terminal velocity must carry the sphere's net weight (Galilean invariance of the terminal state).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vansfem.ibm.axisym import (
    bohlin_wall_factor,
    di_felice_wall_factor,
    haberman_sayre,
    schiller_naumann,
    terminal_velocity,
)

HERE = Path(__file__).parent

pytestmark = [pytest.mark.fluid]


def _run(run_mpi, n_ranks, *args):
    proc = run_mpi(HERE / "axisym_settling_case.py", *map(str, args), n=n_ranks, timeout=900,
                   in_process=n_ranks == 1)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def test_wall_factor_and_drag_references():
    # Haberman–Sayre and Bohlin's series are independent fits of the same Stokes problem
    assert abs(haberman_sayre(0.1) / bohlin_wall_factor(0.1) - 1) < 1e-4
    assert abs(haberman_sayre(0.1) - 1.2633) < 1e-4
    assert haberman_sayre(0.0) == 1.0 and schiller_naumann(0.0) == 1.0
    # Di Felice at Re → 0 is within 0.5 % of the Stokes wall factor (module docstring)
    assert abs(di_felice_wall_factor(0.1, 0.0) / haberman_sayre(0.1) - 1) < 5e-3
    # the terminal velocity balances the net weight
    d, rho_p, rho, eta, g = 1e-3, 2500.0, 1000.0, 1e-3, 9.81
    u, re = terminal_velocity(d, rho_p, rho, eta, g, 0.1)
    drag = 3 * math.pi * eta * d * u * schiller_naumann(re) * haberman_sayre(0.1)
    assert abs(drag / ((rho_p - rho) * math.pi * d**3 / 6 * g) - 1) < 1e-12
    # Stokes limit: U = (ρ_p − ρ) g d² / (18 η K)
    u0, _ = terminal_velocity(1e-5, rho_p, rho, eta, g, 0.1)
    assert abs(u0 / ((rho_p - rho) * g * 1e-10 / (18 * eta * haberman_sayre(0.1))) - 1) < 1e-3
    for bad in (lambda: haberman_sayre(1.0), lambda: schiller_naumann(-1.0),
                lambda: terminal_velocity(d, 900.0, rho, eta, g, 0.1),
                lambda: terminal_velocity(d, rho_p, rho, eta, g, 0.1, wall="x")):
        with pytest.raises(ValueError):
            bad()


def test_axisymmetric_oseen_operator_converges_third_order():
    import dolfinx_solver  # noqa: F401
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from meshes.refined import refined_box
    from vansfem.ibm.axisym import AxisymmetricSphereFlow
    from vansfem.ibm.indicator import InterfaceModel

    comm = MPI.COMM_WORLD
    rho, eta = 10.0, 1.0              # convection as strong as viscosity: the test sees the Oseen term
    errs = []
    for h in (1 / 8, 1 / 16):
        tm = refined_box(comm, [0, 0], [1, 1], h_coarse=h, name="axisym_mms")
        flow = AxisymmetricSphereFlow(tm, rho, eta, InterfaceModel.ri(0.01), dt=1.0, penalty_time=1.0)
        x = ufl.SpatialCoordinate(tm.mesh)
        r, z = x[0], x[1]
        # u = curl(ψ e_θ)/r with ψ = r²(1 − r²)² sin²(πz): divergence-free, u_r = 0 on the axis, u = 0 on
        # the walls r = 1, z = 0, 1
        ur = -r * (1 - r**2) ** 2 * 2 * np.pi * ufl.sin(np.pi * z) * ufl.cos(np.pi * z)
        uz = (2 * (1 - r**2) ** 2 - 4 * r**2 * (1 - r**2)) * ufl.sin(np.pi * z) ** 2
        ue = ufl.as_vector((ur, uz))
        pe = ufl.cos(np.pi * r) * ufl.cos(np.pi * z)

        def lap(f, r=r):
            return f.dx(0).dx(0) + f.dx(0) / r + f.dx(1).dx(1)

        # strong form, cylindrical coordinates without swirl: ρ(u·∇)u − η(Δu_r − u_r/r², Δu_z) + ∇p
        body = rho * ufl.dot(ufl.grad(ue), ue) - eta * ufl.as_vector((lap(ur) - ur / r**2, lap(uz))) \
            + ufl.grad(pe)
        flow.solve_oseen(ue, body)
        uh = flow.w.sub(0)
        wgt = 2 * np.pi * r
        e = comm.allreduce(fem.assemble_scalar(fem.form(ufl.inner(uh - ue, uh - ue) * wgt * ufl.dx)))
        nrm = comm.allreduce(fem.assemble_scalar(fem.form(ufl.inner(ue, ue) * wgt * ufl.dx)))
        errs.append(math.sqrt(e / nrm))
    rate = math.log(errs[0] / errs[1]) / math.log(2)
    assert 2.8 < rate < 3.3, (errs, rate)          # measured 3.01 (h = 1/8 → 1/16), 3.00 (→ 1/32)
    assert errs[1] < 5e-4                           # measured 3.27e-4


def test_stokes_drag_in_a_closed_tube_approaches_haberman_sayre():
    import dolfinx_solver  # noqa: F401
    from mpi4py import MPI

    from vansfem.ibm.axisym import AxisymmetricSphereFlow, container_mesh
    from vansfem.ibm.indicator import InterfaceModel, solid_volume

    comm = MPI.COMM_WORLD
    k_ref = haberman_sayre(0.1)
    errs, vol = [], []
    for n in (5, 10):
        dx = 1.0 / n
        tm = container_mesh(comm, 1.0, n, 5.0, 30.0, (14.2, 15.8))
        model = InterfaceModel.ri(dx)
        flow = AxisymmetricSphereFlow(tm, 1.0, 1.0, model, dt=1.0, penalty_time=dx**2 / 1000)
        flow.set_sphere(15.0, 0.5)
        k = -flow.stokes_drag(1.0) / (3 * math.pi)
        errs.append(k / k_ref - 1)
        vol.append(flow.solid_volume / solid_volume(0.5, model) - 1)
    # measured +4.12 %, +2.34 % (then +1.40 %, +0.58 % at d/Δx = 20, 40: first order, σ = Δx)
    assert 0 < errs[1] < errs[0] < 0.06, errs
    assert errs[1] < 0.03
    # the P1 interpolant of α in the meridional plane integrates (with 2πr) to the exact V_solid of the
    # profile; measured relative excess 5.07e-2, 1.02e-2, 2.6e-3, 8.8e-4 at d/Δx = 5, 10, 20, 40
    assert 0 < vol[1] < vol[0] / 3 and vol[1] < 0.015, vol


@pytest.fixture(scope="module")
def coarse(run_mpi):
    return _run(run_mpi, 1, 5, 1.0, 4.0, 1.0)


def test_monolithic_coupling_satisfies_the_grain_equation(coarse):
    # m_g dV/dt = F + m_g g with F of (1.4) rebuilt from the assembled ∫ f: exact up to round-off
    assert coarse["residual"] < 1e-9, coarse["residual"]


def test_coarse_settling_terminal_velocity(coarse):
    # d/Δx = 5, Re_t = 1, R_i, Λ = 10³, Δt = 0.1 d²ρ/η (Δx/(2U_t)), 40 steps. Measured U_h/U_t = 1.070,
    # drift 1.6e-3; U_h/U_t − 1 = +9.3 % at d/Δx = 10 (docs/ibm.md §5): the bound is that table's,
    # not the reference's accuracy
    err = coarse["U_h"] / coarse["U_ref"] - 1
    assert 0.0 < err < 0.15, err
    assert abs(coarse["drift"]) < 0.01, coarse["drift"]
    # Galilean invariance of the terminal state: the steady sphere-frame Navier–Stokes drag at U_h
    # carries the net weight (measured ratio 0.988)
    ratio = _frame_weight_ratio(5, coarse)
    assert abs(ratio - 1) < 0.03, ratio


@pytest.mark.mpi
def test_two_ranks_give_the_same_settling(run_mpi, coarse):
    # the first 6 steps of the coarse case on 2 ranks (same mesh, built on rank 0 and distributed);
    # measured 4.5e-14 relative
    par = _run(run_mpi, 2, 5, 1.0, 4.0, 1.0, 6)
    assert par["ranks"] == 2
    v2 = np.array(par["v"])
    v1 = np.array(coarse["v"])[: v2.shape[0]]
    assert v2.shape == (6,)
    assert np.max(np.abs(v1 - v2)) < 1e-8 * np.max(np.abs(v1)), np.max(np.abs(v1 - v2))


def _frame_weight_ratio(d_over_dx: float, res: dict) -> float:
    """3πηd U_h K_eff(Re_h) / ((ρ_p − ρ) V_s g): the steady sphere-frame drag at the settling run's U_h."""
    import dolfinx_solver  # noqa: F401
    from mpi4py import MPI

    from vansfem.ibm.axisym import SETTLING_CASE as C
    from vansfem.ibm.axisym import container_mesh, frame_drag
    from vansfem.ibm.indicator import InterfaceModel

    dx = C["d"] / d_over_dx
    tm = container_mesh(MPI.COMM_WORLD, C["d"], d_over_dx, C["radius"], C["height"], (9.2, 10.8))
    u = res["U_h"]
    k, _ = frame_drag(tm, C["d"], 10.0, C["rho"], C["eta"], u, InterfaceModel.ri(dx), dx**2 / 1000.0)
    weight = (C["rho_p"] - C["rho"]) * math.pi * C["d"] ** 3 / 6 * res["g"]
    return 3 * math.pi * C["eta"] * C["d"] * u * k / weight


@pytest.mark.slow
def test_settling_at_re_1_carries_its_weight_with_the_steady_drag(run_mpi):
    # d/Δx = 20, Re_t = 1: the coupled, time-stepped, moving-grain run ends where the steady Navier–Stokes
    # drag of a fixed sphere in the sphere's frame balances the net weight (Galilean invariance). The
    # difference is the error of the moving indicator and of the time stepping (measured: see
    # docs/ibm.md §5).
    res = _run(run_mpi, 1, 20, 1.0, 8.0, 0.5)
    assert res["residual"] < 1e-9
    assert abs(res["drift"]) < 0.01, res["drift"]
    ratio = _frame_weight_ratio(20, res)
    assert abs(ratio - 1) < 0.03, ratio


@pytest.mark.slow
def test_settling_in_the_stokes_regime_within_5_percent_of_haberman_sayre(run_mpi):
    # d/Δx = 20, Re_t = 0.1 (where the inertial correction, 3 %, is smaller than the bound): terminal
    # velocity against U_t of Haberman–Sayre × Schiller–Naumann, within 5 % (issue 5 §5).
    res = _run(run_mpi, 1, 20, 0.1, 3.0, 0.5)
    assert res["residual"] < 1e-9
    assert abs(res["drift"]) < 0.01, res["drift"]
    err = res["U_h"] / res["U_ref"] - 1
    assert abs(err) < 0.05, err
