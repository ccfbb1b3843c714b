"""Closure laws of the mesoscale (VANS) model: drag coefficient β(φ) and effective viscosity η_eff(φ).

Every function is *pure* and works on numpy arrays (or Python floats) and on UFL expressions alike, so
that the same law is used by the fluid forms (UFL, compiled once) and by the coupling/DEM side (numpy,
per particle). The numeric path checks the validity range and warns (``ClosureRangeWarning``) when a
value lies outside it; the symbolic path cannot check and does not.

This module never imports dolfinx; ``ufl`` is imported lazily, only when a UFL expression is passed to
a law that needs a transcendental function (Di Felice, Krieger–Dougherty).

Symbols (SI units): φ solid volume fraction [-], ε = 1 − φ fluid fraction [-], η fluid dynamic viscosity
[Pa s], ρ_f fluid density [kg m⁻³], d grain diameter [m], Re_p particle Reynolds number [-],
β drag coefficient per unit volume [kg m⁻³ s⁻¹] so that the force density on the fluid is
β (⟨v⟩_p − u) [N m⁻³].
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
    "reynolds_particle",
    "viscosity_ratio_series",
    "viscosity_ratio_krieger_dougherty",
    "ZETA_DEFAULT",
]

#: ζ of (3.2), fitted on the IBM/DEM data of the seed (§3.1).
ZETA_DEFAULT = 16.0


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


# ---------------------------------------------------------------------------------------------
# Viscosity laws η_eff/η (φ)
# ---------------------------------------------------------------------------------------------


def viscosity_ratio_series(phi: Any, order: int = 3, zeta: float = ZETA_DEFAULT) -> Any:
    """Effective viscosity ratio of the seed, eq. (3.2): η_eff/η = 1 + 5/2 φ + 7.6 φ² + ζ φ³.

    Truncated at ``order`` = 1 (Einstein 1906), 2 (Batchelor & Green 1972, J. Fluid Mech. 56, 401:
    7.6 φ² for a pure straining flow, Brownian motion neglected) or 3 (ζ = 16 fitted on the seed's
    IBM/DEM data, §3.1, figure 6(b)).

    Validity: dilute to moderately dense suspensions; order 1: φ ≲ 0.05, order 2: φ ≲ 0.15,
    order 3: φ ≤ 0.6 (range of the seed's data). Warns outside [0, 0.6].

    Args:
        phi: solid volume fraction φ [-].
        order: truncation order, 1, 2 or 3.
        zeta: coefficient ζ of the cubic term [-].

    Returns:
        η_eff/η [-].
    """
    if order not in (1, 2, 3):
        raise ValueError(f"order must be 1, 2 or 3, got {order!r}")
    phi = _as_array(phi)
    if _is_numeric(phi):
        _check_range("phi", phi, 0.0, 0.6, f"viscosity (3.2) order {order}")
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


# ---------------------------------------------------------------------------------------------
# Small value objects, so that a scene can carry "which law, which parameters" as data.
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ViscosityLaw:
    """A viscosity closure as data: ``kind`` in {"series", "krieger-dougherty", "constant"}.

    Calling it with φ returns η_eff/η (numpy or UFL).
    """

    kind: str = "series"
    order: int = 1
    zeta: float = ZETA_DEFAULT
    phi_max: float = 0.63

    def __post_init__(self) -> None:
        if self.kind not in ("series", "krieger-dougherty", "constant"):
            raise ValueError(
                f"ViscosityLaw.kind must be 'series', 'krieger-dougherty' or 'constant', got {self.kind!r}"
            )
        if self.kind == "series" and self.order not in (1, 2, 3):
            raise ValueError(f"ViscosityLaw.order must be 1, 2 or 3, got {self.order!r}")

    def __call__(self, phi: Any) -> Any:
        """η_eff/η at solid fraction φ."""
        if self.kind == "series":
            return viscosity_ratio_series(phi, self.order, self.zeta)
        if self.kind == "krieger-dougherty":
            return viscosity_ratio_krieger_dougherty(phi, self.phi_max)
        return 1.0 + 0.0 * _as_array(phi)


@dataclass(frozen=True)
class DragLaw:
    """A drag closure as data: ``kind`` in {"lacaze", "ergun-viscous"}; returns β(φ) (viscous laws)."""

    kind: str = "lacaze"
    xi: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("lacaze", "ergun-viscous"):
            raise ValueError(f"DragLaw.kind must be 'lacaze' or 'ergun-viscous', got {self.kind!r}")

    def __call__(self, phi: Any, eta: float, d: float) -> Any:
        """β(φ) [kg m⁻³ s⁻¹] for viscosity η and diameter d."""
        if self.kind == "lacaze":
            return drag_lacaze(phi, eta, d, self.xi)
        return drag_ergun_viscous(phi, eta, d)
