"""Only what a scene needs: its regime in the map of Courrech du Pont et al. (2003), and which terms matter.

`advise(scene)` computes the Stokes number St and the density ratio r of the scene (docs/design.md §2:
St = √(ρ_p Δρ g d³)/(18√2 η), r = √(ρ_p/ρ_f)), the expected particle Reynolds number, places the scene
in the viscous / inertial / free-fall map and says which modelling terms matter and which can go. Pure
Python (no dolfinx); it reads the scene through ``scene.si()`` and the fluid section's keys only.

**Velocity scales** of one grain released from rest (g' = Δρ g/ρ_p, the buoyant acceleration):

    v_ff = √(2 g' d)                      free fall over one diameter,
    v_v  = Δρ g d²/(18 η)                 viscous (Stokes) terminal velocity,
    v_t  from C_D(Re) Re² = (4/3) Ar       terminal velocity with the standard drag (Dallavalle's
                                          C_D = (0.63 + 4.8/√Re)², the single-grain drag of Di Felice 1994),

with Ar = ρ_f Δρ g d³/η² = 648 St²/r². Then St = v_v/v_ff exactly, Re_v = ρ_f v_v d/η = 36 St²/r²,
Re_ff = ρ_f v_ff d/η = 36 St/r², and Re_t in closed form (the quadratic in √Re of Dallavalle's law).

**Reynolds numbers.** Two estimates, both with the code's convention Re_p = ρ_f ε|w| d/η:

- single grain: Re_1 = min(Re_t, Re_ff), the smaller of its terminal velocity and the velocity of free
  fall over one diameter (an upper bound);
- in the column: Re_col, the settling of a homogeneous suspension at φ_i under the scene's own drag law
  (`vansfem.vans.closures.hindered_settling_reynolds`, model A balance), capped by Re_ff. For (3.1),
  Re_col = Re_v (1 − φ_i)^(2+ξ): 0.26 for the seed (St = 0.5, r = 1.6, ξ = 1), consistent with the
  seed's Re_p < 1 (supplement §3.1). This is the Re_p the drag sees, and the one the Re_p correction is
  judged on.

The column Reynolds number Re_H = ρ_f U H_i/η takes U = min(√(g' H_i), v_t): the dry collapse velocity,
capped by the grains' terminal velocity.

**Regime boundaries.** Courrech du Pont, Gondret, Perrin & Rabaud (2003, Phys. Rev. Lett. 90, 044301)
place a grain in the (St, r) plane: viscous for small St, free fall for large St and large r, inertial
for large St and small r, with O(1) transitions at St ≈ 1 (viscous ↔ free fall) and r ≈ 1 (inertial ↔
free fall), joined by a line St ∝ r (viscous ↔ inertial, where v_v ≈ v_i). (The PRL's text was not at
hand when this module was written: the boundaries are its O(1) transitions as docs/design.md §2
summarises them, placed in the seed's variables by the velocity-scale argument below; check them
against the PRL's figure before relying on a scene near one.) The seed's r = √(ρ_p/ρ_f) is ≥ 1 for every
scene and holds no drag coefficient. The inertial ↔ free-fall crossover is where the inertial terminal
velocity v_i = √(4Δρgd/(3ρ_f C_d)) equals v_ff: v_i/v_ff = r √(2/(3 C_d)), i.e. r_c = √(3 C_d/2), which
is 1.3–2.1 for C_d ≈ 1.1–3 (a single grain at Re ≈ 100 up to a grain in a packing). This module uses

    free fall:  St ≥ ST_C  and r ≥ R_C,
    inertial:   r < R_C    and St ≥ r/R_C,
    viscous:    otherwise  (St < ST_C and St < r/R_C),

with ST_C = 1 and R_C = 2 (the viscous ↔ inertial line St = r/R_C passes through the triple point
(ST_C, R_C)). These are O(1) crossovers, not sharp lines: a scene within a factor 2 of a boundary is
reported as near it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

__all__ = ["AUTO_KEYS", "Advice", "Term", "R_C", "ST_C", "advise", "expected_reynolds", "regime_of",
           "resolve_auto"]

AUTO_KEYS = ("fluid.model", "fluid.inertia", "fluid.reynolds_correction", "fluid.drag_law",
             "fluid.viscosity_order")
"""The keys ``fluid.model = "auto"`` sets from the advice (`resolve_auto`); every other key is the scene's."""

