"""A validated description of what is simulated: the immersed (or dry) granular collapse.

A scene is given either in physical units or by the dimensionless groups of docs/design.md §2
(St, r, a, L_i/d, L_z/d, φ_i); both map to one set of SI values, which `Scene.si()` returns and every
run stores beside its outputs. Every physics term is opt-in: a scene with ``fluid.model = "none"`` is a
dry DEM run and never imports dolfinx.

The sections are strict pydantic dataclasses (`vansfem.runs.schema`): types, finite values and ranges
are declared on the fields; the rules that span fields (`vansfem.runs.limits`: the restitution the DEM
step can integrate, the φ_i the preparation reaches, the projected φ the coupling tolerates) are checked
on construction. Every failure is a `SceneError` naming the field, its value and the allowed range.
docs/reliability.md lists every bad input tried and its message.

Definitions (Courrech du Pont et al. 2003, docs/design.md §2):
    St = √(ρ_p Δρ g d³) / (18 √2 η),   r = √(ρ_p / ρ_f),   Δρ = ρ_p − ρ_f,   a = H_i / L_i.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import tomllib
from collections.abc import Mapping
from dataclasses import field
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BeforeValidator, Field

from vansfem.coupling.stability import STABILITY_FACTOR, stable_fluid_step
from vansfem.coupling.stability import relaxation_time as _relaxation_time
from vansfem.runs import limits
from vansfem.runs.schema import Int, Real, SceneError, check, section
from vansfem.runs.si import IBM_CFL, SIValues, ibm_values
from vansfem.vans.closures import DragLaw, closure_laws

__all__ = [
    "ContactParameters",
    "DEMParameters",
    "FluidParameters",
    "GeometryParameters",
    "OutputParameters",
    "ParticleParameters",
    "Scene",
    "SceneError",
    "TimeParameters",
    "describe",
    "ibm_cost",
    "load_scene",
    "memory_estimate",
    "stokes_number",
    "taylor_hood_box_dofs",
    "viscosity_from_stokes",
]


def stokes_number(rho_p: float, rho_f: float, eta: float, d: float, g: float = 9.81) -> float:
    """St = √(ρ_p Δρ g d³)/(18√2 η) (docs/design.md §2), dimensionless."""
    return math.sqrt(rho_p * (rho_p - rho_f) * g * d**3) / (18.0 * math.sqrt(2.0) * eta)


def viscosity_from_stokes(st: float, rho_p: float, rho_f: float, d: float, g: float = 9.81) -> float:
    """The dynamic viscosity η [Pa s] that gives Stokes number ``st`` (inverse of `stokes_number`)."""
    return math.sqrt(rho_p * (rho_p - rho_f) * g * d**3) / (18.0 * math.sqrt(2.0) * st)


COUPLING_STABILITY = STABILITY_FACTOR
"""Δt_f ≤ 0.25 τ_p: the stability bound of the VANS/DEM coupling, owned by vansfem.coupling.stability."""

PHI_DENSE = 0.64
"""Random close packing: the densest φ a collapse reaches, where τ_p is smallest."""


def relaxation_time(rho_p: float, d: float, eta: float, phi: float, xi: float, model: str = "A") -> float:
    """Particle relaxation time τ_p = m/β_i under the drag (3.1) of exponent ξ [s].

    The drag law's own τ_p (`vansfem.coupling.stability.relaxation_time` of ``DragLaw("lacaze", xi)``):
    ρ_p d²/(18η) (1 − φ)^ξ, smaller by ε = 1 − φ in model B.
    """
    return _relaxation_time(DragLaw("lacaze", xi=xi), rho_p, d, eta, phi, model)


def loosest_solid_fraction(friction: float) -> float:
    """The loosest φ_i admitted with friction μ_p (`vansfem.runs.limits.loosest_admitted_fraction`)."""
    return limits.loosest_admitted_fraction(friction)


PREPARATION_MINIMUM = (8.0, 6.0)
"""(L_i/d, H_i/d): the smallest column `dem.packing.ColumnSpec` prepares (φ_i is measured ≥ 2 d from
the walls, the floor and the surface)."""

MAX_TANK_LENGTH = 100.0
"""L_x/L_i ≤ 100: a bounded tank (the runout of the seed's collapses is below 3 L_i)."""

REUSE_TOLERANCE = 0.01
"""The default fluid.reuse_tolerance δ/d (docs/coupling.md measured its effect: ≤ 0.45 d on the front)."""
REUSE_TOLERANCE_MAX = 1.0
"""Largest fluid.reuse_tolerance δ/d: beyond one grain diameter a moving grain would be projected where it
was a grain ago (the front's φ would lag by a grain), and it is 4× the narrowest kernel width (0.25 d)."""


@section("geometry")
class GeometryParameters:
    """The column and the tank (seed §1.3): column L_i × H_i × L_z in a tank L_x × L_y × L_z.

    Attributes:
        aspect_ratio: a = H_i/L_i, (0, 4].
        column_length: L_i/d, in grain diameters, [4, 200]; H_i/d = a L_i/d >= 2. Columns below what
            the preparation builds (L_i/d >= 8, H_i/d >= 6; `PREPARATION_MINIMUM`) are cut from the
            smallest preparable column of the same a, L_z and φ_i (`vansfem.runs.ibm_collapse`).
        depth: L_z/d, periodic spanwise depth in grain diameters, [3, 200].
        tank_length: L_x/L_i, [1, 100] (seed: ≈ 3).
        tank_height: L_y/L_i, (a, 100] (seed: ≈ 0.8).
    """

    aspect_ratio: Real(gt=0, le=4, description="a = H_i/L_i") = 0.5
    column_length: Real(ge=4, le=200, unit="d", description="L_i/d") = 16.0
    depth: Real(ge=3, le=200, unit="d", description="L_z/d, periodic") = 5.0
    tank_length: Real(ge=1, le=MAX_TANK_LENGTH, unit="L_i", description="L_x/L_i") = 3.0
    tank_height: Real(gt=0, le=100, unit="L_i", description="L_y/L_i, above aspect_ratio") = 0.8

    def __post_init__(self) -> None:
        h = self.aspect_ratio * self.column_length
        check("geometry.aspect_ratio × column_length", h, h >= 2,
              ">= 2 (H_i/d; below 6 the column is cut from a preparable one, see column_length)")
        check("geometry.tank_height", self.tank_height, self.tank_height > self.aspect_ratio,
              f"({self.aspect_ratio:g}, 100] L_i for geometry.aspect_ratio = {self.aspect_ratio:g}",
              "the column must fit under the lid")

    @property
    def needs_cut(self) -> bool:
        """Whether the column is below what `dem.packing` prepares (it is then cut from a larger one)."""
        return (self.column_length < PREPARATION_MINIMUM[0]
                or self.aspect_ratio * self.column_length < PREPARATION_MINIMUM[1])

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range geometry (checked on construction too)."""
        dataclasses.replace(self)


@section("particles")
class ParticleParameters:
    """Grains: diameter d [m], density ρ_p [kg/m³] (or r with the fluid), φ_i, polydispersity.

    Attributes:
        diameter: d [m], (0, 0.1].
        density: ρ_p [kg/m³] (glass: 2500), (0, 1e5]; with a fluid given by r, ρ_f = ρ_p / r².
        solid_fraction: φ_i of the prepared column, [0.55, 0.62], and no looser than the preparation
            reaches with the scene's friction (`vansfem.runs.limits.loosest_admitted_fraction`).
        polydispersity: relative half-width of the uniform radius distribution, [0, 0.2].
        seed: random seed of the column preparation, an integer >= 0.
    """

    diameter: Real(gt=0, le=0.1, unit="m", description="d") = 150e-6
    density: Real(gt=0, le=1e5, unit="kg/m^3", description="rho_p") = 2500.0
    solid_fraction: Real(ge=0.55, le=0.62, description="phi_i of the prepared column") = 0.58
    polydispersity: Real(ge=0, le=0.2, description="radii uniform in [1 - p, 1 + p] d/2") = 0.05
    seed: Int(ge=0, le=2**32 - 1, description="seed of the column preparation") = 1

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range particle parameters (checked on construction too)."""
        dataclasses.replace(self)


HERTZ_REASON = ("the collapse runners build only the linear law from a scene (k_n from max_overlap); "
                "the Hertz law of dem.contact needs a Young modulus and a Poisson ratio, which a scene "
                "does not have yet")


def _refuse_hertz(value: Any) -> Any:
    if value == "hertz":
        raise SceneError(f"contact.law = 'hertz' is not supported: allowed 'linear' ({HERTZ_REASON})")
    return value


@section("contact")
class ContactParameters:
    """Solid contact (DEM): law, stiffness, restitution e, friction μ_p.

    Attributes:
        law: "linear" (spring–dashpot); "hertz" is refused (`HERTZ_REASON`).
        max_overlap: δ/d expected at the floor under the weight of the column, (0, 0.05]; the
            normal stiffness follows from it, k_n = m g (H_i/d) / (max_overlap · d) (linear law), so
            that a scene is stiff enough whatever its grain size.
        restitution: e in [e_min, 1], where e_min(dt_safety) is the smallest e whose contacts the DEM
            step keeps stable (`vansfem.runs.limits.restitution_limit`: 0.077 at dt_safety = 20) and,
            with friction, whose settled bed it keeps stable (`limits.bed_restitution_limit`: 0.145
            at dt_safety = 20).
        friction: μ_p in [0, 10].
        dt_safety: the DEM step is t_c / dt_safety, [5, 1000].
    """

    law: Annotated[Literal["linear"], BeforeValidator(_refuse_hertz)] = "linear"
    max_overlap: Real(gt=0, le=0.05, unit="d", description="delta/d under the column's weight") = 1e-3
    restitution: Real(gt=0, le=1, description="e, above the limit of the DEM step") = 0.9
    friction: Real(ge=0, le=10, description="mu_p") = 0.5
    dt_safety: Real(ge=5, le=1000, description="t_c/dt") = 20.0

    def __post_init__(self) -> None:
        e_min = limits.restitution_limit(self.dt_safety)
        if self.restitution < e_min:
            (h, zn), (_, zt) = limits.contact_modes(self.restitution, self.dt_safety)
            raise SceneError(
                f"contact.restitution = {self.restitution:g} is out of range for contact.dt_safety = "
                f"{self.dt_safety:g}: allowed [{e_min:.3g}, 1] (the dashpot's damping ratio "
                f"zeta = -ln e/sqrt(pi^2 + ln^2 e) = {limits.damping_ratio(self.restitution):.3f} makes "
                f"the velocity-Verlet step at dt = t_c/{self.dt_safety:g} unstable on the fastest mode of "
                f"a chain of grains (omega dt = {h:.3g}, zeta_n = {zn:.3g}, zeta_t = {zt:.3g}; "
                f"dem/stability.py), so the run gains energy; raise dt_safety or e)")
        e_bed = limits.bed_restitution_limit(self.dt_safety)
        if self.friction > 0 and self.restitution < e_bed:
            need = limits.bed_dt_safety(self.restitution)
            allowed = (f"allowed [{e_bed:.3g}, 1]" if math.isfinite(e_bed) else
                       f"allowed: contact.dt_safety >= {limits.bed_dt_safety(1.0):.3g} for any e")
            raise SceneError(
                f"contact.restitution = {self.restitution:g} is out of range for contact.dt_safety = "
                f"{self.dt_safety:g}: {allowed} (a settled bed with friction needs dt_safety >= {need:.3g} "
                f"at this e, {need / limits.binary_dt_safety(self.restitution):.3g} x the single contact's "
                f"{limits.binary_dt_safety(self.restitution):.3g}, measured (docs/dem.md, 'A dense bed needs "
                "more'); below it the bed jitters and compacts, which the energy guard does not catch; "
                "raise dt_safety or e)")

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range contact parameters (checked on construction too)."""
        dataclasses.replace(self)


@section("fluid")
class FluidParameters:
    """The interstitial fluid: VANS (models A, B; which terms are on) or resolved IBM ("ibm").

    Give either (density, viscosity) in SI or (stokes, density_ratio). Only the given pair is used.

    Attributes:
        model: "none" (dry DEM), "A" or "B" (docs/design.md §4), or "ibm" (the microscale IBM/DEM of the
            seed §1, vansfem.ibm.fluid; the VANS-only keys below are then ignored), or "auto": resolved
            when the scene is built from St, r and the expected Re_p by `vansfem.runs.advise.resolve_auto`
            (no fluid in deep free fall, else model A with inertia, the Re_p correction and the η_eff order
            the advice gives); the resolved section carries ``auto_choice``, written to summary.json.
        density: ρ_f [kg/m³], (0, 1e5], below ρ_p.
        viscosity: η [Pa s], (0, 1e4].
        stokes: St, (0, 1e4].
        density_ratio: r = √(ρ_p/ρ_f), (1, 1e4].
        inertia: keep ρ_f (∂(εu)/∂t + ∇·(εu⊗u)) (Navier–Stokes–VANS) or drop the convection (Stokes–VANS).
        drag_exponent: ξ of (3.1), [0, 5].
        reynolds_correction: the (1 + Re_p/60) factor of (3.1).
        viscosity_order: truncation of (3.2): 0 (η_eff = η), 1, 2 or 3.
        drag_law: the drag closure (docs/closures.md): "lacaze" ((3.1) with ξ = drag_exponent),
            "di-felice", "beetstra", "gidaspow" (Ergun/Wen–Yu), "ergun".
        viscosity_law: "series" ((3.2) truncated at viscosity_order, with ζ = viscosity_zeta),
            "krieger-dougherty" or "eilers" (with viscosity_phi_max and intrinsic_viscosity [η]),
            "constant" (η_eff = η).
        dimension: "2d" (spanwise-averaged in (x, y)) or "3d".
        cell_size: Δx_V/d = Δy_V/d, [0.25, 20].
        cell_depth: Δz_V/d in 3D, [0.25, 100].
        kernel, kernel_width, deps_dt: the projection kernel, its width /d ([0.25, 5]) and the ∂ε/∂t
            term (VANS). Kernel, width and cell size must keep the projected φ of the column below 0.74
            (`vansfem.runs.limits.projection_amplification`).
        resolution: IBM only: d/Δx_I, [2, 100] (seed table 1: 20).
        interface: IBM only: "Ro" (l_c = σ) or "Ri" (l_c = 0), seed §1.2.
        sigma_over_d: IBM only: σ/d, ≤ 0.25 for R_i, ≤ 0.5 for R_o (the α = 1 core R + l_c − 2σ ≥ 0),
            with 2σ ≥ Δx_I (seed: "2σ > O(Δx_I)", the transition spans at least one cell).
        penalty_number: IBM only: Λ = ρΔx²/(ητ), [0.1, 1e6]; with τ = Δt_f (seed (1.3), the conservative
            coupling of docs/ibm.md §4) it sets the fluid step, Δt_f = ρΔx²/(ηΛ), and time.fluid_step is
            not used. None: Δt_f = time.fluid_step and Λ follows from it.
        scheme: IBM only: "monolithic" (MUMPS) or "fractional" (pressure correction, Krylov + GAMG).
        forcing: IBM only: "penalty" (the implicit Brinkman penalty, τ = Δt_f, default) or "direct" (the
            direct forcing on the predicted velocity, fractional scheme only, docs/ibm.md §3): its fluid
            step is the convective CFL step Δt_f = C Δx/√(g H_i) (`vansfem.runs.si.ibm_values`), so
            penalty_number must be omitted and time.fluid_step is not used.
        forcing_iterations: IBM direct forcing only: the largest number k of forced velocity solves per
            step, [1, 100] (Anderson mixing on f, the "half" target, docs/ibm.md §3).
        exchange: VANS only: the drag exchange of `vansfem.coupling.step` ("semi-implicit", stable for
            Δt_f ≤ 0.25 τ_p; "implicit": no τ_p bound, first order with a bias growing with Δt_f/τ_p,
            docs/coupling.md).
        reuse_tolerance: VANS only: δ/d of the projection's weight reuse (`Projector(reuse_tolerance=δ)`):
            a grain keeps its Gaussian weights while it stays within δ of where they were computed,
            [0, 1] d (0: only grains that did not move; "off", or None from Python: recomputed every
            step; docs/speed_accuracy.md gives the measured trade).
    """

    model: Literal["none", "A", "B", "ibm", "auto"] = "none"
    density: Real(gt=0, le=1e5, unit="kg/m^3", description="rho_f") | None = None
    viscosity: Real(gt=0, le=1e4, unit="Pa s", description="eta") | None = None
    stokes: Real(gt=0, le=1e4, description="St") | None = None
    density_ratio: Real(gt=1, le=1e4, description="r = sqrt(rho_p/rho_f)") | None = None
    inertia: bool = True
    drag_exponent: Real(ge=0, le=5, description="xi of (3.1)") = 1.0
    reynolds_correction: bool = False
    viscosity_order: Int(ge=0, le=3, description="truncation of (3.2)") = 1
    drag_law: Literal["lacaze", "di-felice", "beetstra", "gidaspow", "ergun"] = "lacaze"
    viscosity_law: Literal["series", "krieger-dougherty", "eilers", "constant"] = "series"
    viscosity_zeta: Real(ge=0, le=100, description="zeta of (3.2)") = 16.0
    viscosity_phi_max: Real(gt=0.5, le=0.74, description="phi_max of KD/Eilers") = 0.63
    intrinsic_viscosity: Real(gt=0, le=10, description="[eta] of KD/Eilers") = 2.5
    dimension: Literal["2d", "3d"] = "2d"
    cell_size: Real(ge=0.25, le=20, unit="d", description="dx_V/d") = 1.0
    cell_depth: Real(ge=0.25, le=100, unit="d", description="dz_V/d (3d)") = 10.0
    kernel: Literal["gaussian", "cell"] = "gaussian"
    kernel_width: Real(ge=0.25, le=5, unit="d", description="sigma/d of the Gaussian") = 1.0
    deps_dt: bool = True
    resolution: Real(ge=2, le=100, description="IBM: d/dx_I") = 20.0
    interface: Literal["Ro", "Ri"] = "Ri"
    sigma_over_d: Real(gt=0, le=0.5, description="IBM: sigma/d") = 0.065
    penalty_number: Real(ge=0.1, le=1e6, description="IBM: rho dx^2/(eta tau)") | None = None
    scheme: Literal["monolithic", "fractional"] = "fractional"
    forcing: Literal["penalty", "direct"] = "penalty"
    forcing_iterations: Int(ge=1, le=100, description="IBM direct forcing: forced solves per step") = 3
    exchange: Literal["semi-implicit", "implicit"] = "semi-implicit"
    reuse_tolerance: Real(ge=0, le=REUSE_TOLERANCE_MAX, unit="d",
                          description="delta/d of the weight reuse") | Literal["off"] | None = REUSE_TOLERANCE

    def __post_init__(self) -> None:
        if self.reuse_tolerance is None:
            # None from Python is "off" (a scene file has no null, and to_dict drops None values, so a
            # written scene would come back with the default 0.01)
            object.__setattr__(self, "reuse_tolerance", "off")
        if not self.enabled:
            return
        si = self.density is not None or self.viscosity is not None
        dimless = self.stokes is not None or self.density_ratio is not None
        if si and dimless:
            raise SceneError("fluid: give either (density, viscosity) or (stokes, density_ratio), "
                             "not both")
        if si:
            for name in ("density", "viscosity"):
                if getattr(self, name) is None:
                    other = "viscosity" if name == "density" else "density"
                    raise SceneError(f"fluid.{name} is missing: with fluid.{other} given, allowed a number "
                                     "> 0 (or give stokes and density_ratio instead)")
        else:
            for name, what in (("stokes", "(0, 1e4]"), ("density_ratio", "(1, 1e4]")):
                if getattr(self, name) is None:
                    raise SceneError(f"fluid.{name} is missing: fluid.model = {self.model!r} needs "
                                     f"(stokes, density_ratio) or (density, viscosity); allowed {what}")
        if self.model == "ibm":
            if self.forcing == "direct" and self.scheme != "fractional":
                raise SceneError(f"fluid.forcing = 'direct' is out of range for fluid.scheme = "
                                 f"{self.scheme!r}: allowed 'penalty' (the direct forcing acts on the "
                                 "predicted velocity of the fractional step; use scheme = 'fractional')")
            if self.forcing == "direct" and self.penalty_number is not None:
                raise SceneError(f"fluid.penalty_number = {self.penalty_number!r} is out of range for "
                                 "fluid.forcing = 'direct': omit it (the direct forcing's step is the "
                                 "convective CFL step, not set by a penalty number)")
            lo = 0.5 / self.resolution
            hi = 0.25 if self.interface == "Ri" else 0.5
            check("fluid.sigma_over_d", self.sigma_over_d, lo <= self.sigma_over_d <= hi,
                  f"[{lo:.4g}, {hi:g}] (2 sigma >= dx = d/{self.resolution:g}, seed 2 sigma > O(dx); the "
                  f"alpha = 1 core r <= R + l_c - 2 sigma must exist for {self.interface})")
            return
        if self.reynolds_correction and self.drag_law != "lacaze":
            raise SceneError(f"fluid.reynolds_correction = true is out of range for fluid.drag_law = "
                             f"{self.drag_law!r}: allowed only with 'lacaze' (the (1 + Re_p/60) factor of "
                             f"(3.1); the other laws carry their own Re_p dependence)")
        try:
            closure_laws(self)
        except ValueError as err:
            raise SceneError(str(err)) from err
        amp = limits.projection_amplification(self.kernel, self.kernel_width, self.cell_size)
        worst = limits.PHI_PROJECTION_LIMIT / (amp * limits.PROJECTION_MARGIN)
        if worst < 0.55:
            raise SceneError(self._projection_message(amp, None))

    def _projection_message(self, amp: float, phi: float | None) -> str:
        lead = (f"fluid.kernel = 'cell' with fluid.cell_size = {self.cell_size:g}"
                if self.kernel == "cell" else
                f"fluid.kernel_width = {self.kernel_width:g} with fluid.cell_size = {self.cell_size:g}")
        layers = "the grain layers at the floor and walls (about 0.85 d apart, coherent over the depth)"
        if self.kernel == "cell":
            which = f"{layers} fill the cell rows unevenly"
        elif self.cell_size > 2 * self.kernel_width:
            which = (f"a Gaussian narrower than half the cell puts each grain in its nearest cells, where "
                     f"{layers} fill the rows unevenly")
        else:
            which = f"a Gaussian narrower than {layers} resolves them"
        target = "any particles.solid_fraction" if phi is None else f"particles.solid_fraction = {phi:g}"
        return (f"{lead} is out of range for {target}: the projected solid fraction would reach "
                f"phi_i x {amp:.3g} (measured peak/phi_i, x {limits.PROJECTION_MARGIN:g} margin) above "
                f"{limits.PHI_PROJECTION_LIMIT:g}, where the coupling stops; {which}; allowed: "
                "kernel_width >= 0.5 with cell_size <= 2 kernel_width, or the cell kernel with "
                "cell_size >= 3.5 (docs/reliability.md, 'Projection')")

    @property
    def enabled(self) -> bool:
        """Whether a fluid is simulated at all."""
        return self.model != "none"

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range or contradictory fluid parameters (checked on construction)."""
        dataclasses.replace(self)


@section("time")
class TimeParameters:
    """Time stepping: the fluid step Δt_f, DEM sub-steps, end time and rest criterion.

    Attributes:
        end_time: t_end √(g/H_i), (0, 1e4].
        fluid_step: Δt_f √(g/H_i), (0, 1]; the DEM step is Δt_f / n_sub. With ``cfl``: the first step
            (the fluid starts at rest, where every step has CFL 0).
        rest_energy: stop once E_k/E_p⁰ stays below this after the front has stopped, [0, 1).
        cfl: the CFL target C of an adaptive fluid step (VANS scenes), (0, 10], or omitted (a fixed
            step ``fluid_step``). Δt_f = C min_K h_K/|u|_K, capped by the coupling's stability bound
            0.25 τ_p(φ = 0.64), a growth of 1.25 per step and the record times (`vansfem.vans.timestep`);
            each step has ⌈Δt_f/Δt_p⌉ DEM sub-steps.
    """

    end_time: Real(gt=0, le=1e4, unit="sqrt(H_i/g)", description="t_end") = 30.0
    fluid_step: Real(gt=0, le=1, unit="sqrt(H_i/g)", description="dt_f") = 0.02
    rest_energy: Real(ge=0, lt=1, description="E_k/E_p0 at rest") = 1e-6
    cfl: Real(gt=0, le=10, description="CFL target of the adaptive fluid step") | None = None

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range time parameters (checked on construction too)."""
        dataclasses.replace(self)


@section("output")
class OutputParameters:
    """Where and how often a run writes.

    Attributes:
        folder: output folder (created; holds the scene, the code version, the wall time), a non-empty
            string.
        frames: number of ParaView frames over the run, [0, 10000].
    """

    folder: Annotated[str, Field(min_length=1, description="output folder")] = "output/run"
    frames: Int(ge=0, le=10000, description="ParaView frames over the run") = 50

    def __post_init__(self) -> None:
        check("output.folder", self.folder, bool(self.folder.strip()), "a non-empty string (a path)")

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range output parameters (checked on construction too)."""
        dataclasses.replace(self)


@section("dem")
class DEMParameters:
    """How the DEM runs on MPI ranks.

    Attributes:
        distributed: true: each rank integrates the grains of its slab along x
            (`dem.parallel.DistributedSimulation`), and the VANS coupling routes them to the mesh ranks
            their kernels reach (docs/coupling.md, "On the distributed DEM"); VANS scenes only (fluid.model
            A or B). false: every rank holds and integrates every grain (the replicated DEM). Omitted (the
            default): true for a VANS scene run on more than one rank, false otherwise (one rank, dry and
            IBM scenes; `vansfem.runs.preparation.uses_distributed_dem`).
    """

    distributed: bool | None = None

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range DEM parameters (checked on construction too)."""
        dataclasses.replace(self)


_SECTIONS = {
    "geometry": GeometryParameters,
    "particles": ParticleParameters,
    "contact": ContactParameters,
    "fluid": FluidParameters,
    "time": TimeParameters,
    "output": OutputParameters,
    "dem": DEMParameters,
}


def _get(si: Any, key: str) -> float:
    """One SI value from `Scene.si()` (a mapping, or an object with attributes)."""
    return si[key] if isinstance(si, Mapping) else getattr(si, key)


@section("")
class Scene:
    """The whole description of one run; every rule is checked on construction (`SceneError`).

    Attributes:
        name: a label for the run, a non-empty string.
        gravity: g [m/s²], (0, 100], along −y.
        preset: "fast", "balanced" or "accurate" (`vansfem.runs.presets`), or None. `Scene.from_dict`
            and `load_scene` fill the keys a scene table does not give from it (explicit keys win); a
            scene built here keeps its fields as given and the name as a record.
    """

    name: Annotated[str, Field(min_length=1, description="a label for the run")] = "collapse"
    gravity: Real(gt=0, le=100, unit="m/s^2", description="g, along -y") = 9.81
    preset: Annotated[Literal["fast", "balanced", "accurate"] | None,
                      Field(description="speed-accuracy preset (docs/speed_accuracy.md); explicit keys "
                                        "win")] = None
    geometry: GeometryParameters = field(default_factory=GeometryParameters)
    particles: ParticleParameters = field(default_factory=ParticleParameters)
    contact: ContactParameters = field(default_factory=ContactParameters)
    fluid: FluidParameters = field(default_factory=FluidParameters)
    time: TimeParameters = field(default_factory=TimeParameters)
    output: OutputParameters = field(default_factory=OutputParameters)
    dem: DEMParameters = field(default_factory=DEMParameters)

    SECTIONS: ClassVar[dict[str, type]] = _SECTIONS

    def __post_init__(self) -> None:
        if self.fluid.model == "auto":
            self._resolve_auto()
        self._check_rules()

    def _resolve_auto(self) -> None:
        """Replace ``fluid.model = "auto"`` by the advice's choice (`vansfem.runs.advise.resolve_auto`)."""
        from vansfem.runs.advise import resolve_auto

        fluid, record = resolve_auto(self)
        # the record rides on the resolved section, so that dataclasses.replace of the scene keeps it
        object.__setattr__(fluid, "auto_choice", record)
        object.__setattr__(self, "fluid", fluid)

    def validate(self) -> None:
        """Check every section, then the cross-section rules (all are checked on construction too)."""
        for name in _SECTIONS:
            getattr(self, name).validate()
        self._check_rules()

    def _check_rules(self) -> None:
        check("name", self.name, bool(self.name.strip()), "a non-empty string")
        p, c, f = self.particles, self.contact, self.fluid
        loosest = limits.loosest_admitted_fraction(c.friction)
        if p.solid_fraction < loosest:
            mu = limits.friction_for_fraction(p.solid_fraction)
            hint = (f"contact.friction >= {mu:.3g} admits it" if math.isfinite(mu)
                    else f"no friction admits it (the loosest admitted is "
                         f"{limits.loosest_admitted_fraction(5.0):.4f})")
            upper = "0.62" if loosest <= 0.62 else "none (the loosest column is denser than 0.62)"
            raise SceneError(
                f"particles.solid_fraction = {p.solid_fraction:g} is out of range for contact.friction = "
                f"{c.friction:g}: allowed [{loosest:.4f}, {upper}]: the column preparation relaxes the "
                f"bed under this friction and cannot hold it looser (measured loosest + scatter - half "
                f"the preparation tolerance, docs/reliability.md); {hint}")
        check("dem.distributed", self.dem.distributed, not self.dem.distributed or f.model in ("A", "B"),
              f"false for fluid.model = {f.model!r} (the distributed DEM runs the VANS scenes only)")
        g = self.geometry
        if self.time.cfl is not None:
            check("time.cfl", self.time.cfl, f.model in ("A", "B"),
                  f"omitted for fluid.model = {f.model!r} (the adaptive fluid step is for VANS scenes)")
        if not f.enabled:
            return
        if f.density is not None and f.density >= p.density:
            raise SceneError(
                f"fluid.density = {f.density:g} kg/m^3 is out of range for particles.density = "
                f"{p.density:g} kg/m^3: allowed (0, {p.density:g}) (the grains must be denser than the "
                "fluid)")
        if f.model == "ibm":
            # the α = 1 core R + l_c − 2σ ≥ 0 of the smallest grain, R = (1 − p) d/2 (vansfem.ibm.indicator)
            r_min = 0.5 * (1.0 - p.polydispersity)
            hi = r_min if f.interface == "Ro" else 0.5 * r_min
            check("fluid.sigma_over_d", f.sigma_over_d, f.sigma_over_d <= hi,
                  f"<= {hi:.4g} for {f.interface} with particles.polydispersity = "
                  f"{p.polydispersity:g} (the smallest grain keeps an alpha = 1 core)")
            si = self.si()
            lam = _get(si, "penalty_number")
            if f.forcing == "penalty":
                check("fluid.penalty_number (from time.fluid_step)", lam, 0.1 <= lam <= 1e6, "[0.1, 1e6]")
            return
        lx, ly, lz = g.tank_length * g.column_length, g.tank_height * g.column_length, g.depth
        if f.cell_size > min(lx, ly) / 2:
            raise SceneError(f"fluid.cell_size = {f.cell_size!r} d is out of range: the tank is "
                             f"{lx:g} d x {ly:g} d, so allowed [0.25, {min(lx, ly) / 2:g}] d")
        amp = limits.projection_amplification(f.kernel, f.kernel_width, f.cell_size)
        if p.solid_fraction * amp * limits.PROJECTION_MARGIN > limits.PHI_PROJECTION_LIMIT:
            raise SceneError(f._projection_message(amp, p.solid_fraction))
        si = self.si()
        limit = self.coupling_step_bound() / _get(si, "time_unit")
        if self.time.fluid_step > limit:
            raise SceneError(
                f"time.fluid_step = {self.time.fluid_step:g} is out of range: the VANS/DEM coupling is "
                f"stable for fluid_step <= {COUPLING_STABILITY:g} tau_p(phi = {PHI_DENSE}) = {limit:.4g} "
                f"(in sqrt(H_i/g); tau_p = m_i/beta_i under fluid.drag_law = {f.drag_law!r}, "
                f"fluid.exchange = {f.exchange!r}; fluid.exchange = 'implicit' has no such bound, "
                "docs/coupling.md)")
        if f.dimension == "3d" and f.cell_depth > lz:
            raise SceneError(f"fluid.cell_depth = {f.cell_depth!r} d is out of range: allowed "
                             f"[0.25, {lz:g}] d (the periodic depth)")

    def coupling_step_bound(self) -> float:
        """The VANS/DEM coupling's stable fluid step [s] (`stable_fluid_step`; ``fluid.exchange``).

        0.25 τ_p(φ = 0.64) for the semi-implicit exchange, none (inf) for the implicit one. τ_p is the
        drag law's Re → 0 value (for Re-dependent laws the drag grows with Re_p, so τ_p
        shrinks); the bound of ``time.fluid_step`` and the cap of the adaptive step (``time.cfl``).
        """
        si = self.si()
        return stable_fluid_step(closure_laws(self.fluid)[0], _get(si, "rho_p"), _get(si, "d"),
                                 _get(si, "eta"), PHI_DENSE, self.fluid.model, self.fluid.exchange)

    # -- the SI mapping -------------------------------------------------------------------------
    def si(self) -> SIValues:
        """All SI values of the run (the record printed and stored with every run, `SIValues`)."""
        g, p, f = self.geometry, self.particles, self.fluid
        d = p.diameter
        L_i = g.column_length * d
        H_i = g.aspect_ratio * L_i
        rho_p = p.density
        St = r = None
        if f.enabled:
            if f.density is not None:
                rho_f, eta = f.density, f.viscosity
            else:
                rho_f = rho_p / f.density_ratio**2
                eta = viscosity_from_stokes(f.stokes, rho_p, rho_f, d, self.gravity)
            St = stokes_number(rho_p, rho_f, eta, d, self.gravity)
            r = math.sqrt(rho_p / rho_f)
        else:
            rho_f, eta = 0.0, 0.0
        if rho_p <= rho_f:
            raise SceneError(f"rho_p = {rho_p:g} kg/m^3 must exceed rho_f = {rho_f:g}")
        time_unit = math.sqrt(H_i / self.gravity)
        dt_fluid = self.time.fluid_step * time_unit
        ibm: dict[str, float] = {}
        if f.model == "ibm":
            # the IBM step (penalty: Λ or time.fluid_step; direct: the convective CFL step), vansfem.runs.si
            ibm = ibm_values(d=d, resolution=f.resolution, sigma_over_d=f.sigma_over_d, interface=f.interface,
                             forcing=f.forcing, rho_f=rho_f, eta=eta, g=self.gravity, H_i=H_i,
                             dt_fluid=dt_fluid, penalty_number=f.penalty_number)
            dt_fluid = ibm.pop("dt_fluid")
        return SIValues(d=d, g=self.gravity, L_i=L_i, H_i=H_i, L_x=g.tank_length * L_i,
                        L_y=g.tank_height * L_i, L_z=g.depth * d, rho_p=rho_p, rho_f=rho_f, eta=eta,
                        St=St, r=r, time_unit=time_unit, dt_fluid=dt_fluid,
                        t_end=self.time.end_time * time_unit, **ibm)

    def to_dict(self) -> dict[str, Any]:
        """A plain dict (TOML-able, None values dropped) of the scene."""
        def clean(obj: Any) -> Any:
            if isinstance(obj, dict):
                return {k: clean(v) for k, v in obj.items() if v is not None}
            return obj

        return clean(dataclasses.asdict(self))

    def to_toml(self) -> str:
        """The scene as TOML text (round-trips through `load_scene`)."""
        d = self.to_dict()
        lines = [f"name = {_toml_value(d.pop('name'))}", f"gravity = {_toml_value(d.pop('gravity'))}"]
        if "preset" in d:
            lines.append(f"preset = {_toml_value(d.pop('preset'))}")
        for section_name, values in d.items():
            lines.append(f"\n[{section_name}]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in values.items())
        return "\n".join(lines) + "\n"

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scene:
        """Build a scene from nested dicts, rejecting unknown sections and keys by name.

        A ``preset`` fills the keys the table does not give (`vansfem.runs.presets.expand_preset`).
        """
        from vansfem.runs.presets import expand_preset

        if not isinstance(data, Mapping):
            raise SceneError(f"a scene must be a table of sections, got {type(data).__name__}")
        data = expand_preset(data)
        kwargs: dict[str, Any] = {k: data.pop(k) for k in ("name", "gravity", "preset") if k in data}
        for section_name, values in data.items():
            if section_name not in _SECTIONS:
                raise SceneError(f"unknown scene section [{section_name}]: allowed "
                                 f"{sorted(_SECTIONS) + ['name', 'gravity', 'preset']}")
            klass = _SECTIONS[section_name]
            if not isinstance(values, Mapping):
                raise SceneError(f"[{section_name}] must be a table, got {section_name} = {values!r}")
            known = {f.name for f in dataclasses.fields(klass)}
            unknown = set(values) - known
            if unknown:
                raise SceneError(f"unknown key(s) {sorted(unknown)} in [{section_name}]: allowed "
                                 f"{sorted(known)}")
            kwargs[section_name] = klass(**values)
        return cls(**kwargs)


def taylor_hood_box_dofs(cells: tuple[int, int, int]) -> dict[str, int]:
    """Exact P2–P1 counts of a box of n_x × n_y × n_z cubes split into 6 tetrahedra (dolfinx create_box).

    Each cube has its 12 axis edges, one diagonal per face and one body diagonal (shared between
    neighbours), so with V = (n_x+1)(n_y+1)(n_z+1) vertices and E edges, the P2 vector velocity has
    3 (V + E) dofs and the P1 pressure V (unreduced: periodic slaves counted).

    Returns:
        vertices, edges, tetrahedra, velocity, pressure and dofs (velocity + pressure).
    """
    nx, ny, nz = (int(c) for c in cells)
    for name, c in zip(("n_x", "n_y", "n_z"), (nx, ny, nz), strict=True):
        if c < 1:
            raise ValueError(f"cells {name} = {c} is out of range: allowed >= 1")
    V = (nx + 1) * (ny + 1) * (nz + 1)
    axis = nx * (ny + 1) * (nz + 1) + (nx + 1) * ny * (nz + 1) + (nx + 1) * (ny + 1) * nz
    faces = nx * ny * (nz + 1) + nx * (ny + 1) * nz + (nx + 1) * ny * nz
    E = axis + faces + nx * ny * nz
    return {"vertices": V, "edges": E, "tetrahedra": 6 * nx * ny * nz, "velocity": 3 * (V + E),
            "pressure": V, "dofs": 3 * (V + E) + V}


IBM_STEP_RATE = 1.96e-5
"""Core-seconds per Taylor–Hood dof per coupled step, fractional scheme with SOR velocity steps: 2.9 s × 2
ranks / 296,465 dofs, measured on the reduced collapse at d/Δx = 4 on 2 cores (docs/ibm.md §10; with GAMG
the same case gave 7.4·10⁻⁵). The penalty forcing (τ = Δt_f)."""

IBM_DIRECT_STEP_RATIO = 35.0
"""Step cost of the direct forcing over that of the penalty (Λ = 100, SOR) at equal dofs and ranks
(benchmarks/ibm_step.py --case collapse --cell-reynolds 0.9, 90,592 dofs, docs/ibm.md §10): a step with k = 3
costs 6.7× the penalty step on 1 rank and 3.5× on 2 ranks; the 10⁻³ slip needs 28 forced solves at the CFL
step (Λ = 1.8), so × 29/4: 49 and 25, geometric mean 35 (×/÷ 1.4). The direct step rate is IBM_STEP_RATE ×
this ratio."""

IBM_BYTES_PER_DOF = 1.1e4
"""Resident memory per dof of the fractional scheme [bytes]: the marginal peak RSS of 2 ranks between
42 k and 296 k dofs (docs/ibm.md §10)."""

IBM_COARSENING = 3.0
"""Coarse cell / Δx of the refined collapse mesh away from the grains (meshes.refined)."""


def _refined_ibm_dofs(scene: Scene) -> float:
    """P2–P1 dofs of the refined collapse mesh (`meshes.refined`) of an IBM scene, from its size field."""
    from meshes.refined import GMSH_DOFS_PER_H3, CollapseZones, refined_dofs_estimate, size_function

    si, g = scene.si(), scene.geometry
    d, dx = si.d, si.dx
    # a = 0.5: the runout is < L_i and the front deposit < H_i/2 (docs/ibm.md §10); a band of 1 d above
    zones = CollapseZones(column_length=g.column_length, column_height=g.aspect_ratio * g.column_length,
                          runout=g.column_length, deposit=0.5 * g.aspect_ratio * g.column_length, band=1.0)
    hfun = size_function(zones.regions(d, dx, 2.0 * d, si.L_z), IBM_COARSENING * dx)
    est = refined_dofs_estimate(hfun, (si.L_x, si.L_y, si.L_z), samples=96)
    return GMSH_DOFS_PER_H3 / 25.0 * est["dofs_structured"]


def ibm_cost(scene: Scene, step_rate: float | None = None, bytes_per_dof: float = IBM_BYTES_PER_DOF,
             end_time: float | None = None, forcing: str = "direct", refined: bool | None = None,
             cfl: float = IBM_CFL) -> dict[str, float]:
    """Cost of an IBM scene: P2–P1 tetrahedra of cell Δx = d/resolution, the fluid step of the forcing.

    ``forcing="direct"`` (the re-priced estimate, the default): Δt_f = C Δx/√(g H_i), the convective CFL
    step with the collapse's velocity scale √(g H_i) (grains move slower, so their displacement per step
    is below C Δx as well; the DEM sub-cycles inside Δt_f, N_sub = Δt_f/Δt_DEM), i.e. H_i/(C Δx) fluid
    steps per unit of t√(g/H_i), on the refined collapse mesh (Δx where the grains go,
    `IBM_COARSENING` × Δx elsewhere) at IBM_STEP_RATE × IBM_DIRECT_STEP_RATIO. ``forcing="penalty"``: the
    scene's Δt_f (τ = Δt_f, so Δt_f = ρΔx²/(ηΛ)) on the uniform box at IBM_STEP_RATE (the first
    estimate). The cost per step is linear in the dofs (Krylov + GAMG: iterations independent of the
    size), with ideal parallel scaling and a memory linear in the dofs; the rates are measured on small
    runs (docs/ibm.md §10).

    Args:
        scene: a scene with ``fluid.model = "ibm"``.
        step_rate: core-seconds per dof and fluid step, > 0 (default: the forcing's measured rate).
        bytes_per_dof: memory per dof [bytes], > 0.
        end_time: t√(g/H_i) of the run for the totals (default ``time.end_time``).
        forcing: "direct" or "penalty".
        refined: the refined mesh's dofs (default: for the direct forcing) or the uniform box's.
        cfl: C of the direct forcing's step, (0, 2].

    Returns:
        cells (n_x, n_y, n_z of the uniform box), its counts (vertices … dofs), uniform_dofs,
        refined_dofs, dofs (the ones priced), memory_GB, steps_per_unit (fluid steps per unit of
        t√(g/H_i)), core_hours_per_unit, core_hours (to end_time), penalty_number (Λ = ρΔx²/(ηΔt_f) of
        the step used), dt_fluid, forcing, end_time.
    """
    if scene.fluid.model != "ibm":
        raise ValueError(f"fluid.model = {scene.fluid.model!r} is out of range: ibm_cost needs 'ibm'")
    if forcing not in ("direct", "penalty"):
        raise ValueError(f"forcing = {forcing!r} is out of range: allowed 'direct' or 'penalty'")
    if not (math.isfinite(cfl) and 0 < cfl <= 2):
        raise ValueError(f"cfl = {cfl!r} is out of range: allowed (0, 2]")
    if step_rate is None:
        step_rate = IBM_STEP_RATE * (IBM_DIRECT_STEP_RATIO if forcing == "direct" else 1.0)
    for name, v in (("step_rate", step_rate), ("bytes_per_dof", bytes_per_dof)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v!r} is out of range: allowed (0, inf)")
    si = scene.si()
    cells = si.ibm_cells
    counts = taylor_hood_box_dofs(cells)
    refined = (forcing == "direct") if refined is None else bool(refined)
    refined_dofs = _refined_ibm_dofs(scene)
    dofs = refined_dofs if refined else float(counts["dofs"])
    if forcing == scene.fluid.forcing and cfl == IBM_CFL:
        dt, penalty_number = si.dt_fluid, si.penalty_number       # the step the runner takes
    else:
        # the other forcing's step for the same scene (`vansfem.runs.si.ibm_values`, the one owner)
        f = scene.fluid
        c = ibm_values(d=si.d, resolution=f.resolution, sigma_over_d=f.sigma_over_d, interface=f.interface,
                       forcing=forcing, rho_f=si.rho_f, eta=si.eta, g=si.g, H_i=si.H_i,
                       dt_fluid=scene.time.fluid_step * si.time_unit, penalty_number=f.penalty_number,
                       cfl=cfl)
        dt, penalty_number = c["dt_fluid"], c["penalty_number"]
    steps = si.time_unit / dt
    t_end = scene.time.end_time if end_time is None else float(end_time)
    per_unit = steps * step_rate * dofs / 3600.0
    return {"cells": cells, **counts, "uniform_dofs": counts["dofs"], "refined_dofs": refined_dofs,
            "dofs": dofs, "memory_GB": bytes_per_dof * dofs / 1e9,
            "steps_per_unit": steps, "core_hours_per_unit": per_unit, "core_hours": per_unit * t_end,
            "penalty_number": penalty_number, "dt_fluid": dt, "forcing": forcing, "end_time": t_end}


VANS_BYTES_PER_DOF = 2.9e3
"""Resident memory per Taylor–Hood dof of a 2D VANS run with MUMPS [bytes]: the marginal peak RSS between
12,770 and 50,161 dofs (389.6 → 492.9 MiB, one rank, docs/reliability.md "Memory"). A direct solver's fill
grows faster than linearly, so large meshes need more."""

DEM_BYTES_PER_GRAIN = 2.5e3
"""Resident memory per grain of the DEM [bytes], an upper bound: the peak RSS of dry runs of 239 to 1415
grains differs by less than 3 MiB (docs/reliability.md "Memory")."""

BASE_MEMORY_GB = {"dry": 0.25, "fluid": 0.385}
"""Peak RSS of the smallest runs measured (239 grains; 3473 dofs): the interpreter, numba and, with a
fluid, dolfinx/PETSc [GB per rank]."""


def _grains(scene: Scene) -> int:
    g, p = scene.geometry, scene.particles
    v_mean = math.pi / 6.0 * (1.0 + p.polydispersity**2)              # E[(2r/d)^3] π/6, in d³
    return int(math.ceil(p.solid_fraction * g.column_length * g.aspect_ratio * g.column_length
                         * g.depth / v_mean))


def _triangle_dofs(nx: int, ny: int) -> int:
    """P2 vector velocity + P1 pressure on n_x × n_y squares split into two triangles each."""
    v = (nx + 1) * (ny + 1)
    e = nx * (ny + 1) + (nx + 1) * ny + nx * ny
    return 2 * (v + e) + v


def memory_estimate(scene: Scene) -> dict[str, float]:
    """Sizes and resident memory of a run, before anything runs (printed by ``vansfem check``).

    Grains N = φ_i L_i H_i L_z / V̄; for VANS the structured mesh of `meshes.collapse` (n_x × n_y cells of
    Δx = cell_size d, triangles in 2D, 6 tetrahedra per hexahedron in 3D) and its Taylor–Hood dofs; for
    IBM `ibm_cost`. The memory is linear in these with the measured rates `DEM_BYTES_PER_GRAIN`,
    `VANS_BYTES_PER_DOF` (2D, MUMPS) and `IBM_BYTES_PER_DOF`, on top of `BASE_MEMORY_GB` (one rank; the
    base is paid once per rank).

    Returns:
        grains, fluid_cells, dofs and memory_GB (0 dofs for a dry scene).
    """
    n = _grains(scene)
    g, f = scene.geometry, scene.fluid
    cells = dofs = 0
    if f.model == "ibm":
        # what `vansfem run` builds today (vansfem.runs.fluid_models.IBMModel): the scene's forcing on the
        # uniform box
        c = ibm_cost(scene, forcing=f.forcing, refined=False)
        cells, dofs, fluid_bytes = c["tetrahedra"], c["dofs"], c["memory_GB"] * 1e9
    elif f.enabled:
        nx = max(1, round(g.tank_length * g.column_length / f.cell_size))
        ny = max(1, round(g.tank_height * g.column_length / f.cell_size))
        if f.dimension == "2d":
            cells, dofs = 2 * nx * ny, _triangle_dofs(nx, ny)
        else:
            nz = max(1, round(g.depth / f.cell_depth))
            counts = taylor_hood_box_dofs((nx, ny, nz))
            cells, dofs = counts["tetrahedra"], counts["dofs"]
        fluid_bytes = VANS_BYTES_PER_DOF * dofs
    else:
        fluid_bytes = 0.0
    base = BASE_MEMORY_GB["fluid" if f.enabled else "dry"]
    return {"grains": n, "fluid_cells": cells, "dofs": dofs,
            "memory_GB": base + (DEM_BYTES_PER_GRAIN * n + fluid_bytes) / 1e9}


def describe(scene: Scene) -> str:
    """One line for ``vansfem check``: grains, fluid cells and dofs, and the memory estimate."""
    m = memory_estimate(scene)
    fluid = (f", {m['fluid_cells']:.3g} fluid cells, {m['dofs']:.3g} dofs" if m["dofs"] else ", no fluid")
    return (f"size: {m['grains']:.3g} grains{fluid}; memory estimate {m['memory_GB']:.3g} GB "
            f"(linear in the grains and dofs at measured rates, docs/reliability.md)")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


def _read_text(path: Path) -> str:
    """The file's text (UTF-8, an optional BOM dropped), or a one-line `SceneError`."""
    name = str(path)
    if not path.exists():
        raise SceneError(f"scene file {name!r} does not exist")
    if path.is_dir():
        raise SceneError(f"scene file {name!r} is a directory: give a TOML file")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise SceneError(f"scene file {name!r} cannot be read: {err.strerror or err}") from None
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise SceneError(f"scene file {name!r} is UTF-16 text: TOML files are UTF-8; save it as UTF-8")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SceneError(f"scene file {name!r} is not UTF-8 text (byte {raw[err.start]:#04x} at offset "
                         f"{err.start}): TOML files are UTF-8; save it as UTF-8") from None
    return text.removeprefix("\ufeff")


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene TOML file (`SceneError` for anything that is not a runnable scene).

    An empty file, or one with comments only, is refused: a scene must say what it is (``vansfem
    template`` prints a complete one).
    """
    path = Path(path)
    text = _read_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"scene file {str(path)!r} is not valid TOML: {err}") from None
    if not data:
        raise SceneError(f"scene file {str(path)!r} is empty (no keys, comments only at most): a scene must "
                         "set at least one value; `vansfem template` prints a complete scene")
    return Scene.from_dict(data)


SCHEMA_PATH = Path(__file__).resolve().parents[2] / "scenes" / "scene.schema.json"
"""Where the JSON Schema of scene files is committed."""


def write_json_schema(path: str | Path = SCHEMA_PATH) -> Path:
    """Write the JSON Schema of scene files (scenes/scene.schema.json; ``python -m vansfem.runs.scene``)."""
    from vansfem.runs.schema import write_json_schema as write

    return write(Scene, path)


def main(argv: list[str] | None = None) -> int:
    """``python -m vansfem.runs.scene [--schema PATH]``: write the JSON Schema of scene files."""
    argv = sys.argv[1:] if argv is None else argv
    path = write_json_schema(*(argv[1:2] if argv[:1] == ["--schema"] else []))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
