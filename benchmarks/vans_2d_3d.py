"""The immersed collapse in 2D (spanwise-averaged) and in 3D (VANS periodic in z): front and cost.

Runs ``demos/immersed_collapse.py`` twice, with ``--dimension 2d`` and with ``--dimension 3d``, and prints
one JSON object: for each run the runout, the fluid dofs, the wall time and its split (DEM, projection,
fluid assembly, solve), the CPU time per rank, and the gap of the front X_f(t) and of the height of the
centre of mass Y_g(t) between the two, RMS and max in grain diameters d, over the common span (both
series on the 2D run's record times up to the shorter run's end).

Cases (``--case``):

* ``quick`` (default): the demo's ``--quick`` column (L_i/d = 12, L_z = 3 d, to t√(g/H_i) = 1.5), 3D with
  ``--cell-depth 1`` (three cell layers across the periodic depth), both on one rank.
* ``seed``: the seed's mesoscale case, the demo's default scene (L_i = 16 d, a = 0.5, L_z = 40 d, 5,099
  grains, the 2D run to rest, the 3D one to rest or to ``--end-time``, a cap that also applies to
  a resumed run), 3D with the seed's Δz_V = 10 d (four layers across the periodic
  depth) on ``--ranks`` ranks with a checkpoint every 0.5 √(H_i/g). ``--piece S`` stops the 3D run after
  S s of wall time (SIGTERM: the run writes a checkpoint); the same command again resumes it
  (``vansfem run --resume``), until its summary exists. ``--price N`` first prices one 3D fluid step
  of the seed's mesh (:func:`price`; kept in DIR/price.json,
  reused with ``--reuse``; ``--only-price`` stops there).

``--phi-peaks`` adds the peak projected φ of the column at rest by quadrature degree of the projection
(:func:`phi_peaks`). ``--reuse`` takes finished run folders (a summary.json not "interrupted") instead
of running again; ``--png`` draws X_f(t) and Y_g(t) of the two runs.

Usage: python benchmarks/vans_2d_3d.py [--case quick|seed] [--out DIR] [--ranks N] [--piece S]
       [--end-time T] [--price N] [--only-price] [--phi-peaks] [--reuse] [--write FILE.json]
       [--png FILE.png]
    python benchmarks/vans_2d_3d.py --out output/vans_2d_3d --write docs/figures/vans_2d_3d_quick.json
    nice -n 5 python benchmarks/vans_2d_3d.py --case seed --out output/seed3d --ranks 2 --end-time 5 \
        --price 4 --phi-peaks --piece 2280 --write docs/figures/vans_2d_3d_seed.json \
        --png docs/figures/vans_2d_3d_seed.png

CPU times are those of the child processes (`resource.getrusage`, their start-up included), summed
over the pieces of a resumed run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from dem.diagnostics import load_timeseries  # noqa: E402

DEMO = ROOT / "demos" / "immersed_collapse.py"
CASES = {
    "quick": {"common": ["--quick"], "2d": ["--dimension", "2d"],
              "3d": ["--dimension", "3d", "--cell-depth", "1"]},
    "seed": {"common": [], "2d": ["--dimension", "2d"],
             "3d": ["--dimension", "3d", "--cell-depth", "10", "--checkpoint-every", "0.5"]},
}
CPU_FILE = "cpu_s.json"
"""Per run folder: the CPU and wall seconds of each piece (a resumed run has several) and its ranks."""

# the seed's scene in SI (demos/immersed_collapse.py: d = 150 µm, St = 0.5, r = 1.6; summary.json "si")
SEED_SI = {"d": 1.5e-4, "L_x": 0.0072, "L_y": 0.00192, "L_z": 0.006, "L_i": 0.0024, "H_i": 0.0012,
           "rho_f": 976.562, "eta": 8.82259e-4, "dt": 2.21201e-4}


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _finished(folder: Path) -> bool:
    """Whether the run in ``folder`` has ended (an interrupted run also writes its summary)."""
    path = folder / "summary.json"
    return path.exists() and not json.loads(path.read_text())["status"].startswith("interrupted")


def _run_piece(cmd: list[str], folder: Path, ranks: int, piece: float | None) -> bool:
    """Run ``cmd`` (under mpiexec -n ranks if > 1); log its CPU/wall to folder/cpu_s.json; True if it ended.

    With ``piece``, SIGTERM after that many seconds: the run writes its checkpoint and stops (False).
    """
    if ranks > 1:
        cmd = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(ranks), *cmd]
    c0, w0 = _children_cpu(), time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT)
    try:
        rc = proc.wait(timeout=piece)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)        # mpiexec forwards it to the ranks: checkpoint, then exit
        rc = proc.wait()
    folder.mkdir(parents=True, exist_ok=True)
    log_path = folder / CPU_FILE
    log = json.loads(log_path.read_text()) if log_path.exists() else {"pieces": []}
    log["pieces"].append({"cpu_s": _children_cpu() - c0, "wall_s": time.perf_counter() - w0, "ranks": ranks,
                          "load_average": os.getloadavg()[0], "command": " ".join(cmd)})
    log_path.write_text(json.dumps(log, indent=1) + "\n")
    done = _finished(folder)
    # the demo's own checks may fail after its summary (a run shorter than its first pressure snapshot)
    if rc != 0 and not done and not (folder / "checkpoint.npz").exists():
        raise SystemExit(f"{' '.join(cmd)} failed with exit status {rc} and left no checkpoint")
    return done


def run_case(name: str, case: str, folder: Path, ranks: int, piece: float | None, end_time: float | None,
             reuse: bool) -> bool:
    """Run (or resume, or with ``reuse`` read) one of the two runs; True if its summary exists."""
    if reuse and _finished(folder):
        return True
    cap = end_time if name == "3d" else None
    if (folder / "checkpoint.npz").exists() and not _finished(folder):
        if cap is not None:
            _cap_end_time(folder / "scene.toml", cap)
        cmd = [sys.executable, "-m", "vansfem.runs.cli", "run", "--resume", str(folder), "--no-progress"]
    else:
        extra = [] if cap is None else ["--end-time", str(cap)]
        cmd = [sys.executable, str(DEMO), *CASES[case]["common"], "--out", str(folder), *CASES[case][name],
               *extra]
    return _run_piece(cmd, folder, ranks if name == "3d" else 1, piece if name == "3d" else None)


def _cap_end_time(scene_toml: Path, end_time: float) -> None:
    """Set time.end_time of a run folder's scene before it is resumed (the cap of a run begun with another).

    The cap only says when the run stops (and the spacing of its ParaView frames): the steps up to it are
    those of a run begun with it.
    """
    import re

    text = scene_toml.read_text()
    new, n = re.subn(r"^end_time = .*$", f"end_time = {float(end_time)!r}", text, flags=re.M)
    if n != 1:
        raise SystemExit(f"{scene_toml}: expected one end_time line, found {n}")
    scene_toml.write_text(new)


def _cpu(folder: Path, summary: dict) -> dict:
    """CPU seconds per rank (mean over ranks, all pieces) and the pieces, from cpu_s.json if written."""
    path = folder / CPU_FILE
    if not path.exists():
        return {}
    pieces = json.loads(path.read_text())["pieces"]
    return {"cpu_s_per_rank": sum(p["cpu_s"] / p["ranks"] for p in pieces), "pieces": len(pieces),
            "load_average_at_piece_ends": [round(p["load_average"], 1) for p in pieces]}


STUDY_SPAN = 5.0
"""t√(g/H_i) of the speed–accuracy and parallel studies' runs: the gaps are also given over [0, 5]."""


