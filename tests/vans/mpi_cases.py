"""The cases of the 2-rank test: `cases()` in-process, or a script on mpiexec's ranks.

As a script it prints one JSON line (rank 0) with `cases()` and `two_rank_cases()`; tests/vans/test_mpi.py
runs it on 2 ranks, compares `cases()` with its own (1-rank) process's and checks `two_rank_cases()`
against the physics bounds of their 1-rank tests (test_energy.py, test_dfg.py, test_mms.py).
"""

import json
import sys
import traceback

import dolfinx_solver  # noqa: F401
from mpi4py import MPI
from test_energy import dg0_work_free
from vans_cases import dfg_2d1, dfg_2d2

from vansfem.vans.mms import run_mms

# The reduced 2-rank twins: one solver each but the BDF2 study's two (a solver's set-up, ≈ 1 s on 2 ranks,
# costs more than its steps), smaller meshes; the discriminating halves (the conservative form fails)
# stay with the 1-rank tests.
ENERGY_CELLS, ENERGY_STEPS = 8, 6                          # the 1-rank test: n = 12, 6 steps
DFG_QUICK_MESH = {"h_cylinder": 0.03, "h_far": 0.06}       # 3.6 k dofs (the 1-rank quick test: 7.7 k)
DFG_QUICK_DT, DFG_QUICK_T = 0.02, 0.3
BDF2_CELLS, BDF2_STEPS = 12, (1 / 20, 1 / 40)              # the 1-rank test: n = 16, Δt = 1/10, 1/20, 1/40


def cases() -> dict:
    """The cases' errors, forces and dofs on COMM_WORLD (the wall times left out)."""
    out = {
        "mms2A": run_mms(8, dim=2, model="A"),
        "mms3B": run_mms(3, dim=3, model="B", convection="none", quadrature_degree=6),
        "dfg": dfg_2d1(h_cylinder=0.006, h_far=0.03),
    }
    return {k: {q: float(v) for q, v in d.items() if q not in ("wall", "setup_time", "solve_time")}
            for k, d in out.items()}


def two_rank_cases() -> dict:
    """The energy inequality, the DFG 2D-2 quick run and the BDF2 temporal errors, on COMM_WORLD.

    Returns:
        "energy_dg0" (`test_energy.dg0_work_free`: closed box, DG0 ε varying in time by work-free
        increments, skew form, CFL ≥ 10); "dfg_quick": max|u| per step and the steps of the skew
        ("extrapolated") form from rest; "bdf2": Δt and the L2 errors of u and p at t = 0.5 of the
        transient MMS (extrapolated convection).
    """
    out = {"energy_dg0": dg0_work_free("extrapolated", n=ENERGY_CELLS, steps=ENERGY_STEPS)}
    r = dfg_2d2(DFG_QUICK_DT, DFG_QUICK_T, "extrapolated", reuse_preconditioner=True, **DFG_QUICK_MESH)
    out["dfg_quick"] = {"u_max": [float(v) for v in r["u_max"]], "steps": r["steps"], "dofs": r["dofs"]}
    runs = [run_mms(BDF2_CELLS, dim=2, model="A", convection="extrapolated", transient=True, dt=dt, t_end=0.5)
            for dt in BDF2_STEPS]
    out["bdf2"] = {"dt": list(BDF2_STEPS), "L2_u": [float(r["L2_u"]) for r in runs],
                   "L2_p": [float(r["L2_p"]) for r in runs],
                   "mass_residual": [float(r["mass_residual"]) for r in runs]}
    return out


def _abort(*exc):  # an exception on one rank must not leave the other waiting forever
    traceback.print_exception(*exc)
    sys.stderr.flush()
    MPI.COMM_WORLD.Abort(1)


if __name__ == "__main__":
    sys.excepthook = _abort
    result = cases() | {"two_rank": two_rank_cases()}
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps(result))
