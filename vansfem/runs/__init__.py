"""What is simulated and how a run goes: scenes, the collapse driver, the command line, progress.

Modules: :mod:`.scene` (a validated description in SI units or the seed's dimensionless numbers,
TOML in and out), :mod:`.si` (its SI values, a frozen record), :mod:`.driver` (the one collapse
driver: from rest to rest, its outputs and summary), :mod:`.preparation` (the column, cut when small,
and its DEM), :mod:`.fluid_models` (none / VANS/DEM / IBM/DEM behind one interface), :mod:`.figures`,
:mod:`.outputs` (the run folder and its status marker), :mod:`.failure` (errors on every MPI rank),
:mod:`.collapse` and :mod:`.ibm_collapse` (entry points), :mod:`.cli` (``vansfem template | check |
run``), :mod:`.progress`. Names are imported lazily: a dry scene never imports dolfinx.

Example (the dry collapse of a small column, a few seconds)::

    from vansfem.runs import Scene, run_collapse

    scene = Scene()  # the dry default; see `vansfem template` for the immersed one
    scene.validate()
    print(scene.si().d)
"""

from vansfem._lazy import lazy_exports

_EXPORTS = {
    "Scene": "scene", "SceneError": "scene", "load_scene": "scene",
    "SIValues": "si", "run": "driver", "RunError": "failure",
    "run_collapse": "collapse", "run_ibm_collapse": "ibm_collapse", "main": "cli",
    "Progress": "progress",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
