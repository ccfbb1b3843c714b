"""The reduced granular collapse with the resolved IBM/DEM fluid (or VANS/DEM on the same cut column).

The microscale model of the seed §1: `IBMFlow` (3D, periodic z) coupled to the DEM by `IBMDEMCoupling`,
the penalty with τ = Δt_f (docs/ibm.md §4) or the direct forcing at the convective CFL step
(``fluid.forcing``), run by the one driver (`vansfem.runs.driver.run`, same outputs as every collapse)
through its IBM fluid model (`vansfem.runs.fluid_models.IBMModel`). Columns smaller than
`dem.packing` prepares are cut from the smallest preparable one (`vansfem.runs.preparation`), for
every fluid model alike; ``fluid_model="vans"`` on a VANS scene runs the mesoscale VANS/DEM on the very
same cut column, for the comparison of docs/ibm.md §10.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vansfem.runs.driver import run
from vansfem.runs.fluid_models import IBMModel
from vansfem.runs.preparation import parent_scene, prepare
from vansfem.runs.scene import Scene

__all__ = ["IBMHalf", "IBMModel", "parent_scene", "prepare_reduced", "run_ibm_collapse"]

IBMHalf = IBMModel
"""The IBM fluid model under its former name (benchmarks/ibm_collapse_step.py)."""

prepare_reduced = prepare
"""The preparation (cuts a column below the preparation's minimum) under its former name."""


def run_ibm_collapse(scene: Scene, out: str | Path | None = None, *, progress: bool = True,
                     cache: bool | str = True, snapshot_times: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0),
                     fluid_model: str = "ibm", max_steps: int | None = None, warmup_steps: int = 10,
                     log=None, checkpoint_every: float | None = None,
                     resume: str | Path | None = None) -> dict[str, Any]:
    """Run the reduced collapse of ``scene`` to rest, ``time.end_time`` or ``max_steps`` fluid steps.

    Args:
        scene: the scene (fluid.model "ibm" for IBM/DEM; "A"/"B" with ``fluid_model="vans"``).
        out: output folder (default ``scene.output.folder``).
        progress: a progress line on rank 0.
        cache: the column cache.
        snapshot_times: t√(g/H_i) of the figure-8 snapshots.
        fluid_model: "ibm" or "vans" (must be the scene's own model, refused by name otherwise).
        max_steps: stop after this many fluid steps (status "stopped ...").
        warmup_steps: IBM: at most this many fluid steps with the gate closed before t = 0, stopping
            once the hydrodynamic force on the grains is their buoyancy to 1 %.
        log: print-like (default: print on rank 0).
        checkpoint_every: write ``checkpoint.npz`` every this many √(H_i/g) (`vansfem.runs.driver.run`).
        resume: a run folder with a checkpoint: continue that run.
    """
    if fluid_model not in ("ibm", "vans"):
        raise ValueError(f"fluid_model = {fluid_model!r} is out of range: allowed 'ibm' or 'vans'")
    return run(scene, out, progress=progress, cache=cache, snapshot_times=snapshot_times,
               fluid_model=fluid_model, max_steps=max_steps, warmup_steps=warmup_steps, log=log,
               checkpoint_every=checkpoint_every, resume=resume)
