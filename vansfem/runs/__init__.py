"""What is simulated and how a run goes: scenes, the collapse driver, the command line, progress.

Modules: :mod:`.scene` (a validated description in SI units or the seed's dimensionless numbers,
TOML in and out), :mod:`.collapse` (the immersed or dry granular collapse from rest to rest, its
outputs and summary), :mod:`.ibm_collapse` (the same collapse with the IBM/DEM reference),
:mod:`.cli` (``vansfem template | check | run``), :mod:`.progress`. Names are imported lazily: a dry
scene never imports dolfinx.

Example (the dry collapse of a small column, a few seconds)::

    from vansfem.runs import Scene, run_collapse

    scene = Scene()  # the dry default; see `vansfem template` for the immersed one
    scene.validate()
    print(scene.si().d)
"""

from vansfem._lazy import lazy_exports

_EXPORTS = {
    "Scene": "scene", "SceneError": "scene", "load_scene": "scene",
    "run_collapse": "collapse", "run_ibm_collapse": "ibm_collapse", "main": "cli",
    "Progress": "progress",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
