"""DFG 2D-1 (Schäfer & Turek 1996) with ε ≡ 1, β = 0: c_D, c_L and Δp within 0.5 %, in under a minute."""

import pytest

pytestmark = pytest.mark.fluid

from vans_cases import DFG_2D2_RANGE, DFG_REF, dfg_2d1, dfg_2d2, shedding_statistics  # noqa: E402


def test_dfg_2d1_within_half_percent():
    r = dfg_2d1()
    for key, ref in DFG_REF.items():
        assert r[key] == pytest.approx(ref, rel=5e-3), (key, r)
    assert r["wall"] < 60.0, r


# DFG 2D-2 from rest (U_m = 1.5, Re = 100, ε ≡ 1, β = 0): the semi-implicit scheme must stay bounded
# where the conservative form diverges (docs/theory.md §5.1: its ½∫(∇·u*)|u|² has no sign for the
# Taylor–Hood u*), and agree with Newton's scheme to the temporal error.
U_M = 1.5


def test_energy_stable_dfg_cylinder_quick():
    # coarse mesh (7.7 k dofs), 15 steps of Δt = 0.02 to t = 0.3
    mesh = {"h_cylinder": 0.02, "h_far": 0.04}
    cons = dfg_2d2(0.02, 0.3, "extrapolated-conservative", stop_speed=10 * U_M, **mesh)
    assert max(cons["u_max"]) > 10 * U_M           # the old default diverges (measured: by step 11)
    s1 = dfg_2d2(0.02, 0.3, "extrapolated", reuse_preconditioner=True, **mesh)
    s2 = dfg_2d2(0.01, 0.3, "extrapolated", reuse_preconditioner=True, **mesh)
    # Newton to 1e-8 (c_D equal to 1e-13 to the 1e-10 default, measured): one iteration fewer per step
    nw = dfg_2d2(0.02, 0.3, "newton", nonlinear_rtol=1e-8, **mesh)
    for r in (s1, s2, nw):
        assert r["steps"] == round(0.3 / (r["t"][1] - r["t"][0]))
        assert max(r["u_max"]) < 2 * U_M              # bounded (measured 2.24–2.34 = 1.5–1.6 U_m)
    # Richardson estimate of the semi-implicit scheme's temporal error at Δt = 0.02 (order 2):
    # (4/3)|c_D(0.02) − c_D(0.01)|; the Newton result at the same Δt lies within twice that
    # (measured at t = 0.3: |Δ| = 0.045, estimate 0.042; at t = 0.4: 0.018, 0.021).
    e_s = 4.0 / 3.0 * abs(s1["c_D"][-1] - s2["c_D"][-1])
    assert abs(s1["c_D"][-1] - nw["c_D"][-1]) <= 2 * e_s, (s1["c_D"][-1], s2["c_D"][-1], nw["c_D"][-1])


def dfg_long_checks(runs):
    """The t = 10 assertions, on runs[(convection, Δt)] of dfg_2d2 (h_cylinder = 0.004, 27 k dofs)."""
    for (_, dt), r in runs.items():
        assert r["steps"] == round(10.0 / dt)
        assert max(r["u_max"]) < 2 * U_M                # bounded throughout (measured ≤ 2.54 = 1.7 U_m)
    stats = {key: shedding_statistics(r, 8.0) for key, r in runs.items()}
    for st in stats.values():
        assert st["periods"] >= 5                       # periodic shedding over t ∈ [8, 10]
    S = {dt: stats[("extrapolated", dt)] for dt in (0.02, 0.01, 0.0025)}
    N = {dt: stats[("newton", dt)] for dt in (0.02, 0.01)}
    for q in ("c_D_max", "c_L_max", "St"):
        # Both schemes tend to the same limit. Newton's: its Richardson extrapolation (4 N(0.01) − N(0.02))/3,
        # with the error estimate |N(0.02) − N(0.01)|/3 at Δt = 0.01; the semi-implicit one's: the Δt = 0.0025
        # run, with |S(0.01) − S(0.0025)|/15 (order 2). They agree within the sum of those temporal errors.
        n_star = (4.0 * N[0.01][q] - N[0.02][q]) / 3.0
        e_n = abs(N[0.02][q] - N[0.01][q]) / 3.0
        e_s = abs(S[0.01][q] - S[0.0025][q]) / 15.0
        assert abs(S[0.0025][q] - n_star) <= e_n + e_s, (q, S, N)
    for q in ("c_D_max", "St"):
        # the semi-implicit scheme converges in Δt: the error at 0.01 is at most half that at 0.02 (order 2:
        # a quarter). (c_L_max is left out: its error changes sign between Δt = 0.02 and 0.01.)
        assert abs(S[0.01][q] - S[0.0025][q]) <= 0.5 * abs(S[0.02][q] - S[0.0025][q]), (q, S)
    # the finest run against the published ranges of Schäfer & Turek (1996), DFG 2D-2
    for q in ("c_D_max", "St"):
        lo, hi = DFG_2D2_RANGE[q]
        assert lo <= S[0.0025][q] <= hi, (q, S[0.0025][q])


@pytest.mark.slow
def test_energy_stable_dfg_cylinder_to_t10():
    # The case to t = 10: semi-implicit Δt = 0.0025, 0.01, 0.02 (CFL 1.5, 6.2, 12 by
    # vansfem.vans.timestep's definition), Newton Δt = 0.01, 0.02; ~1 h of one core with the reuse.
    runs = {(conv, dt): dfg_2d2(dt, 10.0, conv, h_cylinder=0.004, h_far=0.03, reuse_preconditioner=True)
            for conv, dt in (("extrapolated", 0.02), ("extrapolated", 0.01), ("extrapolated", 0.0025),
                             ("newton", 0.02), ("newton", 0.01))}
    dfg_long_checks(runs)
