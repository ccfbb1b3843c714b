# # Immersed granular collapse (VANS/DEM)
#
# The seed's mesoscale case (supplement §1.3 and table 1): a column of glass beads, a = H_i/L_i = 0.5,
# L_i = 16 d, spanwise depth L_z = 40 d (periodic), φ_i = 0.58, in a viscous fluid with St = 0.5 and
# r = √(ρ_p/ρ_f) = 1.6 (about 150 µm glass beads in water), released at t = 0 by removing the gate at
# x = L_i. The fluid is the 2D spanwise-averaged VANS (model A) on cells Δx_V = Δy_V = d, with the drag
# (3.1), ξ = 1, and the viscosity (3.9), η_eff/η = 1 + 5/2 φ. We report the runout (X_f − L_i)/L_i, the
# spreading time T95·√(g/H_i), the curves of figure 7(b–c) and the pressure snapshots of figure 8.
#
# Usage: `python demos/immersed_collapse.py [--out DIR] [--quick] [--xi 1] [--viscosity-order 1] [--cfl C]
# [--exchange implicit] [--dimension 3d] [--distributed-dem | --replicated-dem]`;
# `mpiexec -n 2 python demos/immersed_collapse.py` runs it on two ranks; `make demo` runs the default.
#
# The choices the seed leaves open (docs/coupling.md gives the reasons and the sensitivity runs):
# - contact: linear spring–dashpot, e = 0.9, μ_p = 0.5 (glass beads: e ≈ 0.9–0.97 in binary collisions,
#   Foerster et al., Phys. Fluids 6, 1108 (1994); μ_p = 0.5 is a common DEM value for glass-bead
#   packings, e.g. Silbert et al., Phys. Rev. E 64, 051302 (2001)); the stiffness gives an overlap of
#   10⁻³ d under the buoyant weight of the column (rigid-grain limit), Δt_p = t_c/20;
# - fluid step Δt_f = 0.02 √(H_i/g), N_sub = Δt_f/Δt_p DEM steps per fluid step;
# - Gaussian projection kernel of standard deviation d, cut at 3d (the seed's averaging width, §3.1).

import argparse
import json
from pathlib import Path

import numpy as np

from vansfem.coupling.stability import stable_fluid_step
from vansfem.runs.collapse import run_collapse
from vansfem.runs.scene import (
    PHI_DENSE,
    ContactParameters,
    DEMParameters,
    FluidParameters,
    GeometryParameters,
    OutputParameters,
    Scene,
    TimeParameters,
)
from vansfem.vans.closures import DragLaw

parser = argparse.ArgumentParser(description="VANS/DEM immersed granular collapse (seed table 1)")
parser.add_argument("--out", default="output/immersed_collapse", help="output folder")
parser.add_argument("--quick", action="store_true",
                    help="reduced column (L_i/d = 12, L_z = 3 d, to t√(g/H_i) = 1.5) for the tests")
parser.add_argument("--xi", type=float, default=1.0, help="drag exponent ξ of (3.1)")
parser.add_argument("--viscosity-order", type=int, default=1, help="order of (3.2): 1, 2 or 3")
parser.add_argument("--fluid-step", type=float, default=None,
                    help="Δt_f √(g/H_i) (default: 0.02, or 0.9 of the coupling's stability bound if smaller)")
parser.add_argument("--max-overlap", type=float, default=1e-3, help="δ/d under the column weight")
parser.add_argument("--end-time", type=float, default=40.0, help="cap of t√(g/H_i)")
parser.add_argument("--dimension", choices=("2d", "3d"), default="2d",
                    help="2d: spanwise-averaged VANS (the seed's); 3d: VANS periodic in z, as the grains")
parser.add_argument("--cell-depth", type=float, default=10.0, help="Δz_V/d in 3D (the seed's 10)")
parser.add_argument("--distributed-dem", action="store_true",
                    help="dem.distributed = true: each MPI rank integrates the grains of its slab "
                         "(the default on more than one rank)")
parser.add_argument("--replicated-dem", action="store_true",
                    help="dem.distributed = false: every MPI rank integrates every grain")
