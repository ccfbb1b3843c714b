"""The MMS and DFG cases of the 1-vs-2-rank test: `cases()` in-process, or a script on mpiexec's ranks.

As a script it prints one JSON line (rank 0); tests/vans/test_mpi.py runs it on 2 ranks and calls
`cases()` in its own (1-rank) process.
"""

import json
import sys
import traceback

import dolfinx_solver  # noqa: F401
from mpi4py import MPI
from vans_cases import dfg_2d1

from vansfem.vans.mms import run_mms


def cases() -> dict:
    """The cases' errors, forces and dofs on COMM_WORLD (the wall times left out)."""
    out = {
        "mms2A": run_mms(8, dim=2, model="A"),
        "mms3B": run_mms(3, dim=3, model="B", convection="none", quadrature_degree=6),
        "dfg": dfg_2d1(h_cylinder=0.006, h_far=0.03),
    }
    return {k: {q: float(v) for q, v in d.items() if q not in ("wall", "setup_time", "solve_time")}
            for k, d in out.items()}


def _abort(*exc):  # an exception on one rank must not leave the other waiting forever
    traceback.print_exception(*exc)
    sys.stderr.flush()
    MPI.COMM_WORLD.Abort(1)


if __name__ == "__main__":
    sys.excepthook = _abort
    result = cases()
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps(result))
