"""The selectable drag laws against their papers: limits the papers state, values of the papers' equations
computed here by hand, the Richardson–Zaki exponents, the spread at φ = 0.4 against van der Hoef et al.
(2005), the documented jump of Gidaspow's switch, ranges and warnings. Pure numpy (no dolfinx).

Normalisation (docs/closures.md): B = β d²/η = 18 φ ε F, F = F_d/(3πηd ε|w|) (F = 1: Stokes).
"""

import math
import warnings

import numpy as np
import pytest

from vansfem.ibm.upscaling import van_der_hoef_drag
from vansfem.vans import closures as C

ETA, D, RHO = 1e-3, 2e-4, 1000.0


def _quiet(fn, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", C.ClosureRangeWarning)
        return fn(*a, **k)


# -- (3.1) with ξ ---------------------------------------------------------------------------------

def test_closure_lacaze_by_name_is_the_existing_law_and_its_values():
    # seed (3.1): β d²/η = 18 φ (1 − φ)^(−ξ); by hand at φ = 0.4: 18·0.4/0.6 = 12, 18·0.4/0.216 = 33.333…
    law1, law3 = C.drag_law("lacaze", xi=1), C.drag_law("3.1", xi=3)
    assert law1 == C.DragLaw("lacaze", 1.0) and law3 == C.DragLaw("lacaze", 3.0)
    assert law1.dimensionless(0.4) == pytest.approx(12.0, rel=1e-14)
    assert law3.dimensionless(0.4) == pytest.approx(100.0 / 3.0, rel=1e-14)
    # the call the coupling makes is unchanged (no slip argument, no Re_p factor)
    phi = np.array([0.1, 0.3, 0.58])
    np.testing.assert_array_equal(law3(phi, ETA, D), C.drag_lacaze(phi, ETA, D, 3.0))
    # φ → 0: Stokes' 3πηd per grain, F → 1
    assert law3.normalised_force(1e-9) == pytest.approx(1.0, rel=1e-8)


# -- Di Felice (1994) ---------------------------------------------------------------------------

def test_closure_di_felice_exponent_chi():
    # Di Felice (1994) eq. (13): χ = 3.7 − 0.65 exp(−(1.5 − log10 Re)²/2): its minimum 3.7 − 0.65 = 3.05
    # at Re = 10^1.5, and χ → 3.7 at both ends (the paper's figure of χ(Re)).
    assert C.di_felice_exponent(10**1.5) == pytest.approx(3.05, abs=1e-12)
    np.testing.assert_allclose(C.di_felice_exponent([1e-6, 1e9]), 3.7, atol=1e-6)
    # at Re = 1: 3.7 − 0.65 e^(−1.125) = 3.7 − 0.65·0.324652 = 3.488976 (by hand)
    assert C.di_felice_exponent(1.0) == pytest.approx(3.488976, abs=1e-6)


def test_closure_di_felice_through_the_law_uses_chi_and_dallavalle():
    # F = C_D0 Re/24 · ε^(−χ), C_D0 = (0.63 + 4.8/√Re)² (Dallavalle): at Re = 10^1.5 = 31.6228,
    # C_D0 = (0.63 + 4.8/5.623413)² = 1.483574² = 2.200992; F = 2.200992·31.62278/24 · ε^(−3.05)
    law = C.drag_law("di-felice")
    phi, re = 0.3, 10**1.5
    expected = 2.200992 * 31.62278 / 24.0 * 0.7 ** (-3.05)
    assert law.normalised_force(phi, re) == pytest.approx(expected, rel=1e-6)


def test_closure_di_felice_gives_richardson_zaki():
    # Di Felice fitted χ so that the fluidisation balance reproduces Richardson & Zaki (1954), Trans. Inst.
    # Chem. Eng. 32, 35: n = 4.65 for Re_t < 0.2 and n = 2.39 for Re_t > 500. In the model-A balance
    # (docs/closures.md §1) χ(Re → 0) = 3.7 implies n = χ + 1 = 4.7 and χ(Re → ∞) = 3.7 implies
    # n = (χ + 1)/2 = 2.35: the fit's own rounding is 0.05, the tolerance twice that. (With a model-B
    # reading of Di Felice's force the exponents would be 3.7 and 1.85: this test also fixes the convention.)
    law = C.drag_law("di-felice")
    for phi in (0.1, 0.3):
        assert C.richardson_zaki_exponent(law, phi, 1e-3) == pytest.approx(4.65, abs=0.1)
        assert C.richardson_zaki_exponent(law, phi, 1e9) == pytest.approx(2.39, abs=0.1)
    re_t = [C.hindered_settling_reynolds(law, 0.0, ar) for ar in (1e-3, 1e9)]
    assert re_t[0] < 0.2 and re_t[1] > 500


# -- Beetstra, van der Hoef & Kuipers (2007) ----------------------------------------------------

def test_closure_beetstra_stokes_limit():
    # φ → 0 and Re → 0: the Stokes drag 3πηd on one grain, F = 1, β = n·3πηd = 18ηφ/d²
    law = C.drag_law("beetstra")
    phi = 1e-10
    assert law(phi, ETA, D) == pytest.approx(18 * ETA * phi / D**2, rel=1e-4)
    assert law(phi, ETA, D, rho_f=RHO, slip=0.0) == pytest.approx(18 * ETA * phi / D**2, rel=1e-4)


def test_closure_beetstra_reduces_to_van_der_hoef_at_zero_reynolds():
    # Beetstra et al. (2007): the Re → 0 part is the lattice-Boltzmann fit of van der Hoef et al. (2005)
    # (vansfem.ibm.upscaling.van_der_hoef_drag, an independent implementation); tiny Re changes it by < 1e-6
    law = C.drag_law("beetstra")
    phi = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    np.testing.assert_allclose(law.normalised_force(phi, 0.0), van_der_hoef_drag(phi), rtol=1e-13)
    np.testing.assert_allclose(law.normalised_force(phi, 1e-8), van_der_hoef_drag(phi), rtol=1e-6)


def test_closure_beetstra_inertial_term_by_hand():
    # Beetstra et al. (2007), their F(φ, Re), at φ = 0.4, Re = 100, computed by hand:
    #   F0 = 10·0.4/0.36 + 0.36·(1 + 1.5·0.632456) = 11.111111 + 0.701526 = 11.812637
    #   F1 = 0.413·100/(24·0.36) · (1/0.6 + 3·0.4·0.6 + 8.4·100^−0.343)/(1 + 10^1.2 · 100^−1.3)
    #      = 4.780093 · (1.666667 + 0.72 + 8.4·0.206063)/(1 + 15.848932·0.0025119)
    #      = 4.780093·4.117596/1.039811 = 18.92892
    law = C.drag_law("beetstra")
    assert law.normalised_force(0.4, 100.0) == pytest.approx(11.812637 + 18.92892, rel=1e-6)


# -- Gidaspow: Ergun (ε ≤ 0.8) and Wen–Yu (ε > 0.8) -------------------------------------------------

def test_closure_gidaspow_ergun_branch_gives_ergun_pressure_drop():
    # Ergun (1952): −dp/dx = 150 η φ² U/(ε³ d²) + 1.75 ρ φ U²/(ε³ d), U = ε u superficial. Model A fixed bed:
    # 0 = −ε∇p − β u  ⇒  −dp/dx = β U/ε². By hand with η = d = ρ = U = 1: φ = 0.4: 150·0.16/0.216 = 111.111
    # + 1.75·0.4/0.216 = 3.240741; φ = 0.5: 300 + 7 = 307.
    law = C.drag_law("gidaspow")
    for phi, expected in ((0.4, 111.111111 + 3.240741), (0.5, 307.0)):
        eps = 1 - phi
        beta = law(phi, 1.0, 1.0, rho_f=1.0, slip=1.0 / eps)
        assert beta / eps**2 == pytest.approx(expected, rel=1e-6)
    # viscous limit against Carman–Kozeny (180 instead of 150): the ratio 150/180 exactly
    cf = C.drag_law("gidaspow").dimensionless(0.5) / (180 * 0.25 / 0.5)
    assert cf == pytest.approx(150 / 180, rel=1e-14)


def test_closure_gidaspow_wen_yu_branch():
    # Wen & Yu (1966) in Gidaspow's form: β = (3/4) C_D ρ φ ε |w| ε^−2.65/d, C_D = 24/Re (1 + 0.15 Re^0.687).
    # Re → 0: β d²/η = 18 φ ε^−2.65 (F = ε^−3.65); by hand at φ = 0.1: 1.8·0.9^−2.65 = 1.8·1.322079 = 2.379742
    law = C.drag_law("gidaspow")
    assert law.dimensionless(0.1) == pytest.approx(2.379742, rel=1e-6)
    # at φ → 0 it is the Schiller–Naumann single-sphere drag: F = 1 + 0.15 Re^0.687; Re = 10: 1.729611
    assert law.normalised_force(1e-9, 10.0) == pytest.approx(1.729611, rel=1e-6)
    # Re ≥ 1000: Newton's C_D = 0.44, F = 0.44 Re/24 ε^−1.65; at φ → 0, Re = 2000: 36.6667
    with pytest.warns(C.ClosureRangeWarning, match="re_p"):       # beyond the stated 1000
        assert law.normalised_force(1e-9, 2000.0) == pytest.approx(0.44 * 2000 / 24, rel=1e-6)
    # Wen–Yu's voidage ε^−3.65 in F gives Richardson–Zaki's low-Re n = 4.65 in the model-A balance (Re → 0)
    assert C.richardson_zaki_exponent(law, 0.1, 1e-6) == pytest.approx(4.65, abs=2e-3)


def test_closure_gidaspow_switch_is_discontinuous_by_the_documented_jump():
    # At ε = 0.8 (φ = 0.2) the two branches differ: at Re → 0 Ergun/Wen–Yu = (150/18) φ ε^1.65
    # = 8.333333·0.2·0.8^1.65 = 1.666667·0.691988 = 1.153313 (by hand). The switch is not smoothed.
    law = C.drag_law("gidaspow")
    dense, dilute = law.dimensionless(0.2 + 1e-12), law.dimensionless(0.2 - 1e-12)
    assert dense / dilute == pytest.approx(1.153313, rel=1e-6)
    assert law.dimensionless(0.2) == pytest.approx(dense, rel=1e-9)     # ε = 0.8 belongs to Ergun
    # at Re = 100 (docs/closures.md table): (7.5 + 1.75·0.25·100)/(6.503004·(1 + 0.15·100^0.687))
    jump = law.dimensionless(0.2 + 1e-12, 100.0) / law.dimensionless(0.2 - 1e-12, 100.0)
    assert jump == pytest.approx((7.5 + 43.75) / (6.503004 * (1 + 0.15 * 100**0.687)), rel=1e-6)


# -- all laws at one documented point ---------------------------------------------------------

def test_closure_drag_laws_at_phi_04_against_van_der_hoef():
    # φ = 0.4, Re_p → 0, against the lattice-Boltzmann drag of random arrays, van der Hoef et al. (2005)
    # J. Fluid Mech. 528, 233: F = 11.8126 (their fit; its spread against their data is a few per cent).
    # The laws do not all agree: each ratio F_law/F_vdH is the closed form stated in docs/closures.md §2.
    f_ref = van_der_hoef_drag(0.4)
    assert f_ref == pytest.approx(10 * 0.4 / 0.36 + 0.36 * (1 + 1.5 * math.sqrt(0.4)), rel=1e-14)
    laws = {"beetstra": C.drag_law("beetstra"), "gidaspow": C.drag_law("gidaspow"),
            "di-felice": C.drag_law("di-felice"), "xi=1": C.drag_law("lacaze", xi=1),
            "xi=3": C.drag_law("lacaze", xi=3)}
    r = {k: _quiet(v.normalised_force, 0.4, 0.0) / f_ref for k, v in laws.items()}
    # Beetstra: the same fit (to round-off)
    assert r["beetstra"] == pytest.approx(1.0, abs=1e-12)
    # Ergun: 150/180 of Carman–Kozeny, which is vdH's first term 10φ/ε²: (150/18)(φ/ε²)/F = 0.78384
    assert r["gidaspow"] == pytest.approx(150 / 18 * 0.4 / 0.36 / f_ref, rel=1e-12)
    assert 0.75 < r["gidaspow"] < 0.80
    # Di Felice: 0.96 ε^−3.7 (Dallavalle's 23.04/Re instead of 24/Re, Richardson–Zaki voidage): 0.538
    assert r["di-felice"] == pytest.approx(0.96 * 0.6**-3.7 / f_ref, rel=1e-6)
    # (3.1): ε^−(1+ξ); the seed's bracket ξ ∈ [1, 3] gives 0.235–0.653, below the LB drag (docs/ibm.md)
    assert r["xi=1"] == pytest.approx(0.6**-2 / f_ref, rel=1e-12)
    assert r["xi=3"] == pytest.approx(0.6**-4 / f_ref, rel=1e-12)
    assert r["xi=1"] < r["di-felice"] < r["xi=3"] < r["gidaspow"] < r["beetstra"]


# -- ranges, warnings, errors -----------------------------------------------------------------

@pytest.mark.parametrize("name", ["di-felice", "beetstra", "gidaspow"])
def test_closure_drag_range_warnings(name):
    law = C.drag_law(name)
    lo, hi = law.validity["phi"]
    with pytest.warns(C.ClosureRangeWarning, match="phi"):
        law(np.array([0.3, hi + 0.05]), ETA, D, rho_f=RHO, slip=1e-3)
    re_hi = law.validity["re_p"][1]
    slip = 2 * re_hi * ETA / (RHO * 0.7 * D)
    with pytest.warns(C.ClosureRangeWarning, match="re_p"):
        law(0.3, ETA, D, rho_f=RHO, slip=slip)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        law(np.array([0.3, hi]), ETA, D, rho_f=RHO, slip=np.array([0.1, 0.1]) * ETA / (RHO * D) * 10)


def test_closure_drag_law_by_name_errors():
    with pytest.raises(ValueError, match="unknown: allowed"):
        C.drag_law("stokes")
    with pytest.raises(ValueError, match="takes no parameter"):
        C.drag_law("beetstra", xi=2)
    with pytest.raises(ValueError, match=r"xi = 7 is out of range: allowed \[0, 5\]"):
        C.drag_law("lacaze", xi=7)
    with pytest.raises(ValueError, match="xi"):
        C.drag_law("lacaze", xi=float("nan"))
    with pytest.raises(ValueError, match="applies only to kind 'lacaze'"):
        C.DragLaw("gidaspow", 2.0)
    with pytest.raises(ValueError, match="DragLaw.kind"):
        C.DragLaw("wen-yu")
    assert C.drag_law("Ergun-Wen-Yu") == C.DragLaw("gidaspow")
    assert C.drag_law("di_felice").kind == "di-felice"
    assert not C.drag_law("lacaze").needs_slip and C.drag_law("beetstra").needs_slip


def test_closure_drag_relaxation_time():
    # τ_p = m/β_i = ρ_p φ/β: for (3.1) ρ_p d²/(18η) (1 − φ)^ξ (vansfem.runs.scene.relaxation_time)
    law = C.drag_law("lacaze", xi=3)
    tau = law.relaxation_time(0.64, 2500.0, ETA, D)
    assert tau == pytest.approx(2500 * D**2 / (18 * ETA) * 0.36**3, rel=1e-13)
    assert law.relaxation_time(0.64, 2500.0, ETA, D, model="B") == pytest.approx(tau * 0.36, rel=1e-13)
    # Beetstra at φ = 0.64 (outside its range: no warning escapes): β d²/η = 18·0.64·0.36·F(0.64)
    f = 10 * 0.64 / 0.36**2 + 0.36**2 * (1 + 1.5 * 0.8)
    tau_b = C.drag_law("beetstra").relaxation_time(0.64, 2500.0, ETA, D)
    assert tau_b == pytest.approx(2500 * 0.64 * D**2 / (ETA * 18 * 0.64 * 0.36 * f), rel=1e-12)


def test_closure_closure_laws_from_a_scene_section():
    # the wiring function: with a section that has only today's keys it builds what the runner builds
    from vansfem.runs.scene import FluidParameters

    drag, visc = C.closure_laws(FluidParameters(model="A", stokes=0.5, density_ratio=1.6, drag_exponent=2.0,
                                                viscosity_order=0))
    assert drag == C.DragLaw("lacaze", xi=2.0) and visc.kind == "series" and visc.order == 0
    assert visc(0.4) == 1.0

    class Fluid:                                   # the keys the scene will gain (docs/closures.md §4)
        drag_law = "beetstra"
        drag_exponent = 1.0
        viscosity_law = "krieger-dougherty"
        viscosity_phi_max = 0.64
        intrinsic_viscosity = 2.5

    drag, visc = C.closure_laws(Fluid())
    assert drag == C.DragLaw("beetstra") and visc == C.ViscosityLaw("krieger-dougherty", phi_max=0.64)
    Fluid.drag_law = "nonsense"
    with pytest.raises(ValueError, match="fluid.drag_law = 'nonsense'"):
        C.closure_laws(Fluid())
    Fluid.drag_law, Fluid.viscosity_phi_max = "beetstra", 0.9
    with pytest.raises(ValueError, match="fluid.viscosity_law.*phi_max = 0.9 is out of range"):
        C.closure_laws(Fluid())
