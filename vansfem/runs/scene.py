"""A validated description of what is simulated: the immersed (or dry) granular collapse.

A scene is given either in physical units or by the dimensionless groups of docs/design.md §2
(St, r, a, L_i/d, L_z/d, φ_i); both map to one set of SI values, which `Scene.si()` returns and every
run stores beside its outputs. Every physics term is opt-in: a scene with ``fluid.model = "none"`` is a
dry DEM run and never imports dolfinx.

Definitions (Courrech du Pont et al. 2003, docs/design.md §2):
    St = √(ρ_p Δρ g d³) / (18 √2 η),   r = √(ρ_p / ρ_f),   Δρ = ρ_p − ρ_f,   a = H_i / L_i.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vansfem.coupling.stability import STABILITY_FACTOR
from vansfem.coupling.stability import relaxation_time as _relaxation_time
from vansfem.runs.si import SIValues
from vansfem.vans.closures import DragLaw

__all__ = [
    "ContactParameters",
    "FluidParameters",
    "GeometryParameters",
    "OutputParameters",
    "ParticleParameters",
    "Scene",
    "SceneError",
    "TimeParameters",
    "ibm_cost",
    "load_scene",
    "stokes_number",
    "taylor_hood_box_dofs",
    "viscosity_from_stokes",
]


class SceneError(ValueError):
    """A scene that cannot be run: names the parameter, its value and the allowed range."""


def _check(name: str, value: Any, ok: bool, allowed: str) -> None:
    if not ok:
        raise SceneError(f"{name} = {value!r} is out of range: allowed {allowed}")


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


# The loosest φ_i the column preparation (dem.packing, default options) reaches against the run's
# friction μ_p, measured with a = 0.5, L_i = 16 d, L_z = 5 d (docs/dem.md): the final relaxation under
# the run's own friction compacts any looser deposit to about this.
_LOOSEST = ((0.0, 0.637), (0.1, 0.611), (0.5, 0.574), (1.0, 0.567), (5.0, 0.563))


def loosest_solid_fraction(friction: float) -> float:
    """The loosest φ_i a column with contact friction μ_p can be prepared at (measured table)."""
    mu, phi = zip(*_LOOSEST, strict=True)
    return float(np.interp(friction, mu, phi))


PREPARATION_MINIMUM = (8.0, 6.0)
"""(L_i/d, H_i/d): the smallest column `dem.packing.ColumnSpec` prepares (φ_i is measured ≥ 2 d from
the walls, the floor and the surface)."""


@dataclass(frozen=True)
class GeometryParameters:
    """The column and the tank (seed §1.3): column L_i × H_i × L_z in a tank L_x × L_y × L_z.

    Attributes:
        aspect_ratio: a = H_i/L_i, (0, 4].
        column_length: L_i/d, in grain diameters, [4, 200]; H_i/d = a L_i/d >= 2. Columns below what
            the preparation builds (L_i/d >= 8, H_i/d >= 6; `PREPARATION_MINIMUM`) are cut from the
            smallest preparable column of the same a, L_z and φ_i (`vansfem.runs.ibm_collapse`).
        depth: L_z/d, periodic spanwise depth in grain diameters, [3, 200].
        tank_length: L_x/L_i, ≥ 1 (seed: ≈ 3).
        tank_height: L_y/L_i, > a (seed: ≈ 0.8).
    """

    aspect_ratio: float = 0.5
    column_length: float = 16.0
    depth: float = 5.0
    tank_length: float = 3.0
    tank_height: float = 0.8

    @property
    def needs_cut(self) -> bool:
        """Whether the column is below what `dem.packing` prepares (it is then cut from a larger one)."""
        return (self.column_length < PREPARATION_MINIMUM[0]
                or self.aspect_ratio * self.column_length < PREPARATION_MINIMUM[1])

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range geometry."""
        _check("geometry.aspect_ratio", self.aspect_ratio, 0 < self.aspect_ratio <= 4, "(0, 4]")
        _check("geometry.column_length", self.column_length, 4 <= self.column_length <= 200,
               "[4, 200] grain diameters")
        _check("geometry.depth", self.depth, 3 <= self.depth <= 200, "[3, 200] grain diameters")
        _check("geometry.aspect_ratio × column_length", self.aspect_ratio * self.column_length,
               self.aspect_ratio * self.column_length >= 2,
               ">= 2 (H_i/d; below 6 the column is cut from a preparable one, see column_length)")
        _check("geometry.tank_length", self.tank_length, self.tank_length >= 1, ">= 1 (L_x/L_i)")
        _check("geometry.tank_height", self.tank_height, self.tank_height > self.aspect_ratio,
               f"> aspect_ratio = {self.aspect_ratio} (the column must fit under the lid)")


