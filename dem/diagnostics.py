"""Diagnostics of a granular collapse: centre of mass, front, energies, surface, T95 (docs/design.md §2).

Conventions (seed §2.1 and §3.2). The column stands against the back wall at ``x = x_wall`` on the floor
``y = y_floor``; x is the flow direction, y the vertical (gravity along −y), z spanwise. All lengths are
measured from the back wall and the floor. The dimensionless quantities plotted in the seed's figures 4 and
7(b–c) are

* ``(2 X_g − L_i) / L_i`` and ``(2 Y_g − H_i) / H_i`` (both 0 for the initial rectangular column),
* ``(X_f − L_i) / L_i`` (the runout; 0 at t = 0),
* ``E_p / E_p⁰``, ``E_k / E_p⁰``, ``E_rot / E_p⁰`` with ``E_p = M g (Y_g − y_floor)`` the potential energy
  of the grains above the floor and ``E_p⁰`` its value for the initial centre of mass,
* time ``t √(g / H_i)``.

**Front position X_f.** The *pile* is the largest cluster of grains linked to one another by surface gaps
smaller than d/4 (minimum image along a periodic z). ``X_f`` is the largest ``x_i + r_i`` over the pile,
measured from the back wall. Grains ejected ahead of the pile, bouncing or resting apart from it by more
than a quarter diameter, do not move the front; a grain touching the pile's edge does. For a column at
rest against the gate it equals the gate position, so the runout starts at 0. (A high percentile of the
x_i would instead depend on how many grains the front holds, i.e. on L_z.)

**Surface h(x, t).** On the same bins of width d, ``h_k = max(y_i + r_i) − y_floor`` over the grains of
bin k (0 where the bin is empty): the upper surface of the grains (seed fig. 8).

**T95.** The first time at which ``X_f − L_i`` reaches 95 % of its final value, linearly interpolated between
records (seed §2.2, fig. 5b).

Everything is vectorised numpy: no Python loop over particles.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dem._grain_kernels import connected_labels

__all__ = [
    "CollapseGeometry",
    "TimeSeriesRecorder",
    "centre_of_mass",
    "collapse_quantities",
    "front_position",
    "kinetic_energy",
    "load_profiles",
    "load_timeseries",
    "pile_mask",
    "plot_collapse",
    "potential_energy",
    "rotational_energy",
    "surface_profile",
    "t95",
]


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


@dataclass(frozen=True)
class CollapseGeometry:
    """Scales of a collapse used to make the diagnostics dimensionless.

    Args:
        L_i: initial column length [m] (the gate position is ``x_wall + L_i``).
        H_i: initial column height [m].
        d: mean grain diameter [m] (bin width of the front and surface).
        g: magnitude of gravity [m/s²].
        x_wall: x of the back wall [m].
        y_floor: y of the floor [m].
        L_x: domain length along x from the back wall [m] (extent of h(x)); default ``3 L_i``.
        L_z: spanwise period [m] when z is periodic (the pile's clusters use the minimum image).
    """

    L_i: float
    H_i: float
    d: float
    g: float = 9.81
    x_wall: float = 0.0
    y_floor: float = 0.0
    L_x: float | None = None
    L_z: float | None = None

    def __post_init__(self) -> None:
        for name in ("L_i", "H_i", "d", "g"):
            _positive(name, getattr(self, name))
        for name in ("L_x", "L_z"):
            if getattr(self, name) is not None:
                _positive(name, getattr(self, name))
        if self.d > self.L_i:
            raise ValueError(f"d must be <= L_i, got d={self.d!r} > L_i={self.L_i!r}")

    @property
    def a(self) -> float:
        """Aspect ratio a = H_i / L_i [-]."""
        return self.H_i / self.L_i

    @property
    def time_unit(self) -> float:
        """√(H_i / g) [s]."""
        return math.sqrt(self.H_i / self.g)

    @property
    def length_x(self) -> float:
        """Extent of the surface profile along x [m] (``L_x`` or 3 L_i)."""
        return self.L_x if self.L_x is not None else 3.0 * self.L_i

    def bin_edges(self) -> np.ndarray:
        """Edges of the bins of width d along x from the back wall, covering ``length_x`` [m]."""
        n = max(1, math.ceil(self.length_x / self.d - 1e-9))
        return self.x_wall + self.d * np.arange(n + 1)


def _as_points(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {x.shape}")
    return x


def centre_of_mass(x: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Centre of mass Σ m_i x_i / Σ m_i [m], shape (3,)."""
    x = _as_points(x)
    mass = np.asarray(mass, dtype=np.float64)
    total = mass.sum()
    if total <= 0.0:
        raise ValueError(f"total mass must be > 0, got {total!r}")
    return (mass @ x) / total


def potential_energy(x: np.ndarray, mass: np.ndarray, g: float, y_floor: float = 0.0) -> float:
    """Potential energy above the floor, E_p = Σ m_i g (y_i − y_floor) [J] (gravity along −y)."""
    x = _as_points(x)
    return float(g * (np.asarray(mass, dtype=np.float64) @ (x[:, 1] - y_floor)))


def kinetic_energy(v: np.ndarray, mass: np.ndarray) -> float:
    """Translational kinetic energy E_k = ½ Σ m_i |v_i|² [J]."""
    v = _as_points(v)
    return float(0.5 * (np.asarray(mass, dtype=np.float64) @ np.einsum("ij,ij->i", v, v)))


def rotational_energy(omega: np.ndarray, inertia: np.ndarray) -> float:
    """Rotational kinetic energy E_rot = ½ Σ I_i |ω_i|² [J]."""
    omega = _as_points(omega)
    return float(0.5 * (np.asarray(inertia, dtype=np.float64) @ np.einsum("ij,ij->i", omega, omega)))


def pile_mask(
    x: np.ndarray,
    radius: np.ndarray,
    d: float,
    L_z: float | None = None,
    gap: float = 0.25,
) -> np.ndarray:
    """Grains of the connected pile: the largest cluster of grains linked by gaps below ``gap`` d.

    Args:
        x: positions [m], (N, 3).
        radius: radii [m], (N,).
        d: grain diameter [m].
        L_z: spanwise period [m] (minimum image along z), None if z is not periodic.
        gap: largest surface gap that links two grains, in units of d.

    Returns:
        Boolean mask (N,).
    """
    x = _as_points(x)
    _positive("d", d)
    if not gap >= 0.0:
        raise ValueError(f"gap must be >= 0 (in units of d), got {gap!r}")
    n = x.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    r = np.ascontiguousarray(radius, dtype=np.float64)
    lo = x.min(axis=0) - d
    hi = x.max(axis=0) + d
    periodic = L_z is not None
    pts = np.ascontiguousarray(x)
    if periodic:
        _positive("L_z", L_z)
        pts = pts.copy()
        pts[:, 2] = np.mod(pts[:, 2], L_z)
        lo[2], hi[2] = 0.0, float(L_z)
    labels = connected_labels(pts, r, gap * d, lo, hi, periodic)
    counts = np.bincount(labels, minlength=n)
    return labels == int(np.argmax(counts))


def front_position(
    x: np.ndarray,
    radius: np.ndarray,
    d: float,
    L_z: float | None = None,
    gap: float = 0.25,
    mask: np.ndarray | None = None,
) -> float:
    """Front position X_f = max(x_i + r_i) over the connected pile [m] (module docstring).

    Args:
        x: positions [m], (N, 3).
        radius: radii [m], (N,).
        d: grain diameter [m].
        L_z: spanwise period [m], None if z is not periodic.
        gap: largest linking gap, in units of d.
        mask: the pile, if already computed by :func:`pile_mask`.
    """
    if mask is None:
        mask = pile_mask(x, radius, d, L_z, gap)
    if not mask.any():
        return float("nan")
    x = _as_points(x)
    return float(np.max(x[mask, 0] + np.asarray(radius, dtype=np.float64)[mask]))


def surface_profile(
    x: np.ndarray, radius: np.ndarray, edges: np.ndarray, y_floor: float = 0.0
) -> np.ndarray:
    """Upper surface h_k = max(y_i + r_i) − y_floor of the grains in each bin [m], 0 where empty.

    Args:
        x: positions [m], (N, 3).
        radius: radii [m], (N,).
        edges: increasing bin edges along x [m], (M + 1,).
        y_floor: y of the floor [m].

    Returns:
        h, shape (M,). Grains outside the edges are ignored.
    """
    x = _as_points(x)
    edges = np.asarray(edges, dtype=np.float64)
    h = np.zeros(edges.size - 1)
    k = np.searchsorted(edges, x[:, 0], side="right") - 1
    inside = (k >= 0) & (k < h.size)
    top = x[inside, 1] + np.asarray(radius, dtype=np.float64)[inside] - y_floor
    np.maximum.at(h, k[inside], top)
    return h


def t95(t: np.ndarray, x_f: np.ndarray, L_i: float, fraction: float = 0.95) -> float:
    """Time at which the runout X_f − L_i first reaches ``fraction`` of its final value [s].

    Linear interpolation between the two records that bracket the crossing.

    Args:
        t: times [s], increasing, (n,).
        x_f: front positions measured from the back wall [m], (n,).
        L_i: initial column length [m].
        fraction: fraction of the final runout (0 < fraction <= 1), 0.95 for T95.
    """
    t = np.asarray(t, dtype=np.float64)
    r = np.asarray(x_f, dtype=np.float64) - L_i
    if t.ndim != 1 or t.shape != r.shape or t.size < 2:
        raise ValueError(f"t and x_f must be 1-D of the same length >= 2, got {t.shape}, {r.shape}")
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t must be strictly increasing")
    target = fraction * r[-1]
    if not r[-1] > 0.0:
        return float("nan")  # the front never moved: no spreading time
    i = int(np.argmax(r >= target))
    if i == 0:
        return float(t[0])
    w = (target - r[i - 1]) / (r[i] - r[i - 1])
    return float(t[i - 1] + w * (t[i] - t[i - 1]))


def collapse_quantities(
    x: np.ndarray,
    v: np.ndarray,
    omega: np.ndarray,
    radius: np.ndarray,
    mass: np.ndarray,
    inertia: np.ndarray,
    geometry: CollapseGeometry,
) -> dict[str, float]:
    """One state's X_g, Y_g, X_f (from the back wall / floor) [m], E_p, E_k, E_rot, E_k of the pile [J].

    Also ``n_pile``, the number of grains in the connected pile.
    """
    com = centre_of_mass(x, mass)
    pile = pile_mask(x, radius, geometry.d, geometry.L_z)
    mass = np.asarray(mass, dtype=np.float64)
    return {
        "X_g": float(com[0] - geometry.x_wall),
        "Y_g": float(com[1] - geometry.y_floor),
        "X_f": front_position(x, radius, geometry.d, mask=pile) - geometry.x_wall,
        "E_p": potential_energy(x, mass, geometry.g, geometry.y_floor),
        "E_k": kinetic_energy(v, mass),
        "E_rot": rotational_energy(omega, inertia),
        "E_k_pile": kinetic_energy(np.asarray(v)[pile], mass[pile]),
        "n_pile": float(pile.sum()),
    }


TIMESERIES_COLUMNS = (
    "step", "t", "t_star", "X_g", "Y_g", "X_f", "E_p", "E_k", "E_rot", "E_k_pile", "n_pile",
    "xg_star", "yg_star", "runout", "ep_star", "ek_star", "erot_star", "ek_pile_star",
)  # fmt: skip
"""Columns of the time-series CSV; ``*_star`` and ``runout`` are the dimensionless forms (§2)."""


class TimeSeriesRecorder:
    """Appends one row of collapse diagnostics per call to a CSV and h(x, t) to a second CSV.

    Every row is flushed to the OS as it is written, so a run that crashes keeps all rows so far.
    The reference energy E_p⁰ is the potential energy of the first state recorded, unless given.

    Args:
        path: time-series CSV [created or truncated].
        geometry: scales of the collapse.
        profile_path: CSV of h(x, t) (one row per record: t_star then h/H_i per bin); default
            ``<path stem>_profiles.csv``; ``False`` to skip it.
        E_p0: reference potential energy [J]; default from the first record.
        extra_columns: names of additional per-row values passed to :meth:`record` as keywords.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        geometry: CollapseGeometry,
        profile_path: str | os.PathLike | bool | None = None,
        E_p0: float | None = None,
        extra_columns: Sequence[str] = (),
    ) -> None:
        self.geometry = geometry
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.E_p0 = None if E_p0 is None else _positive("E_p0", E_p0)
        self.extra_columns = tuple(extra_columns)
        clash = set(self.extra_columns) & set(TIMESERIES_COLUMNS)
        if clash:
            raise ValueError(f"extra_columns {sorted(clash)} clash with the standard columns")
        self.edges = geometry.bin_edges()
        self._file = open(self.path, "w", newline="")  # noqa: SIM115 (closed in close())
        self._writer = csv.writer(self._file)
        self._writer.writerow((*TIMESERIES_COLUMNS, *self.extra_columns))
        self._file.flush()
        if profile_path is False:
            self.profile_path = None
            self._pfile = None
        else:
            self.profile_path = (
                Path(profile_path)
                if profile_path not in (None, True)
                else self.path.with_name(self.path.stem + "_profiles.csv")
            )
            self._pfile = open(self.profile_path, "w", newline="")  # noqa: SIM115
            self._pwriter = csv.writer(self._pfile)
            centres = 0.5 * (self.edges[1:] + self.edges[:-1]) - geometry.x_wall
            self._pwriter.writerow(("t_star", *(f"{c / geometry.L_i:.6g}" for c in centres)))
            self._pfile.flush()
        self.rows: list[dict[str, float]] = []

    def record(
        self,
        t: float,
        x: np.ndarray,
        v: np.ndarray,
        omega: np.ndarray,
        radius: np.ndarray,
        mass: np.ndarray,
        inertia: np.ndarray,
        step: int = 0,
        **extra: float,
    ) -> dict[str, float]:
        """Compute the diagnostics of one state, append and flush the rows; return the row."""
        geo = self.geometry
        q = collapse_quantities(x, v, omega, radius, mass, inertia, geo)
        if self.E_p0 is None:
            self.E_p0 = _positive("E_p0 (first recorded E_p)", q["E_p"])
        row = {"step": int(step), "t": float(t), "t_star": float(t) / geo.time_unit, **q}
        row["xg_star"] = (2.0 * q["X_g"] - geo.L_i) / geo.L_i
        row["yg_star"] = (2.0 * q["Y_g"] - geo.H_i) / geo.H_i
        row["runout"] = (q["X_f"] - geo.L_i) / geo.L_i
        row["ep_star"] = q["E_p"] / self.E_p0
        row["ek_star"] = q["E_k"] / self.E_p0
        row["erot_star"] = q["E_rot"] / self.E_p0
        row["ek_pile_star"] = q["E_k_pile"] / self.E_p0
        missing = set(self.extra_columns) - set(extra)
        if missing or set(extra) - set(self.extra_columns):
            raise ValueError(f"extra values {sorted(extra)} differ from extra_columns "
                             f"{list(self.extra_columns)}")
        row.update({k: float(extra[k]) for k in self.extra_columns})
        self._writer.writerow([repr(row[c]) if isinstance(row[c], float) else row[c]
                               for c in (*TIMESERIES_COLUMNS, *self.extra_columns)])
        self._file.flush()
        if self._pfile is not None:
            h = surface_profile(x, radius, self.edges, geo.y_floor) / geo.H_i
            self._pwriter.writerow((repr(row["t_star"]), *(f"{hk:.6g}" for hk in h)))
            self._pfile.flush()
        self.rows.append(row)
        return row

    def record_state(self, t: float, state: Any, step: int = 0, **extra: float) -> dict[str, float]:
        """:meth:`record` from an object with ``x, v, omega, radius, mass, inertia`` arrays."""
        return self.record(t, state.x, state.v, state.omega, state.radius, state.mass,
                           state.inertia, step=step, **extra)

    def close(self) -> None:
        """Close the CSV files (rows are already on disk)."""
        self._file.close()
        if self._pfile is not None:
            self._pfile.close()

    def __enter__(self) -> TimeSeriesRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def load_timeseries(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a time-series CSV written by :class:`TimeSeriesRecorder` into arrays by column."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path} is empty")
    header, body = rows[0], rows[1:]
    data = np.array(body, dtype=np.float64).reshape(len(body), len(header))
    return {name: data[:, j] for j, name in enumerate(header)}


def load_profiles(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read an h(x, t) CSV: returns (t_star (n,), x/L_i of bin centres (M,), h/H_i (n, M))."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    x = np.array(rows[0][1:], dtype=np.float64)
    data = np.array(rows[1:], dtype=np.float64).reshape(len(rows) - 1, x.size + 1)
    return data[:, 0], x, data[:, 1:]


def plot_collapse(
    series: Mapping[str, np.ndarray],
    geometry: CollapseGeometry,
    path: str | os.PathLike,
    profiles: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    title: str | None = None,
    n_snapshots: int = 5,
) -> Path:
    """Plot the collapse in the layout of the seed's figure 7: (a) deposit, (b.1–3) lengths, (c.1–3) energies.

    (a) h(x)/H_i at ``n_snapshots`` times (final deposit in black); (b.1) (X_f − L_i)/L_i,
    (b.2) (2X_g − L_i)/L_i, (b.3) (2Y_g − H_i)/H_i; (c.1) E_p/E_p⁰, (c.2) E_k/E_p⁰, (c.3) E_rot/E_p⁰,
    all against t√(g/H_i). The short vertical bar in each (b) panel is one grain diameter in that
    panel's units (as the thin lines of the seed's fig. 7b).

    Args:
        series: columns as returned by :func:`load_timeseries`.
        geometry: scales of the collapse.
        path: PNG to write.
        profiles: (t_star, x/L_i, h/H_i) as returned by :func:`load_profiles`, for panel (a).
        title: figure title.
        n_snapshots: number of surface profiles drawn in (a).

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ts = np.asarray(series["t_star"])
    fig = plt.figure(figsize=(11, 9.5), layout="constrained")
    grid = fig.add_gridspec(3, 3, height_ratios=(1.1, 1, 1))
    ax_a = fig.add_subplot(grid[0, :])
    if profiles is not None:
        pt, px, ph = profiles
        picks = np.unique(np.linspace(0, pt.size - 1, max(2, n_snapshots)).round().astype(int))
        for j, i in enumerate(picks):
            last = j == picks.size - 1
            ax_a.step(px, ph[i], where="mid", color="k" if last else plt.cm.Greys(0.3 + 0.5 * j /
                      max(1, picks.size - 1)), lw=2.0 if last else 1.0,
                      label=f"t√(g/H_i) = {pt[i]:.2f}" + (" (deposit)" if last else ""))
        ax_a.legend(fontsize=8, loc="upper right")
    ax_a.axvline(1.0, color="0.6", ls=":", lw=1)
    ax_a.set_xlabel("x / L_i")
    ax_a.set_ylabel("h / H_i")
    ax_a.set_title("(a) surface h(x, t) and final deposit", fontsize=10, loc="left")
    d = geometry.d
    panels = [
        ("runout", "(X_f − L_i)/L_i", "(b.1)", d / geometry.L_i),
        ("xg_star", "(2X_g − L_i)/L_i", "(b.2)", 2 * d / geometry.L_i),
        ("yg_star", "(2Y_g − H_i)/H_i", "(b.3)", 2 * d / geometry.H_i),
        ("ep_star", "E_p/E_p⁰", "(c.1)", None),
        ("ek_star", "E_k/E_p⁰", "(c.2)", None),
        ("erot_star", "E_rot/E_p⁰", "(c.3)", None),
    ]
    for n, (key, label, tag, bar) in enumerate(panels):
        ax = fig.add_subplot(grid[1 + n // 3, n % 3])
        y = np.asarray(series[key])
        ax.plot(ts, y, "k-", lw=1.2)
        if bar is not None and ts.size:
            x0 = ts[0] + 0.9 * (ts[-1] - ts[0])
            y0 = np.nanmin(y) + 0.1 * (np.nanmax(y) - np.nanmin(y))
            ax.plot([x0, x0], [y0, y0 + bar], color="0.4", lw=2)
        ax.set_xlabel("t √(g/H_i)")
        ax.set_ylabel(label)
        ax.set_title(tag, fontsize=10, loc="left")
    if title:
        fig.suptitle(title, fontsize=11)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