ST_C = 1.0
"""St of the viscous ↔ free-fall transition (Courrech du Pont et al. 2003: St ≈ 1)."""

R_C = 2.0
"""r = √(ρ_p/ρ_f) of the inertial ↔ free-fall transition: the PRL's "r ≈ 1" in the seed's r (module doc)."""

RE_INERTIA = 1.0
"""Below this column Reynolds number Re_H the convection ρ_f ∇·(εu⊗u) is weaker than the viscous stress."""

RE_CORRECTION = 1.0
"""Below this Re_col the (1 + Re_p/60) factor of (3.1) changes β by < 1.7 % (seed §3.1: "disregarded")."""

RE_LINEAR_CORRECTION_MAX = 60.0
"""Above this Re_col the linear correction doubles β and is outside its range: use a law valid there."""

RE_COLUMN_3D = 1e3
"""Re_H above which the front vortex (seed figure 8) may lose its spanwise invariance (not measured)."""

FREE_FALL_MARGIN = 10.0
"""The fluid can be dropped in free fall when St and r both exceed ST_C and R_C by this factor."""

_DALLAVALLE_A, _DALLAVALLE_B = 0.63, 4.8


@dataclass(frozen=True)
class Term:
    """One modelling term and whether the scene needs it.

    Attributes:
        term: what it is, in words ("fluid inertia", ...).
        key: the scene key that controls it ("fluid.inertia", ...).
        matters: whether the term changes the result enough to keep.
        current: the scene's present setting (None where the scene has no such key).
        recommended: the setting advised.
        reason: why, with the number it rests on.
    """

    term: str
    key: str
    matters: bool
    current: Any
    recommended: Any
    reason: str


@dataclass(frozen=True)
class Advice:
    """What `advise` found for one scene (dimensionless numbers, regime, the terms that matter).

    Attributes:
        stokes: St [-] (inf for a dry scene).
        density_ratio: r = √(ρ_p/ρ_f) [-] (inf for a dry scene).
        regime: "viscous", "inertial" or "free-fall".
        near: the boundaries within a factor 2 (e.g. ["St = 1"]), empty deep inside a regime.
        re_single: single-grain Re_1 = min(Re_t, Re_ff) [-], an upper bound.
        re_column_grain: Re_col, hindered settling at φ_i under the scene's drag law, ≤ Re_ff [-].
        re_terminal: Re_t of the terminal velocity with the standard drag [-].
        re_free_fall: Re_ff of free fall over one diameter [-].
        re_viscous: Re_v = 36 St²/r² of the Stokes terminal velocity [-].
        re_column: Re_H = ρ_f min(√(g' H_i), v_t) H_i/η, the column-scale Reynolds number [-].
        terms: the recommendations, one per term.
        boundaries: the (ST_C, R_C) used.
        auto: what ``fluid.model = "auto"`` chose (`resolve_auto`'s record), None for other scenes.
    """

    stokes: float
    density_ratio: float
    regime: str
    near: list[str]
    re_single: float
    re_column_grain: float
    re_terminal: float
    re_free_fall: float
    re_viscous: float
    re_column: float
    terms: list[Term] = field(default_factory=list)
    boundaries: tuple[float, float] = (ST_C, R_C)
    auto: dict[str, Any] | None = None

    def report(self) -> str:
        """The advice as text; one line reads ``regime: <viscous | inertial | free-fall>``."""
        near = f" (near {', '.join(self.near)})" if self.near else ""
        lines = [
            f"St = {self.stokes:.4g}, r = {self.density_ratio:.4g}",
            f"regime: {self.regime}{near}",
            f"boundaries (Courrech du Pont et al. 2003, docs/closures.md): St_c = {self.boundaries[0]:g}, "
            f"r_c = {self.boundaries[1]:g}",
            f"expected Re_p: {self.re_column_grain:.3g} in the column (hindered, the scene's drag law), "
            f"{self.re_single:.3g} for a single grain (terminal Re_t = {self.re_terminal:.3g}, free fall "
            f"over d Re_ff = {self.re_free_fall:.3g}); column Re_H = {self.re_column:.3g}",
        ]
        for t in self.terms:
            verdict = "keep" if t.matters else "can go"
            lines.append(f"- {t.term} [{t.key} = {t.current!r} -> {t.recommended!r}]: {verdict}: {t.reason}")
        if self.auto is not None:
            a = self.auto
            lines.append(f"fluid.model = 'auto' (St = {a['stokes']:.4g}, r = {a['density_ratio']:.4g}, "
                         f"regime: {a['regime']}) chose:")
            lines.extend(f"  {k} = {c['value']!r}: {c['reason']}" for k, c in a["choices"].items())
        lines.append("(the measured full-against-reduced backing, one scene per regime, is in "
                     "docs/speed_accuracy.md §4)")
        return "\n".join(lines)