@dataclass(frozen=True)
class ParticleParameters:
    """Grains: diameter d [m], density ρ_p [kg/m³] (or r with the fluid), φ_i, polydispersity.

    Attributes:
        diameter: d [m], (0, 0.1].
        density: ρ_p [kg/m³] (glass: 2500); with a fluid given by r, ρ_f = ρ_p / r².
        solid_fraction: φ_i of the prepared column, [0.55, 0.62] (the preparation protocol's range).
        polydispersity: relative half-width of the uniform radius distribution, [0, 0.2].
        seed: random seed of the column preparation.
    """

    diameter: float = 150e-6
    density: float = 2500.0
    solid_fraction: float = 0.58
    polydispersity: float = 0.05
    seed: int = 1

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range particle parameters."""
        _check("particles.diameter", self.diameter, 0 < self.diameter <= 0.1, "(0, 0.1] m")
        _check("particles.density", self.density, self.density > 0, "> 0 kg/m^3")
        _check("particles.solid_fraction", self.solid_fraction,
               0.55 <= self.solid_fraction <= 0.62,
               "[0.55, 0.62] (what the column preparation can reach with polydisperse spheres)")
        _check("particles.polydispersity", self.polydispersity, 0 <= self.polydispersity <= 0.2,
               "[0, 0.2]")


@dataclass(frozen=True)
class ContactParameters:
    """Solid contact (DEM): law, stiffness, restitution e, friction μ_p.

    Attributes:
        law: "linear" (spring–dashpot) or "hertz".
        max_overlap: δ/d expected at the floor under the weight of the column, (0, 0.05]; the
            normal stiffness follows from it, k_n = m g (H_i/d) / (max_overlap · d) (linear law), so
            that a scene is stiff enough whatever its grain size.
        restitution: e in (0, 1].
        friction: μ_p >= 0.
        dt_safety: the DEM step is t_c / dt_safety, >= 5.
    """

    law: str = "linear"
    max_overlap: float = 1e-3
    restitution: float = 0.9
    friction: float = 0.5
    dt_safety: float = 20.0

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range contact parameters."""
        _check("contact.law", self.law, self.law in ("linear", "hertz"), "'linear' or 'hertz'")
        _check("contact.max_overlap", self.max_overlap, 0 < self.max_overlap <= 0.05, "(0, 0.05]")
        _check("contact.restitution", self.restitution, 0 < self.restitution <= 1, "(0, 1]")
        _check("contact.friction", self.friction, self.friction >= 0, ">= 0")
        _check("contact.dt_safety", self.dt_safety, self.dt_safety >= 5,
               ">= 5 (dt <= t_c/5 is the stability limit)")


