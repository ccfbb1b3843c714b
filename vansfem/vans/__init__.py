"""The mesoscale fluid: volume-averaged Navier–Stokes (VANS) on Taylor–Hood P2–P1 elements.

Modules: :mod:`.closures` (drag and viscosity laws, pure numpy), :mod:`.forms` (UFL forms only),
:mod:`.solver` (:class:`VANSSolver`), :mod:`.boundary`, :mod:`.petsc_options` (one dict per solve),
:mod:`.preconditioners` (Cahouet–Chabard Schur complement), :mod:`.periodic` (the periodic reduction
PᵀAP, shared with the IBM fluid), :mod:`.pointeval`, :mod:`.io` (VTX output), :mod:`.mms`
(manufactured solutions), :mod:`.timestep` (the CFL-controlled fluid step). Names are imported
lazily: importing this package does not import dolfinx.

Example (hindered settling column, ε = 0.6, a uniform drag β towards a particle velocity)::

    import dolfinx_solver  # noqa: F401  (before dolfinx)
    from mpi4py import MPI
    from meshes.box import box_mesh
    from vansfem.vans import NoSlip, Pressure, VANSSolver

    tm = box_mesh(MPI.COMM_WORLD, [8, 16])
    s = VANSSolver(tm, [NoSlip(k) for k in ("left", "right", "bottom")] + [Pressure("top")],
                   rho=1000.0, eta=1e-3, gravity=(0.0, -9.81))
    s.initialise(eps=0.6)
    s.set_particle_fields(eps=0.6, beta=1e4, vp=(0.0, -0.01))
    info = s.step(1e-3)
    assert abs(info.mass.residual) < 1e-10
"""

from vansfem._lazy import lazy_exports

_EXPORTS = {
    "VANSSolver": "solver", "StepInfo": "solver", "MassBalance": "solver",
    "NoSlip": "boundary", "FreeSlip": "boundary", "Velocity": "boundary", "Pressure": "boundary",
    "DragLaw": "closures", "ViscosityLaw": "closures", "ClosureRangeWarning": "closures",
    "VANSWriter": "io", "PeriodicConstraint": "periodic", "PeriodicLinearSolver": "periodic",
    "evaluate": "pointeval", "CFLController": "timestep", "cfl_number": "timestep",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
