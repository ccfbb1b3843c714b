"""VANS solver cost per time step vs number of unknowns: assembly and solve, MUMPS vs iterative.

The case is a representative collapse step: closed box (no slip), a dense column ε ≈ 0.42 in the
lower-left quarter with a smooth edge (width 0.05 L), β from (3.1) with ξ = 2, settling grains
⟨v⟩_p = (0, −1 cm/s) in it, gravity, water-like fluid, BDF2 with extrapolated convection.

    python benchmarks/vans_solver.py --quick                  # small sizes, 1 rank
    python benchmarks/vans_solver.py --medium --ranks 1,2     # re-launches itself under mpiexec -n 2
    mpiexec -n 2 python benchmarks/vans_solver.py --quick     # direct parallel run

Prints one JSON document on stdout: per (dim, solver, size) the median assembly and solve time per
step (steps after the first, which also sets up the factorisation/AMG hierarchy), first-step times,
Krylov iterations, dofs/s; plus, per dim, the spread of the iterative iteration counts over the
three largest sizes and the log-log slope of the iterative solve time vs dofs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SIZES = {
    "quick": {2: [32, 64, 128], 3: [6, 9, 12]},
    "medium": {2: [32, 64, 128, 256], 3: [6, 9, 12, 16]},
    "full": {2: [32, 64, 128, 256, 333], 3: [6, 9, 12, 16]},
}


def run_case(dim: int, n: int, solver_name: str, steps: int, dt: float) -> dict:
    import dolfinx_solver  # noqa: F401
    import numpy as np
    from mpi4py import MPI

    from meshes.box import box_mesh
    from vansfem.vans.boundary import NoSlip
    from vansfem.vans.closures import drag_lacaze
    from vansfem.vans.solver import VANSSolver

    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    tm = box_mesh(comm, [n] * dim)
    rho, eta, d = 1000.0, 1e-3, 1e-3
    g = (0.0, -9.81) if dim == 2 else (0.0, -9.81, 0.0)
    names = ["left", "right", "bottom", "top", "back", "front"][: 2 * dim]
    s = VANSSolver(tm, [NoSlip(k) for k in names], rho=rho, eta=eta, gravity=g,
                   convection="extrapolated", solver=solver_name)
    t_setup = time.perf_counter() - t0

    def column(x):
        w = 0.05
        inside = 0.25 * (1 - np.tanh((x[0] - 0.5) / w)) * (1 - np.tanh((x[1] - 0.5) / w))
        return inside

    def phi(x):
        return 0.58 * column(x)

    s.initialise(eps=lambda x: 1.0 - phi(x))
    s.set_particle_fields(
        beta=lambda x: drag_lacaze(phi(x), eta, d, xi=2.0),
        vp=lambda x: np.vstack([np.zeros_like(x[0]), -0.01 * column(x)]
                               + ([np.zeros_like(x[0])] if dim == 3 else [])),
    )
    recs = []
    for _ in range(steps):
        info = s.step(dt)
        recs.append(info)
    dofs = s.num_dofs
    s.destroy()
    later = recs[1:] if len(recs) > 1 else recs
    asm = float(np.median([r.assemble_time for r in later]))
    sol = float(np.median([r.solve_time for r in later]))
    its = [int(sum(r.linear_iterations)) for r in recs]
    return {
        "dim": dim, "n": n, "solver": solver_name, "ranks": comm.size, "dofs": dofs,
        "setup_time": t_setup,
        "first_step": {"assemble": recs[0].assemble_time, "solve": recs[0].solve_time},
        "assemble_per_step": asm, "solve_per_step": sol,
        "krylov_iterations": its,
        "dofs_per_second": dofs / (asm + sol),
        "mass_residual": recs[-1].mass.residual,
    }


def summarise(results: list[dict]) -> dict:
    import numpy as np

    out: dict = {}
    for dim in sorted({r["dim"] for r in results}):
        for ranks in sorted({r["ranks"] for r in results}):
            it = sorted((r for r in results if r["dim"] == dim and r["solver"] == "iterative"
                         and r["ranks"] == ranks), key=lambda r: r["dofs"])
            if len(it) < 2:
                continue
            last = it[-3:]
            its = [float(np.median(r["krylov_iterations"][1:] or r["krylov_iterations"])) for r in last]
            mean = float(np.mean(its))
            slope = float(np.polyfit(np.log([r["dofs"] for r in it]),
                                     np.log([r["solve_per_step"] for r in it]), 1)[0])
            out[f"{dim}d_{ranks}rank"] = {
                "iterations_last3": its,
                "iteration_spread_percent": 100.0 * max(abs(i - mean) for i in its) / mean,
                "iterative_solve_time_slope": slope,
                "bar_iterations_within_20pct": all(abs(i - mean) <= 0.2 * mean for i in its),
                "bar_slope_le_1.15": slope <= 1.15,
            }
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_const", const="quick", dest="size")
    size.add_argument("--medium", action="store_const", const="medium", dest="size")
    size.add_argument("--full", action="store_const", const="full", dest="size")
    ap.add_argument("--dims", default="2,3")
    ap.add_argument("--solvers", default="mumps,iterative")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--ranks", default=None, help="e.g. 1,2: re-launch under mpiexec per rank count")
    ap.add_argument("--sizes2", default=None, help="override 2D n list, e.g. 32,64")
    ap.add_argument("--sizes3", default=None, help="override 3D n list")
    args = ap.parse_args(argv)
    level = args.size or "quick"
    if args.ranks:
        results = []
        for nr in [int(k) for k in args.ranks.split(",")]:
            cmd = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(nr), sys.executable, __file__,
                   f"--{level}", "--dims", args.dims, "--solvers", args.solvers,
                   "--steps", str(args.steps), "--dt", str(args.dt)]
            if args.sizes2:
                cmd += ["--sizes2", args.sizes2]
            if args.sizes3:
                cmd += ["--sizes3", args.sizes3]
            env = dict(os.environ, OMP_NUM_THREADS="1")
            proc = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
            results += json.loads(proc.stdout)["results"]
        print(json.dumps({"level": level, "results": results, "summary": summarise(results)},
                         indent=1))
        return
    from mpi4py import MPI

    sizes = {d: list(v) for d, v in SIZES[level].items()}
    if args.sizes2:
        sizes[2] = [int(k) for k in args.sizes2.split(",")]
    if args.sizes3:
        sizes[3] = [int(k) for k in args.sizes3.split(",")]
    results = []
    for dim in [int(k) for k in args.dims.split(",")]:
        for solver_name in args.solvers.split(","):
            for n in sizes[dim]:
                r = run_case(dim, n, solver_name, args.steps, args.dt)
                results.append(r)
                if MPI.COMM_WORLD.rank == 0:
                    print(f"# {dim}D n={n} {solver_name}: {r['dofs']} dofs, asm {r['assemble_per_step']:.3f}"
                          f" s, solve {r['solve_per_step']:.3f} s, its {r['krylov_iterations']}",
                          file=sys.stderr, flush=True)
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps({"level": level, "results": results, "summary": summarise(results)},
                         indent=1))


if __name__ == "__main__":
    main()
