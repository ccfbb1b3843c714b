"""The microscale reference: IBM/DEM, the fluid resolved around each grain by a P1-penalised forcing.

Modules: :mod:`.indicator` (the smooth indicator α of the grains, no dolfinx), :mod:`.fluid`
(:class:`IBMFlow`: monolithic or fractional-step penalised Navier–Stokes), :mod:`.fractional` (the
pressure-correction sub-solvers and their options), :mod:`.axisym` (one sphere settling on the axis
of a closed cylinder), :mod:`.coupling` (:class:`IBMDEMCoupling`), :mod:`.validation` (arrays and
Couette cells against published drag and viscosity), :mod:`.upscaling` (the averages (3.3)–(3.7)).
Names are imported lazily: ``vansfem.ibm.indicator`` works without dolfinx.

Example (the exact solid volume of an R_o grain, d = 1, σ = d/10)::

    import math
    from vansfem.ibm import InterfaceModel, solid_volume

    v = solid_volume(0.5, InterfaceModel.ro(0.1))
    assert abs(v / (math.pi / 6) - 1) < 0.05
"""

from vansfem._lazy import lazy_exports

_EXPORTS = {
    "InterfaceModel": "indicator", "GrainIndicator": "indicator", "alpha_profile": "indicator",
    "solid_volume": "indicator", "solid_fraction_ratio": "indicator",
    "IBMFlow": "fluid", "IBMDEMCoupling": "coupling", "AxisymmetricSphereFlow": "axisym",
    "ReducedKrylovSolver": "fractional", "fractional_options": "fractional",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