@dataclass(frozen=True)
class FluidParameters:
    """The interstitial fluid: VANS (models A, B; which terms are on) or resolved IBM ("ibm").

    Give either (density, viscosity) in SI or (stokes, density_ratio). Only the given pair is used.

    Attributes:
        model: "none" (dry DEM), "A" or "B" (docs/design.md §4), or "ibm" (the microscale IBM/DEM of the
            seed §1, vansfem.ibm.fluid; the VANS-only keys below are then ignored).
        density: ρ_f [kg/m³].
        viscosity: η [Pa s].
        stokes: St, (0, 1e4].
        density_ratio: r = √(ρ_p/ρ_f), > 1.
        inertia: keep ρ_f (∂(εu)/∂t + ∇·(εu⊗u)) (Navier–Stokes–VANS) or drop the convection (Stokes–VANS).
        drag_exponent: ξ of (3.1), [0, 5].
        reynolds_correction: the (1 + Re_p/60) factor of (3.1).
        viscosity_order: truncation of (3.2): 0 (η_eff = η), 1, 2 or 3.
        dimension: "2d" (spanwise-averaged in (x, y)) or "3d".
        cell_size: Δx_V/d = Δy_V/d, [0.25, 20].
        cell_depth: Δz_V/d in 3D, [0.25, 100].
        kernel, kernel_width, deps_dt: the projection kernel, its width /d and the ∂ε/∂t term (VANS).
        resolution: IBM only: d/Δx_I, [2, 100] (seed table 1: 20).
        interface: IBM only: "Ro" (l_c = σ) or "Ri" (l_c = 0), seed §1.2.
        sigma_over_d: IBM only: σ/d, ≤ 0.25 for R_i, ≤ 0.5 for R_o (the α = 1 core R + l_c − 2σ ≥ 0),
            with 2σ ≥ Δx_I (seed: "2σ > O(Δx_I)", the transition spans at least one cell).
        penalty_number: IBM only: Λ = ρΔx²/(ητ), [0.1, 1e6]; with τ = Δt_f (seed (1.3), the conservative
            coupling of docs/ibm.md §4) it sets the fluid step, Δt_f = ρΔx²/(ηΛ), and time.fluid_step is
            not used. None: Δt_f = time.fluid_step and Λ follows from it.
        scheme: IBM only: "monolithic" (MUMPS) or "fractional" (pressure correction, Krylov + GAMG).
    """

    model: str = "none"
    density: float | None = None
    viscosity: float | None = None
    stokes: float | None = None
    density_ratio: float | None = None
    inertia: bool = True
    drag_exponent: float = 1.0
    reynolds_correction: bool = False
    viscosity_order: int = 1
    dimension: str = "2d"
    cell_size: float = 1.0
    cell_depth: float = 10.0
    kernel: str = "gaussian"
    kernel_width: float = 1.0
    deps_dt: bool = True
    resolution: float = 20.0
    interface: str = "Ri"
    sigma_over_d: float = 0.065
    penalty_number: float | None = None
    scheme: str = "fractional"

    @property
    def enabled(self) -> bool:
        """Whether a fluid is simulated at all."""
        return self.model != "none"

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range or contradictory fluid parameters."""
        _check("fluid.model", self.model, self.model in ("none", "A", "B", "ibm"),
               "'none', 'A', 'B' or 'ibm'")
        if not self.enabled:
            return
        si = self.density is not None or self.viscosity is not None
        dimless = self.stokes is not None or self.density_ratio is not None
        if si and dimless:
            raise SceneError("fluid: give either (density, viscosity) or (stokes, density_ratio), "
                             "not both")
        if si:
            _check("fluid.density", self.density, self.density is not None and self.density > 0,
                   "> 0 kg/m^3")
            _check("fluid.viscosity", self.viscosity,
                   self.viscosity is not None and self.viscosity > 0, "> 0 Pa s")
        else:
            _check("fluid.stokes", self.stokes, self.stokes is not None and 0 < self.stokes <= 1e4,
                   "(0, 1e4]")
            _check("fluid.density_ratio", self.density_ratio,
                   self.density_ratio is not None and 1 < self.density_ratio <= 1e4,
                   "(1, 1e4] (grains denser than the fluid)")
        if self.model == "ibm":
            self._validate_ibm()
            return
        _check("fluid.drag_exponent", self.drag_exponent, 0 <= self.drag_exponent <= 5, "[0, 5]")
        _check("fluid.viscosity_order", self.viscosity_order, self.viscosity_order in (0, 1, 2, 3),
               "0, 1, 2 or 3")
        _check("fluid.dimension", self.dimension, self.dimension in ("2d", "3d"), "'2d' or '3d'")
        _check("fluid.cell_size", self.cell_size, 0.25 <= self.cell_size <= 20, "[0.25, 20] d")
        _check("fluid.cell_depth", self.cell_depth, 0.25 <= self.cell_depth <= 100, "[0.25, 100] d")
        _check("fluid.kernel", self.kernel, self.kernel in ("gaussian", "cell"),
               "'gaussian' or 'cell'")
        _check("fluid.kernel_width", self.kernel_width, 0.25 <= self.kernel_width <= 5,
               "[0.25, 5] d")

    def _validate_ibm(self) -> None:
        _check("fluid.resolution", self.resolution, 2 <= self.resolution <= 100, "[2, 100] (d/dx)")
        _check("fluid.interface", self.interface, self.interface in ("Ro", "Ri"), "'Ro' or 'Ri'")
        lo = 0.5 / self.resolution
        hi = 0.25 if self.interface == "Ri" else 0.5
        _check("fluid.sigma_over_d", self.sigma_over_d, lo <= self.sigma_over_d <= hi,
               f"[{lo:.4g}, {hi:g}] (2 sigma >= dx = d/{self.resolution:g}, seed 2 sigma > O(dx); the "
               f"alpha = 1 core r <= R + l_c - 2 sigma must exist for {self.interface})")
        if self.penalty_number is not None:
            _check("fluid.penalty_number", self.penalty_number, 0.1 <= self.penalty_number <= 1e6,
                   "[0.1, 1e6] (rho dx^2/(eta tau))")
        _check("fluid.scheme", self.scheme, self.scheme in ("monolithic", "fractional"),
               "'monolithic' or 'fractional'")


@dataclass(frozen=True)
class TimeParameters:
    """Time stepping: the fluid step Δt_f, DEM sub-steps, end time and rest criterion.

    Attributes:
        end_time: t_end √(g/H_i), (0, 1e4].
        fluid_step: Δt_f √(g/H_i), (0, 1]; the DEM step is Δt_f / n_sub.
        rest_energy: stop once E_k/E_p⁰ stays below this after the front has stopped, [0, 1).
    """

    end_time: float = 30.0
    fluid_step: float = 0.02
    rest_energy: float = 1e-6

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range time parameters."""
        _check("time.end_time", self.end_time, 0 < self.end_time <= 1e4, "(0, 1e4] (in √(H_i/g))")
        _check("time.fluid_step", self.fluid_step, 0 < self.fluid_step <= 1, "(0, 1] (in √(H_i/g))")
        _check("time.rest_energy", self.rest_energy, 0 <= self.rest_energy < 1, "[0, 1)")


