"""Numba kernels over grains: random sequential placement, contact counting, connected clusters.

Both use a cell list of cubic cells no smaller than the largest diameter, walls on x and y, and an optional
periodic z axis (minimum image). They are O(N) and compiled with ``cache=True``.
"""

from __future__ import annotations

import numba
import numpy as np

from dem.binning import axis_cell


@numba.njit(cache=True)
def _cell_of(p, lo, inv_h, nc):
    c = np.empty(3, dtype=np.int64)
    for a in range(3):
        c[a] = axis_cell((p[a] - lo[a]) * inv_h[a], nc[a])
    return c


@numba.njit(cache=True)
def random_sequential_placement(radius, lo, hi, periodic_z, candidates, head, nxt):
    """Place spheres one after the other at the first non-overlapping candidate position.

    Args:
        radius: radii r_i [m], (N,), placed in this order.
        lo: lower box corner [m], (3,); x and y are walls (centres kept r_i inside), z periodic or walls.
        hi: upper box corner [m], (3,).
        periodic_z: whether z is periodic.
        candidates: uniform random numbers in [0, 1), (M, 3); consumed in order.
        head: work array (number of cells,) of the linked cell list, filled with -1 by the caller.
        nxt: work array (N,) of the linked cell list, filled with -1 by the caller.

    Returns:
        (x (N, 3), number placed, number of candidates used). Fewer than N placed means the candidates
        ran out; -1 means the work arrays are smaller than the cell grid.
    """
    n = radius.shape[0]
    x = np.zeros((n, 3))
    span = hi - lo
    rmax = radius.max()
    nc = np.empty(3, dtype=np.int64)
    inv_h = np.empty(3)
    for a in range(3):
        nc[a] = max(1, int(span[a] / (2.0 * rmax)))
        inv_h[a] = nc[a] / span[a]
    if head.shape[0] < nc[0] * nc[1] * nc[2] or nxt.shape[0] < n:
        return x, -1, 0  # work arrays too small
    used = 0
    placed = 0
    m = candidates.shape[0]
    for i in range(n):
        r = radius[i]
        ok = False
        while used < m and not ok:
            u = candidates[used]
            used += 1
            p = np.empty(3)
            for a in range(3):
                if a == 2 and periodic_z:
                    p[a] = lo[a] + u[a] * span[a]
                else:
                    p[a] = lo[a] + r + u[a] * (span[a] - 2.0 * r)
            c = _cell_of(p, lo, inv_h, nc)
            ok = True
            for dx in range(-1, 2):
                cx = c[0] + dx
                if cx < 0 or cx >= nc[0] or not ok:
                    continue
                for dy in range(-1, 2):
                    cy = c[1] + dy
                    if cy < 0 or cy >= nc[1] or not ok:
                        continue
                    for dz in range(-1, 2):
                        cz = c[2] + dz
                        if periodic_z:
                            cz = cz % nc[2]
                        elif cz < 0 or cz >= nc[2]:
                            continue
                        j = head[(cx * nc[1] + cy) * nc[2] + cz]
                        while j >= 0:
                            d0 = p[0] - x[j, 0]
                            d1 = p[1] - x[j, 1]
                            d2 = p[2] - x[j, 2]
                            if periodic_z:
                                d2 -= span[2] * np.rint(d2 / span[2])
                            s = r + radius[j]
                            if d0 * d0 + d1 * d1 + d2 * d2 < s * s:
                                ok = False
                                break
                            j = nxt[j]
                        if not ok:
                            break
        if not ok:
            break
        x[i] = p
        cell = (c[0] * nc[1] + c[1]) * nc[2] + c[2]
        nxt[i] = head[cell]
        head[cell] = i
        placed += 1
    return x, placed, used


