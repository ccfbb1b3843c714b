"""Cell-binning kernels: points binned per second, the former implementations against dem.binning.

Prints one JSON object on stdout. Points: uniform random in the unit cube (seed 0); the grid has
about 2 points per cell (cubic cells, edge (2/n)^{1/3}); every kernel returns the per-cell lists of
the same grid (checked at 10⁴ points: every kernel puts the same points in every cell). Each time is the
best of ``--repeat`` calls after one untimed call (numba compilation), single thread.

Kernels (the former ones are frozen copies of the code they replaced, so that the comparison stays
reproducible):

- ``dem_neighbours``: dem/neighbours.py `_cell_of` (⌊(x − lo)·inv_h⌋, clamped) + the counting sort
  of `rebuild`;
- ``grain_kernels``: dem/_grain_kernels.py `_cell_of` (a (3,) array per point, truncation) + the linked
  list (head/next) of `contact_counts`;
- ``indicator``: vansfem/ibm/indicator.py `_build_grid` (⌊(x − o)/h⌋ with a (3,) array per point, x-major
  cells) + counting sort;
- ``box_grid``: vansfem/coupling/kernels.py `build_box_grid` with zero-size boxes (how
  vansfem/coupling/projection.py bins the cell centroids): two passes with ⌊(x − o)/h⌋ per axis;
- ``binning``: dem/binning.py `bin_points` (the shared kernel).

Usage:
  python benchmarks/binning.py [--sizes 1e4 1e5 1e6] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dem.binning import bin_points  # noqa: E402
from vansfem.coupling.kernels import build_box_grid  # noqa: E402

FAST = {"cache": True, "error_model": "numpy", "fastmath": {"nsz", "arcp", "contract"}, "nogil": True}


# ---- former implementations (frozen) ------------------------------------------------------------
@numba.njit(**FAST)
def _old_neighbours(x, lower, inv_h, ncell):
    n = x.shape[0]
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    cell = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx = int(math.floor((x[i, 0] - lower[0]) * inv_h[0]))
        cy = int(math.floor((x[i, 1] - lower[1]) * inv_h[1]))
        cz = int(math.floor((x[i, 2] - lower[2]) * inv_h[2]))
        cx = min(max(cx, 0), nx - 1)
        cy = min(max(cy, 0), ny - 1)
        cz = min(max(cz, 0), nz - 1)
        cell[i] = (cz * ny + cy) * nx + cx
    ncells = nx * ny * nz
    cstart = np.zeros(ncells + 1, dtype=np.int64)
    for i in range(n):
        cstart[cell[i] + 1] += 1
    for c in range(ncells):
        cstart[c + 1] += cstart[c]
    order = np.empty(n, dtype=np.int64)
    pos = cstart[:-1].copy()
    for i in range(n):
        c = cell[i]
        order[pos[c]] = i
        pos[c] += 1
    return cstart, order


@numba.njit(cache=True)
def _old_grain_cell(p, lo, inv_h, nc):
    c = np.empty(3, dtype=np.int64)
    for a in range(3):
        k = int((p[a] - lo[a]) * inv_h[a])
        if k < 0:
            k = 0
        if k >= nc[a]:
            k = nc[a] - 1
        c[a] = k
    return c


@numba.njit(cache=True)
def _old_grain_kernels(x, lo, inv_h, nc):
    n = x.shape[0]
    head = -np.ones(nc[0] * nc[1] * nc[2], dtype=np.int64)
    nxt = -np.ones(n, dtype=np.int64)
    cells = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        c = _old_grain_cell(x[i], lo, inv_h, nc)
        cells[i] = c
        k = (c[0] * nc[1] + c[1]) * nc[2] + c[2]
        nxt[i] = head[k]
        head[k] = i
    return head, nxt


@numba.njit(cache=True)
def _old_indicator(points, origin, h, ncell):
    n = points.shape[0]
    cell_of = np.empty(n, dtype=np.int64)
    counts = np.zeros(ncell[0] * ncell[1] * ncell[2] + 1, dtype=np.int64)
    for i in range(n):
        c = np.empty(3, dtype=np.int64)
        for k in range(3):
            ck = int(math.floor((points[i, k] - origin[k]) / h))
            c[k] = min(max(ck, 0), ncell[k] - 1)
        cid = (c[0] * ncell[1] + c[1]) * ncell[2] + c[2]
        cell_of[i] = cid
        counts[cid + 1] += 1
    for c in range(counts.shape[0] - 1):
        counts[c + 1] += counts[c]
    start = counts.copy()
    order = np.empty(n, dtype=np.int64)
    fill = counts[:-1].copy()
    for i in range(n):
        cid = cell_of[i]
        order[fill[cid]] = i
        fill[cid] += 1
    return start, order


# ---- harness -----------------------------------------------------------------------------------
def _best(fn, repeat: int) -> float:
    fn()
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _lists_x_fastest(start, order, ncell):
    """Per cell (x-fastest flat index) the sorted member list, for the cross-check."""
    return [np.sort(order[start[c]:start[c + 1]]) for c in range(int(np.prod(ncell)))]


def run(n: int, repeat: int) -> dict:
    rng = np.random.default_rng(0)
    x = rng.random((n, 3))
    h = (2.0 / n) ** (1.0 / 3.0)
    nc1 = max(1, int(1.0 / h))
    ncell = np.full(3, nc1, dtype=np.int64)
    lo = np.zeros(3)
    # ⌊x·nc⌋ and ⌊x/(1/nc)⌋ differ only within an ulp of a cell face: never for these random points
    inv_h = ncell.astype(float)
    hh = 1.0 / nc1
    out = {"n_points": n, "n_cells": int(np.prod(ncell)), "seconds": {}, "points_per_second": {}}
    kernels = {
        "dem_neighbours": lambda: _old_neighbours(x, lo, inv_h, ncell),
        "grain_kernels": lambda: _old_grain_kernels(x, lo, inv_h, ncell),
        "indicator": lambda: _old_indicator(x, lo, hh, ncell),
        "box_grid": lambda: build_box_grid(x, x, lo, np.full(3, hh), ncell),
        "binning": lambda: bin_points(x, lo, inv_h, ncell),
    }
    for name, fn in kernels.items():
        t = _best(fn, repeat)
        out["seconds"][name] = t
        out["points_per_second"][name] = n / t
    # cross-check on the smallest size only (the python loop over cells is slow)
    if n <= 10**4:
        ref = _lists_x_fastest(*_old_neighbours(x, lo, inv_h, ncell), ncell)
        _, s, o = bin_points(x, lo, inv_h, ncell)
        assert all(np.array_equal(a, b) for a, b in zip(ref, _lists_x_fastest(s, o, ncell), strict=True))
        bs, bo = build_box_grid(x, x, lo, np.full(3, hh), ncell)
        assert all(np.array_equal(a, b) for a, b in zip(ref, _lists_x_fastest(bs, bo, ncell), strict=True))
        # the former indicator numbered its cells z fastest: (c_x n_y + c_y) n_z + c_z
        ist, iod = _old_indicator(x, lo, hh, ncell)
        nx, ny, nz = ncell
        for c in range(int(np.prod(ncell))):
            cx, cy, cz = c % nx, (c // nx) % ny, c // (nx * ny)
            k = (cx * ny + cy) * nz + cz
            assert np.array_equal(ref[c], np.sort(iod[ist[k]:ist[k + 1]]))
        # the linked lists of the former grain kernels hold the same members
        head, nxt = _old_grain_kernels(x, lo, inv_h, ncell)
        for c in range(int(np.prod(ncell))):
            cx, cy, cz = c % nx, (c // nx) % ny, c // (nx * ny)
            members, j = [], head[(cx * ny + cy) * nz + cz]
            while j >= 0:
                members.append(j)
                j = nxt[j]
            assert np.array_equal(ref[c], np.sort(np.array(members, dtype=np.int64)))
        out["checked"] = True
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    if args.repeat < 1:
        raise SystemExit(f"--repeat = {args.repeat} is out of range: allowed >= 1")
    numba.set_num_threads(1)
    res = {"benchmark": "binning", "machine": platform.processor() or platform.machine(),
           "python": platform.python_version(), "numba": numba.__version__,
           "runs": [run(int(n), args.repeat) for n in args.sizes]}
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