def _gaps(series: dict, d: float, t_end: float) -> dict:
    s2, s3 = series["2d"], series["3d"]
    keep = s2["t_star"] <= t_end + 1e-12
    t = s2["t_star"][keep]
    out = {"span_t_star": [float(t[0]), float(t[-1])]}
    for key in ("X_f", "Y_g"):
        gap = (np.interp(t, s3["t_star"], s3[key]) - s2[key][keep]) / d
        tag = "front" if key == "X_f" else "Y_g"
        out[f"{tag}_rms_gap_d"] = float(np.sqrt(np.mean(gap**2)))
        out[f"{tag}_max_gap_d"] = float(np.max(np.abs(gap)))
        out[f"{tag}_gap_at_end_d"] = float(gap[-1])
    out["runout_at_end"] = {k: float(np.interp(t_end, series[k]["t_star"], series[k]["runout"]))
                            for k in ("2d", "3d")}
    return out


def compare(series: dict, d: float) -> dict:
    """Front X_f and centre-of-mass height Y_g gaps 3D − 2D over the common span (and [0, 5]), in d."""
    t_end = min(series["2d"]["t_star"][-1], series["3d"]["t_star"][-1])
    out = _gaps(series, d, t_end)
    out["common_span_t_star"] = out.pop("span_t_star")
    out["runout_at_common_end"] = out.pop("runout_at_end")
    if t_end > STUDY_SPAN + 1e-9:
        out[f"to_t{STUDY_SPAN:g}"] = _gaps(series, d, STUDY_SPAN)
    return out