@numba.njit(cache=True)
def contact_counts(x, radius, lo, hi, periodic_z):
    """Number of particle–particle contacts (overlap > 0) of each particle, (N,) int64.

    Args:
        x: positions [m], (N, 3).
        radius: radii [m], (N,).
        lo: lower box corner [m], (3,); positions outside are clamped to the edge cells.
        hi: upper box corner [m], (3,).
        periodic_z: minimum image along z with period hi[2] − lo[2].
    """
    n = x.shape[0]
    counts = np.zeros(n, dtype=np.int64)
    if n == 0:
        return counts
    span = hi - lo
    rmax = radius.max()
    nc = np.empty(3, dtype=np.int64)
    inv_h = np.empty(3)
    for a in range(3):
        nc[a] = max(1, int(span[a] / (2.0 * rmax)))
        inv_h[a] = nc[a] / span[a]
    ncell = nc[0] * nc[1] * nc[2]
    head = -np.ones(ncell, dtype=np.int64)
    nxt = -np.ones(n, dtype=np.int64)
    cells = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        c = _cell_of(x[i], lo, inv_h, nc)
        cells[i] = c
        k = (c[0] * nc[1] + c[1]) * nc[2] + c[2]
        nxt[i] = head[k]
        head[k] = i
    # z neighbours: with fewer than 3 cells along a periodic z, visit each distinct cell once
    zoff = np.arange(-1, 2) if nc[2] >= 3 or not periodic_z else np.arange(0, nc[2])
    for i in range(n):
        c = cells[i]
        for dx in range(-1, 2):
            cx = c[0] + dx
            if cx < 0 or cx >= nc[0]:
                continue
            for dy in range(-1, 2):
                cy = c[1] + dy
                if cy < 0 or cy >= nc[1]:
                    continue
                for dz in zoff:
                    if nc[2] >= 3 or not periodic_z:
                        cz = c[2] + dz
                    else:
                        cz = dz
                    if periodic_z:
                        cz = cz % nc[2]
                    elif cz < 0 or cz >= nc[2]:
                        continue
                    j = head[(cx * nc[1] + cy) * nc[2] + cz]
                    while j >= 0:
                        if j > i:
                            d0 = x[i, 0] - x[j, 0]
                            d1 = x[i, 1] - x[j, 1]
                            d2 = x[i, 2] - x[j, 2]
                            if periodic_z:
                                d2 -= span[2] * np.rint(d2 / span[2])
                            s = radius[i] + radius[j]
                            if d0 * d0 + d1 * d1 + d2 * d2 < s * s:
                                counts[i] += 1
                                counts[j] += 1
                        j = nxt[j]
    return counts


@numba.njit(cache=True)
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        nxt_i = parent[i]
        parent[i] = root
        i = nxt_i
    return root


@numba.njit(cache=True)
def connected_labels(x, radius, gap, lo, hi, periodic_z):
    """Label the clusters of grains linked by gaps below ``gap`` (|x_i − x_j| < r_i + r_j + gap).

    Args:
        x: positions [m], (N, 3).
        radius: radii [m], (N,).
        gap: largest surface gap that still links two grains [m].
        lo: lower corner of a box holding every centre [m], (3,).
        hi: upper corner [m], (3,); along a periodic z, the period is hi[2] − lo[2].
        periodic_z: minimum image along z.

    Returns:
        labels (N,) int64: the root index of each grain's cluster.
    """
    n = x.shape[0]
    parent = np.arange(n)
    if n == 0:
        return parent
    span = hi - lo
    reach = 2.0 * radius.max() + gap
    nc = np.empty(3, dtype=np.int64)
    inv_h = np.empty(3)
    for a in range(3):
        nc[a] = max(1, int(span[a] / reach))
        inv_h[a] = nc[a] / span[a]
    head = -np.ones(nc[0] * nc[1] * nc[2], dtype=np.int64)
    nxt = -np.ones(n, dtype=np.int64)
    cells = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        c = _cell_of(x[i], lo, inv_h, nc)
        cells[i] = c
        k = (c[0] * nc[1] + c[1]) * nc[2] + c[2]
        nxt[i] = head[k]
        head[k] = i
    few_z = periodic_z and nc[2] < 3
    for i in range(n):
        c = cells[i]
        for dx in range(-1, 2):
            cx = c[0] + dx
            if cx < 0 or cx >= nc[0]:
                continue
            for dy in range(-1, 2):
                cy = c[1] + dy
                if cy < 0 or cy >= nc[1]:
                    continue
                for m in range(nc[2] if few_z else 3):
                    if few_z:
                        cz = m
                    else:
                        cz = c[2] + m - 1
                        if periodic_z:
                            cz = cz % nc[2]
                        elif cz < 0 or cz >= nc[2]:
                            continue
                    j = head[(cx * nc[1] + cy) * nc[2] + cz]
                    while j >= 0:
                        if j > i:
                            d0 = x[i, 0] - x[j, 0]
                            d1 = x[i, 1] - x[j, 1]
                            d2 = x[i, 2] - x[j, 2]
                            if periodic_z:
                                d2 -= span[2] * np.rint(d2 / span[2])
                            s = radius[i] + radius[j] + gap
                            if d0 * d0 + d1 * d1 + d2 * d2 < s * s:
                                ri = _find(parent, i)
                                rj = _find(parent, j)
                                if ri != rj:
                                    parent[max(ri, rj)] = min(ri, rj)
                        j = nxt[j]
    for i in range(n):
        parent[i] = _find(parent, i)
    return parent