@dataclass(frozen=True)
class OutputParameters:
    """Where and how often a run writes.

    Attributes:
        folder: output folder (created; holds the scene, the code version, the wall time).
        frames: number of ParaView frames over the run, [0, 10000].
    """

    folder: str = "output/run"
    frames: int = 50

    def validate(self) -> None:
        """Raise `SceneError` for out-of-range output parameters."""
        _check("output.frames", self.frames, 0 <= self.frames <= 10000, "[0, 10000]")


_SECTIONS = {
    "geometry": GeometryParameters,
    "particles": ParticleParameters,
    "contact": ContactParameters,
    "fluid": FluidParameters,
    "time": TimeParameters,
    "output": OutputParameters,
}


@dataclass(frozen=True)
class Scene:
    """The whole description of one run; `validate()` is called on construction.

    Attributes:
        name: a label for the run.
        gravity: g [m/s²], > 0, along −y.
    """

    name: str = "collapse"
    gravity: float = 9.81
    geometry: GeometryParameters = field(default_factory=GeometryParameters)
    particles: ParticleParameters = field(default_factory=ParticleParameters)
    contact: ContactParameters = field(default_factory=ContactParameters)
    fluid: FluidParameters = field(default_factory=FluidParameters)
    time: TimeParameters = field(default_factory=TimeParameters)
    output: OutputParameters = field(default_factory=OutputParameters)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Check every section, then the cross-section constraints."""
        _check("gravity", self.gravity, 0 < self.gravity <= 100, "(0, 100] m/s^2")
        for name in _SECTIONS:
            getattr(self, name).validate()
        loosest = loosest_solid_fraction(self.contact.friction)
        if self.particles.solid_fraction < loosest - 0.01:
            raise SceneError(
                f"particles.solid_fraction = {self.particles.solid_fraction:g} is out of range for "
                f"contact.friction = {self.contact.friction:g}: the column preparation reaches "
                f"[{loosest - 0.01:.3f}, 0.62] with it (a column of grains with this friction cannot stand "
                "looser; raise contact.friction for a looser column)")
        f = self.fluid
        if f.model == "ibm":
            # the α = 1 core R + l_c − 2σ ≥ 0 of the smallest grain, R = (1 − p) d/2 (vansfem.ibm.indicator)
            r_min = 0.5 * (1.0 - self.particles.polydispersity)
            hi = r_min if f.interface == "Ro" else 0.5 * r_min
            _check("fluid.sigma_over_d", f.sigma_over_d, f.sigma_over_d <= hi,
                   f"<= {hi:.4g} for {f.interface} with particles.polydispersity = "
                   f"{self.particles.polydispersity:g} (the smallest grain keeps an alpha = 1 core)")
            si = self.si()
            _check("fluid.penalty_number (from time.fluid_step)", si.penalty_number,
                   0.1 <= si.penalty_number <= 1e6, "[0.1, 1e6]")
        elif f.enabled:
            g = self.geometry
            lx, ly, lz = g.tank_length * g.column_length, g.tank_height * g.column_length, g.depth
            if f.cell_size > min(lx, ly) / 2:
                raise SceneError(f"fluid.cell_size = {f.cell_size} d is out of range: the tank is "
                                 f"{lx:g} d × {ly:g} d, so allowed (0, {min(lx, ly) / 2:g}] d")
            si = self.si()
            tau = relaxation_time(si.rho_p, si.d, si.eta, PHI_DENSE, f.drag_exponent, f.model)
            limit = COUPLING_STABILITY * tau / si.time_unit
            if self.time.fluid_step > limit:
                raise SceneError(
                    f"time.fluid_step = {self.time.fluid_step:g} is out of range: the VANS/DEM coupling is "
                    f"stable for fluid_step <= {COUPLING_STABILITY:g} tau_p(phi = {PHI_DENSE}) = {limit:.4g} "
                    f"(in sqrt(H_i/g); tau_p = rho_p d^2/(18 eta) (1 - phi)^xi, docs/coupling.md)")
            if f.dimension == "3d" and f.cell_depth > lz:
                raise SceneError(f"fluid.cell_depth = {f.cell_depth} d is out of range: allowed "
                                 f"(0, {lz:g}] d (the periodic depth)")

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
            dx = d / f.resolution
            sigma = f.sigma_over_d * d
            visc = rho_f * dx**2 / eta                          # ρΔx²/η: the viscous time of one cell
            if f.penalty_number is not None:
                dt_fluid = visc / f.penalty_number              # τ = Δt_f (seed (1.3))
            ibm = {"dx": dx, "sigma": sigma, "contact_length": sigma if f.interface == "Ro" else 0.0,
                   "penalty_time": dt_fluid, "penalty_number": visc / dt_fluid}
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
        for section, values in d.items():
            lines.append(f"\n[{section}]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in values.items())
        return "\n".join(lines) + "\n"

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scene:
        """Build a scene from nested dicts, rejecting unknown sections and keys by name."""
        data = dict(data)
        top = {k: data.pop(k) for k in ("name", "gravity") if k in data}
        kwargs: dict[str, Any] = dict(top)
        for section, values in data.items():
            if section not in _SECTIONS:
                raise SceneError(f"unknown scene section [{section}]: allowed "
                                 f"{sorted(_SECTIONS) + ['name', 'gravity']}")
            klass = _SECTIONS[section]
            if not isinstance(values, dict):
                raise SceneError(f"[{section}] must be a table, got {values!r}")
            known = {f.name for f in dataclasses.fields(klass)}
            unknown = set(values) - known
            if unknown:
                raise SceneError(f"unknown key(s) {sorted(unknown)} in [{section}]: allowed "
                                 f"{sorted(known)}")
            kwargs[section] = klass(**values)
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
the same case gave 7.4·10⁻⁵)."""

