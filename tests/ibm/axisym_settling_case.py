"""The coupled axisymmetric settling of vansfem.ibm.axisym at a coarse resolution, on any number of ranks.

Usage: python axisym_settling_case.py D_OVER_DX RE TRAVEL CFL [MAX_STEPS]. Prints one line ``RESULT {json}``
(rank 0) with the velocity history, the terminal estimate, the reference and the largest residual
of the grain's equation.
"""

import json
import sys

import dolfinx_solver  # noqa: F401
from mpi4py import MPI

from vansfem.ibm.axisym import settling_case

comm = MPI.COMM_WORLD
n, re, travel, cfl = (float(a) for a in sys.argv[1:5])
max_steps = int(sys.argv[5]) if len(sys.argv) > 5 else None
out = settling_case(comm, n, re, travel, cfl=cfl, max_steps=max_steps)
if comm.rank == 0:
    keep = ("U_ref", "Re_ref", "U_h", "drift", "g", "dt", "tau", "residual", "m_grain", "solid_volume",
            "dofs", "seconds", "n_steps")
    res = {k: out[k] for k in keep}
    res["v"] = out["v"].tolist()
    res["ranks"] = comm.size
    print("RESULT " + json.dumps(res), flush=True)
