"""The SI values of a scene: one frozen record, computed once by `vansfem.runs.scene.Scene.si`.

Every run prints these values and stores them beside its outputs (``si.json``, `SIValues.as_dict`), so
that a result can be traced to the numbers that produced it. The names are the symbols of
docs/design.md §2 (d, L_i, H_i, St, r, …).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

__all__ = ["IBM_CFL", "SIValues", "ibm_values"]

IBM_CFL = 0.5
"""Convective Courant number C of the direct forcing's step Δt_f = C Δx/√(g H_i) (docs/ibm.md §10)."""


def ibm_values(*, d: float, resolution: float, sigma_over_d: float, interface: str, forcing: str,
               rho_f: float, eta: float, g: float, H_i: float, dt_fluid: float,
               penalty_number: float | None, cfl: float = IBM_CFL) -> dict[str, float]:
    """The IBM entries of `SIValues`: Δx, σ, l_c and the fluid step with its τ and Λ (the one owner).

    ``forcing="penalty"``: τ = Δt_f (seed (1.3)), so Λ = ρΔx²/(ηΔt_f) fixes the step, Δt_f = ρΔx²/(ηΛ),
    or, without Λ, Δt_f = ``dt_fluid`` and Λ follows from it. ``forcing="direct"``: the forcing acts on the
    predicted velocity, so no penalty number limits the step; Δt_f = C Δx/√(g H_i), the convective CFL
    step of the collapse's velocity scale √(g H_i) (grains and fluid move slower, so a grain's displacement
    per step is below C Δx as well), and the DEM sub-cycles inside it (N_sub = ⌈Δt_f/Δt_DEM⌉,
    `vansfem.runs.preparation`). τ is then unused by the fluid and recorded as Δt_f; Λ = ρΔx²/(ηΔt_f) is
    the step's viscous number (it decides how many forced re-solves the 10⁻³ slip needs, docs/ibm.md §3).

    Args:
        d: grain diameter d [m].
        resolution: d/Δx [-].
        sigma_over_d: σ/d [-].
        interface: "Ro" (l_c = σ) or "Ri" (l_c = 0).
        forcing: "penalty" or "direct".
        rho_f: fluid density ρ_f [kg/m³].
        eta: fluid viscosity η [Pa s].
        g: gravity g [m/s²].
        H_i: column height H_i [m].
        dt_fluid: the scene's time.fluid_step in seconds [s] (penalty forcing without Λ only).
        penalty_number: Λ of the scene, or None.
        cfl: C of the direct forcing's step.

    Returns:
        dx, sigma, contact_length, penalty_time, penalty_number and dt_fluid, all SI.
    """
    dx = d / resolution
    visc = rho_f * dx**2 / eta                       # ρΔx²/η: the viscous time of one cell
    if forcing == "direct":
        dt_fluid = cfl * dx / math.sqrt(g * H_i)
    elif penalty_number is not None:
        dt_fluid = visc / penalty_number             # τ = Δt_f (seed (1.3))
    sigma = sigma_over_d * d
    return {"dx": dx, "sigma": sigma, "contact_length": sigma if interface == "Ro" else 0.0,
            "penalty_time": dt_fluid, "penalty_number": visc / dt_fluid, "dt_fluid": dt_fluid}


@dataclass(frozen=True, kw_only=True)
class SIValues:
    """The SI values of one run (a scene mapped once to physical units).

    Attributes:
        d: grain diameter d [m].
        g: gravity g [m/s²] (along −y).
        L_i: initial column length L_i [m].
        H_i: initial column height H_i = a L_i [m].
        L_x: tank length L_x [m].
        L_y: tank height L_y [m].
        L_z: spanwise (periodic) depth L_z [m].
        rho_p: grain density ρ_p [kg/m³].
        rho_f: fluid density ρ_f [kg/m³] (0 for a dry scene).
        eta: fluid dynamic viscosity η [Pa s] (0 for a dry scene).
        St: Stokes number St = √(ρ_p Δρ g d³)/(18√2 η) [-], None for a dry scene.
        r: density ratio r = √(ρ_p/ρ_f) [-], None for a dry scene.
        time_unit: √(H_i/g) [s], the unit of every dimensionless time of the scene.
        dt_fluid: fluid step Δt_f [s] (a dry scene keeps the value of time.fluid_step, unused).
        t_end: end time of the run [s].
        dx: IBM mesh cell Δx = d/resolution [m], None unless ``fluid.model = "ibm"``.
        sigma: IBM interface half-width σ [m], None unless IBM.
        contact_length: IBM contact length l_c [m] (σ for R_o, 0 for R_i), None unless IBM.
        penalty_time: IBM penalty time τ = Δt_f [s] (seed (1.3); unused by the direct forcing), None
            unless IBM.
        penalty_number: IBM penalty number Λ = ρ_f Δx²/(η τ) [-] (direct forcing: the step's viscous
            number ρ_f Δx²/(η Δt_f)), None unless IBM.
    """

    d: float
    g: float
    L_i: float
    H_i: float
    L_x: float
    L_y: float
    L_z: float
    rho_p: float
    rho_f: float
    eta: float
    St: float | None = None
    r: float | None = None
    time_unit: float
    dt_fluid: float
    t_end: float
    dx: float | None = None
    sigma: float | None = None
    contact_length: float | None = None
    penalty_time: float | None = None
    penalty_number: float | None = None

    def as_dict(self) -> dict[str, float]:
        """The values by name, the inapplicable (None) ones left out: the content of ``si.json``."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) is not None}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SIValues:
        """The record back from `as_dict` (e.g. a run's ``si.json``); unknown names are refused."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown SI value(s) {sorted(unknown)}: allowed {sorted(known)}")
        return cls(**{k: float(v) for k, v in data.items()})

    @property
    def ibm_cells(self) -> tuple[int, int, int]:
        """(n_x, n_y, n_z): the IBM box in whole cells of Δx (each side rounded, at least one cell).

        The one owner of the IBM cell count: the runner's mesh and `vansfem.runs.scene.ibm_cost`.
        """
        if self.dx is None:
            raise ValueError("dx = None: the IBM cell count needs fluid.model = 'ibm'")
        return tuple(max(1, round(length / self.dx)) for length in (self.L_x, self.L_y, self.L_z))
