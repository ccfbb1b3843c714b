"""Uniform cell binning of points: the cell of a point and a counting sort of points by cell.

One kernel for every point binning of the project: the DEM's cell lists (:mod:`dem.neighbours`), the
grain kernels of the packing (:mod:`dem._grain_kernels`) and the IBM indicator's background grid
(``vansfem.ibm.indicator``). It lives in dem/ because dem must never import vansfem; vansfem imports it.

Conventions (the DEM's, kept bit for bit):

- the cell of x along axis a is ⌊(x_a − lower_a) · inv_h_a⌋ clamped to [0, n_a − 1] (points outside the
  grid go to the edge cells; the clamp is monotone and 1-Lipschitz, so points closer than a cell edge
  stay in the same or adjacent cells);
- the flat index of cell (c_x, c_y, c_z) is (c_z n_y + c_y) n_x + c_x (x fastest);
- the counting sort is stable: within a cell, points keep their input order; ``start`` (n_cells + 1)
  and ``order`` (n) are the CSR arrays: the points of cell c are ``order[start[c]:start[c + 1]]``.

Multiplying by the inverse edge rather than dividing by the edge is the faster form (benchmarks/
binning.py); a query that reads the grid must compute its cell range with the same formula.

numba's on-disk cache (``cache=True``) does not see a change of a function compiled into a caller in
another module: after editing this file, delete the ``__pycache__/*.nbi|*.nbc`` of dem/ and of the
users.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["axis_cell", "cell_index", "cell_indices", "counting_sort", "bin_points"]

# the DEM's flags (dem/neighbours.py): no flag changes the two operations a cell index takes
JIT = {"cache": True, "error_model": "numpy", "fastmath": {"nsz", "arcp", "contract"}, "nogil": True}


@numba.njit(inline="always", cache=True)
def axis_cell(t, n):
    """⌊t⌋ clamped to [0, n − 1], for t = (x_a − lower_a) · inv_h_a the scaled coordinate."""
    c = int(math.floor(t))
    return min(max(c, 0), n - 1)


@numba.njit(inline="always", **JIT)
def cell_index(x0, x1, x2, lower, inv_h, ncell):
    """Flat index (c_z n_y + c_y) n_x + c_x of the cell holding the point (x0, x1, x2) [m]."""
    cx = axis_cell((x0 - lower[0]) * inv_h[0], ncell[0])
    cy = axis_cell((x1 - lower[1]) * inv_h[1], ncell[1])
    cz = axis_cell((x2 - lower[2]) * inv_h[2], ncell[2])
    return (cz * ncell[1] + cy) * ncell[0] + cx


@numba.njit(**JIT)
def cell_indices(x, lower, inv_h, ncell, cell):
    """cell[i] = the flat cell index of x[i] (x: (n, 3) [m]; lower (3,) [m]; inv_h (3,) [1/m]; ncell (3,))."""
    for i in range(x.shape[0]):
        cell[i] = cell_index(x[i, 0], x[i, 1], x[i, 2], lower, inv_h, ncell)


@numba.njit(**JIT)
def counting_sort(cell, n_cells):
    """Stable counting sort of the points by cell, O(n + n_cells).

    Args:
        cell: (n,) int64 cell index of each point, in [0, n_cells).
        n_cells: number of cells.

    Returns:
        (start (n_cells + 1,), order (n,)): the points of cell c are order[start[c]:start[c + 1]].
    """
    n = cell.shape[0]
    start = np.zeros(n_cells + 1, dtype=np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    order = np.empty(n, dtype=np.int64)
    fill = start[:-1].copy()
    for i in range(n):
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1
    return start, order


@numba.njit(**JIT)
def bin_points(x, lower, inv_h, ncell):
    """Bin the points x (n, 3) [m] on the grid (lower, inv_h, ncell): (cell, start, order).

    ``cell`` (n,) is each point's flat cell index; ``start``/``order`` as in :func:`counting_sort`.
    """
    n = x.shape[0]
    cell = np.empty(n, dtype=np.int64)
    cell_indices(x, lower, inv_h, ncell, cell)
    start, order = counting_sort(cell, ncell[0] * ncell[1] * ncell[2])
    return cell, start, order
