"""Cell lists and the Verlet neighbour list (half list in CSR form) with history carry-over.

A rebuild (1) bins the particles into cells of edge ≥ 2 r_max + skin, (2) sorts the particles by
cell (counting sort, O(N + cells)) and permutes every per-particle array so that neighbours are
close in memory, (3) builds the half list: row i holds the j > i with |x_i − x_j| < r_i + r_j + skin
(minimum image on periodic axes), and the particle–wall list (i, w) with distance < r_i + skin,
(4) carries the tangential history of every pair over to the new list (sign flipped when the sort
reversed the pair's order). All O(N).
"""

from __future__ import annotations

import numba
import numpy as np

# the cell of each particle: the shared binning kernel (⌊(x − lower)·inv_h⌋ clamped, x fastest)
from dem.binning import cell_indices as _cell_of

__all__ = ["CellGrid", "rebuild", "grid_for"]

FASTMATH = {"nsz", "arcp", "contract"}
JIT = {"cache": True, "error_model": "numpy", "fastmath": FASTMATH, "nogil": True}


@numba.njit(inline="always")
def pair_distance2(x, i, j, box_len, periodic):
    """|x_i − x_j|² with the minimum image on periodic axes [m²]."""
    dd = 0.0
    for a in range(3):
        d = x[i, a] - x[j, a]
        if periodic[a]:
            if d > 0.5 * box_len[a]:
                d -= box_len[a]
            elif d < -0.5 * box_len[a]:
                d += box_len[a]
        dd += d * d
    return dd


class CellGrid:
    """Cell grid over the domain box.

    Attributes:
        ncell: number of cells per axis (3,) int64.
        inv_h: inverse cell edge per axis (3,) [1/m].
        cutoff: list cut-off 2 r_max + skin [m].
    """

    def __init__(self, ncell: np.ndarray, inv_h: np.ndarray, cutoff: float) -> None:
        self.ncell = ncell
        self.inv_h = inv_h
        self.cutoff = cutoff

    @property
    def n_cells(self) -> int:
        """Total number of cells."""
        return int(np.prod(self.ncell))


def grid_for(lower: np.ndarray, upper: np.ndarray, cutoff: float, n_particles: int) -> CellGrid:
    """Cells of edge ≥ cutoff; coarsened so that the grid holds at most ~4 N + 64 cells.

    Args:
        lower: box lower corner [m].
        upper: box upper corner [m].
        cutoff: minimum cell edge [m].
        n_particles: N, to bound the memory of sparse scenes.
    """
    length = upper - lower
    h = cutoff
    max_cells = 4 * n_particles + 64
    while True:
        ncell = np.maximum(1, np.floor(length / h)).astype(np.int64)
        if int(np.prod(ncell)) <= max_cells:
            break
        h *= 1.2
    inv_h = ncell / length
    return CellGrid(ncell, inv_h.astype(np.float64), cutoff)


@numba.njit(**JIT)
def _permute2(a, order, tmp):
    n = order.shape[0]
    for k in range(n):
        o = order[k]
        for c in range(a.shape[1]):
            tmp[k, c] = a[o, c]
    for k in range(n):
        for c in range(a.shape[1]):
            a[k, c] = tmp[k, c]


@numba.njit(**JIT)
def _permute1(a, order, tmp):
    n = order.shape[0]
    for k in range(n):
        tmp[k] = a[order[k]]
    for k in range(n):
        a[k] = tmp[k]


@numba.njit(**JIT)
def _permute1i(a, order, tmp):
    n = order.shape[0]
    for k in range(n):
        tmp[k] = a[order[k]]
    for k in range(n):
        a[k] = tmp[k]


@numba.njit(**JIT)
def _permute3(a, order, tmp):
    # a: (N, W, 3)
    n = order.shape[0]
    nw = a.shape[1]
    for k in range(n):
        o = order[k]
        for w in range(nw):
            for c in range(3):
                tmp[k, w, c] = a[o, w, c]
    for k in range(n):
        for w in range(nw):
            for c in range(3):
                a[k, w, c] = tmp[k, w, c]


@numba.njit(**JIT)
def _axis_offsets(ncell_a, periodic_a):
    # range of cell offsets to visit along one axis, without visiting a periodic cell twice
    if periodic_a and ncell_a == 1:
        return 0, 0
    if periodic_a and ncell_a == 2:
        return 0, 1
    return -1, 1


