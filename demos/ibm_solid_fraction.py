"""Figure 5a of the seed: φ_solid|i/φ_i against σ/d for R_o and R_i.

φ_solid|i of (2.1) uses ∫ α_j dV of each grain alone, so φ_solid|i/φ_i = V_solid/(π d³/6) exactly
(vansfem.ibm.indicator.solid_fraction_ratio). Beside it, the volume fraction of the *combined* indicator
α = min(1, Σ α_j), measured by midpoint quadrature on a 96³ grid of a periodic FCC packing — at
φ_i = 0.58 (expanded lattice: nearest gap 0.084 d) and at contact (φ = 0.7405) — shows what the cap
removes where the shells of grains overlap. Result: nothing, up to the quadrature error — for R_o the
profile is point-symmetric about r = R (α(R + s) + α(R − s) = 1) and r_1 + r_2 ≥ d between grains that
do not overlap, so α_1 + α_2 ≤ 1 everywhere; R_i shells never meet. The cap acts only on DEM overlaps.

Writes docs/figures/ibm_solid_fraction.{png,csv}. Runs in about 30 s.
"""

import argparse
from pathlib import Path

import numpy as np

from vansfem.ibm.indicator import GrainIndicator, InterfaceModel, solid_fraction_ratio


def fcc(n_cells: int, phi: float, d: float = 1.0) -> tuple[np.ndarray, float]:
    """FCC lattice of n_cells³ unit cells (4 grains each) at solid fraction phi; returns x, box length."""
    a = (4 * np.pi * d**3 / 6 / phi) ** (1 / 3)
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) + 0.25
    ijk = np.stack(np.meshgrid(*[np.arange(n_cells)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (ijk[:, None, :] + base[None]).reshape(-1, 3) * a
    return x, n_cells * a


def combined_fraction(phi: float, model: InterfaceModel, n_grid: int = 96) -> float:
    x, L = fcc(2, phi)
    g = (np.arange(n_grid) + 0.5) / n_grid * L
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    ind = GrainIndicator(pts, model, lower=(0, 0, 0), upper=(L, L, L), periodic=(True, True, True))
    ind.update(x, np.full(x.shape[0], 0.5))
    return float(ind.alpha.mean()) / phi


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    s = np.array([0.01, 0.02, 0.0325, 0.05, 0.065, 0.08, 0.1])
    rows = []
    for sd in s:
        row = [sd, solid_fraction_ratio(sd, 1.0), solid_fraction_ratio(sd, 0.0)]
        for phi in (0.58, 0.7405):
            row += [combined_fraction(phi, InterfaceModel.ro(sd)),
                    combined_fraction(phi, InterfaceModel.ri(sd))]
        rows.append(row)
    rows = np.array(rows, dtype=float)
    header = ("sigma_over_d,Ro_eq2.1,Ri_eq2.1,Ro_combined_fcc058,Ri_combined_fcc058,"
              "Ro_combined_fcc0741,Ri_combined_fcc0741")
    np.savetxt(out / "ibm_solid_fraction.csv", rows, delimiter=",", header=header, comments="", fmt="%.6f")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(s, rows[:, 1], "k-", label=r"$R_o$, (2.1)")
    ax.plot(s, rows[:, 2], "-", color="0.6", label=r"$R_i$, (2.1)")
    ax.plot(s, rows[:, 3], "k--", label=r"$R_o$, min(1, Σα), FCC φ=0.58")
    ax.plot(s, rows[:, 5], "k:", label=r"$R_o$, min(1, Σα), FCC at contact")
    ax.plot(s, rows[:, 4], "--", color="0.6", label=r"$R_i$, min(1, Σα), FCC φ=0.58")
    for v in (0.0325, 0.065):
        ax.axvline(v, color="0.8", lw=0.8)
    ax.set_xlabel(r"$\sigma/d$")
    ax.set_ylabel(r"$\phi_{solid|i}/\phi_i$")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "ibm_solid_fraction.png", dpi=150)
    print(header)
    print(np.array2string(rows, precision=4))


if __name__ == "__main__":
    main()
