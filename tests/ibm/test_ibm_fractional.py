"""IBMFlow(scheme="fractional"): the rotational incremental pressure correction.

References:
- Guermond, Minev & Shen, CMAME 195, 6011 (2006), §3.4: the rotational incremental scheme with BDF2
  is second order in time for the velocity (L²), BDF1 first order;
- the decaying Taylor–Green vortex, an exact Navier–Stokes solution on the periodic square
  (Taylor 1923, Phil. Mag. 46, 671; the 3D case is Taylor & Green 1937):
  u = e^{−2νk²t} (sin kx cos ky, −cos kx sin ky);
- discrete momentum conservation on a periodic box: the velocity step tested with a constant gives
  ρ d/dt ∫ ũ = ∫ f(ũ) (conservative convection, ∫∇p* = 0), so the grains receive −∫ f exactly;
- at a steady state the increment vanishes and ∇·ũ = 0 weakly: the steady Taylor–Hood penalised
  problem, i.e. the monolithic steady solve;
- hydrostatics: a fluid at rest under gravity in a box with a traction-free top stays at rest;
- plane Couette flow u = U y e_x, an exact steady solution in P2.
"""

import json
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).parent

pytestmark = [pytest.mark.fluid]


def _run(run_mpi, n_ranks, *which):
    proc = run_mpi(HERE / "fractional_cases.py", *which, n=n_ranks, timeout=900,
                   in_process=n_ranks == 1)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


@pytest.fixture(scope="module")
def quick(run_mpi):
    return _run(run_mpi, 1, "transient", "transient_explicit", "rest", "couette", "taylor_green_quick")


@pytest.fixture(scope="module")
def quick2(run_mpi):
    # the Couette flow to the same t = 4 in 40 steps of Δt = 0.1 (fractional_cases.couette: the slowest mode
    # is left at 1e-14); 1 rank, measured: rel_l2 = 4.9e-11 (80 × 0.05) and 6.6e-11 (40 × 0.1), the solver's
    # floor, against the bound 1e-8. The 2-rank Couette run was ~60 % of this spawn's CPU time.
    return _run(run_mpi, 2, "transient", "transient_explicit", "rest", 'couette:{"dt": 0.1, "steps": 40}')


def _order(dt, err):
    return np.polyfit(np.log(dt), np.log(err), 1)[0]


@pytest.mark.parametrize("case", ["transient", "transient_explicit"])
def test_momentum_balance_holds_with_the_fractional_scheme(quick, case):
    for k, s in enumerate(quick[case]):
        scale = max(abs(np.array(s["dPdt"])).max(), 1e-30)
        # the fluid's momentum changes only through the forcing (to the Krylov tolerance, rtol 1e-10)
        assert np.allclose(s["F_no_rate"], -np.array(s["dPdt"]), atol=1e-9 * scale), k
        assert np.allclose(s["forcing"], s["dPdt"], atol=1e-9 * scale), k
        assert np.dot(s["F"], [0.3, 0.1]) < 0 and s["T"] < 0          # a dragged grain is resisted


@pytest.mark.parametrize("convection", ["fractional_bdf2", "explicit_bdf2"])
def test_taylor_green_bdf2_is_second_order(quick, convection):
    r = quick["taylor_green_quick"]
    p2 = _order(np.array(r["dt"]), r[convection])        # Oseen (implicit) or extrapolated convection
    assert 1.8 < p2 < 2.3, p2


def test_hydrostatic_state_stays_at_rest(quick):
    r = quick["rest"]
    assert r["traction"]                                # the top is found to be traction-free
    assert r["umax"] < 1e-10 * r["gdt"]                 # g Δt is what an unbalanced gravity would give


def test_couette_flow_with_a_moving_wall_is_exact(quick):
    # u = U y is in P2 and is the steady state; the wall velocity enters through the lifting of the
    # fixed (mass, viscous) and varying parts of the velocity operator alike
    assert quick["couette"]["rel_l2"] < 1e-8
    assert not quick["couette"]["traction"]             # walls + periodic x: a closed box


@pytest.mark.mpi
def test_two_ranks_equal_one_rank(quick, quick2):
    for case in ("transient", "transient_explicit"):
        for a, b in zip(quick[case], quick2[case], strict=True):
            assert np.allclose(a["F"], b["F"], rtol=1e-7, atol=1e-9)
            assert b["T"] == pytest.approx(a["T"], rel=1e-7)
    assert quick2["rest"]["umax"] < 1e-10 * quick2["rest"]["gdt"]
    assert quick2["couette"]["rel_l2"] < 1e-8


@pytest.mark.slow
def test_taylor_green_time_order(run_mpi):
    r = _run(run_mpi, 1, "taylor_green")["taylor_green"]
    dt = np.array(r["dt"])
    p2 = _order(dt, r["fractional_bdf2"])
    p1 = _order(dt, r["fractional_bdf1"])
    assert 1.8 < p2 < 2.3, p2
    assert 0.8 < p1 < 1.3, p1
    # the monolithic BDF2 error is the time-discretisation floor the splitting adds to
    assert np.all(np.array(r["monolithic_bdf2"]) <= np.array(r["fractional_bdf2"]) * 1.01)


@pytest.mark.slow
def test_cylinder_array_fractional_matches_monolithic(run_mpi):
    r = _run(run_mpi, 1, "cylinder")["cylinder"]
    dt = np.array(r["dt"])
    diff = np.abs(np.array(r["fractional"]["F"]) - np.array(r["monolithic"]["F"]))
    assert _order(dt, diff) > 1.7, diff                 # the splitting error is second order (fixed τ)
    # τ = Δt (seed (1.3)): the penalty acts on ũ, not on u^{n+1}; the extra term (Δt/τ) α ∇φ/c0 is
    # O(Δt²/τ) = O(Δt) — at least first order
    diff = np.abs(np.array(r["tau_dt_fractional"]["F"]) - np.array(r["tau_dt_monolithic"]["F"]))
    assert _order(dt, diff) > 0.9, diff
    s = r["steady"]
    assert s["F_change_last_step"] < 1e-9 * abs(s["F_fractional"])
    assert s["F_fractional"] == pytest.approx(s["F_monolithic"], rel=1e-6)
    assert s["U_fractional"] == pytest.approx(s["U_monolithic"], rel=1e-6)


def test_bad_input_is_rejected():
    import dolfinx_solver  # noqa: F401
    from dolfinx import mesh
    from mpi4py import MPI

    from vansfem.ibm.fluid import IBMFlow
    from vansfem.ibm.indicator import InterfaceModel

    msh = mesh.create_unit_square(MPI.COMM_SELF, 4, 4)
    ok = {"rho": 1.0, "eta": 1.0, "interface": InterfaceModel.ro(0.1), "dt": 0.1}
    with pytest.raises(ValueError, match="scheme"):
        IBMFlow(msh, **ok, scheme="projection")
    with pytest.raises(ValueError, match="pressure_update"):
        IBMFlow(msh, **ok, scheme="fractional", pressure_update="curl")
    with pytest.raises(ValueError, match="convection"):
        IBMFlow(msh, **ok, convection="explicit")                  # only with the fractional scheme
    with pytest.raises(ValueError, match="petsc_options"):
        IBMFlow(msh, **ok, scheme="fractional", petsc_options={"ksp_type": "cg"})