def regime_of(stokes: float, density_ratio: float, st_c: float = ST_C, r_c: float = R_C) -> str:
    """The regime of (St, r) with the boundaries of the module docstring."""
    for name, v in (("stokes", stokes), ("density_ratio", density_ratio)):
        if not (v > 0):        # also refuses NaN; inf (a dry scene) is allowed
            raise ValueError(f"{name} = {v!r} is out of range: allowed (0, inf]")
    if stokes >= st_c and density_ratio >= r_c:
        return "free-fall"
    if density_ratio < r_c and stokes >= density_ratio / r_c:
        return "inertial"
    return "viscous"


def _near(stokes: float, r: float, st_c: float, r_c: float, factor: float = 2.0) -> list[str]:
    """The boundary segments within ``factor`` of (St, r) (each segment with its own extent)."""
    out = []
    if not (math.isfinite(stokes) and math.isfinite(r)):
        return out
    if r >= r_c / factor and 1 / factor < stokes / st_c < factor:
        out.append(f"St = {st_c:g}")
    if stokes >= st_c / factor and 1 / factor < r / r_c < factor:
        out.append(f"r = {r_c:g}")
    if r < r_c * factor and 1 / factor < stokes * r_c / r < factor:
        out.append(f"St = r/{r_c:g}")
    return out


def expected_reynolds(stokes: float, density_ratio: float) -> dict[str, float]:
    """Re_v, Re_ff, Re_t and Re_p = min(Re_t, Re_ff) of one grain at (St, r) (module docstring)."""
    st, r = float(stokes), float(density_ratio)
    if not (0 < st < math.inf and 1 < r < math.inf):
        raise ValueError(f"(St, r) = ({st!r}, {r!r}) is out of range: allowed finite St > 0, r > 1")
    archimedes = 648.0 * st**2 / r**2
    re_v = archimedes / 18.0
    re_ff = 36.0 * st / r**2
    # (A √Re + B)² Re = (4/3) Ar  ⇔  A s² + B s − √(4Ar/3) = 0, s = √Re
    c = math.sqrt(4.0 * archimedes / 3.0)
    s = (-_DALLAVALLE_B + math.sqrt(_DALLAVALLE_B**2 + 4.0 * _DALLAVALLE_A * c)) / (2.0 * _DALLAVALLE_A)
    re_t = s * s
    return {"re_viscous": re_v, "re_free_fall": re_ff, "re_terminal": re_t, "re_p": min(re_t, re_ff)}


def _fluid_key(scene: Any, key: str) -> Any:
    return getattr(scene.fluid, key, None)


def advise(scene: Any) -> Advice:
    """Place a scene in the viscous / inertial / free-fall map and say which terms it needs.

    Args:
        scene: a validated `vansfem.runs.scene.Scene` (anything with ``si()`` returning the SI mapping —
            St, r, ρ_p, ρ_f, η, d, g, H_i — a ``fluid`` section and ``particles.solid_fraction``).

    Returns:
        The `Advice`; ``advice.report()`` is the text ``vansfem advise`` prints.
    """
    si = scene.si()
    model = _fluid_key(scene, "model") or "none"
    if model == "auto":      # advised as the VANS it would resolve to (`resolve_auto`)
        model = "A"
    dry = model == "none" or (si.rho_f or 0.0) <= 0.0
    st = math.inf if dry else float(si.St)
    r = math.inf if dry else float(si.r)
    regime = regime_of(st, r)
    if dry:      # no fluid: no Reynolds number, no terms
        re = dict.fromkeys(("re_viscous", "re_free_fall", "re_terminal", "re_p"), 0.0)
        re_col, re_h, terms = 0.0, 0.0, []
    else:
        re = expected_reynolds(st, r)
        re_col = min(_column_reynolds(scene, st, r), re["re_free_fall"])
        g_red = si.g * (si.rho_p - si.rho_f) / si.rho_p
        v_t = re["re_terminal"] * si.eta / (si.rho_f * si.d)
        re_h = si.rho_f * min(math.sqrt(g_red * si.H_i), v_t) * si.H_i / si.eta
        terms = _terms(scene, model, st, r, regime, re_col, re_h)
    return Advice(stokes=st, density_ratio=r, regime=regime, near=_near(st, r, ST_C, R_C),
                  re_single=re["re_p"], re_column_grain=re_col, re_terminal=re["re_terminal"],
                  re_free_fall=re["re_free_fall"], re_viscous=re["re_viscous"], re_column=re_h, terms=terms,
                  auto=getattr(getattr(scene, "fluid", None), "auto_choice", None))


