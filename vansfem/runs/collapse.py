"""Run a granular collapse described by a :class:`~vansfem.runs.scene.Scene`: dry DEM, VANS/DEM or IBM/DEM.

`run_collapse` is the entry point of the one driver, `vansfem.runs.driver.run` (its docstring lists the
outputs); the pieces live in `vansfem.runs.preparation` (column, contact law, DEM),
`vansfem.runs.fluid_models` (none / VANS / IBM) and `vansfem.runs.figures`. A scene without fluid
never imports dolfinx.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vansfem.runs.driver import code_version, collapse_numbers, run
from vansfem.runs.fluid_models import REUSE_TOLERANCE, VANSModel
from vansfem.runs.preparation import CollapseSetup, contact_model, prepare
from vansfem.runs.scene import Scene

__all__ = ["REUSE_TOLERANCE", "CollapseSetup", "VANSModel", "code_version", "collapse_numbers",
           "contact_model", "prepare", "run_collapse"]


def run_collapse(scene: Scene, out: str | Path | None = None, *, progress: bool = True,
                 cache: bool | str = True, snapshot_times: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0),
                 log=None, **options: Any) -> dict[str, Any]:
    """Run the collapse of ``scene`` to rest (or to ``time.end_time``); return the summary.

    Args:
        scene: the validated scene (a column below the preparation's minimum is cut, any fluid model).
        out: output folder (default ``scene.output.folder``).
        progress: print a progress line (rank 0).
        cache: the column cache (see :func:`dem.packing.prepare_column`).
        snapshot_times: t√(g/H_i) of the p̃/velocity snapshots (figure 8).
        log: a print-like callable (default: print on rank 0).
        **options: the other keywords of `vansfem.runs.driver.run` (``max_steps``, ...).
    """
    return run(scene, out, progress=progress, cache=cache, snapshot_times=snapshot_times, log=log, **options)
