"""vansfem: grains immersed in a viscous fluid, at two levels of modelling that share one DEM (``dem``).

The subpackages are the architecture (docs/design.md):

* :mod:`vansfem.vans`: the mesoscale fluid — volume-averaged Navier–Stokes on Taylor–Hood P2–P1,
  closures, forms, solvers, boundary conditions, PETSc options, output, the periodic reduction;
* :mod:`vansfem.coupling`: particles ↔ mesh (projection, interpolation, their numba kernels) and the
  VANS–DEM time step with its exchange ledger;
* :mod:`vansfem.ibm`: the microscale reference — indicator α, the penalised fluid, the fractional step,
  the axisymmetric settling sphere, the IBM–DEM coupling, validation cases and upscaling;
* :mod:`vansfem.runs`: scenes, the collapse driver, the command line and the progress line;
* :mod:`vansfem.study`: convergence studies.

Example::

    from vansfem.runs import load_scene, run_collapse
    summary = run_collapse(load_scene("scene.toml"))
    print(summary["runout"])
"""

__version__ = "0.1.0"
