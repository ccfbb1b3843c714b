"""Contact laws of the soft-sphere DEM: linear spring–dashpot and Hertz–Mindlin.

Both laws share one structure (docs/dem.md, "Contact laws"): a normal force
F_n = F_el(δ) − c_n(δ) v_n along the unit normal n, and a tangential force
F_t = −k_t(δ) ξ − c_t(δ) v_t from an incremental tangential spring ξ (the history), capped by the
Coulomb limit |F_t| ≤ μ_p max(F_n, 0).

- ``law="linear"`` (Cundall & Strack 1979): F_el = k_n δ, c_n = α_e √(m* k_n), k_t constant,
  c_t = α_e √(m* k_t), with α_e = −2 ln e / √(π² + ln² e), which gives the restitution e exactly for a
  binary collision (the damped oscillator returns to δ = 0 at t_c = π / √(k_n/m* − (c_n/2m*)²)).
- ``law="hertz"`` (Hertz–Mindlin no-slip, Tsuji et al. 1992 damping as in Antypov & Elliott 2011):
  F_el = 4/3 E* √R* δ^{3/2}, S_n = 2 E* √(R* δ), S_t = 8 G* √(R* δ), c_n = √(5/6) α_e √(S_n m*),
  c_t = √(5/6) α_e √(S_t m*).

Walls are rigid planes of infinite mass: m* = m_i, R* = r_i and, for Hertz, E* = E/(1 − ν²),
G* = G/(2 − ν) (the plane has infinite E).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .stability import NORMAL_THETA, TANGENTIAL_THETA, ContactMode
from .validation import real_number

__all__ = ["ContactModel", "restitution_damping_factor", "HERTZ_CONTACT_TIME_FACTOR",
           "TANGENTIAL_MASS_FACTOR"]

# ∫_0^1 dx / √(1 − x^{5/2}) = (2/5) B(2/5, 1/2): the elastic Hertz contact lasts
# t_c = 2 · 1.4716 · δ_max / v (Johnson, Contact Mechanics, 1985, §11.4).
_HERTZ_HALF = 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)
HERTZ_CONTACT_TIME_FACTOR = 2.0 * _HERTZ_HALF

LAW_CODES = {"linear": 0, "hertz": 1}

TANGENTIAL_MASS_FACTOR = 2.0 / 7.0
"""m_t / m*: the effective mass of the tangential motion of a contact between solid spheres
(I = 2/5 m r²): 1/m_t = 1/m_i + 1/m_j + r_i²/I_i + r_j²/I_j = 7/(2 m*) (also against a wall)."""


def restitution_damping_factor(e: float) -> float:
    """α_e = −2 ln e / √(π² + ln² e), so that c = α_e √(m* k) gives restitution e (linear law)."""
    le = math.log(e)
    return -2.0 * le / math.sqrt(math.pi**2 + le * le)


@dataclass(frozen=True, kw_only=True)
class ContactModel:
    """Contact law parameters (SI units).

    Attributes:
        law: ``"linear"`` (spring–dashpot) or ``"hertz"`` (Hertz–Mindlin).
        restitution: normal coefficient of restitution e, 0 < e ≤ 1.
        friction: Coulomb friction coefficient μ_p ≥ 0 (particle–particle and particle–wall).
        stiffness_normal: k_n [N/m], linear law only (> 0).
        stiffness_tangential: k_t [N/m], linear law only; default 2/7 k_n.
        young_modulus: E [Pa], Hertz only (> 0).
        poisson_ratio: ν, Hertz only (−1 < ν ≤ 0.5).
        impact_velocity: reference impact speed v_ref [m/s] used for the Hertz contact time (the
            Hertz t_c shrinks as v^{-1/5}; pick the largest relative speed expected). Default 1 m/s.
        tangential_damping: when True the tangential dashpot uses the same α_e as the normal one.
    """

    law: str = "linear"
    restitution: float
    friction: float
    stiffness_normal: float | None = None
    stiffness_tangential: float | None = None
    young_modulus: float | None = None
    poisson_ratio: float | None = None
    impact_velocity: float = 1.0
    tangential_damping: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.law, str) or self.law not in LAW_CODES:
            raise ValueError(f"law = {self.law!r} is invalid; allowed: 'linear' or 'hertz'")
        if not isinstance(self.tangential_damping, bool | np.bool_):
            raise TypeError(f"tangential_damping = {self.tangential_damping!r} is invalid; allowed: True "
                            "or False")

        def field(name: str, symbol: str, unit: str, ok, allowed: str) -> None:
            value = getattr(self, name)
            law = "Hertz" if self.law == "hertz" else "linear"
            if value is None:
                raise ValueError(f"{name} {symbol} = None{unit} is invalid for the {law} law; allowed "
                                 f"range: {allowed}")
            v = real_number(f"{name} {symbol}{unit and ' [' + unit.strip() + ']'}", value, allowed)
            if not (math.isfinite(v) and ok(v)):
                raise ValueError(f"{name} {symbol} = {value!r}{unit} is invalid; allowed range: {allowed}")
            object.__setattr__(self, name, v)  # numpy scalars become floats (JSON, equality)

        field("restitution", "e", "", lambda v: 0.0 < v <= 1.0, "0 < e <= 1")
        field("friction", "mu_p", "", lambda v: v >= 0.0, "mu_p >= 0")
        if self.law == "linear":
            field("stiffness_normal", "k_n", " N/m", lambda v: v > 0.0, "0 < k_n < inf")
            if self.stiffness_tangential is None:
                object.__setattr__(self, "stiffness_tangential", 2.0 / 7.0 * float(self.stiffness_normal))
            field("stiffness_tangential", "k_t", " N/m", lambda v: v >= 0.0, "0 <= k_t < inf")
        else:
            field("young_modulus", "E", " Pa", lambda v: v > 0.0, "0 < E < inf")
            field("poisson_ratio", "nu", "", lambda v: -1.0 < v <= 0.5, "-1 < nu <= 0.5")
        field("impact_velocity", "v_ref", " m/s", lambda v: v > 0.0, "0 < v < inf")

    # -- derived moduli --------------------------------------------------------------------------
    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + ν)) [Pa] (Hertz only)."""
        return float(self.young_modulus) / (2.0 * (1.0 + float(self.poisson_ratio)))

    def effective_young(self, wall: bool = False) -> float:
        """E* [Pa]: E/(2(1 − ν²)) between two particles, E/(1 − ν²) against a rigid wall."""
        nu = float(self.poisson_ratio)
        e_star = float(self.young_modulus) / (1.0 - nu * nu)
        return e_star if wall else 0.5 * e_star

    def effective_shear(self, wall: bool = False) -> float:
        """G* [Pa]: G/(2(2 − ν)) between two particles, G/(2 − ν) against a rigid wall."""
        g_star = self.shear_modulus / (2.0 - float(self.poisson_ratio))
        return g_star if wall else 0.5 * g_star

    # -- damping and contact time ---------------------------------------------------------------
    @property
    def damping_factor(self) -> float:
        """α_e = −2 ln e / √(π² + ln² e) (dimensionless)."""
        return restitution_damping_factor(float(self.restitution))

    def damping(self, m_eff: float, overlap: float | None = None, r_eff: float | None = None,
                wall: bool = False) -> float:
        """Normal dashpot coefficient c_n [kg/s].

        Linear law: c = −2 ln e √(m* k_n) / √(π² + ln² e). Hertz: c = √(5/6) α_e √(S_n m*) with
        S_n = 2 E* √(R* δ), which needs ``overlap`` δ [m] and ``r_eff`` R* [m].

        Args:
            m_eff: effective mass m* [kg].
            overlap: overlap δ [m] (Hertz only).
            r_eff: effective radius R* [m] (Hertz only).
            wall: Hertz only, use the wall modulus E/(1 − ν²).
        """
        if self.law == "linear":
            return self.damping_factor * math.sqrt(m_eff * float(self.stiffness_normal))
        if overlap is None or r_eff is None:
            raise ValueError("the Hertz damping needs overlap and r_eff")
        s_n = 2.0 * self.effective_young(wall) * math.sqrt(r_eff * overlap)
        return math.sqrt(5.0 / 6.0) * self.damping_factor * math.sqrt(s_n * m_eff)

    def contact_time(self, m_eff: float, r_eff: float, wall: bool = False) -> float:
        """Binary contact duration t_c [s].

        Linear law: t_c = π / √(k_n/m* − (c/2m*)²). Hertz: the elastic contact time at the reference
        speed v_ref, t_c = 2.943 δ_max / v_ref with δ_max = (15 m* v_ref² / (16 E* √R*))^{2/5}
        (≈ 2.87 (m*²/(R* E*² v_ref))^{1/5}, Johnson 1985).

        Args:
            m_eff: effective mass m* [kg].
            r_eff: effective radius R* [m] (Hertz only).
            wall: Hertz only, use the wall modulus E/(1 − ν²).
        """
        if self.law == "linear":
            kn = float(self.stiffness_normal)
            c = self.damping(m_eff)
            return math.pi / math.sqrt(kn / m_eff - (c / (2.0 * m_eff)) ** 2)
        v = float(self.impact_velocity)
        e_star = self.effective_young(wall)
        d_max = (15.0 * m_eff * v * v / (16.0 * e_star * math.sqrt(r_eff))) ** 0.4
        return HERTZ_CONTACT_TIME_FACTOR * d_max / v

    def contact_modes(self, m_eff: float, r_eff: float | None = None,
                      wall: bool = False) -> list[ContactMode]:
        """The damped modes of one closed contact, as the explicit step sees them (dem/stability.py).

        Normal: k = k_n (linear) or the tangent stiffness S_n = 2 E* √(R* δ_max) at the overlap
        δ_max of an impact at v_ref (Hertz), mass m*. Tangential (only when μ_p > 0 and the tangential
        stiffness is > 0): k_t or S_t, mass m_t = 2/7 m* (rotation included).

        Args:
            m_eff: effective mass m* [kg] (m_i m_j/(m_i + m_j), or m_i against a wall).
            r_eff: effective radius R* [m] (Hertz only).
            wall: Hertz only, the wall moduli.
        """
        alpha = self.damping_factor
        alpha_t = alpha if self.tangential_damping else 0.0
        m_t = TANGENTIAL_MASS_FACTOR * m_eff
        where = "particle-wall" if wall else "particle-particle"
        if self.law == "linear":
            kn, kt = float(self.stiffness_normal), float(self.stiffness_tangential)
            cn, ct = alpha * math.sqrt(m_eff * kn), alpha_t * math.sqrt(m_eff * kt)
        else:
            if r_eff is None:
                raise ValueError("the Hertz contact modes need r_eff")
            v = float(self.impact_velocity)
            e_star = self.effective_young(wall)
            d_max = (15.0 * m_eff * v * v / (16.0 * e_star * math.sqrt(r_eff))) ** 0.4
            root = math.sqrt(r_eff * d_max)
            kn = 2.0 * e_star * root
            kt = 8.0 * self.effective_shear(wall) * root
            s = math.sqrt(5.0 / 6.0)
            cn, ct = s * alpha * math.sqrt(kn * m_eff), s * alpha_t * math.sqrt(kt * m_eff)
        modes = [ContactMode(f"normal, {where}", kn, cn, m_eff, NORMAL_THETA)]
        if float(self.friction) > 0.0 and kt > 0.0:
            modes.append(ContactMode(f"tangential, {where}", kt, ct, m_t, TANGENTIAL_THETA))
        return modes

    def stable_time_step(self, m_eff: float, r_eff: float | None = None, wall: bool = False) -> float:
        """Largest Δt [s] for which every mode of one closed contact is stable (dem/stability.py).

        A necessary condition: a dense bed needs a shorter step (docs/dem.md, "Stability").

        Args:
            m_eff: effective mass m* [kg].
            r_eff: effective radius R* [m] (Hertz only).
            wall: Hertz only, the wall moduli.
        """
        return min(m.max_time_step() for m in self.contact_modes(m_eff, r_eff, wall))

    def kernel_parameters(self) -> np.ndarray:
        """Flat float64 array of the parameters read by the numba kernels (internal)."""
        alpha = self.damping_factor
        alpha_t = alpha if self.tangential_damping else 0.0
        p = np.zeros(12)
        p[0] = LAW_CODES[self.law]
        p[5] = float(self.friction)
        if self.law == "linear":
            kn = float(self.stiffness_normal)
            kt = float(self.stiffness_tangential)
            p[1] = kn
            p[2] = kt
            p[3] = alpha * math.sqrt(kn)        # c_n = p3 √m*
            p[4] = alpha_t * math.sqrt(kt)      # c_t = p4 √m*
        else:
            s = math.sqrt(5.0 / 6.0)
            p[3] = s * alpha                    # c_n = p3 √(S_n m*)
            p[4] = s * alpha_t                  # c_t = p4 √(S_t m*)
            p[6] = self.effective_young(False)
            p[7] = self.effective_shear(False)
            p[8] = self.effective_young(True)
            p[9] = self.effective_shear(True)
        return p