def plot(series: dict, d: float, path: str, title: str) -> None:
    """X_f(t)/d and Y_g(t)/d, 2D and 3D, over the common span, and their gaps 3D − 2D in d."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_end = min(series["2d"]["t_star"][-1], series["3d"]["t_star"][-1])
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, key, label in zip(axes, ("X_f", "Y_g"), ("front $X_f/d$", "centre of mass $Y_g/d$"),
                              strict=False):
        for name, style in (("2d", "-"), ("3d", "--")):
            s = series[name]
            keep = s["t_star"] <= t_end + 1e-12
            ax.plot(s["t_star"][keep], s[key][keep] / d, style,
                    label="2D spanwise-averaged" if name == "2d" else "3D periodic in z")
        ax.set_ylabel(label)
    s2, s3 = series["2d"], series["3d"]
    keep = s2["t_star"] <= t_end + 1e-12
    t = s2["t_star"][keep]
    for key, label in (("X_f", "$X_f$"), ("Y_g", "$Y_g$")):
        axes[2].plot(t, (np.interp(t, s3["t_star"], s3[key]) - s2[key][keep]) / d, label=label)
    axes[2].set_ylabel("3D − 2D [d]")
    axes[2].axhline(0.0, color="0.6", lw=0.5)
    for ax in axes:
        ax.set_xlabel(r"$t\sqrt{g/H_i}$")
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def price_one(config: str, steps: int) -> dict:
    """One configuration of :func:`price`, in this process: dofs, CPU s per step, iterations, peak RSS."""
    import dolfinx_solver  # noqa: F401
    from mpi4py import MPI

    from meshes.collapse import collapse_box_3d
    from vansfem.vans import petsc_options
    from vansfem.vans.boundary import FreeSlip, NoSlip, Pressure
    from vansfem.vans.closures import ViscosityLaw, drag_lacaze
    from vansfem.vans.solver import VANSSolver

    s = SEED_SI
    d = s["d"]
    tm = collapse_box_3d(MPI.COMM_WORLD, s["L_x"], s["L_y"], s["L_z"], d, 10 * d)
    walls = [NoSlip("left"), NoSlip("right"), NoSlip("bottom"), Pressure("top", 0.0)]
    periodic = config == "mumps-periodic"
    if not periodic:   # the same mesh closed in z by free-slip walls: the iterative solver has no P^T A P
        walls += [FreeSlip("back"), FreeSlip("front")]
    solver = ({**petsc_options.named("mumps"), "mat_mumps_icntl_14": 100} if config.startswith("mumps")
              else "iterative")
    v = VANSSolver(tm, walls, rho=s["rho_f"], eta=s["eta"], gravity=(0.0, -9.81, 0.0), model="A",
                   convection="extrapolated", viscosity=ViscosityLaw("series", order=1),
                   particle_element=("DG", 0), solver=solver,
                   periodic=(False, False, True) if periodic else None)

    def phi(x, t):
        # the column φ_i = 0.58 of the seed, its front moving at 0.2 √(gH_i) (a slumping column), edge d
        front = s["L_i"] + 0.2 * np.sqrt(9.81 * s["H_i"]) * t
        return 0.58 * 0.25 * (1 - np.tanh((x[0] - front) / d)) * (1 - np.tanh((x[1] - s["H_i"]) / d))

    v.initialise(eps=lambda x: 1.0 - phi(x, 0.0))
    cpu, its = [], []
    for k in range(steps):
        t = (k + 1) * s["dt"]
        v.set_particle_fields(
            eps=lambda x, t=t: 1.0 - phi(x, t), beta=lambda x, t=t: drag_lacaze(phi(x, t), s["eta"], d, 1.0),
            vp=lambda x, t=t: np.vstack([np.zeros_like(x[0]), -0.01 * phi(x, t), np.zeros_like(x[0])]))
        c0 = time.process_time()
        info = v.step(s["dt"])
        cpu.append(time.process_time() - c0)
        its.append(int(sum(info.linear_iterations)))
    out = {"dofs": v.num_dofs, "first_step_cpu_s": cpu[0], "cpu_s_per_step": float(np.mean(cpu[1:] or cpu)),
           "krylov_iterations": its, "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    v.destroy()
    return out


def price(steps: int) -> dict:
    """Price one 3D fluid step of the seed's mesh (48 × 13 × 4 boxes of d × d × 10 d, 6 tetrahedra each).

    On one rank, each in its own process (its peak RSS alone): MUMPS on the periodic reduction (what the
    collapse runs), and, on the same mesh closed in z by free-slip walls (the periodic reduction is solved
    with a direct solver only, `vansfem.vans.solver.VANSSolver`), MUMPS and the iterative fieldsplit/GAMG
    solver (``petsc_options.named("iterative")``). A column φ = 0.58 slumping at 0.2 √(gH_i), drag (3.1)
    ξ = 1, Δt_f = 0.02 √(H_i/g), ``steps`` steps; the first (factorisation / AMG set-up) apart.
    """
    out = {}
    for config in ("mumps-periodic", "mumps-closed-z", "iterative-closed-z"):
        r = subprocess.run([sys.executable, __file__, "--price-one", config, "--price", str(steps)], cwd=ROOT,
                           check=True, capture_output=True, text=True)
        out[config] = json.loads(r.stdout.strip().splitlines()[-1])
    out["load_average"] = os.getloadavg()[0]
    return out


def phi_peaks(scene_toml: Path) -> dict:
    """Peak projected φ of the seed's column at rest (t = 0), 2D and 3D, by quadrature degree of the weights.

    The DG0 value of a cell is the degree-q rule of the Gaussian kernel sum over the cell: q = 1 samples
    it at the centroid. The 3D cells are Δx_V × Δy_V × Δz_V = d × d × 10 d (six tetrahedra) for a kernel
    of width d, the 2D ones d × d (the kernel sum divided by L_z). Returns, per case, the peak, where
    (in d) and the cells above φ_max = 0.64.
    """
    import dolfinx_solver  # noqa: F401
    from mpi4py import MPI

    from meshes.collapse import collapse_box_2d, collapse_box_3d
    from vansfem.coupling.projection import Projector
    from vansfem.runs.preparation import column_spec, prepare_column_checked
    from vansfem.runs.scene import load_scene

    scene = load_scene(scene_toml)
    si = scene.si()
    d = si.d
    spec, contact = column_spec(scene)
    col = prepare_column_checked(spec, contact, True, log=lambda *a, **k: None)
    x, r = col.state.x, col.state.radius
    out = {}

    def peak(proj, pts):
        rep = proj.project(pts, r).report
        return {"phi_peak": float(rep.phi_peak), "at_d": (np.asarray(rep.phi_peak_location) / d).tolist(),
                "cells_above_0.64": int(rep.n_exceeding)}

    tm2 = collapse_box_2d(MPI.COMM_WORLD, si.L_x, si.L_y, d)
    out["2d_q1"] = peak(Projector(tm2.mesh, kernel="gaussian", width=d, spanwise_depth=si.L_z, space="DG0",
                                  quadrature_degree=1, phi_max=0.64, warn=False), x[:, :2])
    tm3 = collapse_box_3d(MPI.COMM_WORLD, si.L_x, si.L_y, si.L_z, d, scene.fluid.cell_depth * d)
    for q in (1, 2, 3):
        out[f"3d_q{q}"] = peak(Projector(tm3.mesh, kernel="gaussian", width=d, space="DG0",
                                         periodic_lengths=(None, None, si.L_z), quadrature_degree=q,
                                         phi_max=0.64, warn=False), x)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=tuple(CASES), default="quick")
    ap.add_argument("--out", default=None, help="folder of the two runs (default output/vans_2d_3d[_seed])")
    ap.add_argument("--ranks", type=int, default=1, help="MPI ranks of the 3D run")
    ap.add_argument("--piece", type=float, default=None, help="stop the 3D run after this many s (resumable)")
    ap.add_argument("--end-time", type=float, default=None,
                    help="t√(g/H_i) cap of the 3D run (also of one resumed; default: the demo's, to rest); "
                         "the 2D run goes to rest")
    ap.add_argument("--price", type=int, default=None, metavar="N", help="price a seed 3D step, N steps")
    ap.add_argument("--only-price", action="store_true", help="with --price: price and stop (no runs)")
    ap.add_argument("--phi-peaks", action="store_true",
                    help="the peak projected φ at t = 0 by quadrature degree (reads DIR/3d/scene.toml)")
    ap.add_argument("--price-one", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--reuse", action="store_true", help="read the finished runs already in --out")
    ap.add_argument("--write", default=None, help="also write the JSON to this file")
    ap.add_argument("--png", default=None, help="draw X_f(t), Y_g(t) of both runs to this file")
    args = ap.parse_args()
    if args.price_one:
        print(json.dumps(price_one(args.price_one, args.price)))
        return
    if args.ranks < 1 or (args.piece is not None and not args.piece > 0):
        ap.error(f"--ranks = {args.ranks} (allowed >= 1), --piece = {args.piece} (allowed > 0)")
    out = Path(args.out or ("output/vans_2d_3d" if args.case == "quick" else "output/vans_2d_3d_seed"))
    result: dict = {"command": "python benchmarks/vans_2d_3d.py " + " ".join(sys.argv[1:]), "case": args.case}
    price_path = out / "price.json"
    if args.price and not (args.reuse and price_path.exists()):
        out.mkdir(parents=True, exist_ok=True)
        price_path.write_text(json.dumps(price(args.price), indent=1) + "\n")
    if price_path.exists():
        result["price"] = json.loads(price_path.read_text())
    if args.phi_peaks:
        result["phi_peaks_t0"] = phi_peaks(out / "3d" / "scene.toml")
    if args.only_price:
        print(json.dumps(result, indent=1))
        return
    for name in ("2d", "3d"):
        if not run_case(name, args.case, out / name, args.ranks, args.piece, args.end_time, args.reuse):
            print(f"the 3D run stopped after --piece {args.piece} s with a checkpoint in {out / name}: "
                  "run the same command again to continue it", file=sys.stderr)
            raise SystemExit(3)
    series = {}
    for name in ("2d", "3d"):
        folder = out / name
        s = json.loads((folder / "summary.json").read_text())
        series[name] = load_timeseries(folder / "timeseries.csv")
        keys = ("runout", "T95", "status", "t_end_star", "n_particles", "n_fluid_dofs", "fluid_steps",
                "wall_time_s", "timings_s", "n_ranks")
        result[name] = {k: s[k] for k in keys}
        result[name].update(_cpu(folder, s))
        d = s["si"]["d"]
    result.update(compare(series, d))
    # the runs may end at different times (the 2D seed run to rest): cost per fluid step (the same Δt_f),
    # wall and CPU summed over the ranks, and the wall time to the common end (the series' wall_s)
    per_step = {}
    for k in ("2d", "3d"):
        r = result[k]
        cpu = r["cpu_s_per_rank"] * r["n_ranks"] / r["fluid_steps"] if "cpu_s_per_rank" in r else None
        per_step[k] = {"wall_s": r["wall_time_s"] / r["fluid_steps"], "cpu_s_all_ranks": cpu}
    result["per_fluid_step"] = per_step
    result["cost_ratio_3d_over_2d"] = per_step["3d"]["wall_s"] / per_step["2d"]["wall_s"]
    if per_step["2d"]["cpu_s_all_ranks"] and per_step["3d"]["cpu_s_all_ranks"]:
        result["cpu_ratio_3d_over_2d"] = per_step["3d"]["cpu_s_all_ranks"] / per_step["2d"]["cpu_s_all_ranks"]
    t_common = result["common_span_t_star"][1]
    result["wall_s_to_common_end"] = {k: float(np.interp(t_common, series[k]["t_star"], series[k]["wall_s"]))
                                      for k in ("2d", "3d")}
    result["load_average"] = os.getloadavg()[0]
    text = json.dumps(result, indent=1)
    print(text)
    if args.write:
        Path(args.write).write_text(text + "\n")
    if args.png:
        plot(series, d, args.png, f"{args.case} case: 2D spanwise-averaged vs 3D periodic in z")


if __name__ == "__main__":
    main()