def _column_reynolds(scene: Any, st: float, r: float) -> float:
    """Re_col: hindered settling at φ_i with the scene's drag law (the (3.1) law of ξ when it has none)."""
    from vansfem.vans.closures import closure_laws, drag_law, hindered_settling_reynolds

    try:
        law = closure_laws(scene.fluid)[0]
    except ValueError:
        law = drag_law("lacaze", xi=1.0)
    phi = float(getattr(getattr(scene, "particles", None), "solid_fraction", 0.58))
    return hindered_settling_reynolds(law, phi, 648.0 * st**2 / r**2)


def _terms(scene: Any, model: str, st: float, r: float, regime: str, re_col: float,
           re_h: float) -> list[Term]:
    """The recommendations, by the module's thresholds (backed per regime: docs/speed_accuracy.md §4)."""
    out: list[Term] = []
    drop_fluid = regime == "free-fall" and st >= FREE_FALL_MARGIN * ST_C and r >= FREE_FALL_MARGIN * R_C
    out.append(Term(
        "the fluid itself", "fluid.model", not drop_fluid, model, "none" if drop_fluid else model,
        (f"free fall with St = {st:.3g} >= {FREE_FALL_MARGIN * ST_C:g} and r = {r:.3g} >= "
         f"{FREE_FALL_MARGIN * R_C:g}: drag slows the fall by O(1/St) = {1 / st:.2g} and buoyancy lightens "
         f"the grains by 1/r^2 = {1 / r**2:.2g}; a dry run (no buoyancy) is the free-fall limit")
        if drop_fluid else
        (f"in the {regime} regime the fluid sets the grains' velocity (St = {st:.3g}, r = {r:.3g}); a dry "
         f"run needs St >= {FREE_FALL_MARGIN * ST_C:g} and r >= {FREE_FALL_MARGIN * R_C:g}")))
    if model == "ibm":
        return out
    inertia = re_h >= RE_INERTIA
    out.append(Term(
        "fluid inertia (convection)", "fluid.inertia", inertia, _fluid_key(scene, "inertia"), inertia,
        f"column Re_H = {re_h:.3g} {'>=' if inertia else '<'} {RE_INERTIA:g}: the convection is "
        f"{'comparable to or above' if inertia else 'below'} the viscous stress at the column scale"))
    correction = re_col >= RE_CORRECTION
    reason = f"Re_col = {re_col:.3g}: (1 + Re_p/60) changes beta by {re_col / 60:.2%}"
    if re_col > RE_LINEAR_CORRECTION_MAX:
        reason += (f"; above Re_p = {RE_LINEAR_CORRECTION_MAX:g} the linear correction of (3.1) is outside "
                   "its range: select a law valid there (fluid.drag_law = 'di-felice', 'beetstra' or "
                   "'gidaspow')")
    out.append(Term("the Re_p correction of the drag", "fluid.reynolds_correction", correction,
                    _fluid_key(scene, "reynolds_correction"), correction, reason))
    order = {"viscous": 1, "inertial": 1, "free-fall": 0}[regime]
    why = {"viscous": "in the viscous regime the suspension's viscous stress matters; order 1 (Einstein) "
                      "suffices for the collapse (seed §3.2.2: the viscosity model acts less than the drag); "
                      "order 3 reproduces the seed's IBM/DEM eta_eff in the dense pile",
           "inertial": "in the inertial regime the grains' motion is set by fluid inertia and drag; order 1 "
                       "is enough",
           "free-fall": "in free fall the fluid's stress barely acts on the grains; order 0 (eta_eff = eta)"}
    out.append(Term("the eta_eff order", "fluid.viscosity_order", order > 0,
                    _fluid_key(scene, "viscosity_order"), order, why[regime]))
    three_d = re_h > RE_COLUMN_3D
    out.append(Term(
        "3D against 2D", "fluid.dimension", three_d, _fluid_key(scene, "dimension"),
        "3d" if three_d else "2d",
        f"column Re_H = {re_h:.3g} {'>' if three_d else '<='} {RE_COLUMN_3D:g}: "
        + ("the front vortex may break its spanwise invariance; check with 3D" if three_d else
           "the flow is spanwise invariant on average; the spanwise-averaged 2D model (the seed's) "
           "suffices")))
    if drop_fluid:
        # a term of a fluid that can go can go with it. Measured (docs/speed_accuracy.md §4, St = 50, r = 25):
        # the dry run and the runs without inertia, without the Re_p correction or at order 0 are all
        # within the noise floor of the full model, although Re_H and Re_col alone said "keep"
        out[1:] = [dataclasses.replace(
            t, matters=False, reason=f"with the fluid (which can go, above); if a fluid is kept: {t.reason}")
            for t in out[1:]]
    return out


