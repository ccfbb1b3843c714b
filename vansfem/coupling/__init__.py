"""Particles ↔ mesh and the VANS–DEM time step.

Modules: :mod:`.projection` (φ, ⟨v⟩_p and the drag momentum projected with a compact kernel,
renormalised at walls; fluid fields interpolated back to the grains), :mod:`.kernels` (their numba
kernels), :mod:`.step` (:class:`VANSDEMCoupling`: one fluid step, the DEM sub-steps, the exchange
ledger and the stability bound). Names are imported lazily.

Example (project grains onto a mesh: the volume is conserved to round-off)::

    import dolfinx_solver  # noqa: F401
    import numpy as np
    from dolfinx import mesh
    from mpi4py import MPI
    from vansfem.coupling import Projector

    m = mesh.create_unit_square(MPI.COMM_WORLD, 16, 16)
    x = np.random.default_rng(0).uniform(0.2, 0.8, (50, 2))
    proj = Projector(m, kernel="gaussian", width=0.05, spanwise_depth=0.1)
    fields = proj.project(x, radius=0.02)
    assert fields.report.relative_volume_error < 1e-12
"""

from vansfem._lazy import lazy_exports

_EXPORTS = {
    "Projector": "projection", "ProjectedFields": "projection", "ProjectionReport": "projection",
    "ParticleInterpolator": "projection", "ParticleValues": "projection", "CellLocator": "projection",
    "VANSDEMCoupling": "step", "ExchangeLedger": "step", "CouplingUnstable": "step",
    "STABILITY_FACTOR": "stability", "relaxation_time": "stability", "stable_fluid_step": "stability",
    "CouplingStabilityWarning": "step",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
