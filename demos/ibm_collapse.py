# # Immersed granular collapse, microscale (IBM/DEM), reduced
#
# The seed's microscale model (supplement §1: penalised Navier–Stokes (1.1)–(1.3) resolved at a scale
# below the grain, the grains' forces (1.4)–(1.5), soft-sphere DEM) on a column small enough for
# 2 cores: the seed's full case (table 1: L_i/d = 16, L_z = 5 d, d/Δx_I = 20, scenes/ibm_full.toml)
# has ≈ 6·10⁸ dofs and costs ≈ 6·10⁴ core-hours per unit of t√(g/H_i) (docs/ibm.md §10).
#
# Usage: `python demos/ibm_collapse.py [--out DIR] [--quick] [--vans] [--resolution 4] [--forcing direct]
# [--checkpoint-every 1] [--resume DIR]`;
# `mpiexec -n 2 python demos/ibm_collapse.py`. `--vans` runs the mesoscale VANS/DEM (model A, ξ = 1,
# η_eff = η(1 + 5/2 φ), Δx_V = d, 2D) on the very same cut column, for the comparison of docs/ibm.md §10.
#
# Choices (docs/ibm.md §10 gives the cost behind them):
# - column: a = 0.5 (seed), L_i/d = 6 (H_i = 3 d, 43 grains): the smallest column that still has a
#   few grain layers to collapse. dem.packing prepares columns from L_i/d = 8, H_i/d = 6, L_z/d = 3
#   only (φ_i is measured 2 d from every boundary), so the column is cut from the prepared
#   L_i/d = 12, a = 0.5, L_z = 3 d column (vansfem.runs.ibm_collapse: the protocol's cut, applied to x too,
#   then a relaxation with the gate closed). L_z = 3 d periodic (the preparation's minimum; 1–2 d would
#   be cheaper but cannot be prepared). φ_i = 0.58, St = 0.5, r = 1.6 (seed table 1), the contact law
#   of the mesoscale demo (linear, e = 0.9, μ_p = 0.5, overlap 10⁻³ d under the parent column).
# - tank: L_x = 2 L_i (the runout of a = 0.5 is < 1 L_i, figure 7), L_y = 0.8 L_i (seed).
# - fluid: d/Δx = 3 (--resolution; the seed uses 20), uniform tetrahedra, P2–P1, BDF2, periodic z,
#   no-slip walls and floor, traction-free top, the fractional (pressure-correction) scheme of
#   vansfem.ibm.fluid with SOR-preconditioned velocity steps (MUMPS at 10⁵ dofs costs minutes a step).
#   The cost grows as (d/Δx)⁵ at a fixed Λ (cells³ and Δt_f ∝ Δx²): on 2 ranks, 206 s in all at
#   d/Δx = 3 (1.3·10⁵ dofs, 0.99 s per coupled step) and 17.5 min at d/Δx = 4 (3.0·10⁵ dofs, 2.9 s per
#   step; same front to 0.003 L_i), so d/Δx = 3 keeps the demo well inside 30 minutes (docs/ibm.md §10).
# - interface R_o with σ = Δx (σ/d = 1/3): the 2σ transition must span cells (seed: 2σ > O(Δx)), and
#   R_o keeps α = ½ on the contact sphere, where R_i at this σ would leave a solid core of radius
#   R − 2σ < 0 (not allowed). The price: V^α is 1.25 grain volumes (docs/ibm.md §1, 1 + 12 s²(1 − 8/π²)),
#   a fuzzy, larger hydrodynamic grain.
# - penalty: τ = Δt_f (seed (1.3), the conservative coupling of docs/ibm.md §4) with Λ = ρΔx²/(ητ) = 10:
#   Δt_f = ρΔx²/(10η) = 0.041 √(H_i/g). Λ = 10 is the penalty whose R_o drag is within a few % on the
#   2D array at coarse resolution (docs/ibm.md §5); a larger Λ needs a proportionally smaller Δt_f
#   (τ = Δt_f) and would not fit 30 minutes.
# - DEM sub-steps: Δt_DEM = t_c/20, shortened so that N_sub steps fill Δt_f.

import argparse
import json
from pathlib import Path

import numpy as np

from vansfem.coupling.stability import stable_fluid_step
from vansfem.runs.ibm_collapse import run_ibm_collapse
from vansfem.runs.scene import (
    PHI_DENSE,
    ContactParameters,
    FluidParameters,
    GeometryParameters,
    OutputParameters,
    Scene,
    TimeParameters,
)
from vansfem.vans.closures import DragLaw

parser = argparse.ArgumentParser(description="IBM/DEM reduced immersed granular collapse")
parser.add_argument("--out", default="output/ibm_collapse", help="output folder")
parser.add_argument("--quick", action="store_true",
                    help="tiny column (L_i/d = 4, d/dx = 2, 6 fluid steps) for the tests")
