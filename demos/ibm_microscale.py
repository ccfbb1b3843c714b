# # The microscale reference, reduced: IBM/DEM collapse against VANS/DEM at ξ = 1, 2, 3 (issue 11 items 5, 7)
#
# One command makes the reduced resolved collapse, the three VANS/DEM runs of the very same scene and
# docs/figures/microscale_summary.json with figures 3 (grain-centre trajectories, dots every
# t√(g/H_i) ≈ 1), 4 (X_g, Y_g, X_f) and 7 (X_f, X_g, Y_g, E_p, E_k, E_rot, IBM vs ξ = 1, 2, 3; one PNG,
# one CSV table). Figure 5b (T95 against φ_solid|i/φ_i) needs more than one (R, σ) couple and is not made.
#
# Usage:
#   python demos/ibm_microscale.py [--resolution 3] [--forcing direct] [--end-time 20] [--out DIR]
#   mpiexec -n 2 python demos/ibm_microscale.py ...   (the IBM run on 2 ranks; the VANS runs on rank 0's
#   share of the same communicator)
#   python demos/ibm_microscale.py --measure 3 --resolution 4   (only 3 fluid steps: the cost per step)
# The IBM run writes checkpoint.npz every --checkpoint-every √(H_i/g); a second call continues it (resume)
# and then makes the VANS runs and the summary; --summary-only remakes the JSON and the figures.
#
# Scene (docs/ibm.md §12): a = 0.5, L_i/d = 8 (H_i = 4 d, cut from the prepared L_i/d = 12 column),
# L_z = 3 d periodic, tank 2 L_i × 0.8 L_i, St = 0.5, r = 1.6, R_o, σ = Δx/2 (the smallest σ with 2σ ≥ Δx,
# nearest the seed's σ/d = 0.065 that a coarse mesh allows), the contact law of demos/ibm_collapse.py.

import argparse
import csv
import json
import math
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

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
    ibm_cost,
)
from vansfem.vans.closures import DragLaw

ROOT = Path(__file__).resolve().parents[1]
XIS = (1, 2, 3)

parser = argparse.ArgumentParser(description="reduced IBM/DEM collapse against VANS/DEM at xi = 1, 2, 3")
parser.add_argument("--out", default="output/ibm_microscale", help="output folder (ibm/, vans_xi*/)")
parser.add_argument("--figures", default=str(ROOT / "docs" / "figures"), help="folder of the JSON/figures")
parser.add_argument("--resolution", type=float, default=3.0, help="d/dx_eff = d/h (h the P2-P1 cell)")
parser.add_argument("--column-length", type=float, default=8.0, help="L_i/d (>= 8 in issue 11)")
parser.add_argument("--sigma-over-d", type=float, default=None, help="sigma/d (default dx/2: 2 sigma = dx)")
parser.add_argument("--interface", default="Ro", help="Ro or Ri")
parser.add_argument("--forcing", default="direct", choices=("direct", "penalty"))
parser.add_argument("--penalty-number", type=float, default=10.0, help="penalty forcing: Lambda")
parser.add_argument("--forcing-iterations", type=int, default=3, help="direct forcing: solves per step")
parser.add_argument("--end-time", type=float, default=20.0, help="cap of t sqrt(g/H_i)")
parser.add_argument("--checkpoint-every", type=float, default=0.5, help="sqrt(H_i/g) between checkpoints")
parser.add_argument("--measure", type=int, default=0, help="only this many fluid steps: the cost per step")
parser.add_argument("--summary-only", action="store_true", help="remake the JSON and figures")
parser.add_argument("--warmup-steps", type=int, default=None,
                    help="most fluid steps with the gate closed (default: the runner's 10; --measure: 1)")
args = parser.parse_args()
comm = MPI.COMM_WORLD
out = Path(args.out)
sigma_over_d = args.sigma_over_d or 0.5 / args.resolution
geometry = GeometryParameters(aspect_ratio=0.5, column_length=args.column_length, depth=3.0, tank_length=2.0,
                              tank_height=0.8)
