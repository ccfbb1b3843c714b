"""Parallel scaling of the distributed DEM and of the mesoscale demo (issue 13, §3–§4): one JSON object.

Measured:
  dem    the dense bed of benchmarks/dem_throughput.py (a settled 1,000-sphere tile, periodic in x and y,
         tiled to 10⁵ spheres; 10 × 10 tiles, 200 × 200 mm, slabs along x) on 1 and 2 ranks with
         dem.parallel.DistributedSimulation, and on 1 rank with today's serial dem.simulation.Simulation
         (A/B in the same process). dem_speedup_2_ranks = T(serial Simulation) / T(2 ranks); also against
         the distributed code on 1 rank. Per rank: owned and ghost grains, the halo fraction n_ghost/n_own,
         the time per step in the kernels, ghost updates, rebuilds (migration) and reductions.
  demo   `demos/immersed_collapse.py --out DIR` on 1 rank (the replicated DEM, the default), on 2 ranks
         with the distributed DEM (`--distributed-dem`, scene key dem.distributed) and on 2 ranks replicated:
         wall_time_s of its summary.json, demo_speedup_2_ranks = T(1 rank) / T(2 ranks, distributed DEM),
         demo_speedup_2_ranks_replicated = T(1) / T(2, replicated); per run the CPU seconds of all ranks
         (user + sys, mpiexec's children) and the summary's split (timings_s: DEM, projection, fluid
         assembly and solve, interpolation, output), the runout and T95 (rank 0's timings).
Model (§4): the per-rank cost fitted to the measured rows, T_busy = a (n_own + n_ghost) + c (T_busy: the
kernels and the rebuilds, without the ghost updates and reductions), plus the ghost messages and the
reductions of an assumed cluster network (latency α, bandwidth B: stated in the output, not measured here),
projected to 64–1,024 ranks for 10⁶–10⁸ grains in two geometries, with where it breaks.

Usage (the whole measurement, one command, on a quiet machine with ≥ 2 free cores):
  python benchmarks/parallel_scaling.py > scaling.json
  python benchmarks/parallel_scaling.py --quick        # small sizes: tests the script (numbers meaningless)
  python benchmarks/parallel_scaling.py --skip-demo    # the DEM part only
  python benchmarks/parallel_scaling.py --demo-only --demo-end-time 5 --demo-repeat 2   # the demo only,
                                                       # to t√(g/H_i) = 5, the fastest of 2 interleaved rounds
  python benchmarks/parallel_scaling.py --model-only   # the projection with the documented 1-rank cost
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

# an assumed cluster network for the projection (typical InfiniBand HDR figures; not measured here)
NET_LATENCY_S = 2e-6          # α: one point-to-point message [s]
NET_BANDWIDTH_B_PER_S = 1e10  # B [bytes/s]
ALLREDUCE_LEVEL_S = 2e-6      # one level of a tree allreduce of a few doubles [s]
GHOST_BYTES = 9 * 8           # a ghost update: x, v*, ω* (dem/parallel.py)
PHI = 0.58                    # the seed's column solid fraction
N_PER_D3 = PHI / (math.pi / 6.0)   # grains per d³


def _mpiexec() -> str:
    here = Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else "mpiexec"


def _spawn(n: int, args: list[str], timeout: float) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    cmd = [_mpiexec(), "-n", str(n), sys.executable, *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n"
                           f"{proc.stderr[-3000:]}")
    return proc


# ---------------------------------------------------------------------- the DEM worker (under mpiexec)
def dem_worker(tile_file: str, nx: int, ny: int, steps: int, repeat: int) -> None:
    import dem_throughput as bt
    from mpi4py import MPI

    from dem.parallel import DistributedSimulation
    from dem.simulation import Simulation
    from dem.state import ParticleState

    comm = MPI.COMM_WORLD
    with np.load(tile_file) as f:
        tile = ParticleState.from_arrays(f["x"], f["radius"], f["density"])
    st, dom = bt.tiled(tile, nx, ny)
    out: dict = {"ranks": comm.size, "n_particles": st.n, "steps": steps}
    if comm.size == 1:
        ser = Simulation(st.copy(), bt.contact_model(), dom, gravity=bt.GRAVITY, dt=bt.DT)
        ser.step(500)   # the tiles' springs load, as in dem_throughput.py
        best = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            ser.step(steps)
            best = min(best, time.perf_counter() - t0)
        out["serial_s_per_step"] = best / steps
        out["serial_ns_per_particle_step"] = 1e9 * best / (steps * st.n)
        del ser
    st, dom = bt.tiled(tile, nx, ny)
    sim = DistributedSimulation(st, bt.contact_model(), dom, comm=comm, gravity=bt.GRAVITY, dt=bt.DT)
    sim.step(500)
    best = math.inf
    best_timers = None
    for _ in range(repeat):
        for k in sim.timers:
            sim.timers[k] = 0.0
        comm.Barrier()
        t0 = time.perf_counter()
        sim.step(steps)
        comm.Barrier()
        t = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        if t < best:
            best = t
            best_timers = dict(sim.timers)
    rank = {"n_owned": sim.n_owned, "n_ghosts": sim.n_ghosts, "halo_fraction": sim.n_ghosts / sim.n_owned,
            **{f"{k}_s_per_step": v / steps for k, v in best_timers.items()}}
    # busy: the kernels and the rebuilds; the ghost messages and reductions (whose waits hold the other
    # rank's imbalance and, on a shared machine, the scheduler) are modelled apart
    rank["busy_s_per_step"] = (rank["total_s_per_step"] - rank["allreduce_s_per_step"]
                               - rank["ghost_update_s_per_step"])
    rows = comm.gather(rank)
    if comm.rank == 0:
        out["s_per_step"] = best / steps
        out["ns_per_particle_step"] = 1e9 * best / (steps * st.n)
        out["per_rank"] = rows
        print(json.dumps(out))


# ---------------------------------------------------------------------- the driver
def prepare_tile(path: Path, settle_steps: int) -> None:
    import dem_throughput as bt

    tile = bt.periodic_tile(seed=7, settle_steps=settle_steps)
    np.savez(path, x=tile.x, radius=tile.radius, density=tile.density)


def measure_dem(quick: bool, ranks: list[int], tmp: Path) -> dict:
    tile = tmp / "tile.npz"
    prepare_tile(tile, 5_000 if quick else 50_000)
    # the big bed (10⁵ grains; quick: 4·10³) and a small one (fixes the per-step constant of the fit)
    sizes = [(2, 2, 200), (1, 1, 400)] if quick else [(10, 10, 300), (2, 2, 1000)]
    repeat = 1 if quick else 3
    runs = []
    for nx, ny, steps in sizes:
        for p in ranks:
            proc = _spawn(p, [__file__, "--worker", "dem", "--tile", str(tile), "--nx", str(nx), "--ny",
                              str(ny), "--steps", str(steps), "--repeat", str(repeat)], timeout=3600)
            runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    big = [r for r in runs if r["n_particles"] == runs[0]["n_particles"]]
    by_p = {r["ranks"]: r for r in big}
    res: dict = {"runs": runs, "n_particles": big[0]["n_particles"]}
    if 1 in by_p and 2 in by_p:
        res["dem_speedup_2_ranks"] = by_p[1]["serial_s_per_step"] / by_p[2]["s_per_step"]
        res["dem_speedup_2_ranks_vs_distributed_1_rank"] = by_p[1]["s_per_step"] / by_p[2]["s_per_step"]
        res["distributed_1_rank_over_serial"] = by_p[1]["s_per_step"] / by_p[1]["serial_s_per_step"]
        res["halo_fraction_2_ranks"] = [r["halo_fraction"] for r in by_p[2]["per_rank"]]
    return res


def measure_demo(quick: bool, ranks: list[int], tmp: Path, end_time: float | None = None,
                 repeat: int = 1) -> dict:
    import resource

    out: dict = {"end_time": end_time, "quick": quick, "repeat": repeat}
    # the configurations interleaved, `repeat` rounds; each keeps its fastest run (a shared machine's load
    # changes between runs: the fastest is the least disturbed)
    runs = ([(p, False) for p in ranks] + [(p, True) for p in ranks if p > 1]) * max(1, repeat)
    for p, dist in runs:
        key = f"{p}_distributed" if dist else str(p)
        folder = tmp / f"demo_{key}"
        args = [str(ROOT / "demos" / "immersed_collapse.py"), "--out", str(folder)]
        if quick:
            args += ["--quick"]
        if end_time is not None:
            args += ["--end-time", str(end_time)]
        if dist:
            args += ["--distributed-dem"]
        elif p > 1:
            args += ["--replicated-dem"]       # the default on more than one rank is the distributed DEM
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        _spawn(p, args, timeout=7200)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        summary = json.loads((folder / "summary.json").read_text())
        walls = out.get(key, {}).get("wall_times_s", []) + [summary["wall_time_s"]]
        if key in out and out[key]["wall_time_s"] <= summary["wall_time_s"]:
            out[key]["wall_times_s"] = walls
            continue
        out[key] = {"ranks": p, "wall_times_s": walls, "distributed": dist,
                    "wall_time_s": summary["wall_time_s"], "cpu_s_all_ranks": cpu,
                    "timings_s_rank0": summary.get("timings_s"),
                    **{k: summary[k] for k in ("runout", "T95", "fluid_steps", "n_particles", "n_fluid_dofs",
                                               "exchange_residual", "t_end_star", "distributed_dem")
                       if k in summary}}
    if "1" in out and "2_distributed" in out:
        out["demo_speedup_2_ranks"] = out["1"]["wall_time_s"] / out["2_distributed"]["wall_time_s"]
    if "1" in out and "2" in out:
        out["demo_speedup_2_ranks_replicated"] = out["1"]["wall_time_s"] / out["2"]["wall_time_s"]
    return out


def fit_cost(runs: list[dict]) -> dict:
    """T_busy = a (n_own + n_ghost) + c over every rank of every run (least squares)."""
    rows = [(r["n_owned"] + r["n_ghosts"], r["busy_s_per_step"]) for run in runs for r in run["per_rank"]]
    n = np.array([q[0] for q in rows], dtype=float)
    t = np.array([q[1] for q in rows], dtype=float)
    a, c = np.linalg.lstsq(np.stack([n, np.ones_like(n)], 1), t, rcond=None)[0]
    c = max(float(c), 0.0)
    resid = t - (a * n + c)
    ar = [r["allreduce_s_per_step"] for run in runs if run["ranks"] > 1 for r in run["per_rank"]]
    return {"a_s_per_grain_step": float(a), "c_s_per_step": c,
            "fit_rel_rms": float(np.sqrt(np.mean((resid / t) ** 2))),
            "allreduce_s_per_step_measured_2_ranks": float(np.mean(ar)) if ar else None}


def model(fit: dict, halo_d: float = 2.2) -> dict:
    """Weak/strong projection of the slab decomposition (module docstring) and where it breaks."""
    a, c = fit["a_s_per_grain_step"], fit["c_s_per_step"]
    geometries = {
        # the seed's cross-section (H_i = 8 d column height, L_z = 40 d), the bed long in x (a runout)
        "seed_cross_section_long_in_x": lambda n: (n / (N_PER_D3 * 8.0 * 40.0), 8.0 * 40.0),
        # the column scaled in every direction (a = 0.5, L_z = 2.5 L_i), slabs over its deposit ~3 L_i
        "scaled_column_3d": lambda n: _scaled(n),
    }
    out: dict = {"network_assumed": {"latency_s": NET_LATENCY_S, "bandwidth_B_per_s": NET_BANDWIDTH_B_PER_S,
                                     "allreduce_level_s": ALLREDUCE_LEVEL_S},
                 "per_rank_memory": "owned + ghosts only (the initial state may be given per rank)",
                 "halo_width_d": halo_d, "formula": "T = a (N/P + n_ghost) + c + 2 (alpha + 72 n_face / B) "
                 "+ alpha_r ceil(log2 P); n_face = n_d3 A_yz h; efficiency = a N/P / T"}
    for name, geo in geometries.items():
        table = []
        for n_grains in (1e6, 1e7, 1e8):
            length, area = geo(n_grains)
            for p in (64, 128, 256, 512, 1024):
                width = length / p
                n_face = N_PER_D3 * area * halo_d
                n_own = n_grains / p
                t_msg = 2 * (NET_LATENCY_S + GHOST_BYTES * n_face / NET_BANDWIDTH_B_PER_S)
                t = a * (n_own + 2 * n_face) + c + t_msg + ALLREDUCE_LEVEL_S * math.ceil(math.log2(p))
                row = {"grains": n_grains, "ranks": p, "slab_width_d": width, "n_own": n_own,
                       "halo_fraction": 2 * n_face / n_own, "s_per_step": t, "efficiency": a * n_own / t}
                if width < halo_d:
                    row["breaks"] = "slab narrower than the halo (ghosts from beyond the neighbours)"
                elif row["efficiency"] < 0.5:
                    row["breaks"] = "efficiency < 50 % (the halo and the per-step constant dominate)"
                table.append(row)
        out[name] = table
    return out


def _scaled(n: float) -> tuple[float, float]:
    """(L_x, A_yz) [d, d²]: N = n_d3 L_i (a L_i)(2.5 L_i), a = 0.5, gives L_i; the deposit is ~3 L_i long."""
    li = (n / (N_PER_D3 * 0.5 * 2.5)) ** (1.0 / 3.0)
    length = 3.0 * li
    return length, n / N_PER_D3 / length


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes, to test the script")
    ap.add_argument("--skip-demo", action="store_true", help="the DEM part only")
    ap.add_argument("--demo-only", action="store_true", help="the demo part only")
    ap.add_argument("--demo-repeat", type=int, default=1,
                    help="rounds of the demo configurations, interleaved; each keeps its fastest run")
    ap.add_argument("--demo-end-time", type=float, default=None,
                    help="the demo's --end-time t√(g/H_i) (a reduced demo; default: the demo's own)")
    ap.add_argument("--ranks", default="1,2", help="rank counts (default 1,2)")
    ap.add_argument("--model-only", action="store_true",
                    help="the projection alone, with the single-rank cost of docs/dem.md (108 ns per "
                         "particle-step, no per-step constant): the geometric figures (slab width, halo "
                         "fraction, where slabs break) do not depend on it")
    ap.add_argument("--worker", choices=["dem"], help=argparse.SUPPRESS)
    ap.add_argument("--tile", help=argparse.SUPPRESS)
    ap.add_argument("--nx", type=int, default=10, help=argparse.SUPPRESS)
    ap.add_argument("--ny", type=int, default=10, help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, default=300, help=argparse.SUPPRESS)
    ap.add_argument("--repeat", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker == "dem":
        dem_worker(args.tile, args.nx, args.ny, args.steps, args.repeat)
        return 0
    if args.model_only:
        fit = {"a_s_per_grain_step": 108e-9, "c_s_per_step": 0.0}
        json.dump({"cost_fit": fit, "model": model(fit)}, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return 0
    ranks = [int(p) for p in args.ranks.split(",")]
    result: dict = {"quick": args.quick, "cpu_count": os.cpu_count(),
                    "load_average_1min": os.getloadavg()[0]}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_demo:
            demo = measure_demo(args.quick, ranks, Path(tmp), args.demo_end_time, args.demo_repeat)
            result["demo_speedup_2_ranks"] = demo.get("demo_speedup_2_ranks")
            result["demo"] = demo
        if args.demo_only:
            result["wall_s"] = time.perf_counter() - t0
            result["load_average_1min_end"] = os.getloadavg()[0]
            json.dump(result, sys.stdout, indent=1)
            sys.stdout.write("\n")
            return 0
        dem = measure_dem(args.quick, ranks, Path(tmp))
        result["dem_speedup_2_ranks"] = dem.get("dem_speedup_2_ranks")
        result["dem"] = dem
    big = [r for r in dem["runs"] if r["n_particles"] == dem["n_particles"]]
    result["per_rank_cost_ns_per_particle_step"] = {
        str(r["ranks"]): [1e9 * q["busy_s_per_step"] / q["n_owned"] for q in r["per_rank"]] for r in big}
    result["halo_fraction"] = {str(r["ranks"]): [q["halo_fraction"] for q in r["per_rank"]] for r in big}
    fit = fit_cost(dem["runs"])
    result["cost_fit"] = fit
    result["model"] = model(fit)
    result["wall_s"] = time.perf_counter() - t0
    result["load_average_1min_end"] = os.getloadavg()[0]
    json.dump(result, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