@numba.njit(**JIT)
def _half_list(x, rad, skin, cell, cstart, members, sort, ncell, periodic, box_len, nbr, start):
    """Fill the half list (row i: the j > i within r_i + r_j + skin) into nbr, up to its capacity.

    Returns:
        The number of pairs found (larger than nbr.size when nbr was too small: call again).
    """
    n = x.shape[0]
    cap = nbr.shape[0]
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    lx, ly, lz = box_len[0], box_len[1], box_len[2]
    px, py, pz = periodic[0], periodic[1], periodic[2]
    any_per = px or py or pz
    ox0, ox1 = _axis_offsets(nx, px)
    oy0, oy1 = _axis_offsets(ny, py)
    oz0, oz1 = _axis_offsets(nz, pz)
    npairs = 0
    for i in range(n):
        start[i] = npairs
        c = cell[i]
        cx = c % nx
        cy = (c // nx) % ny
        cz = c // (nx * ny)
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        ri = rad[i] + skin
        # the x-cells of a stencil row, as at most two contiguous cell ranges
        kx_lo = cx + ox0
        kx_hi = cx + ox1
        rb0 = 0
        rb1 = -1
        if px:
            if kx_lo < 0:
                ra0 = kx_lo + nx
                ra1 = nx - 1
                rb1 = kx_hi
            elif kx_hi >= nx:
                ra0 = kx_lo
                ra1 = nx - 1
                rb1 = kx_hi - nx
            else:
                ra0 = kx_lo
                ra1 = kx_hi
        else:
            ra0 = max(kx_lo, 0)
            ra1 = min(kx_hi, nx - 1)
        for oz in range(oz0, oz1 + 1):
            kz = cz + oz
            if kz < 0 or kz >= nz:
                if not pz:
                    continue
                kz = kz % nz
            for oy in range(oy0, oy1 + 1):
                ky = cy + oy
                if ky < 0 or ky >= ny:
                    if not py:
                        continue
                    ky = ky % ny
                row = (kz * ny + ky) * nx
                for part in range(2):
                    if part == 0:
                        a = cstart[row + ra0]
                        b = cstart[row + ra1 + 1]
                    else:
                        if rb1 < rb0:
                            break
                        a = cstart[row + rb0]
                        b = cstart[row + rb1 + 1]
                    if sort and a <= i:
                        # sorted by cell: members[m] == m, keep j > i only
                        a = i + 1
                    for m in range(a, b):
                        j = members[m]
                        if not sort and j <= i:
                            continue
                        d0 = xi0 - x[j, 0]
                        d1 = xi1 - x[j, 1]
                        d2 = xi2 - x[j, 2]
                        if any_per:
                            if px:
                                if d0 > 0.5 * lx:
                                    d0 -= lx
                                elif d0 < -0.5 * lx:
                                    d0 += lx
                            if py:
                                if d1 > 0.5 * ly:
                                    d1 -= ly
                                elif d1 < -0.5 * ly:
                                    d1 += ly
                            if pz:
                                if d2 > 0.5 * lz:
                                    d2 -= lz
                                elif d2 < -0.5 * lz:
                                    d2 += lz
                        rc = ri + rad[j]
                        if d0 * d0 + d1 * d1 + d2 * d2 < rc * rc:
                            if npairs < cap:
                                nbr[npairs] = j
                            npairs += 1
    start[n] = npairs
    return npairs


@numba.njit(**JIT)
def rebuild(
    vec2,            # tuple of (N, 3) per-particle arrays to permute (x first)
    vec1,            # tuple of (N,) float per-particle arrays to permute (radius first)
    ids,             # (N,) int64 caller index of each working slot, permuted
    whist,           # (N, W, 3) particle–wall history, permuted
    start_old, nbr_old, hist_old,
    lower, box_len, inv_h, ncell, periodic, skin,
    wall_p, wall_n, wall_on, sort,
):
    """Sort by cell, build the half list and the wall list, carry the history over.

    Returns:
        (start, nbr, hist, wp_i, wp_w, n_wall_pairs)
    """
    x = vec2[0]
    rad = vec1[0]
    n = x.shape[0]
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    ncells = nx * ny * nz
    cell = np.empty(n, dtype=np.int64)
    _cell_of(x, lower, inv_h, ncell, cell)

    # counting sort by cell: order[new] = old
    cstart = np.zeros(ncells + 1, dtype=np.int64)
    for i in range(n):
        cstart[cell[i] + 1] += 1
    for c in range(ncells):
        cstart[c + 1] += cstart[c]
    order = np.empty(n, dtype=np.int64)
    if sort:
        pos = cstart[:-1].copy()
        for i in range(n):
            c = cell[i]
            order[pos[c]] = i
            pos[c] += 1
    else:
        # keep the order; still need particles grouped by cell for the search
        for i in range(n):
            order[i] = i
    newidx = np.empty(n, dtype=np.int64)
    for k in range(n):
        newidx[order[k]] = k

    if sort:
        tmp2 = np.empty((n, 3))
        for a in vec2:
            _permute2(a, order, tmp2)
        tmp1 = np.empty(n)
        for a in vec1:
            _permute1(a, order, tmp1)
        tmpi = np.empty(n, dtype=np.int64)
        _permute1i(ids, order, tmpi)
        _permute1i(cell, order, tmpi)
        if whist.shape[1] > 0:
            tmp3 = np.empty_like(whist)
            _permute3(whist, order, tmp3)
        members = np.arange(n)
    else:
        # members of each cell, listed cell by cell
        members = np.empty(n, dtype=np.int64)
        pos = cstart[:-1].copy()
        for i in range(n):
            c = cell[i]
            members[pos[c]] = i
            pos[c] += 1

    # half neighbour list, CSR (capacity from the previous list; rebuilt once if too small)
    cap = max(64, nbr_old.shape[0] + nbr_old.shape[0] // 4 + 2 * n)
    nbr = np.empty(cap, dtype=np.int32)
    start = np.empty(n + 1, dtype=np.int64)
    npairs = _half_list(x, rad, skin, cell, cstart, members, sort, ncell, periodic, box_len, nbr,
                        start)
    if npairs > cap:
        nbr = np.empty(npairs, dtype=np.int32)
        npairs = _half_list(x, rad, skin, cell, cstart, members, sort, ncell, periodic, box_len,
                            nbr, start)
    nbr = nbr[:npairs].copy()
    hist = np.zeros((npairs, 3))

    # carry the tangential history over (pairs with a non-zero spring only)
    n_old = start_old.shape[0] - 1
    if n_old == n:
        for io in range(n_old):
            for k in range(start_old[io], start_old[io + 1]):
                h0 = hist_old[k, 0]
                h1 = hist_old[k, 1]
                h2 = hist_old[k, 2]
                if h0 == 0.0 and h1 == 0.0 and h2 == 0.0:
                    continue
                a = newidx[io]
                b = newidx[nbr_old[k]]
                sgn = 1.0
                if a > b:
                    a, b = b, a
                    sgn = -1.0
                for kk in range(start[a], start[a + 1]):
                    if nbr[kk] == b:
                        hist[kk, 0] = sgn * h0
                        hist[kk, 1] = sgn * h1
                        hist[kk, 2] = sgn * h2
                        break

    # particle–wall list
    nw = wall_p.shape[0]
    n_on = 0
    for w in range(nw):
        if wall_on[w]:
            n_on += 1
    wp_i = np.empty(max(1, n * n_on), dtype=np.int32)
    wp_w = np.empty(max(1, n * n_on), dtype=np.int32)
    nwp = 0
    for i in range(n):
        for w in range(nw):
            if not wall_on[w]:
                continue
            dist = ((x[i, 0] - wall_p[w, 0]) * wall_n[w, 0]
                    + (x[i, 1] - wall_p[w, 1]) * wall_n[w, 1]
                    + (x[i, 2] - wall_p[w, 2]) * wall_n[w, 2])
            if dist < rad[i] + skin:
                wp_i[nwp] = i
                wp_w[nwp] = w
                nwp += 1
            else:
                whist[i, w, 0] = 0.0
                whist[i, w, 1] = 0.0
                whist[i, w, 2] = 0.0
    return start, nbr, hist, wp_i[:nwp].copy(), wp_w[:nwp].copy(), nwp