contact = ContactParameters(law="linear", max_overlap=1e-3, restitution=0.9, friction=0.5)
direct = args.forcing == "direct"
ibm_fluid = FluidParameters(model="ibm", stokes=0.5, density_ratio=1.6, inertia=True,
                            resolution=args.resolution, interface=args.interface, sigma_over_d=sigma_over_d,
                            penalty_number=None if direct else args.penalty_number, scheme="fractional",
                            forcing=args.forcing, forcing_iterations=args.forcing_iterations)
frames = int(math.ceil(args.end_time))                       # a particle frame every t√(g/H_i) ≈ 1
ibm_scene = Scene(name="ibm-microscale-reduced", geometry=geometry, contact=contact, fluid=ibm_fluid,
                  time=TimeParameters(end_time=args.end_time, fluid_step=0.02, rest_energy=1e-5),
                  output=OutputParameters(folder=str(out / "ibm"), frames=frames))
si = ibm_scene.si()


def vans_scene(xi: float) -> Scene:
    """The same scene with VANS/DEM (model A, (3.1) with ξ, η_eff first order, Δx_V = d, 2D)."""
    fluid = FluidParameters(model="A", stokes=0.5, density_ratio=1.6, drag_exponent=float(xi),
                            viscosity_order=1, dimension="2d", cell_size=1.0, kernel="gaussian",
                            kernel_width=1.0)
    # the IBM run's fluid step, or 0.9 of the VANS coupling bound 0.25 τ_p(φ = 0.64) if smaller
    bound = stable_fluid_step(DragLaw("lacaze", xi=float(xi)), si.rho_p, si.d, si.eta, PHI_DENSE)
    step = min(si.dt_fluid, 0.9 * bound) / si.time_unit
    return Scene(name=f"vans-microscale-xi{xi}", geometry=geometry, contact=contact, fluid=fluid,
                 time=TimeParameters(end_time=args.end_time, fluid_step=step, rest_energy=1e-5),
                 output=OutputParameters(folder=str(out / f"vans_xi{xi}"), frames=frames))


def finished(folder: Path) -> bool:
    s = folder / "summary.json"
    return s.exists() and not (folder / "checkpoint.npz").exists() and "status" in json.loads(s.read_text())


# ## Cost per fluid step at this size
if args.measure:
    t0 = time.perf_counter()
    folder = out / f"measure_{args.forcing}_{args.resolution:g}"
    s = run_ibm_collapse(ibm_scene, folder,
                         max_steps=args.measure, warmup_steps=args.warmup_steps or 1, snapshot_times=(),
                         progress=False)
    if comm.rank == 0:
        keys = ("n_fluid_dofs", "cells", "n_sub", "dt_fluid", "penalty_number", "forcing",
                "seconds_per_fluid_step", "interior_slip_median", "n_particles", "rest_load")
        rec = {k: s.get(k) for k in keys}
        # the last step's wall time: the earlier ones include the BDF1 and BDF2 set-ups (direct forcing:
        # the constant velocity operator and its GAMG hierarchy), made once per run
        from dem.diagnostics import load_timeseries

        wall = load_timeseries(folder / "timeseries.csv")["wall_s"]
        rec.update(resolution=args.resolution, n_ranks=comm.size, steps_timed=args.measure + 1,
                   last_step_s=float(wall[-1] - wall[-2]), steps_per_unit=si.time_unit / si.dt_fluid,
                   wall_s=time.perf_counter() - t0)
        print("MEASURE " + json.dumps(rec))
    raise SystemExit(0)

# ## The IBM/DEM run (checkpointed, resumable), then VANS/DEM at ξ = 1, 2, 3 on the same cut column
ibm_out = out / "ibm"
if not args.summary_only and not finished(ibm_out):
    resume = ibm_out if (ibm_out / "checkpoint.npz").exists() else None
    run_ibm_collapse(ibm_scene, ibm_out, checkpoint_every=args.checkpoint_every, resume=resume,
                     snapshot_times=(0.5, 1.0, 2.0, 4.0), warmup_steps=args.warmup_steps or 10)
    if (ibm_out / "checkpoint.npz").exists() and comm.rank == 0:
        # the run ended (at rest or at the cap): the checkpoint is no longer needed for a resume
        (ibm_out / "checkpoint.npz").unlink()
    comm.barrier()
