"""Closure laws of the mesoscale (VANS) model: drag coefficient β(φ) and effective viscosity η_eff(φ).

Every function is *pure* and works on numpy arrays (or Python floats) and on UFL expressions alike, so
that the same law is used by the fluid forms (UFL, compiled once) and by the coupling/DEM side (numpy,
per particle). The numeric path checks the validity range and warns (``ClosureRangeWarning``) when a
value lies outside it; the symbolic path cannot check and does not.

This module never imports dolfinx; ``ufl`` is imported lazily, only when a UFL expression is passed to
a law that needs a transcendental function or a switch (Di Felice, Beetstra, Gidaspow).

Symbols (SI units): φ solid volume fraction [-], ε = 1 − φ fluid fraction [-], η fluid dynamic viscosity
[Pa s], ρ_f fluid density [kg m⁻³], d grain diameter [m], Re_p particle Reynolds number [-],
β drag coefficient per unit volume [kg m⁻³ s⁻¹] so that the force density on the fluid is
β (⟨v⟩_p − u) [N m⁻³].

Conventions shared by every drag law (docs/closures.md):

- β is the model-A coefficient: the drag it gives excludes the mean-pressure-gradient force −V_p∇p (a
  separate term of model A); model B uses β/ε (vansfem.coupling.step). Per grain, β_i = V_i β(φ)/φ.
- The slip w = ⟨v⟩_p − u is the *interstitial* slip (u is the intrinsic fluid velocity); the superficial
  slip is ε w. Every Reynolds number is Re_p = ρ_f ε |w| d/η (superficial, `reynolds_particle`), the
  convention of Di Felice (1994), Beetstra et al. (2007) and Gidaspow (1994).
- In the normalisation of van der Hoef et al. (2005), F = F_d/(3πηd ε|w|) (F = 1: Stokes drag on one
  sphere), β d²/η = 18 φ ε F: `DragLaw.normalised_force` returns F, `DragLaw.dimensionless` β d²/η.
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "ClosureRangeWarning",
    "DragLaw",
    "ViscosityLaw",
    "drag_lacaze",
    "drag_ergun_viscous",
    "drag_ergun",
    "drag_di_felice",
    "drag_beetstra",
    "drag_gidaspow",
    "di_felice_exponent",
    "reynolds_particle",
    "viscosity_ratio_series",
    "viscosity_ratio_krieger_dougherty",
    "viscosity_ratio_eilers",
    "drag_law",
    "viscosity_law",
    "closure_laws",
    "hindered_settling_reynolds",
    "richardson_zaki_exponent",
    "DRAG_LAWS",
    "VISCOSITY_LAWS",
    "GIDASPOW_SWITCH",
    "PHI_MAX_DEFAULT",
    "ZETA_DEFAULT",
]

#: ζ of (3.2), fitted on the IBM/DEM data of the seed (§3.1).
ZETA_DEFAULT = 16.0

#: φ_m of Krieger–Dougherty and Eilers when none is given (random close packing ≈ 0.63–0.64).
PHI_MAX_DEFAULT = 0.63

#: ε at which Gidaspow (1994) switches from Ergun (ε ≤ 0.8) to Wen–Yu (ε > 0.8).
GIDASPOW_SWITCH = 0.8


class ClosureRangeWarning(UserWarning):
    """A closure law was evaluated outside the range in which its source validates it."""


def _is_numeric(x: Any) -> bool:
    """True for Python numbers and numpy arrays/scalars (the path that can check ranges)."""
    return isinstance(x, (numbers.Number, np.ndarray, np.generic)) or (
        isinstance(x, (list, tuple)) and all(isinstance(v, numbers.Number) for v in x)
    )


def _as_array(x: Any) -> Any:
    return np.asarray(x, dtype=float) if isinstance(x, (list, tuple)) else x


def _check_range(name: str, x: Any, lo: float, hi: float, law: str, *, lo_open: bool = False,
                 hi_open: bool = False) -> None:
    """Warn if a numeric argument leaves [lo, hi] (open ends where asked)."""
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return
    bad_lo = (a <= lo) if lo_open else (a < lo)
    bad_hi = (a >= hi) if hi_open else (a > hi)
    if np.any(bad_lo | bad_hi) or not np.all(np.isfinite(a)):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        warnings.warn(
            f"{law}: {name} in [{np.nanmin(a):.4g}, {np.nanmax(a):.4g}] leaves the validity range "
            f"{lb}{lo:g}, {hi:g}{rb}",
            ClosureRangeWarning,
            stacklevel=3,
        )


def _require_positive(name: str, value: float) -> None:
    if not (isinstance(value, numbers.Real) and value > 0 and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


# ---------------------------------------------------------------------------------------------
# Drag laws β(φ)
# ---------------------------------------------------------------------------------------------


def reynolds_particle(phi: Any, slip: Any, d: float, rho_f: float, eta: float) -> Any:
    """Particle Reynolds number based on the superficial slip velocity.

    Re_p = ρ_f ε |⟨v⟩_p − u| d / η, ε = 1 − φ (Di Felice 1994 convention).

    Args:
        phi: solid volume fraction φ [-].
        slip: magnitude of the slip velocity |⟨v⟩_p − u| [m s⁻¹] (array or UFL scalar).
        d: grain diameter [m].
        rho_f: fluid density [kg m⁻³].
        eta: fluid dynamic viscosity [Pa s].

    Returns:
        Re_p [-], same kind (numpy/UFL) as the inputs.
    """
    _require_positive("d", d)
    _require_positive("eta", eta)
    if rho_f < 0:
        raise ValueError(f"rho_f must be >= 0, got {rho_f!r}")
    return rho_f * (1.0 - _as_array(phi)) * _as_array(slip) * d / eta


def drag_lacaze(phi: Any, eta: float, d: float, xi: float = 1.0, re_p: Any = None) -> Any:
    """Drag coefficient of the seed, eq. (3.1): β = 18 η/d² φ (1 − φ)^(−ξ) (1 + Re_p/60).

    Source: Lacaze, Bouteloup, Fry & Izard, *Immersed granular collapse*, supplement eq. (3.1)
    (eq. (2.6) of the main paper); ξ ∈ [1, 3] brackets the IBM/DEM data of its figure 6(a). The
    Re_p term is the weak inertial correction; omit it (``re_p=None``) in the viscous regime.

    Validity: 0 ≤ φ ≤ 0.65 (up to random close packing), 1 ≤ ξ ≤ 3, Re_p ≲ 1 (the seed's data have
    Re_p < 1; the linear correction is not meant for Re_p ≫ 1).

    Args:
        phi: solid volume fraction φ [-] (numpy array/float or UFL expression).
        eta: fluid dynamic viscosity η [Pa s].
        d: grain diameter d [m].
        xi: exponent ξ [-].
        re_p: particle Reynolds number Re_p [-] or None for the viscous law.

    Returns:
        β [kg m⁻³ s⁻¹].
    """
    _require_positive("eta", eta)
    _require_positive("d", d)
    if not (isinstance(xi, numbers.Real) and math.isfinite(xi)):
        raise ValueError(f"xi must be a finite real number, got {xi!r}")
    phi = _as_array(phi)
    if _is_numeric(phi):
        _check_range("phi", phi, 0.0, 0.65, "drag (3.1)")
        if not 1.0 <= xi <= 3.0:
            warnings.warn(f"drag (3.1): xi={xi:g} outside [1, 3]", ClosureRangeWarning, stacklevel=2)
    beta = 18.0 * eta / d**2 * phi * (1.0 - phi) ** (-xi)
    if re_p is not None:
        re_p = _as_array(re_p)
        if _is_numeric(re_p):
            _check_range("re_p", re_p, 0.0, 1.0, "drag (3.1)")
        beta = beta * (1.0 + re_p / 60.0)
    return beta


def drag_ergun_viscous(phi: Any, eta: float, d: float) -> Any:
    """Viscous (Blake–Kozeny) part of the Ergun law as a VANS drag coefficient.

    β = 150 η φ² / (ε d²), ε = 1 − φ. Source: Ergun (1952), Chem. Eng. Prog. 48, 89; written in
    the interstitial-velocity form of Gidaspow (1994), *Multiphase Flow and Fluidization*, eq. (5.78),
    which is the model A form: ε∇p = −β u for a fixed bed reproduces Δp/L = 150 η φ² U/(ε³ d²) with
    U = ε u the superficial velocity.

    Validity: dense beds, 0.2 ≤ φ ≤ 0.65 (Gidaspow switches to Wen–Yu below φ = 0.2).

    Args:
        phi: solid volume fraction φ [-].
        eta: fluid dynamic viscosity η [Pa s].
        d: grain diameter d [m].

    Returns:
        β [kg m⁻³ s⁻¹].
    """
    _require_positive("eta", eta)
    _require_positive("d", d)
    phi = _as_array(phi)
    if _is_numeric(phi):
        _check_range("phi", phi, 0.2, 0.65, "viscous Ergun")
    return 150.0 * eta * phi**2 / ((1.0 - phi) * d**2)


def drag_ergun(phi: Any, eta: float, d: float, rho_f: float, slip: Any) -> Any:
    """Full Ergun law (viscous + inertial) as a VANS drag coefficient.

    β = 150 η φ²/(ε d²) + 1.75 ρ_f φ |⟨v⟩_p − u| / d. Source: Ergun (1952); Gidaspow (1994) eq. (5.78).
    Validity: 0.2 ≤ φ ≤ 0.65.

    Args:
        phi: solid volume fraction φ [-].
        eta: fluid dynamic viscosity η [Pa s].
        d: grain diameter d [m].
        rho_f: fluid density ρ_f [kg m⁻³].
        slip: |⟨v⟩_p − u| [m s⁻¹].

    Returns:
        β [kg m⁻³ s⁻¹].
    """
    if rho_f < 0:
        raise ValueError(f"rho_f must be >= 0, got {rho_f!r}")
    return drag_ergun_viscous(phi, eta, d) + 1.75 * rho_f * _as_array(phi) * _as_array(slip) / d


def drag_di_felice(phi: Any, eta: float, d: float, rho_f: float, slip: Any) -> Any:
    """Di Felice (1994) drag law as a VANS drag coefficient.

    Force on one grain F = ½ C_D0 ρ_f (π d²/4) ε² |w| w ε^(−χ), w = ⟨v⟩_p − u interstitial slip,
    C_D0 = (0.63 + 4.8/√Re_p)² (Dallavalle), Re_p = ρ_f ε |w| d/η,
    χ = 3.7 − 0.65 exp(−(1.5 − log₁₀ Re_p)²/2). With n = φ/(π d³/6) grains per unit volume and
    n F = β w: β = (3/4) C_D0 ρ_f φ ε^(2−χ) |w| / d.

    Source: R. Di Felice, Int. J. Multiphase Flow 20 (1994) 153–159, eqs. (2), (8), (13).
    Validity: 10⁻² ≤ Re_p ≤ 10⁴ and 0 ≤ φ ≤ 0.6 (fitted on fluidised and fixed beds).
    C_D0 |w| = (0.63 √Re_p + 4.8)² η/(ρ_f ε d) is evaluated in that form, so that β stays finite
    (→ 17.28 η φ ε^(1−χ)/d²) as |w| → 0; a floor of 1e-12 on Re_p keeps log₁₀ finite.

    Args:
        phi: solid volume fraction φ [-].
        eta: fluid dynamic viscosity η [Pa s].
        d: grain diameter d [m].
        rho_f: fluid density ρ_f [kg m⁻³] (> 0).
        slip: |⟨v⟩_p − u| [m s⁻¹].

    Returns:
        β [kg m⁻³ s⁻¹].
    """
    _require_positive("rho_f", rho_f)
    phi = _as_array(phi)
    slip = _as_array(slip)
    re_p = reynolds_particle(phi, slip, d, rho_f, eta)
    eps = 1.0 - phi
    if _is_numeric(phi) and _is_numeric(slip):
        _check_range("phi", phi, 0.0, 0.6, "Di Felice")
        _check_range("re_p", re_p, 1e-2, 1e4, "Di Felice")
        re_s = np.maximum(re_p, 1e-12)
        chi = 3.7 - 0.65 * np.exp(-((1.5 - np.log10(re_s)) ** 2) / 2.0)
        # C_D0 |w| = (0.63 + 4.8/sqrt(Re))² |w|, written so that |w| -> 0 stays finite.
        cd_w = (0.63 * np.sqrt(re_s) + 4.8) ** 2 * eta / (rho_f * eps * d)
        return 0.75 * cd_w * rho_f * phi * eps ** (2.0 - chi) / d
    import ufl  # lazy: only the symbolic path needs it

    re_s = ufl.max_value(re_p, 1e-12)
    chi = 3.7 - 0.65 * ufl.exp(-((1.5 - ufl.ln(re_s) / math.log(10.0)) ** 2) / 2.0)
    cd_w = (0.63 * ufl.sqrt(re_s) + 4.8) ** 2 * eta / (rho_f * eps * d)
    return 0.75 * cd_w * rho_f * phi * eps ** (2.0 - chi) / d


def di_felice_exponent(re_p: Any) -> Any:
    """χ(Re_p) = 3.7 − 0.65 exp(−(1.5 − log₁₀ Re_p)²/2) of Di Felice (1994), eq. (13) [-].

    Numeric input only; a floor of 10⁻¹² on Re_p keeps log₁₀ finite (χ → 3.7 as Re_p → 0 and → ∞,
    with its minimum 3.05 at Re_p = 10^1.5).
    """
    re_s = np.maximum(np.asarray(re_p, dtype=float), 1e-12)
    return 3.7 - 0.65 * np.exp(-((1.5 - np.log10(re_s)) ** 2) / 2.0)


def _exp(x: Any) -> Any:
    if _is_numeric(x):
        return np.exp(x)
    import ufl  # lazy: only the symbolic path needs it

    return ufl.exp(x)


def _sqrt(x: Any) -> Any:
    if _is_numeric(x):
        return np.sqrt(x)
    import ufl

    return ufl.sqrt(x)


def drag_beetstra(phi: Any, eta: float, d: float, rho_f: float = 0.0, slip: Any = 0.0) -> Any:
    """Beetstra, van der Hoef & Kuipers (2007) drag law for monodisperse random arrays, as a VANS β.

    F(φ, Re) = 10φ/ε² + ε²(1 + 1.5√φ)
             + 0.413 Re/(24 ε²) · (1/ε + 3φε + 8.4 Re^(−0.343)) / (1 + 10^(3φ) Re^(−(1+4φ)/2)),

    with F = F_d/(3πηd ε|w|) and Re = Re_p = ρ_f ε |w| d/η (superficial slip), so that
    β = 18 η φ ε F/d². The Re = 0 part is the lattice-Boltzmann fit of van der Hoef, Beetstra &
    Kuipers (2005), J. Fluid Mech. 528, 233 (`vansfem.ibm.upscaling.van_der_hoef_drag`); φ → 0 and
    Re → 0 give F = 1, Stokes' 3πηd per grain. The inertial term is evaluated with numerator and
    denominator multiplied by Re^((1+4φ)/2), so that it is finite (→ 0) at Re = 0.

    Source: R. Beetstra, M. A. van der Hoef & J. A. M. Kuipers, AIChE J. 53 (2007) 489–501
    (the monodisperse form; the polydisperse correction of the paper is not implemented).
    Validity: 0 ≤ φ ≤ 0.6 (lattice-Boltzmann data 0.1 ≤ φ ≤ 0.6; φ → 0 is Stokes by construction),
    0 ≤ Re_p ≤ 1000.

    Args:
        phi: solid volume fraction φ [-] (numpy or UFL).
        eta: fluid dynamic viscosity η [Pa s].
        d: grain diameter d [m].
        rho_f: fluid density ρ_f [kg m⁻³] (0: the viscous limit Re = 0).
        slip: |⟨v⟩_p − u| [m s⁻¹] (interstitial slip; numpy or UFL).

    Returns:
        β [kg m⁻³ s⁻¹].
    """
    phi = _as_array(phi)
    slip = _as_array(slip)
    re = reynolds_particle(phi, slip, d, rho_f, eta)
    eps = 1.0 - phi
    if _is_numeric(phi) and _is_numeric(slip):
        _check_range("phi", phi, 0.0, 0.6, "Beetstra")
        _check_range("re_p", re, 0.0, 1000.0, "Beetstra")
        re = np.maximum(re, 0.0)
    a = (1.0 + 4.0 * phi) / 2.0
    f0 = 10.0 * phi / eps**2 + eps**2 * (1.0 + 1.5 * _sqrt(phi))
    # (0.413 Re/(24 ε²)) (1/ε + 3φε + 8.4 Re^-0.343)/(1 + 10^(3φ) Re^-a), times Re^a/Re^a
    num = re ** (1.0 + a) * (1.0 / eps + 3.0 * phi * eps) + 8.4 * re ** (0.657 + a)
    den = re**a + _exp(3.0 * math.log(10.0) * phi)
    f1 = 0.413 / (24.0 * eps**2) * num / den
    return 18.0 * eta * phi * eps * (f0 + f1) / d**2


def drag_gidaspow(phi: Any, eta: float, d: float, rho_f: float = 0.0, slip: Any = 0.0) -> Any:
    """Ergun (1952) for ε ≤ 0.8 and Wen & Yu (1966) for ε > 0.8, as combined by Gidaspow (1994).

    ε ≤ 0.8:  β = 150 η φ²/(ε d²) + 1.75 ρ_f φ |w|/d                       (Ergun)
    ε > 0.8:  β = (3/4) C_D ρ_f φ ε |w| ε^(−2.65)/d,
              C_D = 24/Re_p (1 + 0.15 Re_p^0.687) (Re_p < 1000), 0.44 (Re_p ≥ 1000)  (Wen–Yu)

    with w the interstitial slip and Re_p = ρ_f ε |w| d/η. The Wen–Yu branch is evaluated as
    β = 18 η φ ε^(−2.65) (1 + 0.15 Re_p^0.687)/d², finite at zero slip: at Re_p → 0 it is (3.1) with
    ξ = 2.65. The switch is **discontinuous** at ε = 0.8: at Re_p → 0 the Ergun value exceeds the
    Wen–Yu one by the factor (150/18) φ ε^1.65 = 1.153 (docs/closures.md).

    Source: D. Gidaspow, *Multiphase Flow and Fluidization* (Academic Press, 1994), the Ergun and
    Wen–Yu drag of ch. 5; S. Ergun, Chem. Eng. Prog. 48 (1952) 89; C. Y. Wen & Y. H. Yu,
    Chem. Eng. Prog. Symp. Ser. 62 (1966) 100.
    Validity: 0 ≤ φ ≤ 0.65, 0 ≤ Re_p ≤ 1000 (the code warns beyond; the Newton branch C_D = 0.44
    carries Wen–Yu on above Re_p = 1000).

    Args:
        phi: solid volume fraction φ [-] (numpy or UFL).
        eta: fluid dynamic viscosity η [Pa s].
        d: grain diameter d [m].
        rho_f: fluid density ρ_f [kg m⁻³] (0: the viscous limit Re = 0).
        slip: |⟨v⟩_p − u| [m s⁻¹] (interstitial slip; numpy or UFL).

    Returns:
        β [kg m⁻³ s⁻¹].
    """
    _require_positive("eta", eta)
    _require_positive("d", d)
    phi = _as_array(phi)
    slip = _as_array(slip)
    re = reynolds_particle(phi, slip, d, rho_f, eta)
    eps = 1.0 - phi
    numeric = _is_numeric(phi) and _is_numeric(slip)
    if numeric:
        _check_range("phi", phi, 0.0, 0.65, "Gidaspow")
        _check_range("re_p", re, 0.0, 1000.0, "Gidaspow")
        re = np.maximum(re, 0.0)
    ergun = 150.0 * eta * phi**2 / (eps * d**2) + 1.75 * rho_f * phi * slip / d
    wen_yu_low = 18.0 * eta * phi * eps ** (-2.65) * (1.0 + 0.15 * re**0.687) / d**2
    wen_yu_high = 0.75 * 0.44 * rho_f * phi * eps ** (-1.65) * slip / d
    if numeric:
        wen_yu = np.where(re < 1000.0, wen_yu_low, wen_yu_high)
        return np.where(eps <= GIDASPOW_SWITCH, ergun, wen_yu)
    import ufl

    wen_yu = ufl.conditional(ufl.lt(re, 1000.0), wen_yu_low, wen_yu_high)
    return ufl.conditional(ufl.le(eps, GIDASPOW_SWITCH), ergun, wen_yu)


# ---------------------------------------------------------------------------------------------
# Viscosity laws η_eff/η (φ)
# ---------------------------------------------------------------------------------------------


def viscosity_ratio_series(phi: Any, order: int = 3, zeta: float = ZETA_DEFAULT) -> Any:
    """Effective viscosity ratio of the seed, eq. (3.2): η_eff/η = 1 + 5/2 φ + 7.6 φ² + ζ φ³.

    Truncated at ``order`` = 0 (η_eff = η: no grain contribution), 1 (Einstein 1906/1911), 2 (Batchelor
    & Green 1972, J. Fluid Mech. 56, 401: 7.6 φ² for a pure straining flow, Brownian motion neglected)
    or 3 (ζ = 16 fitted on the seed's IBM/DEM data, §3.1, figure 6(b)).

    Validity: dilute to moderately dense suspensions; order 1: φ ≲ 0.05, order 2: φ ≲ 0.15,
    order 3: φ ≤ 0.6 (range of the seed's data). Warns outside [0, 0.6].

    Args:
        phi: solid volume fraction φ [-].
        order: truncation order, 0, 1, 2 or 3.
        zeta: coefficient ζ of the cubic term [-].

    Returns:
        η_eff/η [-].
    """
    if order not in (0, 1, 2, 3) or isinstance(order, bool):
        raise ValueError(f"order must be 0, 1, 2 or 3, got {order!r}")
    phi = _as_array(phi)
    if _is_numeric(phi):
        _check_range("phi", phi, 0.0, 0.6, f"viscosity (3.2) order {order}")
    if order == 0:
        return 1.0 + 0.0 * phi
    ratio = 1.0 + 2.5 * phi
    if order >= 2:
        ratio = ratio + 7.6 * phi**2
    if order >= 3:
        ratio = ratio + zeta * phi**3
    return ratio


def viscosity_ratio_krieger_dougherty(phi: Any, phi_max: float = 0.63, intrinsic: float = 2.5) -> Any:
    """Krieger–Dougherty effective viscosity ratio: η_eff/η = (1 − φ/φ_m)^(−[η] φ_m).

    Source: I. M. Krieger & T. J. Dougherty, Trans. Soc. Rheol. 3 (1959) 137–152. Reduces to
    Einstein's 1 + 5/2 φ as φ → 0 with the intrinsic viscosity [η] = 5/2.
    Validity: 0 ≤ φ < φ_m (diverges at φ_m); warns outside [0, φ_m).

    Args:
        phi: solid volume fraction φ [-].
        phi_max: maximum packing fraction φ_m [-].
        intrinsic: intrinsic viscosity [η] [-].

    Returns:
        η_eff/η [-].
    """
    _require_positive("phi_max", phi_max)
    phi = _as_array(phi)
    if _is_numeric(phi):
        _check_range("phi", phi, 0.0, phi_max, "Krieger-Dougherty", hi_open=True)
    return (1.0 - phi / phi_max) ** (-intrinsic * phi_max)


def viscosity_ratio_eilers(phi: Any, phi_max: float = PHI_MAX_DEFAULT, intrinsic: float = 2.5) -> Any:
    """Eilers effective viscosity ratio: η_eff/η = (1 + ([η]/2) φ/(1 − φ/φ_m))², [η]/2 = 1.25.

    Source: H. Eilers, Kolloid-Z. 97 (1941) 313–321. Reduces to Einstein's 1 + 5/2 φ as φ → 0 and
    diverges as (1 − φ/φ_m)^(−2) at the maximum packing φ_m.
    Validity: 0 ≤ φ < φ_m; warns outside [0, φ_m).

    Args:
        phi: solid volume fraction φ [-] (numpy or UFL).
        phi_max: maximum packing fraction φ_m [-].
        intrinsic: intrinsic viscosity [η] [-] (Eilers' 1.25 is [η]/2 with [η] = 5/2).

    Returns:
        η_eff/η [-].
    """
    _require_positive("phi_max", phi_max)
    _require_positive("intrinsic", intrinsic)
    phi = _as_array(phi)
    if _is_numeric(phi):
        _check_range("phi", phi, 0.0, phi_max, "Eilers", hi_open=True)
    return (1.0 + 0.5 * intrinsic * phi / (1.0 - phi / phi_max)) ** 2


# ---------------------------------------------------------------------------------------------
# Small value objects, so that a scene can carry "which law, which parameters" as data.
# ---------------------------------------------------------------------------------------------



#: Selectable drag laws: canonical name → (validity range of φ, of Re_p, whether β depends on the slip).
DRAG_LAWS: dict[str, tuple[tuple[float, float], tuple[float, float], bool]] = {
    "lacaze": ((0.0, 0.65), (0.0, 1.0), False),          # (3.1); its Re_p factor is the coupling's option
    "ergun-viscous": ((0.2, 0.65), (0.0, 0.0), False),
    "ergun": ((0.2, 0.65), (0.0, 1e3), True),
    "di-felice": ((0.0, 0.6), (1e-2, 1e4), True),
    "beetstra": ((0.0, 0.6), (0.0, 1e3), True),
    "gidaspow": ((0.0, 0.65), (0.0, 1e3), True),
}

#: Selectable viscosity laws: canonical name → the parameters it takes.
VISCOSITY_LAWS: dict[str, tuple[str, ...]] = {
    "series": ("order", "zeta"),
    "krieger-dougherty": ("phi_max", "intrinsic"),
    "eilers": ("phi_max", "intrinsic"),
    "constant": (),
}

_DRAG_ALIASES = {"3.1": "lacaze", "seed": "lacaze", "difelice": "di-felice", "di_felice": "di-felice",
                 "ergun-wen-yu": "gidaspow", "wen-yu-ergun": "gidaspow", "ergun_viscous": "ergun-viscous",
                 "beetstra-van-der-hoef-kuipers": "beetstra"}
_VISCOSITY_ALIASES = {"3.2": "series", "kd": "krieger-dougherty", "krieger_dougherty": "krieger-dougherty",
                      "none": "constant"}

PHI_PACKING = 0.74
"""Densest packing of equal spheres (Kepler): the largest φ_m a viscosity law may be given."""


def _canonical(name: Any, table: dict, aliases: dict, what: str) -> str:
    if not isinstance(name, str):
        raise ValueError(f"{what} = {name!r}: a name is required, allowed {sorted(table)}")
    key = name.strip().lower().replace(" ", "-")
    key = aliases.get(key, key)
    if key not in table:
        raise ValueError(f"{what} = {name!r} is unknown: allowed {sorted(table)} "
                         f"(aliases {sorted(aliases)})")
    return key


def _check_real(name: str, value: Any, ok, allowed: str) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) \
            or not ok(value):
        raise ValueError(f"{name} = {value!r} is out of range: allowed {allowed}")


@dataclass(frozen=True)
class ViscosityLaw:
    """A viscosity closure as data; calling it with φ returns η_eff/η (numpy or UFL).

    ``kind`` is one of `VISCOSITY_LAWS`: "series", "krieger-dougherty", "eilers", "constant".

    Attributes:
        kind: the law.
        order: truncation of the series (3.2), 0–3 (0: η_eff = η).
        zeta: ζ of (3.2).
        phi_max: φ_m of Krieger–Dougherty and Eilers, (0, 0.74].
        intrinsic: the intrinsic viscosity [η] of Krieger–Dougherty and Eilers, > 0 (Einstein: 5/2).
    """

    kind: str = "series"
    order: int = 1
    zeta: float = ZETA_DEFAULT
    phi_max: float = PHI_MAX_DEFAULT
    intrinsic: float = 2.5

    def __post_init__(self) -> None:
        if self.kind not in VISCOSITY_LAWS:
            raise ValueError(f"ViscosityLaw.kind must be one of {sorted(VISCOSITY_LAWS)}, got {self.kind!r}")
        if self.kind == "series":
            if self.order not in (0, 1, 2, 3) or isinstance(self.order, bool):
                raise ValueError(f"ViscosityLaw.order = {self.order!r} is out of range: allowed 0, 1, 2 or 3")
            _check_real("ViscosityLaw.zeta", self.zeta, lambda z: True, "a finite real number")
        if self.kind in ("krieger-dougherty", "eilers"):
            _check_real("ViscosityLaw.phi_max", self.phi_max, lambda p: 0 < p <= PHI_PACKING,
                        f"(0, {PHI_PACKING}] (the densest packing of spheres)")
            _check_real("ViscosityLaw.intrinsic", self.intrinsic, lambda k: k > 0,
                        "> 0 (Einstein's [eta] = 2.5 for rigid spheres)")

    def __call__(self, phi: Any) -> Any:
        """η_eff/η at solid fraction φ."""
        if self.kind == "series":
            return viscosity_ratio_series(phi, self.order, self.zeta)
        if self.kind == "krieger-dougherty":
            return viscosity_ratio_krieger_dougherty(phi, self.phi_max, self.intrinsic)
        if self.kind == "eilers":
            return viscosity_ratio_eilers(phi, self.phi_max, self.intrinsic)
        return 1.0 + 0.0 * _as_array(phi)

    @property
    def label(self) -> str:
        """A short human-readable name, e.g. ``series(order=3, zeta=16)``."""
        if self.kind == "series":
            return f"series(order={self.order}, zeta={self.zeta:g})"
        if self.kind == "constant":
            return "constant"
        return f"{self.kind}(phi_max={self.phi_max:g}, [eta]={self.intrinsic:g})"


@dataclass(frozen=True)
class DragLaw:
    """A drag closure as data: ``kind`` in `DRAG_LAWS`; calling it returns β [kg m⁻³ s⁻¹].

    ``law(phi, eta, d)`` is the viscous law (Re_p → 0) — the call the coupling makes today, unchanged
    for "lacaze" and "ergun-viscous"; ``law(phi, eta, d, rho_f=..., slip=...)`` adds the Reynolds-number
    dependence of the laws that have one (`needs_slip`). The (1 + Re_p/60) factor of (3.1) stays the
    coupling's ``reynolds_correction`` option and is not applied here.

    Attributes:
        kind: the law.
        xi: ξ of (3.1) (only "lacaze").
    """

    kind: str = "lacaze"
    xi: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in DRAG_LAWS:
            raise ValueError(f"DragLaw.kind must be one of {sorted(DRAG_LAWS)}, got {self.kind!r}")
        _check_real("DragLaw.xi", self.xi, lambda x: True, "a finite real number")
        if self.kind != "lacaze" and self.xi != 1.0:
            raise ValueError(f"DragLaw.xi = {self.xi!r} applies only to kind 'lacaze' (3.1), "
                             f"not {self.kind!r}")

    @property
    def needs_slip(self) -> bool:
        """Whether β depends on the slip through Re_p (then pass ``rho_f`` and ``slip``)."""
        return DRAG_LAWS[self.kind][2]

    @property
    def validity(self) -> dict[str, tuple[float, float]]:
        """The ranges of φ and Re_p in which the law's source validates it (outside: a warning)."""
        phi, re, _ = DRAG_LAWS[self.kind]
        return {"phi": phi, "re_p": re}

    @property
    def label(self) -> str:
        """A short human-readable name, e.g. ``lacaze(xi=3)``."""
        return f"lacaze(xi={self.xi:g})" if self.kind == "lacaze" else self.kind

    def __call__(self, phi: Any, eta: float, d: float, rho_f: float | None = None, slip: Any = None) -> Any:
        """β(φ) [kg m⁻³ s⁻¹] for viscosity η [Pa s], diameter d [m], and (optional) ρ_f and |w|.

        Without ``rho_f`` or ``slip`` a Reynolds-number-dependent law is evaluated at Re_p = 0 (for
        Di Felice, whose fit starts at Re_p = 10⁻², at its finite zero-slip limit, with a warning).
        """
        if self.kind == "lacaze":
            return drag_lacaze(phi, eta, d, self.xi)
        if self.kind == "ergun-viscous":
            return drag_ergun_viscous(phi, eta, d)
        viscous = rho_f is None or slip is None
        if self.kind == "ergun":
            return drag_ergun_viscous(phi, eta, d) if viscous else drag_ergun(phi, eta, d, rho_f, slip)
        if self.kind == "di-felice":
            if viscous:   # the Re_p -> 0 limit does not depend on rho_f
                return drag_di_felice(phi, eta, d, 1.0, 0.0 * _as_array(phi))
            return drag_di_felice(phi, eta, d, rho_f, slip)
        fn = drag_beetstra if self.kind == "beetstra" else drag_gidaspow
        return fn(phi, eta, d) if viscous else fn(phi, eta, d, rho_f, slip)

    def dimensionless(self, phi: Any, re_p: Any = 0.0) -> Any:
        """β d²/η at (φ, Re_p) [-] (numeric): evaluated with η = d = ρ_f = 1, |w| = Re_p/ε."""
        phi = np.asarray(phi, dtype=float)
        re_p = np.asarray(re_p, dtype=float)
        if not self.needs_slip:
            return self(phi, 1.0, 1.0)
        return self(phi, 1.0, 1.0, rho_f=1.0, slip=re_p / (1.0 - phi))

    def normalised_force(self, phi: Any, re_p: Any = 0.0) -> Any:
        """F = F_d/(3πηd ε|w|) of van der Hoef et al. (2005) at (φ, Re_p) [-]: β d²/η = 18 φ ε F."""
        phi = np.asarray(phi, dtype=float)
        return self.dimensionless(phi, re_p) / (18.0 * phi * (1.0 - phi))

    def relaxation_time(self, phi: float, rho_p: float, eta: float, d: float, *, model: str = "A",
                        rho_f: float | None = None, slip: float | None = None) -> float:
        """τ_p = m_i/β_i = ρ_p φ/β(φ) [s] (model B: β/ε, so τ_p ε); warnings of the law silenced.

        The wiring for the scene's stability bound Δt_f ≤ 0.25 τ_p(φ = 0.64) with any law.
        """
        if model not in ("A", "B"):
            raise ValueError(f"model = {model!r}: allowed 'A' or 'B'")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ClosureRangeWarning)
            beta = float(self(phi, eta, d, rho_f=rho_f, slip=slip))
        tau = rho_p * phi / beta
        return tau * (1.0 - phi) if model == "B" else tau


def drag_law(name: str, **params: Any) -> DragLaw:
    """A drag law by name: ``drag_law("lacaze", xi=3)``, ``drag_law("beetstra")``, ``drag_law("gidaspow")``.

    Names: see `DRAG_LAWS` ("lacaze" is (3.1), alias "3.1"; "di-felice"; "beetstra"; "gidaspow", alias
    "ergun-wen-yu"; "ergun"; "ergun-viscous"). Only "lacaze" takes a parameter, ``xi`` in [0, 5].

    Raises:
        ValueError: an unknown name or parameter, or a parameter out of range (named, with the range).
    """
    kind = _canonical(name, DRAG_LAWS, _DRAG_ALIASES, "drag law")
    allowed = {"xi"} if kind == "lacaze" else set()
    unknown = set(params) - allowed
    if unknown:
        raise ValueError(f"drag law {kind!r} takes no parameter {sorted(unknown)}: allowed "
                         f"{sorted(allowed) if allowed else 'none'}")
    if "xi" in params:
        _check_real("xi", params["xi"], lambda x: 0 <= x <= 5, "[0, 5] (the seed's data bracket [1, 3])")
        return DragLaw(kind, float(params["xi"]))
    return DragLaw(kind)


def viscosity_law(name: str, **params: Any) -> ViscosityLaw:
    """A viscosity law by name, with its parameters checked.

    ``viscosity_law("series", order=3)``, ``viscosity_law("krieger-dougherty", phi_max=0.64)``,
    ``viscosity_law("eilers", phi_max=0.64, intrinsic=2.5)``, ``viscosity_law("constant")``.

    Raises:
        ValueError: an unknown name or parameter, or a parameter out of range (named, with the range).
    """
    kind = _canonical(name, VISCOSITY_LAWS, _VISCOSITY_ALIASES, "viscosity law")
    allowed = set(VISCOSITY_LAWS[kind])
    unknown = set(params) - allowed
    if unknown:
        raise ValueError(f"viscosity law {kind!r} takes no parameter {sorted(unknown)}: allowed "
                         f"{sorted(allowed) if allowed else 'none'}")
    if "order" in params and (isinstance(params["order"], bool) or params["order"] not in (0, 1, 2, 3)):
        raise ValueError(f"order = {params['order']!r} is out of range: allowed 0, 1, 2 or 3")
    return ViscosityLaw(kind, **params)


def closure_laws(fluid: Any) -> tuple[DragLaw, ViscosityLaw]:
    """The (drag, viscosity) laws a scene's fluid section selects (the wiring of scene → run).

    Reads, with these defaults when the section has no such key: ``drag_law`` ("lacaze"),
    ``drag_exponent`` (ξ, 1.0), ``viscosity_law`` ("series"), ``viscosity_order`` (1),
    ``viscosity_zeta`` (16), ``viscosity_phi_max`` (0.63), ``intrinsic_viscosity`` (2.5). With the
    defaults this is exactly what the runner builds today: DragLaw("lacaze", ξ) and the series of
    ``viscosity_order`` (order 0: η_eff = η).

    Raises:
        ValueError: naming the scene key (``fluid.drag_law = ...``) and the allowed values.
    """
    def get(key: str, default: Any) -> Any:
        value = getattr(fluid, key, default)
        return default if value is None else value

    name = get("drag_law", "lacaze")
    try:
        kind = _canonical(name, DRAG_LAWS, _DRAG_ALIASES, "drag law")
        drag = drag_law(kind, xi=get("drag_exponent", 1.0)) if kind == "lacaze" else drag_law(kind)
    except ValueError as err:
        raise ValueError(f"fluid.drag_law = {name!r} (fluid.drag_exponent = "
                         f"{get('drag_exponent', 1.0)!r}): {err}") from err
    vname = get("viscosity_law", "series")
    try:
        vkind = _canonical(vname, VISCOSITY_LAWS, _VISCOSITY_ALIASES, "viscosity law")
        if vkind == "series":
            visc = viscosity_law(vkind, order=get("viscosity_order", 1),
                                 zeta=get("viscosity_zeta", ZETA_DEFAULT))
        elif vkind == "constant":
            visc = viscosity_law(vkind)
        else:
            visc = viscosity_law(vkind, phi_max=get("viscosity_phi_max", PHI_MAX_DEFAULT),
                                 intrinsic=get("intrinsic_viscosity", 2.5))
    except ValueError as err:
        raise ValueError(f"fluid.viscosity_law = {vname!r}: {err}") from err
    return drag, visc


def hindered_settling_reynolds(law: DragLaw, phi: float, archimedes: float) -> float:
    """Re_p = ρ_f ε|w| d/η of a homogeneous suspension settling at φ under ``law`` (model A) [-].

    The grains' buoyant weight less the mixture's pressure gradient, φ ε Δρ g, balances the drag
    β(φ, |w|) |w| per unit volume (zero volume flux, so the superficial slip ε|w| is the settling
    velocity). In units η = d = ρ_f = 1 the buoyant weight Δρ g is the Archimedes number
    Ar = ρ_f Δρ g d³/η². Solved by bisection in log Re_p (β grows with |w| for every law here); the
    laws' range warnings are silenced. φ → 0 gives the single grain's terminal Reynolds number.

    Args:
        law: the drag law.
        phi: solid fraction φ, [0, 0.74) (0 is evaluated at 10⁻⁹).
        archimedes: Ar > 0.
    """
    _check_real("phi", phi, lambda p: 0 <= p < PHI_PACKING, f"[0, {PHI_PACKING})")
    _check_real("archimedes", archimedes, lambda a: a > 0, "(0, inf)")
    phi = max(float(phi), 1e-9)
    eps = 1.0 - phi

    def excess(re: float) -> float:
        w = re / eps
        return float(law(phi, 1.0, 1.0, rho_f=1.0, slip=w)) * w - phi * eps * archimedes

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ClosureRangeWarning)
        if not law.needs_slip:           # β independent of the slip: closed form
            return phi * eps**2 * archimedes / float(law(phi, 1.0, 1.0))
        lo, hi = 1e-16, 1e12
        if excess(lo) > 0 or excess(hi) < 0:
            raise ValueError(f"archimedes = {archimedes!r}: no settling velocity in Re_p in [1e-16, 1e12]")
        for _ in range(200):
            mid = math.sqrt(lo * hi)
            if excess(mid) > 0:
                hi = mid
            else:
                lo = mid
            if hi / lo < 1 + 1e-13:
                break
        return math.sqrt(lo * hi)


def richardson_zaki_exponent(law: DragLaw, phi: float, archimedes: float) -> float:
    """The exponent n of v/v_t = ε^n implied by ``law`` at φ and Ar (`hindered_settling_reynolds`).

    Richardson & Zaki (1954), Trans. Inst. Chem. Eng. 32, 35, measured n = 4.65 for terminal Reynolds
    numbers Re_t < 0.2 and n = 2.39 for Re_t > 500.
    """
    v = hindered_settling_reynolds(law, phi, archimedes)
    v_t = hindered_settling_reynolds(law, 0.0, archimedes)
    return math.log(v / v_t) / math.log(1.0 - phi)


def tables_markdown() -> str:
    """The closure tables of docs/closures.md (``python -m vansfem.vans.closures`` prints them)."""
    phis = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    laws = [("(3.1) xi = 1", drag_law("lacaze", xi=1.0)), ("(3.1) xi = 3", drag_law("lacaze", xi=3.0)),
            ("Di Felice", drag_law("di-felice")), ("Beetstra", drag_law("beetstra")),
            ("Gidaspow", drag_law("gidaspow"))]
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ClosureRangeWarning)
        for re_p in (0.0, 10.0, 100.0):
            out.append(f"F = F_d/(3 pi eta d eps|w|) at Re_p = {re_p:g}\n")
            out.append("| law | " + " | ".join(f"phi = {p:g}" for p in phis) + " |")
            out.append("|---|" + "---|" * len(phis))
            for name, law in laws:
                vals = [float(law.normalised_force(p, re_p)) for p in phis]
                out.append(f"| {name} | " + " | ".join(f"{v:.4g}" for v in vals) + " |")
            out.append("")
        ref = float(drag_law("beetstra").normalised_force(0.4, 0.0))
        out.append("F/F_vdH at phi = 0.4, Re_p -> 0 (F_vdH = van der Hoef et al. 2005 = Beetstra at Re = 0 = "
                   f"{ref:.4f})\n")
        out.append("| law | F | F/F_vdH |")
        out.append("|---|---|---|")
        for name, law in laws:
            f = float(law.normalised_force(0.4, 0.0))
            out.append(f"| {name} | {f:.4f} | {f / ref:.4f} |")
        out.append("")
        out.append("Gidaspow's switch at eps = 0.8: beta(Ergun)/beta(Wen-Yu)\n")
        out.append("| Re_p | 0 | 1 | 10 | 100 | 1000 |")
        out.append("|---|---|---|---|---|---|")
        g = drag_law("gidaspow")
        jumps = [float(g.dimensionless(0.2 + 1e-12, re) / g.dimensionless(0.2 - 1e-12, re))
                 for re in (0.0, 1.0, 10.0, 100.0, 1000.0)]
        out.append("| ratio | " + " | ".join(f"{j:.4f}" for j in jumps) + " |")
        out.append("")
        out.append("Richardson-Zaki exponent n (v/v_t = eps^n) implied in the model-A balance, phi = 0.1\n")
        out.append("| law | Ar = 1e-3 (Re_t ~ 6e-5) | Ar = 1e9 (Re_t ~ 5e4) |")
        out.append("|---|---|---|")
        for name, law in laws:
            n_lo = richardson_zaki_exponent(law, 0.1, 1e-3)
            n_hi = richardson_zaki_exponent(law, 0.1, 1e9)
            out.append(f"| {name} | {n_lo:.3f} | {n_hi:.3f} |")
        out.append("| Richardson & Zaki (1954) | 4.65 | 2.39 |")
        out.append("")
        vphis = (0.05, 0.1, 0.3, 0.5, 0.6)
        vlaws = [(f"series order {k}", viscosity_law("series", order=k)) for k in range(4)]
        vlaws += [("Krieger-Dougherty phi_m = 0.64", viscosity_law("krieger-dougherty", phi_max=0.64)),
                  ("Eilers phi_m = 0.64", viscosity_law("eilers", phi_max=0.64))]
        out.append("eta_eff/eta\n")
        out.append("| law | " + " | ".join(f"phi = {p:g}" for p in vphis) + " |")
        out.append("|---|" + "---|" * len(vphis))
        for name, law in vlaws:
            out.append(f"| {name} | " + " | ".join(f"{float(law(p)):.4g}" for p in vphis) + " |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(tables_markdown())
