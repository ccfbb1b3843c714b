"""Run the MMS and DFG cases on however many ranks mpiexec gives; print one JSON line (rank 0)."""

import json
import sys
import traceback

import dolfinx_solver  # noqa: F401
from mpi4py import MPI
from vans_cases import dfg_2d1

from vansfem.vans.mms import run_mms


def _abort(*exc):  # an exception on one rank must not leave the other waiting forever
    traceback.print_exception(*exc)
    sys.stderr.flush()
    MPI.COMM_WORLD.Abort(1)


sys.excepthook = _abort

out = {
    "mms2A": run_mms(8, dim=2, model="A"),
    "mms3B": run_mms(3, dim=3, model="B", convection="none", quadrature_degree=6),
    "dfg": dfg_2d1(h_cylinder=0.006, h_far=0.03),
}
if MPI.COMM_WORLD.rank == 0:
    print(json.dumps({k: {q: v for q, v in d.items() if q not in ("wall", "setup_time", "solve_time")}
                      for k, d in out.items()}))
