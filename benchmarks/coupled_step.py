"""Time split of a VANS/DEM coupled step on the immersed-collapse demo scene (JSON on stdout).

Runs the demo's scene (a = 0.5, L_i/d = 16, L_z = 40 d, St = 0.5, r = 1.6, 2D spanwise-averaged VANS,
Δx = d) for ``--steps`` fluid steps right after the gate is removed, and reports per fluid step the
wall time of the DEM sub-cycle, the projection (particles → mesh), the fluid assembly and solve, the
interpolation (mesh → particles) and the rest, with the bar of the issue: coupling overhead
(everything but the DEM and the fluid solve) / DEM time ≤ 0.5.

Usage: python benchmarks/coupled_step.py [--steps 100] [--quick]   (mpiexec -n 2 ... works too)
"""

import argparse
import json
import time

import dolfinx_solver  # noqa: F401
from mpi4py import MPI

from vansfem.runs.fluid_models import VANSModel
from vansfem.runs.preparation import prepare
from vansfem.runs.scene import FluidParameters, GeometryParameters, Scene, TimeParameters

parser = argparse.ArgumentParser()
parser.add_argument("--steps", type=int, default=100)
parser.add_argument("--quick", action="store_true", help="L_z = 5 d instead of 40 d")
args = parser.parse_args()
comm = MPI.COMM_WORLD
scene = Scene(name="bench", geometry=GeometryParameters(column_length=16, depth=5 if args.quick else 40),
              fluid=FluidParameters(model="A", stokes=0.5, density_ratio=1.6), time=TimeParameters())
setup = prepare(scene, comm, log=lambda *a, **k: None)
fluid = VANSModel(setup, comm, None)
fluid.setup()
setup.sim.remove_wall("gate")
fluid.step()                                   # JIT and form compilation out of the timing
cpl = fluid.coupling
for k in cpl.timings:
    cpl.timings[k] = 0.0
t0 = time.perf_counter()
recomputed = 0
for _ in range(args.steps):
    fluid.step()
    recomputed += fluid.projector.n_recomputed
wall = time.perf_counter() - t0
t = {k: v / args.steps for k, v in cpl.timings.items()}
fluid_solve = t["fluid_solve"]
overhead = t["projection"] + t["interpolation"] + t["other"]
n = setup.sim.n_particles
out = {
    "scene": "immersed-collapse (demo)", "n_particles": n, "n_fluid_dofs": fluid.solver.num_dofs,
    "n_sub": fluid.n_sub, "n_ranks": comm.size, "fluid_steps": args.steps,
    "per_fluid_step_s": {**t, "total": wall / args.steps},
    "dem_particle_steps_per_s": n * fluid.n_sub / t["dem"] if t["dem"] > 0 else None,
    "projection_particles_per_s": n / t["projection"] if t["projection"] > 0 else None,
    "projection_recomputed_fraction": recomputed / (n * args.steps),
    "fluid_dofs_per_s": fluid.solver.num_dofs / (t["fluid_assembly"] + fluid_solve),
    "coupling_overhead_over_dem": overhead / t["dem"],
    "bar_overhead_over_dem": 0.5,
}
if comm.rank == 0:
    print(json.dumps(out, indent=1))