if not args.summary_only:
    for xi in XIS:
        if not finished(out / f"vans_xi{xi}"):
            run_ibm_collapse(vans_scene(xi), out / f"vans_xi{xi}", fluid_model="vans", snapshot_times=(),
                             progress=False)
if comm.rank != 0:
    raise SystemExit(0)

# ## Summary (docs/figures/microscale_summary.json) and figures 3, 4, 7
from dem.diagnostics import load_timeseries  # noqa: E402
from dem.output import read_pvd, read_vtp  # noqa: E402

ibm_sum = json.loads((ibm_out / "summary.json").read_text())
ibm_ts = load_timeseries(ibm_out / "timeseries.csv")
vans = {xi: load_timeseries(out / f"vans_xi{xi}" / "timeseries.csv") for xi in XIS}
vans_sum = {xi: json.loads((out / f"vans_xi{xi}" / "summary.json").read_text()) for xi in XIS}
d, L_i, H_i = si.d, si.L_i, si.H_i


def front_gap(ts_v) -> float:
    """RMS of X_f^IBM(t) − X_f^VANS(t) over the common times, in d (VANS interpolated on the IBM records)."""
    t_i, t_v = ibm_ts["t_star"], ts_v["t_star"]
    keep = (t_i >= 0) & (t_i <= t_v[-1])
    gap = ibm_ts["X_f"][keep] - np.interp(t_i[keep], t_v, ts_v["X_f"])
    return float(np.sqrt(np.mean(gap**2)) / d)


gaps = {str(xi): front_gap(vans[xi]) for xi in XIS}
status = ibm_sum["status"]
if status != "at rest":
    ek = float(ibm_ts["ek_star"][-1])
    status = (f"{status}; E_k/E_p0 = {ek:.2g} at t sqrt(g/H_i) = {ibm_ts['t_star'][-1]:.3g} against the rest "
              f"threshold {ibm_scene.time.rest_energy:g}")
full = ibm_cost(__import__("vansfem.runs.scene", fromlist=["load_scene"]).load_scene(
    ROOT / "scenes" / "ibm_full.toml"))
summary = {
    "d_over_dx_eff": args.resolution, "dx_convention": "d/h, h the P2-P1 cell edge (docs/ibm.md §6)",
    "n_grains": int(ibm_sum["n_particles"]), "status": status, "T95": ibm_sum["T95"],
    "runout": ibm_sum["runout"],
    "wall_time_s": ibm_sum["wall_time_s"], "n_ranks": ibm_sum["n_ranks"], "interface": args.interface,
    "sigma_over_d": sigma_over_d, "forcing": args.forcing, "forcing_iterations": args.forcing_iterations
    if direct else None, "column_length_over_d": args.column_length, "depth_over_d": 3.0,
    "n_fluid_dofs": ibm_sum["n_fluid_dofs"], "fluid_steps": ibm_sum["fluid_steps"],
    "seconds_per_fluid_step": ibm_sum["seconds_per_fluid_step"], "dt_fluid_star": si.dt_fluid / si.time_unit,
    "interior_slip_median": ibm_sum.get("interior_slip_median"),
    "vans_front_gap_d": gaps, "best_xi": min(gaps, key=gaps.get),
    "vans": {str(xi): {"status": vans_sum[xi]["status"], "T95": vans_sum[xi]["T95"],
                       "runout": vans_sum[xi]["runout"]} for xi in XIS},
    "full_case_core_hours": full["core_hours"],
    "command": "python demos/ibm_microscale.py " + " ".join(
        f"--{k} {v}" for k, v in (("resolution", args.resolution), ("forcing", args.forcing),
                                  ("end-time", args.end_time))),
}
figs = Path(args.figures)
figs.mkdir(parents=True, exist_ok=True)
(figs / "microscale_summary.json").write_text(json.dumps(summary, indent=2) + "\n")

