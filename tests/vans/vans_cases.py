"""Shared VANS validation cases (used by the tests and by the 1-vs-2-rank script)."""

import time

import dolfinx_solver  # noqa: F401
import numpy as np
from mpi4py import MPI

from meshes.dfg import dfg_channel
from vansfem.vans.boundary import NoSlip, Pressure, Velocity
from vansfem.vans.solver import VANSSolver

# Schäfer & Turek (1996), DFG benchmark 2D-1 (Re = 20), reference values of John & Matthies (2001).
DFG_REF = {"c_D": 5.57954, "c_L": 0.010619, "dp": 0.117520}


def dfg_2d1(comm=MPI.COMM_WORLD, h_cylinder=0.003, h_far=0.03, solver="mumps"):
    """Steady DFG 2D-1 with ε ≡ 1, β = 0: drag/lift by the volume-integral method, Δp at the cylinder."""
    t0 = time.perf_counter()
    tm = dfg_channel(comm, h_cylinder=h_cylinder, h_far=h_far, order=2)
    H, Um, D = 0.41, 0.3, 0.1

    def inflow(x):
        return np.vstack([4 * Um * x[1] * (H - x[1]) / H**2, np.zeros_like(x[0])])

    s = VANSSolver(tm, [Velocity("inflow", inflow), NoSlip("walls"), NoSlip("cylinder"),
                        Pressure("outflow", 0.0)], rho=1.0, eta=1e-3, convection="newton",
                   solver=solver)
    s.set_particle_fields(eps=1.0, beta=0.0)
    info = s.solve_steady()
    F = s.boundary_force("cylinder")
    Ubar = 2 * Um / 3
    p = s.pressure_at(np.array([[0.15, 0.2, 0.0], [0.25, 0.2, 0.0]]))
    out = {"c_D": 2 * F[0] / (Ubar**2 * D), "c_L": 2 * F[1] / (Ubar**2 * D), "dp": p[0] - p[1],
           "dofs": s.num_dofs, "newton": info.nonlinear_iterations,
           "wall": time.perf_counter() - t0}
    s.destroy()
    return out
