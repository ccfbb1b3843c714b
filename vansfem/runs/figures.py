"""The figures of a collapse run, as free functions of the recorded data (rank 0 only).

`collapse_figure` is the layout of the seed's figure 7 (`dem.diagnostics.plot_collapse`);
`pressure_snapshots_figure` the panels of figure 8: the reduced pressure p̃ (colour), the velocity
(arrows) and the surface h(x, t) (line) at the snapshot times. Both return None, writing nothing, when
there is nothing to plot (a run that stopped before its second record, a dry run without snapshots).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dem.diagnostics import CollapseGeometry, plot_collapse

__all__ = ["Snapshot", "collapse_figure", "pressure_snapshots_figure"]

Snapshot = tuple[float, np.ndarray, np.ndarray, np.ndarray]
"""(t√(g/H_i), xy (n, 2) [m], p̃ (n,) [-], u (n, 2) [m/s]) at the nodes of one fluid snapshot.

p̃ = (p − ρ_f g(L_y − y))/(ρ_f g H_i) (`vansfem.vans.io.reduced_pressure`)."""


def collapse_figure(series: Mapping[str, np.ndarray], geometry: CollapseGeometry, path: Path,
                    profiles=None, title: str | None = None) -> Path | None:
    """Figure 7 layout of the recorded series (None for fewer than two records)."""
    if len(series.get("t", ())) < 2:
        return None
    return plot_collapse(series, geometry, path, profiles=profiles, title=title)


def pressure_snapshots_figure(snapshots: Sequence[Snapshot], path: Path, profiles, L_i: float,
                              H_i: float) -> Path | None:
    """Figure 8: p̃ (colour), velocity (arrows) and h(x, t) (line) at the snapshot times.

    Args:
        snapshots: the fluid snapshots (`Snapshot`), in time order.
        path: the PNG to write.
        profiles: (t_star, x/L_i, h/H_i) of `dem.diagnostics.load_profiles`, or None.
        L_i: column length [m] (the unit of x and y in the panels).
        H_i: column height [m].
    """
    if not snapshots:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(snapshots)
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.2 * n), squeeze=False)
    lim = max(float(np.abs(s[2]).max()) for s in snapshots) or 1.0
    for ax, (ts, xy, pt, uv) in zip(axes[:, 0], snapshots, strict=True):
        tc = ax.tricontourf(xy[:, 0] / L_i, xy[:, 1] / L_i, pt, levels=21, cmap="RdBu_r", vmin=-lim, vmax=lim)
        stride = max(1, len(xy) // 400)
        ax.quiver(xy[::stride, 0] / L_i, xy[::stride, 1] / L_i, uv[::stride, 0], uv[::stride, 1], width=0.002)
        if profiles is not None and len(profiles[0]):
            t_p, x_p, h_p = profiles
            k = int(np.argmin(np.abs(t_p - ts)))
            ax.plot(x_p, h_p[k] * H_i / L_i, "k-", lw=1.2)
        ax.set_aspect("equal")
        ax.set_ylabel("y / L_i")
        ax.set_title(f"t sqrt(g/H_i) = {ts:.2f}", fontsize=9)
        fig.colorbar(tc, ax=ax, label="(p - rho_f g (L_y - y)) / (rho_f g H_i)", shrink=0.8)
    axes[-1, 0].set_xlabel("x / L_i")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
