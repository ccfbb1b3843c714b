"""Cost of one IBM/DEM step of the reduced collapse (demos/ibm_collapse.py) vs d/Δx, as JSON on stdout.

For each resolution the demo's scene (a = 0.5, L_i = 6 d, L_z = 3 d, L_x = 2 L_i, L_y = 0.8 L_i, R_o,
σ = min(Δx, 0.4 d) (R_o needs σ below the smallest radius), Λ = 10, τ = Δt_f) is built, the gate
stays closed, and ``--steps`` coupled steps (fluid + DEM
sub-cycle) are timed after one untimed first step (set-up, compilation). Reports dofs, the median
seconds per step (max over ranks), and the peak resident memory summed over ranks (getrusage).
`mpiexec -n 2 python benchmarks/ibm_collapse_step.py` for 2 ranks. Timings on a shared machine are
noisy: record the load.

Usage: python benchmarks/ibm_collapse_step.py [--resolution 2 2.5 3] [--scheme fractional] [--steps 3]
"""

import argparse
import json
import resource
import time

import dolfinx_solver  # noqa: F401
import numpy as np
from mpi4py import MPI

from vansfem.runs.ibm_collapse import IBMHalf, prepare_reduced
from vansfem.runs.scene import ContactParameters, FluidParameters, GeometryParameters, Scene


def scene(resolution: float, scheme: str) -> Scene:
    return Scene(name="bench",
                 geometry=GeometryParameters(aspect_ratio=0.5, column_length=6.0, depth=3.0,
                                             tank_length=2.0, tank_height=0.8),
                 contact=ContactParameters(law="linear", max_overlap=1e-3, restitution=0.9, friction=0.5),
                 fluid=FluidParameters(model="ibm", stokes=0.5, density_ratio=1.6, resolution=resolution,
                                       interface="Ro", sigma_over_d=min(1.0 / resolution, 0.4),
                                       penalty_number=10.0,
                                       scheme=scheme))


def run(resolution: float, scheme: str, steps: int) -> dict:
    comm = MPI.COMM_WORLD
    setup = prepare_reduced(scene(resolution, scheme), comm, log=lambda *a: None)
    fluid = IBMHalf(setup, comm, None)
    fluid.step()
    times = []
    for _ in range(steps):
        comm.barrier()
        t0 = time.perf_counter()
        fluid.step()
        times.append(comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
    rss = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, op=MPI.SUM)
    return {"ranks": comm.size, "scheme": scheme, "d_over_dx": resolution, "dofs": fluid.num_dofs,
            "cells": fluid.cells, "n_sub": setup.n_sub, "grains": setup.n_particles,
            "seconds_per_step": float(np.median(times)), "all_steps_s": times, "peak_rss_bytes": rss}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=float, nargs="+", default=[2.0, 2.5, 3.0])
    ap.add_argument("--scheme", default="fractional")
    ap.add_argument("--steps", type=int, default=3)
    args = ap.parse_args()
    out = [run(r, args.scheme, args.steps) for r in args.resolution]
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
