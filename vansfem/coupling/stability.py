"""The stability bound of the VANS/DEM coupling: Δt_f ≤ 0.25 τ_p, with τ_p from the drag law (3.1).

This module never imports dolfinx: the scene checks the fluid step against the bound before anything
is built, and `vansfem.coupling.step` warns at run time against the same constant.

τ_p is the grain's relaxation time m_i/β_i with the per-grain coefficient β_i = V_i β(φ)/φ of
`vansfem.coupling.step` (3.1): τ_p = ρ_p φ/β(φ) = ρ_p d²/(18η) (1 − φ)^ξ; in model B the grains feel
β/ε, so τ_p is smaller by the factor ε = 1 − φ.
"""

from __future__ import annotations

from vansfem.vans.closures import DragLaw

__all__ = ["STABILITY_FACTOR", "relaxation_time", "stable_fluid_step"]

STABILITY_FACTOR = 0.25
"""Δt_f ≤ 0.25 min_i τ_i (τ_i = m_i/β_i): the stability bound measured on hindered settling at φ = 0.5,
ξ = 3 (stable and within 1 % of the analytic velocity at 0.25 τ, oscillating at 0.5 τ; docs/coupling.md)."""


def relaxation_time(drag: DragLaw, rho_p: float, d: float, eta: float, phi: float, model: str = "A") -> float:
    """Particle relaxation time τ_p = m_i/β_i = ρ_p φ/β(φ) under ``drag`` [s].

    Args:
        drag: the drag closure (e.g. ``DragLaw("lacaze", xi=1)``, (3.1)).
        rho_p: grain density ρ_p [kg/m³].
        d: grain diameter d [m].
        eta: fluid dynamic viscosity η [Pa s].
        phi: solid fraction φ at which τ_p is evaluated, (0, 0.65].
        model: "A" or "B" (model B: the grains feel β/ε).
    """
    if not 0.0 < phi <= 0.65:
        raise ValueError(f"phi = {phi!r} is out of range: allowed (0, 0.65] (the range of (3.1))")
    # the drag law owns τ_p (`DragLaw.relaxation_time`); ξ outside [1, 3] is said by the run itself
    return drag.relaxation_time(phi, rho_p, eta, d, model=model)


def stable_fluid_step(drag: DragLaw, rho_p: float, d: float, eta: float, phi: float,
                      model: str = "A") -> float:
    """The largest stable fluid step STABILITY_FACTOR · τ_p(φ) [s] (docs/coupling.md)."""
    return STABILITY_FACTOR * relaxation_time(drag, rho_p, d, eta, phi, model)
