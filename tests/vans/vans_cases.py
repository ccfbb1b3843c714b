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


# Schäfer & Turek (1996), DFG benchmark 2D-2 (Re = 100, U_m = 1.5): the ranges of their table 4.
DFG_2D2_RANGE = {"c_D_max": (3.2200, 3.2400), "c_L_max": (0.9900, 1.0100), "St": (0.2950, 0.3050)}


def dfg_2d2(dt, t_end, convection="extrapolated", h_cylinder=0.004, h_far=0.03, comm=MPI.COMM_WORLD,
            solver="mumps", stop_speed=None, **solver_kw):
    """DFG 2D-2 from rest (impulsive inflow U_m = 1.5, Re = 100), ε ≡ 1, β = 0, BDF2.

    Returns the time series t, c_D, c_L (volume-integral method) and max|u| (nodal), the wall time and
    the dofs. ``stop_speed``: stop early once max|u| exceeds it (a diverging run).
    """
    t0 = time.perf_counter()
    tm = dfg_channel(comm, h_cylinder=h_cylinder, h_far=h_far, order=2)
    H, Um, D = 0.41, 1.5, 0.1

    def inflow(x):
        return np.vstack([4 * Um * x[1] * (H - x[1]) / H**2, np.zeros_like(x[0])])

    s = VANSSolver(tm, [Velocity("inflow", inflow), NoSlip("walls"), NoSlip("cylinder"),
                        Pressure("outflow", 0.0)], rho=1.0, eta=1e-3, convection=convection,
                   solver=solver, **solver_kw)
    s.set_particle_fields(eps=1.0, beta=0.0)
    s.initialise()
    Ubar = 2 * Um / 3
    out = {"t": [], "c_D": [], "c_L": [], "u_max": [], "dofs": s.num_dofs, "steps": 0}
    n = int(round(t_end / dt))
    for _ in range(n):
        s.step(dt)
        F = s.boundary_force("cylinder")
        local = float(np.max(np.abs(s.u.x.array))) if s.u.x.array.size else 0.0
        umax = comm.allreduce(local, op=MPI.MAX)
        out["t"].append(s.t)
        out["c_D"].append(2 * F[0] / (Ubar**2 * D))
        out["c_L"].append(2 * F[1] / (Ubar**2 * D))
        out["u_max"].append(umax)
        out["steps"] += 1
        if not np.isfinite(umax) or (stop_speed is not None and umax > stop_speed):
            break
    out["wall"] = time.perf_counter() - t0
    s.destroy()
    return out


def shedding_statistics(r, t_from):
    """max c_D, max c_L and the Strouhal number St = f D/Ū over t ≥ t_from (Ū = 1, D = 0.1)."""
    t, cd, cl = (np.asarray(r[k]) for k in ("t", "c_D", "c_L"))
    sel = t >= t_from
    t, cd, cl = t[sel], cd[sel], cl[sel]
    # lift zero up-crossings, linearly interpolated: the period is their mean spacing
    k = np.flatnonzero((cl[:-1] < 0) & (cl[1:] >= 0))
    tz = t[k] - cl[k] * (t[k + 1] - t[k]) / (cl[k + 1] - cl[k])
    period = float(np.mean(np.diff(tz))) if tz.size >= 2 else float("nan")
    return {"c_D_max": float(cd.max()), "c_L_max": float(cl.max()), "St": 0.1 / period,
            "periods": int(tz.size - 1)}
