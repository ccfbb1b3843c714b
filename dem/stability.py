"""Stability of the explicit velocity-Verlet step for one damped contact (docs/dem.md, "Stability").

A contact that stays closed is a damped oscillator m ẍ = −k x − c ẋ (tangent stiffness k, dashpot c,
effective mass m). ``dem/integrate.py`` advances it with velocity Verlet whose dashpot sees the
predicted velocity v* = v_n + Δt a_n; the normal overlap moves with the half-step velocity,
x_{n+1} = x_n + Δt v_n + θ Δt² a_n with θ = 1/2, the tangential spring with the predicted one,
ξ_{n+1} = ξ_n + Δt v*, i.e. θ = 1. With Ω = ω Δt (ω² = k/m), s = γ Δt (γ = c/m = 2 ζ ω) and the
state (x, Δt v, Δt² a), one step is the linear map

    x'      = x + u + θ b
    b'      = −Ω² x' − s (u + b)
    u'      = u + b/2 + b'/2

whose characteristic polynomial is λ³ + a₂ λ² + a₁ λ + a₀ with

    a₂ = Ω² (1/2 + θ) + 3 s/2 − 2,    a₁ = 1 − 2 s + Ω² (1/2 − θ),    a₀ = s/2.

Jury's criterion (all roots in the unit disc) gives, besides p(1) = Ω² > 0 and a₀ < 1:

    (J1)  s < 1 − θ Ω²/2                                    [from (−1)³ p(−1) > 0]
    (J2)  (1 − s)(2 + s) > Ω² (θ − 1/2 + s (1/2 + θ)/2)     [from |a₀² − 1| > |a₀ a₂ − a₁|]

(the other half of |a₀² − 1| > |a₀ a₂ − a₁| holds for every s ≥ 0). Undamped (s = 0) this is the
classical Ω < 2 for the normal spring, and Ω < √2 for the tangential one; a pure dashpot (Ω → 0)
needs γ Δt < 1. Checked against the eigenvalues of the 3 × 3 map in ``tests/dem/test_stability.py``.

For the linear law c_n = α_e √(m* k_n) gives ζ_n = α_e/2, which tends to 1 as e → 0, while the
contact time t_c = π/(ω √(1 − ζ²)) grows without bound: the default Δt = t_c/20 then violates (J1).
The tangential mode is damped harder, ζ_t = √(7/2) α_e/2 (its effective mass is 2/7 m* once the
rotation of two solid spheres is included, 1/m_t = 1/m* + Σ r²/I = 7/(2 m*)).

These are conditions for one contact. A dense bed has stiffer collective modes: a settled random
bed needed a time step 2.4–2.6 times shorter than this bound (measured, docs/dem.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "NORMAL_THETA",
    "TANGENTIAL_THETA",
    "ContactMode",
    "mode_is_stable",
    "max_stable_omega_dt",
]

NORMAL_THETA = 0.5
"""θ of the normal overlap: x_{n+1} = x_n + Δt v_n + Δt²/2 a_n (velocity Verlet)."""

TANGENTIAL_THETA = 1.0
"""θ of the tangential spring: ξ_{n+1} = ξ_n + Δt v*, v* = v_n + Δt a_n (predicted velocity)."""


def mode_is_stable(omega_dt: float, zeta: float, theta: float) -> bool:
    """Whether one damped contact mode is stable under the explicit step (conditions J1, J2).

    Args:
        omega_dt: Ω = ω Δt, ω = √(k/m) [-].
        zeta: damping ratio ζ = c / (2 √(k m)) ≥ 0 [-].
        theta: 1/2 (normal overlap) or 1 (tangential spring).
    """
    a = omega_dt * omega_dt
    s = 2.0 * zeta * omega_dt
    j1 = s < 1.0 - 0.5 * theta * a
    j2 = (1.0 - s) * (2.0 + s) > a * (theta - 0.5 + 0.5 * s * (0.5 + theta))
    return bool(j1 and j2)


def max_stable_omega_dt(zeta: float, theta: float) -> float:
    """Largest Ω = ω Δt for which the mode is stable (bisection on J1, J2; monotone in Ω).

    Args:
        zeta: damping ratio ζ ≥ 0.
        theta: 1/2 (normal) or 1 (tangential).
    """
    lo, hi = 0.0, 2.0  # stable for Ω → 0 (ζ ≥ 0); unstable at Ω = 2 for every ζ, θ
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if mode_is_stable(mid, zeta, theta):
            lo = mid
        else:
            hi = mid
    return lo


@dataclass(frozen=True)
class ContactMode:
    """One damped contact mode (spring k, dashpot c, effective mass m).

    Attributes:
        name: e.g. "normal, particle-particle".
        stiffness: tangent stiffness k [N/m].
        damping: dashpot c [kg/s].
        mass: effective mass m [kg].
        theta: 1/2 (normal) or 1 (tangential).
    """

    name: str
    stiffness: float
    damping: float
    mass: float
    theta: float

    @property
    def omega(self) -> float:
        """Angular frequency ω = √(k/m) [rad/s]."""
        return math.sqrt(self.stiffness / self.mass)

    @property
    def zeta(self) -> float:
        """Damping ratio ζ = c / (2 √(k m)) [-]."""
        return self.damping / (2.0 * math.sqrt(self.stiffness * self.mass))

    def stable(self, dt: float) -> bool:
        """Whether the explicit step Δt [s] is stable for this mode."""
        return mode_is_stable(self.omega * dt, self.zeta, self.theta)

    def max_time_step(self) -> float:
        """Largest stable Δt [s] of this mode."""
        return max_stable_omega_dt(self.zeta, self.theta) / self.omega
