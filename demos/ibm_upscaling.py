"""Drag upscaled from fixed random arrays of spheres (seed §3.1, Appendix A, figures 6 and 10).

Each case: a periodic cube of side L = box·d with N non-overlapping random spheres
(`vansfem.ibm.validation.random_sphere_packing`: seeded uniform centres relaxed until no pair overlaps),
steady penalised Stokes driven by the mean pressure gradient G = e_x (`random_array`: uniform
tetrahedral mesh, σ = Δx, Λ = ρΔx²/(ητ) = 10³, R_i and R_o, ρ = η = d = 1). Extracted:

- box averages: the whole force per grain F_D = −∫ f_j dV (= G|Ω|/N exactly, which includes the
  mean-pressure-gradient force V_p G), the drag F_d = (1 − φ) F_D without it, ⟨u⟩_f, and
  |nF_d| d²/(η|Δ|) (Δ = −⟨u⟩_f) against (3.1) and against van der Hoef, Beetstra & Kuipers (2005)
  in the seed's normalisation 18φ(1 − φ)F (docs/ibm.md §7 has the derivation);
- Gaussian local averages (std d, cut 3d, z-invariant, periodic window) at a k × k grid of centres:
  local φ (by grain centres, nominal volumes) against local drag n F_d = n F_D − φ G — the raw data of
  figure 10 — and Appendix A's sliding-window means of them (figure 6a);
- ξ of (3.1) fitted with `fit_xi` (± standard error), closures compared with `compare_closure`;
- the simple cubic array at the same d/Δx on the same kind of mesh against Zick & Homsy (1982): the
  accuracy of the solver at this resolution, the context for the random-array numbers.

η_eff of (3.7): fixed grains in a pressure-driven flow have no meaningful one, so figures 6b/10b use
torque-free spheres in plane Couette cells (`sheared_sphere`: one sphere per cell, walls in y, periodic
in x and z, the spin from the linearity of Stokes in ω), with the seed's window at the cell centre —
a confined, ordered cell, not the random suspension of free grains behind (3.2); the captions say so.
Writes also ibm_viscosity_vs_phi.csv.

Writes (to --out, default docs/figures): ibm_drag_vs_phi.{csv,png}, ibm_drag_local.csv,
ibm_upscaling_summary.json, ibm_fig6.png, ibm_fig10.png. Sizes: ``--size small`` (one case, seconds,
for the test), ``--size full`` (the study: 5 φ × 6 seeds R_i and × 3 seeds R_o at d/Δx = 4, L = 3d, a
d/Δx = 5 check in a 2.4d box, d/Δx = 14/3 on two of the same packings, the SC arrays and 9 Couette
cells; with ``--isolate`` each case in its own process; ≈ 1 h on 2 busy cores, where the results in
docs/figures were produced in parts with ``--part``, ``--add-seeds`` and ``--replot``).
Per case the CSV records dofs, solve time and the case process's peak resident memory.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SIZES = {
    "small": {"phis": (0.2,), "seeds": {"Ro": (0,)}, "interfaces": ("Ro",), "d_over_dx": 3.0, "box": 2.25,
              "centres": 3, "check": (), "sc": ()},
    "full": {"phis": (0.1, 0.2, 0.3, 0.4, 0.5), "seeds": {"Ri": (0, 1, 2, 3, 4, 5), "Ro": (0, 1, 2)},
             "interfaces": ("Ri", "Ro"),
             "d_over_dx": 4.0, "box": 3.0, "centres": 4,
             "check": ((5.0, 2.4, (0.1, 0.2, 0.3, 0.4, 0.5), (0,), ("Ri",)),
                       (14 / 3, 3.0, (0.2, 0.4), (0,), ("Ri",))),
             "sc": (0.125, 0.216, 0.343)},
}
SLIDING_WIDTH = 0.02   # Appendix A window over φ (Gaussian std)
SHEAR = {"small": (), "full": ((0.02, "Ri", 4.0), (0.05, "Ri", 4.0), (0.1, "Ri", 4.0), (0.2, "Ri", 4.0),
                               (0.05, "Ri", 6.0), (0.1, "Ri", 6.0),
                               (0.02, "Ro", 4.0), (0.05, "Ro", 4.0), (0.1, "Ro", 4.0))}
SHEAR_COLUMNS = ["case", "interface", "phi", "d_over_dx", "box_over_d", "dofs", "solve_s", "case_s",
                 "peak_rss_gb", "omega_over_half_shear", "torque_residual", "force", "eta_ratio_window",
                 "eta_ratio_cell", "Sp_share_window", "einstein"]


def random_case(phi: float, seed: int, interface: str, d_over_dx: float, box: float, n_centres: int
                ) -> tuple[dict, dict]:
    """One random array: the CSV row and the local (Gaussian-averaged) samples."""
    from vansfem.ibm import upscaling as up
    from vansfem.ibm.validation import random_array

    t0 = time.perf_counter()
    run = random_array(phi, d_over_dx, box, interface, seed=seed)
    dd = run.drag_dimensionless()
    N, d, L = run.n_grains, run.d, run.box
    samples = up.samples_from_flow(run.flow, grain_volume=np.full(N, np.pi * d**3 / 6))
    g = (np.arange(n_centres) + 0.5) * L / n_centres
    X, Y = np.meshgrid(g, g, indexing="ij")
    centres = np.column_stack([X.ravel(), Y.ravel()])
    avg = up.gaussian_average_fields(centres, samples.nodes, samples.volumes, samples.alpha, samples.u,
                                     samples.grain_x, samples.grain_volume, samples.grain_v,
                                     samples.grain_drag, std=d, period=(L, L))
    slip = avg.v_p - avg.u_f
    s = np.linalg.norm(slip, axis=1)
    eta = samples.eta
    nFd = up.drag_without_pressure_gradient(avg.drag_density, avg.phi_grains, [run.G, 0.0, 0.0])
    local_drag = -np.sum(nFd * slip, axis=1) / s * d**2 / (eta * s)        # seed (3.6), ∇⟨p⟩ part removed
    local_total = -np.sum(avg.drag_density * slip, axis=1) / s * d**2 / (eta * s)
    F_ref = float(up.van_der_hoef_drag(run.phi))
    row = {"case": "random", "interface": interface, "phi_target": phi, "phi": run.phi,
           "phi_alpha": run.phi_alpha, "n_grains": N, "seed": seed, "d_over_dx": run.d_over_dx,
           "box_over_d": run.box_over_d, "dofs": run.dofs, "solve_s": run.seconds,
           "case_s": time.perf_counter() - t0, "peak_rss_gb": run.peak_rss_gb, "balance": run.balance,
           "total": dd["total"], "drag": dd["drag"], "F": dd["F"], "F_vdH": F_ref,
           "F_error": dd["F"] / F_ref - 1.0, "K": float("nan"), "K_ref": float("nan")}
    local = {"interface": interface, "phi_target": phi, "seed": seed, "phi": avg.phi_grains.tolist(),
             "phi_alpha": avg.phi.tolist(), "drag": local_drag.tolist(), "total": local_total.tolist()}
    return row, local


def sc_case(phi: float, interface: str, d_over_dx: float) -> tuple[dict, dict]:
    """Simple cubic array on a uniform box mesh (ibm_validation.sphere_array) vs Zick & Homsy."""
    import resource

    from vansfem.ibm.validation import sphere_array

    t0 = time.perf_counter()
    # sphere_array's uniform mesh has n = round((d/Δx)/d) cells per unit cell; R_i needs R ≥ 2σ = 2Δx:
    # take the smallest n ≥ that of d/Δx which allows it (d/Δx a little above the request)
    R = (3 * phi / (4 * np.pi)) ** (1 / 3)
    n = max(int(round(d_over_dx / (2 * R))), int(np.ceil(2.0 / R - 1e-9)) if interface == "Ri" else 2)
    r = sphere_array(phi, n * 2 * R, interface)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    nan = float("nan")
    row = {"case": "sc", "interface": interface, "phi_target": phi, "phi": phi, "phi_alpha": nan,
           "n_grains": 1, "seed": -1, "d_over_dx": r.d_over_dx, "box_over_d": nan, "dofs": r.dofs,
           "solve_s": r.seconds, "case_s": time.perf_counter() - t0, "peak_rss_gb": rss,
           "balance": r.balance, "total": 18 * phi * r.value, "drag": 18 * phi * (1 - phi) * r.value,
           "F": (1 - phi) * r.value, "F_vdH": nan, "F_error": r.error, "K": r.value, "K_ref": r.reference}
    return row, {}


def shear_case(phi: float, interface: str, d_over_dx: float) -> tuple[dict, dict]:
    """A torque-free sphere in plane Couette flow (ibm_validation.sheared_sphere): η_eff of (3.7)."""
    from vansfem.ibm import upscaling as up
    from vansfem.ibm.validation import sheared_sphere

    t0 = time.perf_counter()
    r = sheared_sphere(phi, d_over_dx, interface)
    s = up.samples_from_flow(r.flow)
    L, d = r.box, r.d
    centre = np.array([[L / 2, L / 2]])
    # the seed's window (std d, cut 3d), periodic in x, cut by the walls in y; and the whole cell
    win = up.stress_averages(s, centre, std=d, period=(L, np.inf))
    box = up.stress_averages(s, centre, std=1e6, period=None)
    eta = s.eta
    row = {"case": "shear", "interface": interface, "phi": r.phi, "d_over_dx": r.d_over_dx,
           "box_over_d": L / d, "dofs": r.dofs, "solve_s": r.seconds, "case_s": time.perf_counter() - t0,
           "peak_rss_gb": r.peak_rss_gb, "omega_over_half_shear": r.omega / (-0.5 * r.shear_rate),
           "torque_residual": r.torque_residual, "force": float(np.linalg.norm(r.force)),
           "eta_ratio_window": float(up.effective_viscosity(win.S, win.grad_u)[0] / eta),
           "eta_ratio_cell": float(up.effective_viscosity(box.S, box.grad_u)[0] / eta),
           "Sp_share_window": float(up.tensor_norm(up.deviatoric(win.S_p))[0]
                                    / up.tensor_norm(up.deviatoric(win.S))[0]),
           "einstein": 1 + 2.5 * r.phi}
    return row, {}


KINDS = {"random": random_case, "sc": sc_case, "shear": shear_case}


def _run(spec: dict, isolate: bool) -> tuple[dict, dict]:
    if not isolate:
        return KINDS[spec["kind"]](**spec["args"])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "case.json"
        cmd = [sys.executable, __file__, "--case", json.dumps(spec), "--case-out", str(out)]
        subprocess.run(cmd, check=True)
        res = json.loads(out.read_text())
    return res["row"], res["local"]


COLUMNS = ["case", "interface", "phi_target", "phi", "phi_alpha", "n_grains", "seed", "d_over_dx",
           "box_over_d", "dofs", "solve_s", "case_s", "peak_rss_gb", "balance", "total", "drag", "F",
           "F_vdH", "F_error", "K", "K_ref"]


def analyse(rows: list[dict], locals_: list[dict], d_over_dx: float) -> dict:
    """Fits of ξ, closure comparisons and sliding-window means (per interface, main resolution)."""
    from vansfem.ibm import upscaling as up
    from vansfem.vans import closures

    out: dict = {}
    for iface in sorted({r["interface"] for r in rows if r["case"] == "random"}):
        main = [r for r in rows if r["case"] == "random" and r["interface"] == iface
                and abs(r["d_over_dx"] - d_over_dx) < 0.05 * d_over_dx]
        if not main:
            continue
        phi = np.array([r["phi"] for r in main])
        drag = np.array([r["drag"] for r in main])
        loc = [x for x in locals_ if x["interface"] == iface]
        lphi = np.concatenate([x["phi"] for x in loc]) if loc else np.zeros(0)
        ldrag = np.concatenate([x["drag"] for x in loc]) if loc else np.zeros(0)
        res = {"n_runs": len(main)}
        if len(main) >= 2:
            f = up.fit_xi(phi, drag)
            res["xi_box"] = [f.value, f.error, f.n, f.rms]
        ok = (lphi > 0) & (lphi < 0.65) & (ldrag > 0)
        if ok.sum() >= 2:
            f = up.fit_xi(lphi[ok], ldrag[ok])
            res["xi_local"] = [f.value, f.error, f.n, f.rms]
        for xi in (1.0, 2.0, 3.0):
            c = up.compare_closure(phi, drag, closures.drag_lacaze, f"(3.1) xi={xi:g}", eta=1.0, d=1.0, xi=xi)
            res[f"rms_dev_xi{xi:g}"] = c["rms_deviation"]
        c = up.compare_closure(phi, drag, lambda p: up.seed_drag_from_normalised_force(
            p, up.van_der_hoef_drag(p)), "van der Hoef 2005")
        res["rms_dev_vdH"] = c["rms_deviation"]
        res["dev_vdH"] = c["deviation"].tolist()
        grid = np.round(np.arange(0.05, 0.60, 0.025), 4)
        mean, err, n_eff = up.sliding_window(lphi[ok], ldrag[ok], grid, SLIDING_WIDTH)
        # only where the window holds data: Σ_k g_k ≥ 3 and ≥ 20 % of its largest value (the local φ of a
        # run cluster within ±0.01–0.04 of its box value; n_eff alone stays large far from every sample)
        mass = np.exp(-0.5 * ((lphi[ok][None, :] - grid[:, None]) / SLIDING_WIDTH) ** 2).sum(axis=1)
        keep = np.isfinite(mean) & (n_eff >= 3) & (mass >= 3) & (mass >= 0.2 * mass.max(initial=0.0))
        res["window"] = {"phi": grid[keep].tolist(), "mean": mean[keep].tolist(), "err": err[keep].tolist(),
                         "n_eff": n_eff[keep].tolist()}
        out[iface] = res
    return out


def plot(rows: list[dict], locals_: list[dict], summary: dict, shear_rows: list[dict], outdir: Path,
         d_over_dx: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vansfem.ibm import upscaling as up
    from vansfem.vans import closures

    p = np.linspace(0.01, 0.55, 200)
    vdh = up.seed_drag_from_normalised_force(p, up.van_der_hoef_drag(p))
    style = {"Ri": ("o", "C0"), "Ro": ("s", "C3")}

    def model_lines(ax, xis=(1.0, 2.0, 3.0)):
        for xi in xis:
            gray = {1.0: "0.7", 2.0: "0.45", 3.0: "0.0"}[xi]
            ax.plot(p, closures.drag_lacaze(p, 1.0, 1.0, xi=xi), color=gray, lw=1.2,
                    label=f"(3.1) ξ = {xi:g}")
        ax.plot(p, vdh, "k--", lw=1.2, label="van der Hoef et al. 2005")
        ax.set_yscale("log")
        ax.set_xlabel("φ")
        ax.set_ylabel(r"$|nF_d|\,d^2/(\eta|\langle v\rangle_p-\langle u\rangle_f|)$")

    def viscosity_panel(ax, orders=(1, 2, 3)):
        for order in orders:
            gray = {1: "0.7", 2: "0.45", 3: "0.0"}[order]
            ax.plot(p, closures.viscosity_ratio_series(p, order=order), color=gray,
                    label=f"(3.2) O(φ{'' if order == 1 else '²' if order == 2 else '³'})"
                    + (", ζ = 16" if order == 3 else ""))
        if shear_rows:
            for iface, (m, c) in style.items():
                for dx in sorted({round(r["d_over_dx"]) for r in shear_rows if r["interface"] == iface}):
                    sel = [r for r in shear_rows if r["interface"] == iface and round(r["d_over_dx"]) == dx]
                    ax.plot([r["phi"] for r in sel], [r["eta_ratio_window"] for r in sel], m, color=c,
                            mfc=c if dx == round(d_over_dx) else "none",
                            label=f"{iface}, d/Δx = {dx}: torque-free sphere, Couette cell")
            ax.text(0.04, 0.97, "η_eff of (3.7), window std d at the cell centre;\n"
                    "one sphere per cell between walls (not a random suspension)",
                    transform=ax.transAxes, va="top", fontsize=7)
        else:
            ax.text(0.04, 0.9, "model curves only: no η_eff data\n(no shear run)", transform=ax.transAxes,
                    va="top", fontsize=8)
        ax.set_xlabel("φ")
        ax.set_ylabel("η_eff/η")
        ax.legend(fontsize=6, loc="lower right")

    # drag vs phi (box averages)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    model_lines(ax)
    for r in rows:
        if r["case"] != "random":
            continue
        m, c = style[r["interface"]]
        main = abs(r["d_over_dx"] - d_over_dx) < 0.05 * d_over_dx
        ax.plot(r["phi"], r["drag"], m, color=c, mfc=c if main else "none", ms=5)
    for iface, (m, c) in style.items():
        if any(r["interface"] == iface and r["case"] == "random" for r in rows):
            ax.plot([], [], m, color=c, label=f"{iface}, d/Δx = {d_over_dx:g} (box averages)")
    other = sorted({(r["interface"], round(r["d_over_dx"], 2), round(r["box_over_d"], 2)) for r in rows
                    if r["case"] == "random" and abs(r["d_over_dx"] - d_over_dx) >= 0.05 * d_over_dx})
    if other:
        ax.plot([], [], "o", color="C0", mfc="none",
                label="open: " + "; ".join(f"{i}, d/Δx = {dx:g}, L = {b:g}d" for i, dx, b in other))
    ax.set_title("fixed random arrays, steady Stokes, σ = Δx, Λ = 10³", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(outdir / "ibm_drag_vs_phi.png", dpi=130)
    plt.close(fig)

    # figure 6: sliding-window means
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.2))
    model_lines(a, (1.0, 3.0))
    for iface, res in summary.items():
        m, c = style[iface]
        w = res["window"]
        a.errorbar(w["phi"], w["mean"], yerr=w["err"], fmt=m, color=c, ms=4, capsize=2,
                   label=f"{iface}: sliding mean of local data")
    a.legend(fontsize=7)
    a.set_title("(a) drag, Appendix A means", fontsize=9)
    viscosity_panel(b)
    b.set_title("(b) effective viscosity", fontsize=9)
    fig.tight_layout()
    fig.savefig(outdir / "ibm_fig6.png", dpi=130)
    plt.close(fig)

    # figure 10: raw local data + means, R_i
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.2))
    model_lines(a, (1.0, 3.0))
    present = sorted({x["interface"] for x in locals_})
    for iface in (["Ri"] if "Ri" in present else present[:1]):      # the seed's figure 10: (R_i, σ)
        loc = [x for x in locals_ if x["interface"] == iface]
        a.plot(np.concatenate([x["phi"] for x in loc]), np.concatenate([x["drag"] for x in loc]), ".",
               color="C0", ms=3, alpha=0.6, label=f"{iface}: local Gaussian averages (raw)")
        if iface in summary:
            w = summary[iface]["window"]
            a.errorbar(w["phi"], w["mean"], yerr=w["err"], fmt="ks", ms=4, capsize=2, label="sliding mean")
    a.legend(fontsize=7)
    a.set_title(f"(a) drag, ({(['Ri'] if 'Ri' in present else present[:1] or ['-'])[0]}, σ = Δx)", fontsize=9)
    viscosity_panel(b, (1, 2))
    b.set_title("(b) effective viscosity", fontsize=9)
    fig.tight_layout()
    fig.savefig(outdir / "ibm_fig10.png", dpi=130)
    plt.close(fig)


def write_csv(rows: list[dict], path: Path, columns: list[str] = COLUMNS) -> None:
    lines = [",".join(columns)]
    for r in rows:
        lines.append(",".join(str(r[c]) if isinstance(r[c], str) else f"{r[c]:.6g}" for c in columns))
    path.write_text("\n".join(lines) + "\n")


def read_csv(path: Path) -> list[dict]:
    """Rows of a CSV written by `write_csv` (numbers as floats); [] if the file does not exist."""
    import csv

    if not path.exists():
        return []
    out = []
    for r in csv.DictReader(open(path)):
        out.append({k: (v if k in ("case", "interface") else float(v)) for k, v in r.items()})
    return out


def read_locals(path: Path) -> list[dict]:
    """The local samples of ibm_drag_local.csv, grouped per run."""
    groups: dict = {}
    for r in read_csv(path):
        key = (r["interface"], r["phi_target"], r["seed"])
        g = groups.setdefault(key, {"interface": key[0], "phi_target": key[1], "seed": key[2], "phi": [],
                                    "phi_alpha": [], "drag": [], "total": []})
        for a, b in (("phi", "phi_local"), ("phi_alpha", "phi_alpha_local"), ("drag", "drag_local"),
                     ("total", "total_local")):
            g[a].append(r[b])
    return list(groups.values())


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", choices=sorted(SIZES), default="full")
    ap.add_argument("--out", default="docs/figures")
    ap.add_argument("--part", choices=("all", "drag", "viscosity"), default="all",
                    help="run the drag cases, the shear (viscosity) cases or both")
    ap.add_argument("--replot", action="store_true", help="no runs: analyse and plot the CSVs in --out")
    ap.add_argument("--add-seeds", type=int, nargs="+", default=None,
                    help="run only these extra seeds (main resolution) and append them to the CSVs")
    ap.add_argument("--interfaces", nargs="+", default=None, help="with --add-seeds: the interfaces")
    ap.add_argument("--isolate", action="store_true", help="run every case in its own process")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--case-out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.case:
        spec = json.loads(args.case)
        row, local = _run(spec, isolate=False)
        Path(args.case_out).write_text(json.dumps({"row": row, "local": local}))
        return
    cfg = SIZES[args.size]
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    drag_csv, local_csv = outdir / "ibm_drag_vs_phi.csv", outdir / "ibm_drag_local.csv"
    visc_csv = outdir / "ibm_viscosity_vs_phi.csv"
    specs = []
    appending = args.add_seeds is not None
    if appending:
        for iface in args.interfaces or cfg["interfaces"]:
            for phi in cfg["phis"]:
                for seed in args.add_seeds:
                    specs.append({"kind": "random", "args": {
                        "phi": phi, "seed": seed, "interface": iface, "d_over_dx": cfg["d_over_dx"],
                        "box": cfg["box"], "n_centres": cfg["centres"]}})
    elif args.part in ("all", "drag") and not args.replot:
        for iface in cfg["interfaces"]:
            for phi in cfg["phis"]:
                for seed in cfg["seeds"][iface]:
                    specs.append({"kind": "random", "args": {
                        "phi": phi, "seed": seed, "interface": iface, "d_over_dx": cfg["d_over_dx"],
                        "box": cfg["box"], "n_centres": cfg["centres"]}})
        for dx, box, phis, seeds, ifaces in cfg["check"]:
            for iface in ifaces:
                for phi in phis:
                    for seed in seeds:
                        specs.append({"kind": "random", "args": {
                            "phi": phi, "seed": seed, "interface": iface, "d_over_dx": dx, "box": box,
                            "n_centres": cfg["centres"]}})
        for phi in cfg["sc"]:
            for iface in ("Ri", "Ro"):
                specs.append({"kind": "sc", "args": {"phi": phi, "interface": iface,
                                                     "d_over_dx": cfg["d_over_dx"]}})
    shear_specs = []
    if args.part in ("all", "viscosity") and not args.replot and not appending:
        shear_specs = [{"kind": "shear", "args": {"phi": phi, "interface": iface, "d_over_dx": dx}}
                       for phi, iface, dx in SHEAR[args.size]]
    rows, locals_, shear_rows = [], [], []
    if appending:
        rows, locals_ = read_csv(drag_csv), read_locals(local_csv)
    for spec in specs:
        row, local = _run(spec, args.isolate)
        rows.append(row)
        if local and abs(row["d_over_dx"] - cfg["d_over_dx"]) < 0.05 * cfg["d_over_dx"]:
            locals_.append(local)
        print(json.dumps({k: row[k] for k in ("case", "interface", "phi", "seed", "d_over_dx", "dofs",
                                              "solve_s", "peak_rss_gb", "drag", "F", "F_error", "K")}),
              flush=True)
        write_csv(rows, drag_csv)
    for spec in shear_specs:
        row, _ = _run(spec, args.isolate)
        shear_rows.append(row)
        print(json.dumps(row), flush=True)
        write_csv(shear_rows, visc_csv, SHEAR_COLUMNS)
    if specs:
        with open(local_csv, "w") as f:
            f.write("interface,phi_target,seed,phi_local,phi_alpha_local,drag_local,total_local\n")
            for x in locals_:
                for k in range(len(x["phi"])):
                    f.write(f"{x['interface']},{x['phi_target']},{x['seed']},{x['phi'][k]:.6g},"
                            f"{x['phi_alpha'][k]:.6g},{x['drag'][k]:.6g},{x['total'][k]:.6g}\n")
    # analyse and plot whatever the folder holds (this run's results, or earlier runs of the other part)
    rows = rows or read_csv(drag_csv)
    locals_ = locals_ or read_locals(local_csv)
    shear_rows = shear_rows or read_csv(visc_csv)
    summary = analyse(rows, locals_, cfg["d_over_dx"]) if rows else {}
    if shear_rows:
        summary["viscosity"] = viscosity_summary(shear_rows)
    (outdir / "ibm_upscaling_summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "window"} for k, v in summary.items()
                      if k != "viscosity"}))
    if shear_rows:
        print(json.dumps(summary["viscosity"]))
    plot(rows, locals_, {k: v for k, v in summary.items() if k != "viscosity"}, shear_rows, outdir,
         cfg["d_over_dx"])


def viscosity_summary(shear_rows: list[dict]) -> dict:
    """ζ of (3.2) fitted (± standard error) to η_eff/η of the window, per interface and resolution."""
    from vansfem.ibm import upscaling as up

    out = {}
    for iface in sorted({r["interface"] for r in shear_rows}):
        for dx in sorted({round(r["d_over_dx"]) for r in shear_rows if r["interface"] == iface}):
            sel = [r for r in shear_rows if r["interface"] == iface and round(r["d_over_dx"]) == dx]
            phi = np.array([r["phi"] for r in sel])
            ratio = np.array([r["eta_ratio_window"] for r in sel])
            res = {"phi": phi.tolist(), "eta_ratio": ratio.tolist(),
                   "increment_over_einstein": ((ratio - 1) / (2.5 * phi)).tolist()}
            if len(sel) >= 2:
                f = up.fit_zeta(phi, ratio)
                res["zeta"] = [f.value, f.error, f.n, f.rms]
            out[f"{iface}_dx{dx}"] = res
    return out


if __name__ == "__main__":
    main()
