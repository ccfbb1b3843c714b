"""DFG 2D-1 (Schäfer & Turek 1996) with ε ≡ 1, β = 0: c_D, c_L and Δp within 0.5 %, in under a minute."""

import pytest

pytestmark = pytest.mark.fluid

from vans_cases import DFG_REF, dfg_2d1, dfg_2d2  # noqa: E402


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
    # coarse mesh (7.7 k dofs), 20 steps of Δt = 0.02 (CFL ≈ 1.5 at the cylinder) to t = 0.4
    mesh = {"h_cylinder": 0.02, "h_far": 0.04}
    cons = dfg_2d2(0.02, 0.4, "extrapolated-conservative", stop_speed=10 * U_M, **mesh)
    assert max(cons["u_max"]) > 10 * U_M           # the old default diverges (measured: by step 11)
    s1 = dfg_2d2(0.02, 0.4, "extrapolated", reuse_preconditioner=True, **mesh)
    s2 = dfg_2d2(0.01, 0.4, "extrapolated", reuse_preconditioner=True, **mesh)
    nw = dfg_2d2(0.02, 0.4, "newton", **mesh)
    for r in (s1, s2, nw):
        assert r["steps"] == round(0.4 / (r["t"][1] - r["t"][0]))
        assert max(r["u_max"]) < 2 * U_M              # bounded (measured 2.29 = 1.5 U_m)
    # Richardson estimate of the semi-implicit scheme's temporal error at Δt = 0.02 (order 2):
    # (4/3)|c_D(0.02) − c_D(0.01)|; the Newton result at the same Δt lies within twice that
    # (measured: |Δ| = 0.018, estimate 0.021).
    e_s = 4.0 / 3.0 * abs(s1["c_D"][-1] - s2["c_D"][-1])
    assert abs(s1["c_D"][-1] - nw["c_D"][-1]) <= 2 * e_s, (s1["c_D"][-1], s2["c_D"][-1], nw["c_D"][-1])