IBM_BYTES_PER_DOF = 1.1e4
"""Resident memory per dof of the fractional scheme [bytes]: the marginal peak RSS of 2 ranks between
42 k and 296 k dofs (docs/ibm.md §10)."""


def ibm_cost(scene: Scene, step_rate: float = IBM_STEP_RATE, bytes_per_dof: float = IBM_BYTES_PER_DOF,
             end_time: float | None = None) -> dict[str, float]:
    """Cost of an IBM scene on a uniform P2–P1 tetrahedral box mesh of cell Δx = d/resolution.

    The estimate assumes a cost per step linear in the dofs (Krylov + GAMG: iterations independent of
    the size) at ``step_rate`` core-seconds per dof, ideal parallel scaling, and a memory linear in the
    dofs; both rates are measured on small runs (docs/ibm.md §10). The fluid step is the scene's Δt_f
    (τ = Δt_f, so Δt_f = ρΔx²/(ηΛ)).

    Args:
        scene: a scene with ``fluid.model = "ibm"``.
        step_rate: core-seconds per dof and fluid step, > 0.
        bytes_per_dof: memory per dof [bytes], > 0.
        end_time: t√(g/H_i) of the run for the totals (default ``time.end_time``).

    Returns:
        cells (n_x, n_y, n_z), dofs, memory_GB, steps_per_unit (fluid steps per unit of t√(g/H_i)),
        core_hours_per_unit, core_hours (to end_time), penalty_number, dt_fluid.
    """
    if scene.fluid.model != "ibm":
        raise ValueError(f"fluid.model = {scene.fluid.model!r} is out of range: ibm_cost needs 'ibm'")
    for name, v in (("step_rate", step_rate), ("bytes_per_dof", bytes_per_dof)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v!r} is out of range: allowed (0, inf)")
    si = scene.si()
    cells = si.ibm_cells
    counts = taylor_hood_box_dofs(cells)
    steps = si.time_unit / si.dt_fluid
    t_end = scene.time.end_time if end_time is None else float(end_time)
    per_unit = steps * step_rate * counts["dofs"] / 3600.0
    return {"cells": cells, **counts, "memory_GB": bytes_per_dof * counts["dofs"] / 1e9,
            "steps_per_unit": steps, "core_hours_per_unit": per_unit, "core_hours": per_unit * t_end,
            "penalty_number": si.penalty_number, "dt_fluid": si.dt_fluid, "end_time": t_end}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene TOML file."""
    path = Path(path)
    if not path.exists():
        raise SceneError(f"scene file {str(path)!r} does not exist")
    with path.open("rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as err:
            raise SceneError(f"scene file {str(path)!r} is not valid TOML: {err}") from err
    return Scene.from_dict(data)
