"""Interleaved A/B timing of the DEM step: this checkout's ``dem/`` against ``dem/`` at another git revision.

On a shared machine two separate runs of benchmarks/dem_throughput.py differ by ±20 % from the load alone.
Here both versions run in one process on the same scene (settled-bed-1000 of dem_throughput.py, phase B:
the bed settled for 50,000 steps), and their timings alternate, step(steps) by step(steps), so that both
see the same load; the minimum over the repeats is the least disturbed figure. It also reports whether
the two versions stay bit-identical (max |x_A − x_B|).

With ``--edits`` it times instead a ``step(1)`` call after an edit of one grain's position (what a
caller that moves grains between calls pays: re-check, rebuild, forces), in µs per call.

Usage:
  python benchmarks/dem_ab.py --base HEAD~1 [--repeat 80] [--steps 2000]
  python benchmarks/dem_ab.py --base HEAD~1 --edits [--repeat 400]
"""

from __future__ import annotations

import argparse
import importlib
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import dem_throughput as bench  # noqa: E402
import numba  # noqa: E402


def base_package(rev: str, folder: Path) -> str:
    """Extract dem/ at ``rev`` into ``folder``/dem_base (its modules import each other relatively)."""
    archive = subprocess.run(["git", "archive", rev, "dem"], cwd=ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    shutil.move(str(folder / "dem"), str(folder / "dem_base"))
    sys.path.insert(0, str(folder))
    return "dem_base"


def scene(package: str):
    sim_mod = importlib.import_module(f"{package}.simulation")
    contact = importlib.import_module(f"{package}.contact")
    state = importlib.import_module(f"{package}.state")
    walls = importlib.import_module(f"{package}.walls")
    x = bench.random_placement(bench.N_BED, bench.REGION[0], bench.REGION[1], bench.RADIUS, 2024)
    st = state.ParticleState.from_arrays(x, bench.RADIUS, bench.DENSITY)
    cm = contact.ContactModel(law="linear", stiffness_normal=1e4, stiffness_tangential=5e3, restitution=0.9,
                              friction=0.5)
    return sim_mod.Simulation(st, cm, walls.Domain.box((0, 0, 0), bench.BOX), gravity=bench.GRAVITY,
                              dt=bench.DT)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--base", required=True, help="git revision of the baseline dem/")
    ap.add_argument("--repeat", type=int, default=80)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--edits", action="store_true", help="time step(1) after an edit of state.x")
    args = ap.parse_args(argv)
    numba.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        sims = {"base": scene(base_package(args.base, Path(tmp))), "this": scene("dem")}
        for sim in sims.values():
            sim.step(3)
            sim.step(50_000)
        cost = {k: [] for k in sims}
        for _ in range(args.repeat):
            for k, sim in sims.items():
                if args.edits:
                    sim.state.x[10, 0] += 1e-12
                    c0 = time.perf_counter()
                    sim.step(1)
                    cost[k].append(1e6 * (time.perf_counter() - c0))
                    continue
                c0 = time.process_time()
                sim.step(args.steps)
                cost[k].append(1e9 * (time.process_time() - c0) / (args.steps * sim.n_particles))
        unit = "us_per_edited_step_call_wall" if args.edits else "ns_per_particle_step_cpu"
        out = {"base": args.base, "repeat": args.repeat, "steps": 1 if args.edits else args.steps,
               "contacts": sims["this"].contacts(),
               "max_abs_dx_m": float(np.abs(sims["base"].state.x - sims["this"].state.x).max())}
        for k, c in cost.items():
            out[f"{k}_{unit}_min"] = float(np.min(c))
            out[f"{k}_{unit}_median"] = float(np.median(c))
        out["change_min"] = out[f"this_{unit}_min"] / out[f"base_{unit}_min"] - 1
        out["change_median"] = out[f"this_{unit}_median"] / out[f"base_{unit}_median"] - 1
    json.dump(out, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