parser.add_argument("--vans", action="store_true", help="VANS/DEM on the same cut column instead")
parser.add_argument("--resolution", type=float, default=None, help="d/dx (default 3; quick 2)")
parser.add_argument("--penalty-number", type=float, default=10.0, help="Lambda = rho dx^2/(eta dt_f)")
parser.add_argument("--interface", default="Ro", help="Ro or Ri")
parser.add_argument("--scheme", default="fractional", help="monolithic or fractional")
parser.add_argument("--end-time", type=float, default=8.0, help="cap of t sqrt(g/H_i)")
parser.add_argument("--max-steps", type=int, default=None, help="cap of fluid steps")
parser.add_argument("--forcing", default="penalty", choices=("penalty", "direct"),
                    help="penalty (tau = dt_f, Lambda sets dt_f) or direct (fractional; dt_f = the CFL step)")
parser.add_argument("--forcing-iterations", type=int, default=3,
                    help="direct forcing: forced solves per step")
parser.add_argument("--checkpoint-every", type=float, default=None,
                    help="write checkpoint.npz every this many sqrt(H_i/g) (resume with --resume DIR)")
parser.add_argument("--resume", default=None, help="continue the checkpointed run in this folder")
args = parser.parse_args()

if args.quick:
    length, resolution, max_steps, scheme = 4.0, args.resolution or 2.0, args.max_steps or 6, "monolithic"
    if args.forcing == "direct":
        scheme = "fractional"          # the direct forcing acts on the fractional step's prediction
else:
    length, resolution, max_steps, scheme = 6.0, args.resolution or 3.0, args.max_steps, args.scheme
sigma_over_d = 0.25 if args.quick else 1.0 / resolution     # σ = Δx (quick: 2σ = Δx)
geometry = GeometryParameters(aspect_ratio=0.5, column_length=length, depth=3.0, tank_length=2.0,
                              tank_height=0.8)
contact = ContactParameters(law="linear", max_overlap=1e-3, restitution=0.9, friction=0.5)
if args.vans:
    fluid = FluidParameters(model="A", stokes=0.5, density_ratio=1.6, drag_exponent=1.0, viscosity_order=1,
                            dimension="2d", cell_size=1.0, kernel="gaussian", kernel_width=1.0)
    # the IBM run's fluid step, or 0.9 of the VANS coupling bound 0.25 τ_p(φ = 0.64) if smaller
    # (docs/coupling.md), as demos/immersed_collapse.py
    probe = Scene(geometry=geometry, fluid=FluidParameters(
        model="ibm", stokes=0.5, density_ratio=1.6, resolution=resolution, interface=args.interface,
        sigma_over_d=sigma_over_d, penalty_number=args.penalty_number))
    psi = probe.si()
    bound = stable_fluid_step(DragLaw("lacaze", xi=1.0), psi.rho_p, psi.d, psi.eta, PHI_DENSE) / psi.time_unit
    fluid_step = min(psi.dt_fluid / psi.time_unit, 0.9 * bound)
else:
    direct = args.forcing == "direct"
    fluid = FluidParameters(model="ibm", stokes=0.5, density_ratio=1.6, inertia=True, resolution=resolution,
                            interface=args.interface, sigma_over_d=sigma_over_d,
                            penalty_number=None if direct else args.penalty_number, scheme=scheme,
                            forcing=args.forcing, forcing_iterations=args.forcing_iterations)
    fluid_step = 0.02                              # not used: Λ (penalty) or the CFL step (direct) sets Δt_f
scene = Scene(name="ibm-collapse-reduced" if not args.vans else "vans-collapse-reduced",
              geometry=geometry, contact=contact, fluid=fluid,
              time=TimeParameters(end_time=args.end_time, fluid_step=fluid_step, rest_energy=1e-5),
              output=OutputParameters(folder=args.out, frames=3 if args.quick else 8))

# ## Run
summary = run_ibm_collapse(scene, args.out, fluid_model="vans" if args.vans else "ibm", max_steps=max_steps,
                           snapshot_times=() if args.quick else (0.5, 1.0, 2.0, 4.0),
                           checkpoint_every=args.checkpoint_every, resume=args.resume)

# ## Checks
# Finite to the end; before the release, the walls (floor, and by friction the back wall and the gate)
# carry the buoyant weight of the grains, which the DEM only sees through the IBM force F_j of (1.4)
# (the DEM applies the full weight m g; F_j carries −ρV^α g): wall load / Σ(m − ρV^α) g = 1 to the rest
# state's contact fluctuation.
out = Path(args.out)
assert np.isfinite(summary["runout"]) and np.isfinite(summary["final_positions_sum"]), summary["status"]
assert not summary["status"].startswith("unstable"), summary["status"]
if not args.vans:
    load = summary["rest_load"]
    ratio = load["wall_load"] / load["buoyant_weight"]
    print(f"wall load / buoyant weight = {ratio:.5f}; hydrodynamic force / buoyancy = "
          f"{load['hydro_force_y'] / load['buoyancy']:.5f}")
    assert abs(ratio - 1) < 0.05, ratio
if summary["n_ranks"] == 1 or __import__("mpi4py.MPI").MPI.COMM_WORLD.rank == 0:
    for name in ("summary.json", "timeseries.csv", "collapse.png", "scene.toml", "paraview/particles.pvd"):
        assert (out / name).exists(), name
    assert json.loads((out / "summary.json").read_text())["n_particles"] == summary["n_particles"]