# figure 7 table: the six quantities at t√(g/H_i) = 1, 2, 4, 8, 12, … (IBM and ξ = 1, 2, 3)
cols = [("xg_star", "(X_g - X_g0)/L_i"), ("yg_star", "(Y_g - Y_g0)/H_i"), ("runout", "(X_f - L_i)/L_i"),
        ("ep_star", "E_p/E_p0"), ("ek_star", "E_k/E_p0"), ("erot_star", "E_rot/E_p0")]
times = [t for t in (0.5, 1, 2, 4, 6, 8, 12, 16, 20, 30) if t <= ibm_ts["t_star"][-1] + 1e-9]
with open(figs / "microscale_fig7.csv", "w", newline="") as fh:
    w = csv.writer(fh)
    w.writerow(["t_star", "run", *[c[0] for c in cols]])
    for t in times:
        for name, ts in (("ibm", ibm_ts), *((f"vans_xi{xi}", vans[xi]) for xi in XIS)):
            w.writerow([t, name, *[f"{np.interp(t, ts['t_star'], ts[c]):.5g}" for c, _ in cols]])

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), sharex=True)
for ax, (c, label) in zip(axes.flat, cols, strict=True):
    ax.plot(ibm_ts["t_star"], ibm_ts[c], "k-", lw=2, label=f"IBM/DEM d/Δx = {args.resolution:g}")
    for xi, style in zip(XIS, ("C0--", "C1-.", "C2:"), strict=True):
        ax.plot(vans[xi]["t_star"], vans[xi][c], style, label=f"VANS/DEM ξ = {xi}")
    ax.set_ylabel(label)
    if c in ("ek_star", "erot_star"):
        ax.set_yscale("log")
for ax in axes[1]:
    ax.set_xlabel("t √(g/H_i)")
axes[0, 0].legend(fontsize=8)
fig.suptitle(f"figure 7 (reduced): {summary['n_grains']} grains, L_i = {args.column_length:g} d, "
             f"{args.forcing} forcing, {args.interface} σ/d = {sigma_over_d:.3g}")
fig.tight_layout()
fig.savefig(figs / "microscale_fig7.png", dpi=110)
plt.close(fig)

# figure 4: X_g, Y_g, X_f of the IBM run (normalised as the seed)
fig, ax = plt.subplots(figsize=(6, 4))
for c, label, style in (("xg_star", "(X_g − X_g0)/L_i", "C0-"), ("yg_star", "(Y_g − Y_g0)/H_i", "C1-"),
                        ("runout", "(X_f − L_i)/L_i", "C2-")):
    ax.plot(ibm_ts["t_star"], ibm_ts[c], style, label=label)
ax.axvline(ibm_sum["T95"], color="0.5", ls=":", label="T95")
ax.set_xlabel("t √(g/H_i)")
ax.legend()
ax.set_title(f"figure 4 (reduced IBM/DEM, {args.interface}, σ/d = {sigma_over_d:.3g})")
fig.tight_layout()
fig.savefig(figs / "microscale_fig4.png", dpi=110)
plt.close(fig)

# figure 3: grain-centre trajectories in the (x, y) plane, a dot at every particle frame (t√(g/H_i) ≈ 1)
entries = read_pvd(ibm_out / "paraview" / "particles.pvd")
pts = np.array([read_vtp(f)["Points"][:, :2] for _, f in entries])       # (frames, N, 2)
fig, ax = plt.subplots(figsize=(8, 3.5))
for j in range(pts.shape[1]):
    ax.plot(pts[:, j, 0] / L_i, pts[:, j, 1] / H_i, "-", color="0.6", lw=0.6)
    ax.plot(pts[:, j, 0] / L_i, pts[:, j, 1] / H_i, ".", color="C3", ms=2)
ax.set_xlabel("x / L_i")
ax.set_ylabel("y / H_i")
ax.set_aspect(L_i / H_i)
ax.set_title(f"figure 3 (reduced IBM/DEM): grain centres, dots every t√(g/H_i) ≈ "
             f"{(entries[-1][0] - entries[0][0]) / si.time_unit / max(len(entries) - 1, 1):.2g}")
fig.tight_layout()
fig.savefig(figs / "microscale_fig3.png", dpi=110)
plt.close(fig)
print(json.dumps(summary, indent=2))