parser.add_argument("--cfl", type=float, default=None,
                    help="adaptive fluid step with this CFL target (time.cfl; default: the fixed step)")
parser.add_argument("--exchange", choices=("semi-implicit", "implicit"), default="semi-implicit",
                    help="fluid.exchange: the drag exchange (implicit: no 0.25 τ_p bound on Δt_f)")
parser.add_argument("--checkpoint-every", type=float, default=None, metavar="T",
                    help="write OUT/checkpoint.npz every T √(H_i/g); resume with vansfem run --resume OUT")
args = parser.parse_args()

length, depth = (12.0, 3.0) if args.quick else (16.0, 40.0)

# The coupling is stable for Δt_f ≤ 0.25 τ_p, τ_p = ρ_p d²/(18η)(1 − φ)^ξ at the densest φ = 0.64
# (docs/coupling.md): ξ = 1 allows the seed-like 0.02 √(H_i/g), ξ = 3 needs about 0.0037.
probe = Scene(fluid=FluidParameters(model="A", stokes=0.5, density_ratio=1.6), time=TimeParameters())
si = probe.si()
bound = stable_fluid_step(DragLaw("lacaze", xi=args.xi), si.rho_p, si.d, si.eta, PHI_DENSE) / si.time_unit
fluid_step = args.fluid_step if args.fluid_step is not None else min(0.02, 0.9 * bound)
scene = Scene(
    name="immersed-collapse",
    geometry=GeometryParameters(aspect_ratio=0.5, column_length=length, depth=depth,
                                tank_length=3.0, tank_height=0.8),
    contact=ContactParameters(law="linear", max_overlap=args.max_overlap, restitution=0.9,
                              friction=0.5),
    fluid=FluidParameters(model="A", stokes=0.5, density_ratio=1.6, drag_exponent=args.xi,
                          viscosity_order=args.viscosity_order, dimension=args.dimension, cell_size=1.0,
                          cell_depth=args.cell_depth,
                          kernel="gaussian", kernel_width=1.0, exchange=args.exchange),
    time=TimeParameters(end_time=1.5 if args.quick else args.end_time, fluid_step=fluid_step,
                        rest_energy=1e-5, cfl=args.cfl),
    output=OutputParameters(folder=args.out, frames=10 if args.quick else 60),
    dem=DEMParameters(distributed=True if args.distributed_dem else False if args.replicated_dem else None),
)

# ## Run
#
# `run_collapse` prepares (or loads from the cache) the column, builds the DEM, the mesh, the VANS
# solver, the projector and the coupling, solves the initial hydrostatic state, removes the gate and
# runs until the front has moved less than d/10 in one time unit and E_k/E_p⁰ < 10⁻⁵ (as the dry demo), or
# to the end time.
summary = run_collapse(scene, checkpoint_every=args.checkpoint_every)

# ## Checks
#
# The exchange of momentum between the fluid and the grains balances to round-off (the ledger of
# vansfem.coupling.step), the fluid volume is conserved to solver tolerance at every step, the deposit spread
# and every output was written.
out = Path(args.out)
assert summary["exchange_residual"] < 1e-10, summary["exchange_residual"]
assert summary["max_mass_residual"] < 1e-12, summary["max_mass_residual"]
assert summary["runout"] > 0.0, summary["runout"]
assert np.isfinite(summary["T95"]), summary["T95"]
if summary["n_ranks"] == 1 or __import__("mpi4py.MPI").MPI.COMM_WORLD.rank == 0:
    for name in ("summary.json", "timeseries.csv", "collapse.png", "pressure_snapshots.png", "scene.toml",
                 "paraview/particles.pvd"):
        assert (out / name).exists(), name
    assert json.loads((out / "summary.json").read_text())["n_particles"] == summary["n_particles"]
if not args.quick and args.end_time == parser.get_default("end_time"):
    # a shorter --end-time stops the run before rest (the reduced demo of benchmarks/parallel_scaling.py)
    assert summary["status"] == "at rest", summary["status"]
