"""Interrupt and resume a VANS and an IBM run on the ranks it is started on; print the comparison (rank 0).

Used by tests/runs/test_checkpoint.py under ``mpiexec -n 2``: for each model, one run with a checkpoint
in its middle, a copy of its folder resumed from that checkpoint, and on rank 0 one JSON line with the
largest grain displacement between the two (in d), the summary entries that differ (wall times
aside) beyond 1e-12 relative (the round-off residuals of test_checkpoint.ROUND_OFF: 1e-12 absolute),
and those that differ only below it. The second list exists because a
2-rank VANS run with the reused LU factors is itself reproducible only to round-off: two uninterrupted
runs of the same scene gave exchange_residual 4.38e-16 and 4.20e-16 and pressure_lag_relative equal to
1e-15 relative, with identical grains (MUMPS's parallel factorisation schedules its work dynamically).
Usage: python checkpoint_two_ranks.py OUT_DIR [vans] [ibm] (default both)
"""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

from vansfem.runs.driver import run

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_checkpoint import CASES, ROUND_OFF, WALL, _close, _no_wall, fluid_scene  # noqa: E402


def main(out: Path, kinds: list[str]) -> None:
    comm = MPI.COMM_WORLD
    quiet = lambda *a, **k: None  # noqa: E731
    result = {}
    for kind in kinds:
        case = CASES[kind]
        full, resumed = out / f"{kind}_full", out / f"{kind}_resumed"
        a = run(fluid_scene(kind), full, progress=False, log=quiet, max_steps=case["max_steps"],
                checkpoint_every=case["every"], warmup_steps=1)
        if comm.rank == 0:
            shutil.copytree(full, resumed)
        comm.barrier()
        b = run(None, progress=False, log=quiet, resume=resumed)
        if comm.rank == 0:
            a, b = _no_wall(a), _no_wall(b)
            xa, xb = (np.load(p / "final_positions.npy") for p in (full, resumed))
            exact = sorted(k for k in a if k not in WALL and json.dumps(a[k], default=str)
                           != json.dumps(b.get(k), default=str))
            differ = [k for k in exact
                      if not (k in ROUND_OFF and abs(a[k] - b.get(k, float("inf"))) <= 1e-12)
                      and not _close(json.loads(json.dumps(a[k], default=str)),
                                     json.loads(json.dumps(b.get(k), default=str)))]
            result[kind] = {"dx_over_d": float(np.abs(xa - xb).max() / a["si"]["d"]), "differ": differ,
                            "round_off": [k for k in exact if k not in differ],
                            "n_ranks": b["n_ranks"], "fluid_steps": b["fluid_steps"],
                            "distributed_dem": "distributed_dem" in b,
                            "runout": a["runout"]}
    if comm.rank == 0:
        print("RESULT " + json.dumps(result), flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2:] or list(CASES))
