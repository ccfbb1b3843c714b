"""A sphere settling on the axis of a closed cylinder (D = 10 d): the axisymmetric IBM with the monolithic
grain coupling of vansfem.ibm.axisym, against Haberman–Sayre × Schiller–Naumann (docs/ibm.md §5).

Three studies, each a table on stdout and rows of docs/figures/ibm_settling.csv:

- ``drag``: the Stokes drag of a sphere translating on the axis of the closed tube (steady, R_i,
  σ = Δx, Λ = 10³) against Haberman & Sayre's K(0.1) = 1.2633, at several d/Δx;
- ``frame``: the steady Navier–Stokes drag in the frame of the sphere (walls and inflow at U) at
  several Re, against K × (1 + 0.15 Re^0.687): the wall factor combined with the inertial correction;
- ``settle``: the coupled settling from rest, terminal velocity U_h against U_t of the same combination,
  at several d/Δx; the V(t) curves go to docs/figures/ibm_settling.png.

Example: ``python demos/ibm_settling.py --study settle --resolutions 10 20 --re 1.0 --travel 8``.
"""

import argparse
import csv
import json
import os
import time
from pathlib import Path

import dolfinx_solver  # noqa: F401
import numpy as np
from mpi4py import MPI

from vansfem.ibm.axisym import (
    SETTLING_CASE,
    AxisymmetricSphereFlow,
    container_mesh,
    frame_drag,
    haberman_sayre,
    schiller_naumann,
    settling_case,
)
from vansfem.ibm.indicator import InterfaceModel
from vansfem.ibm.validation import observed_order

comm = MPI.COMM_WORLD
ROOT = Path(__file__).resolve().parents[1]


def drag_study(resolutions: list[float]) -> list[dict]:
    c = SETTLING_CASE
    lam = c["d"] / (2 * c["radius"])
    k_ref = haberman_sayre(lam)
    rows = []
    for n in resolutions:
        dx = c["d"] / n
        zc = 0.5 * c["height"]
        tm = container_mesh(comm, c["d"], n, c["radius"], c["height"], (zc - 0.8, zc + 0.8))
        flow = AxisymmetricSphereFlow(tm, 1.0, 1.0, InterfaceModel.ri(dx), 1.0, dx**2 / 1000.0)
        flow.set_sphere(zc, 0.5 * c["d"])
        t0 = time.perf_counter()
        k = -flow.stokes_drag(1.0) / (3 * np.pi)
        rows.append({"study": "drag", "d_over_dx": n, "Re": 0.0, "value": k, "reference": k_ref,
                     "error": k / k_ref - 1, "dofs": flow.num_dofs(), "seconds": time.perf_counter() - t0})
    return rows


def frame_study(resolution: float, reynolds: list[float]) -> list[dict]:
    c = SETTLING_CASE
    lam = c["d"] / (2 * c["radius"])
    dx = c["d"] / resolution
    zc = 10.0
    tm = container_mesh(comm, c["d"], resolution, c["radius"], c["height"], (zc - 0.8, zc + 0.8))
    rows = []
    for re in reynolds:
        t0 = time.perf_counter()
        rho = max(re, 1e-3)                          # d = η = U = 1: Re = ρ; Λ = ρΔx²/(ητ) = 10³
        k, it = frame_drag(tm, c["d"], zc, rho, 1.0, 1.0, InterfaceModel.ri(dx), rho * dx**2 / 1000.0,
                           inertia=re > 0)
        ref = haberman_sayre(lam) * schiller_naumann(re)
        rows.append({"study": "frame", "d_over_dx": resolution, "Re": re, "value": k, "reference": ref,
                     "error": k / ref - 1, "dofs": 0, "seconds": time.perf_counter() - t0, "iterations": it})
    return rows


def settle_study(resolutions: list[float], re: float, travel: float, cfl: float) -> tuple[list[dict], dict]:
    rows, curves = [], {}
    for n in resolutions:
        out = settling_case(comm, n, re, travel, cfl=cfl)
        rows.append({"study": "settle", "d_over_dx": n, "Re": out["Re_ref"], "value": out["U_h"],
                     "reference": out["U_ref"], "error": out["U_h"] / out["U_ref"] - 1, "dofs": out["dofs"],
                     "seconds": out["seconds"], "steps": out["n_steps"], "drift": out["drift"],
                     "residual": out["residual"], "cfl": cfl})
        curves[n] = (out["t"], -out["v"] / out["U_ref"], out["U_ref"])
        if comm.rank == 0:
            print(json.dumps(rows[-1]), flush=True)
    return rows, curves


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", choices=["drag", "frame", "settle", "all"], default="all")
    ap.add_argument("--resolutions", type=float, nargs="+", default=[10, 20])
    ap.add_argument("--re", type=float, default=1.0)
    ap.add_argument("--frame-re", type=float, nargs="+", default=[0.0, 0.1, 0.5, 1.0, 2.0])
    ap.add_argument("--travel", type=float, default=8.0)
    ap.add_argument("--cfl", type=float, default=0.5)
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "ibm_settling"))
    args = ap.parse_args()
    rows: list[dict] = []
    curves: dict = {}
    if args.study in ("drag", "all"):
        rows += drag_study(args.resolutions)
    if args.study in ("frame", "all"):
        rows += frame_study(max(args.resolutions), args.frame_re)
    if args.study in ("settle", "all"):
        r, curves = settle_study(args.resolutions, args.re, args.travel, args.cfl)
        rows += r
    if comm.rank != 0:
        return
    load = os.getloadavg()[0]
    for study in ("drag", "frame", "settle"):
        sel = [r for r in rows if r["study"] == study]
        if not sel:
            continue
        print(f"\n{study} (load {load:.1f}):")
        for r in sel:
            cells = (f"{k}={v:.5g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items())
            print("  " + ", ".join(cells))
        if study != "frame" and len(sel) > 1:
            h = [1.0 / r["d_over_dx"] for r in sel]
            print("  observed order:", np.round(observed_order(h, [r["error"] for r in sel]), 2))
    out = Path(args.out)
    keys = sorted({k for r in rows for k in r})
    with open(out.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in keys})
    if curves:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for n, (t, v, u_ref) in curves.items():
            ax.plot(t * u_ref, v, label=f"d/Δx = {n:g}")
        ax.axhline(1.0, color="k", lw=0.8, ls="--", label="Haberman–Sayre × Schiller–Naumann")
        ax.set_xlabel("distance travelled by the reference sphere, U_t t / d")
        ax.set_ylabel("|V| / U_t")
        ax.set_title(f"sphere settling in a closed cylinder, D = 10 d, Re_t = {args.re:g}")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out.with_suffix(".png"), dpi=120)


if __name__ == "__main__":
    main()