def resolve_auto(scene: Any) -> tuple[Any, dict[str, Any]]:
    """The concrete fluid section of a scene with ``fluid.model = "auto"``, and the record of what was chosen.

    The choice follows `advise` (the regime map of Courrech du Pont et al. 2003 and the thresholds of this
    module): no fluid (``"none"``, the dry free-fall limit) when the advice says the fluid can go; else the
    VANS model A (the seed's) with ``fluid.inertia`` from the column Reynolds number Re_H ≥ RE_INERTIA,
    the (1 + Re_p/60) correction of (3.1) from Re_col ≥ RE_CORRECTION, and the η_eff order of the regime.
    Above Re_col = RE_LINEAR_CORRECTION_MAX, where the linear correction is outside its range, a (3.1) drag
    is replaced by Di Felice (1994), which carries its own Re_p dependence. Every other key of the section
    (closure parameters, mesh, kernel, dimension) is kept as the scene gives it.

    Args:
        scene: a `vansfem.runs.scene.Scene` whose fluid section has ``model = "auto"`` (St and r given).

    Returns:
        (fluid, record): the resolved `FluidParameters` and a JSON-ready dict ``{"requested": "auto",
        "regime", "stokes", "density_ratio", "re_column_grain", "re_column", "choices": {key: {"value",
        "reason"}}}`` that `vansfem.runs.driver` writes into summary.json as ``fluid_auto``.
    """
    import dataclasses

    f = scene.fluid
    if f.model != "auto":
        raise ValueError(f"fluid.model = {f.model!r}: resolve_auto needs 'auto'")
    adv = advise(scene)
    terms = {t.key: t for t in adv.terms}
    choices: dict[str, dict[str, Any]] = {}

    def choose(key: str, value: Any, reason: str) -> None:
        choices[key] = {"value": value, "reason": reason}

    fluid_term = terms["fluid.model"]
    if not fluid_term.matters:
        choose("fluid.model", "none", fluid_term.reason)
        resolved = dataclasses.replace(f, model="none")
    else:
        choose("fluid.model", "A", f"{fluid_term.reason}; model A, the seed's VANS (docs/design.md §4)")
        changes: dict[str, Any] = {"model": "A"}
        for key in ("fluid.inertia", "fluid.viscosity_order"):
            t = terms[key]
            changes[key.split(".")[1]] = t.recommended
            choose(key, t.recommended, t.reason)
        t = terms["fluid.reynolds_correction"]
        if f.drag_law == "lacaze" and adv.re_column_grain > RE_LINEAR_CORRECTION_MAX:
            changes.update(drag_law="di-felice", reynolds_correction=False)
            choose("fluid.drag_law", "di-felice", t.reason)
            choose("fluid.reynolds_correction", False,
                   "the Di Felice (1994) law carries its own Re_p dependence")
        elif f.drag_law == "lacaze":
            changes["reynolds_correction"] = t.recommended
            choose("fluid.reynolds_correction", t.recommended, t.reason)
        else:
            changes["reynolds_correction"] = False
            choose("fluid.reynolds_correction", False,
                   f"fluid.drag_law = {f.drag_law!r} carries its own Re_p dependence ({t.reason})")
        resolved = dataclasses.replace(f, **changes)
    record = {"requested": "auto", "regime": adv.regime, "near": list(adv.near), "stokes": adv.stokes,
              "density_ratio": adv.density_ratio, "re_column_grain": adv.re_column_grain,
              "re_column": adv.re_column, "choices": choices}
    return resolved, record
