"""Numba kernels of `vansfem.coupling.projection` (particles ↔ mesh).

Everything here works on plain arrays so that it never imports dolfinx. Conventions:

- ``E`` (n_monomials, tdim) int64: exponents of the monomials that span a Lagrange element on its
  reference cell; ``C`` (n_dofs, n_monomials) float64: the element's basis in that monomial set,
  ψ_j(ξ) = Σ_k C[j, k] Π_d ξ_d^E[k, d]. The geometry map uses the same representation (``Eg``, ``Cg``).
- Cells are the rank's owned cells 0 … n_cells − 1; ``geom_dofs`` (n_cells, n_nodes) gives their
  geometry nodes in ``geom_x`` (n_nodes_total, gdim).
- Uniform background grids (bin size ``h[d]`` along axis d, ``nb[d]`` bins from ``origin``) are CSR
  arrays: ``bptr`` (n_bins + 1), ``bidx``; the bin of integer coordinates (b_0, …, b_{D−1}) is
  b_0 + nb_0 (b_1 + nb_1 b_2).
"""

import math

import numba
import numpy as np

# ---------------------------------------------------------------------------------------------
# reference-cell algebra


@numba.njit(cache=True)
def _monomials(E, xi, m, dm, want_grad):
    """Monomials m_k(ξ) = Π_d ξ_d^E[k, d] and, if want_grad, ∂m_k/∂ξ_d into dm[k, d]."""
    nm, tdim = E.shape
    for k in range(nm):
        val = 1.0
        for d in range(tdim):
            for _ in range(E[k, d]):
                val *= xi[d]
        m[k] = val
        if want_grad:
            for d in range(tdim):
                e = E[k, d]
                if e == 0:
                    dm[k, d] = 0.0
                    continue
                g = float(e)
                for dd in range(tdim):
                    ee = E[k, dd] - 1 if dd == d else E[k, dd]
                    for _ in range(ee):
                        g *= xi[dd]
                dm[k, d] = g


@numba.njit(cache=True)
def _basis(C, m, dm, psi, dpsi, want_grad):
    """ψ_j = Σ_k C[j, k] m_k and (if want_grad) ∂ψ_j/∂ξ_d."""
    nd, nm = C.shape
    tdim = dm.shape[1]
    for j in range(nd):
        s = 0.0
        for k in range(nm):
            s += C[j, k] * m[k]
        psi[j] = s
        if want_grad:
            for d in range(tdim):
                s = 0.0
                for k in range(nm):
                    s += C[j, k] * dm[k, d]
                dpsi[j, d] = s


@numba.njit(cache=True)
def _invert(J, Jinv, n):
    """Inverse of the n × n matrix J (n = 2 or 3) into Jinv; returns det J."""
    if n == 2:
        det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
        Jinv[0, 0] = J[1, 1] / det
        Jinv[0, 1] = -J[0, 1] / det
        Jinv[1, 0] = -J[1, 0] / det
        Jinv[1, 1] = J[0, 0] / det
        return det
    det = (
        J[0, 0] * (J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1])
        - J[0, 1] * (J[1, 0] * J[2, 2] - J[1, 2] * J[2, 0])
        + J[0, 2] * (J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0])
    )
    Jinv[0, 0] = (J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1]) / det
    Jinv[0, 1] = (J[0, 2] * J[2, 1] - J[0, 1] * J[2, 2]) / det
    Jinv[0, 2] = (J[0, 1] * J[1, 2] - J[0, 2] * J[1, 1]) / det
    Jinv[1, 0] = (J[1, 2] * J[2, 0] - J[1, 0] * J[2, 2]) / det
    Jinv[1, 1] = (J[0, 0] * J[2, 2] - J[0, 2] * J[2, 0]) / det
    Jinv[1, 2] = (J[0, 2] * J[1, 0] - J[0, 0] * J[1, 2]) / det
    Jinv[2, 0] = (J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0]) / det
    Jinv[2, 1] = (J[0, 1] * J[2, 0] - J[0, 0] * J[2, 1]) / det
    Jinv[2, 2] = (J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]) / det
    return det


@numba.njit(cache=True)
def _jacobian(c, xi, geom_x, geom_dofs, Cg, Eg, mg, dmg, N, dN, J, xphys):
    """Geometry map of cell c at ξ: x(ξ) into xphys and J = ∂x/∂ξ into J."""
    gdim = geom_x.shape[1]
    tdim = Eg.shape[1]
    # np.bool_, not True/False: a literal makes numba compile one more specialisation per value
    _monomials(Eg, xi, mg, dmg, np.bool_(True))
    _basis(Cg, mg, dmg, N, dN, np.bool_(True))
    for a in range(gdim):
        xphys[a] = 0.0
        for d in range(tdim):
            J[a, d] = 0.0
    for j in range(geom_dofs.shape[1]):
        node = geom_dofs[c, j]
        for a in range(gdim):
            X = geom_x[node, a]
            xphys[a] += N[j] * X
            for d in range(tdim):
                J[a, d] += X * dN[j, d]


@numba.njit(cache=True)
def _inside(xi, simplex, tol):
    tdim = xi.shape[0]
    if simplex:
        s = 0.0
        for d in range(tdim):
            if xi[d] < -tol:
                return False
            s += xi[d]
        return s <= 1.0 + tol
    for d in range(tdim):
        if xi[d] < -tol or xi[d] > 1.0 + tol:
            return False
    return True


@numba.njit(cache=True)
def _pull_back(c, x, geom_x, geom_dofs, Cg, Eg, xi0, maxit, xi, mg, dmg, N, dN, J, Jinv, xphys):
    """Reference coordinates ξ of the physical point x in cell c (Newton; one step if affine)."""
    tdim = Eg.shape[1]
    for d in range(tdim):
        xi[d] = xi0[d]
    for _ in range(maxit):
        _jacobian(c, xi, geom_x, geom_dofs, Cg, Eg, mg, dmg, N, dN, J, xphys)
        _invert(J, Jinv, tdim)
        step = 0.0
        for d in range(tdim):
            delta = 0.0
            for a in range(tdim):
                delta += Jinv[d, a] * (x[a] - xphys[a])
            xi[d] += delta
            step = max(step, abs(delta))
        if step < 1e-14:
            break


@numba.njit(cache=True)
def _reference_coordinates(
    c, x, Ainv, x0, geom_x, geom_dofs, Cg, Eg, xi0, maxit, xi, mg, dmg, N, dN, J, Jinv, xphys
):
    """ξ of x in cell c: ξ = A⁻¹ (x − x_0) for affine cells (``Ainv`` non-empty), else Newton."""
    if Ainv.shape[0] > 0:
        for d in range(xi.shape[0]):
            s = 0.0
            for a in range(x.shape[0]):
                s += Ainv[c, d, a] * (x[a] - x0[c, a])
            xi[d] = s
        return
    _pull_back(c, x, geom_x, geom_dofs, Cg, Eg, xi0, maxit, xi, mg, dmg, N, dN, J, Jinv, xphys)


# ---------------------------------------------------------------------------------------------
# background grids


@numba.njit(cache=True)
def _box_bins(lo, hi, c, origin, h, nb, blo, bhi):
    gdim = lo.shape[1]
    for d in range(3):
        blo[d] = 0
        bhi[d] = 0
    for d in range(gdim):
        blo[d] = min(max(int(math.floor((lo[c, d] - origin[d]) / h[d])), 0), nb[d] - 1)
        bhi[d] = min(max(int(math.floor((hi[c, d] - origin[d]) / h[d])), 0), nb[d] - 1)


@numba.njit(cache=True)
def build_box_grid(lo, hi, origin, h, nb):
    """CSR bins of a uniform grid holding every box [lo_c, hi_c] in each bin it overlaps."""
    n, gdim = lo.shape
    nbins = 1
    for d in range(gdim):
        nbins *= nb[d]
    n1 = nb[0]
    n2 = nb[0] * nb[1] if gdim > 1 else 0
    count = np.zeros(nbins + 1, dtype=np.int64)
    blo = np.zeros(3, dtype=np.int64)
    bhi = np.zeros(3, dtype=np.int64)
    for c in range(n):
        _box_bins(lo, hi, c, origin, h, nb, blo, bhi)
        for k2 in range(blo[2], bhi[2] + 1):
            for k1 in range(blo[1], bhi[1] + 1):
                for k0 in range(blo[0], bhi[0] + 1):
                    count[k0 + n1 * k1 + n2 * k2 + 1] += 1
    for b in range(nbins):
        count[b + 1] += count[b]
    idx = np.empty(count[nbins], dtype=np.int64)
    fill = count[:-1].copy()
    for c in range(n):
        _box_bins(lo, hi, c, origin, h, nb, blo, bhi)
        for k2 in range(blo[2], bhi[2] + 1):
            for k1 in range(blo[1], bhi[1] + 1):
                for k0 in range(blo[0], bhi[0] + 1):
                    b = k0 + n1 * k1 + n2 * k2
                    idx[fill[b]] = c
                    fill[b] += 1
    return count, idx


# ---------------------------------------------------------------------------------------------
# point location with a per-particle cache


@numba.njit(cache=True)
def locate(
    xp,
    cells,
    xi_all,
    geom_x,
    geom_dofs,
    Cg,
    Eg,
    simplex,
    xi0,
    maxit,
    tol,
    origin,
    h,
    nb,
    bptr,
    bidx,
    key,
    Ainv,
    x0,
):
    """Update the cached cell of every particle; return how many changed cell.

    A particle whose cached cell still contains it (reference coordinates inside to ``tol``) keeps
    it; the others are searched in the bin of their centre, and the containing cell of smallest
    ``key`` is taken (deterministic whatever the cell numbering). Not found: cell −1.
    """
    npart, gdim = xp.shape
    tdim = Eg.shape[1]
    nn = geom_dofs.shape[1]
    nmg = Eg.shape[0]
    xi = np.zeros(tdim)
    best_xi = np.zeros(tdim)
    mg = np.zeros(nmg)
    dmg = np.zeros((nmg, tdim))
    N = np.zeros(nn)
    dN = np.zeros((nn, tdim))
    J = np.zeros((gdim, tdim))
    Jinv = np.zeros((tdim, gdim))
    xphys = np.zeros(gdim)
    changed = 0
    for i in range(npart):
        c = cells[i]
        if c >= 0:
            _reference_coordinates(
                c, xp[i], Ainv, x0, geom_x, geom_dofs, Cg, Eg, xi0, maxit, xi, mg, dmg, N, dN, J, Jinv, xphys
            )
            if _inside(xi, simplex, tol):
                for d in range(tdim):
                    xi_all[i, d] = xi[d]
                continue
        best = -1
        best_key = np.inf
        b = 0
        stride = 1
        outside = False
        for d in range(gdim):
            k = int(math.floor((xp[i, d] - origin[d]) / h[d]))
            if k < 0 or k >= nb[d]:
                outside = True
                break
            b += stride * k
            stride *= nb[d]
        if not outside:
            for s in range(bptr[b], bptr[b + 1]):
                cc = bidx[s]
                if key[cc] >= best_key:
                    continue
                _reference_coordinates(
                    cc,
                    xp[i],
                    Ainv,
                    x0,
                    geom_x,
                    geom_dofs,
                    Cg,
                    Eg,
                    xi0,
                    maxit,
                    xi,
                    mg,
                    dmg,
                    N,
                    dN,
                    J,
                    Jinv,
                    xphys,
                )
                if _inside(xi, simplex, tol):
                    best = cc
                    best_key = key[cc]
                    for d in range(tdim):
                        best_xi[d] = xi[d]
        if best != c:
            changed += 1
        cells[i] = best
        for d in range(tdim):
            xi_all[i, d] = best_xi[d] if best >= 0 else 0.0
    return changed


# ---------------------------------------------------------------------------------------------
# evaluation of a Lagrange field at located particles (mesh → particles)


@numba.njit(cache=True)
def evaluate(cells, xi_all, mask, E, C, dofs, bs, f, want_grad, geom_x, geom_dofs, Cg, Eg, Ainv, val, grad):
    """val[i, b] += u_b(x_i), grad[i, b, a] += ∂u_b/∂x_a(x_i) for the particles with mask[i].

    ``f`` is the local dof array of a (blocked, block size ``bs``) Lagrange/DG function whose cell
    dofs are ``dofs``; ``Ainv`` (n_cells, tdim, gdim) the inverse Jacobians of affine cells, or empty.
    """
    npart = cells.shape[0]
    tdim = E.shape[1]
    gdim = geom_x.shape[1]
    nm = E.shape[0]
    nd = dofs.shape[1]
    nn = geom_dofs.shape[1]
    nmg = Eg.shape[0]
    m = np.zeros(nm)
    dm = np.zeros((nm, tdim))
    psi = np.zeros(nd)
    dpsi = np.zeros((nd, tdim))
    mg = np.zeros(nmg)
    dmg = np.zeros((nmg, tdim))
    N = np.zeros(nn)
    dN = np.zeros((nn, tdim))
    J = np.zeros((gdim, tdim))
    Jinv = np.zeros((tdim, gdim))
    xphys = np.zeros(gdim)
    dpx = np.zeros(gdim)
    for i in range(npart):
        if not mask[i]:
            continue
        c = cells[i]
        xi = xi_all[i]
        _monomials(E, xi, m, dm, want_grad)
        _basis(C, m, dm, psi, dpsi, want_grad)
        if want_grad:
            if Ainv.shape[0] > 0:
                for d in range(tdim):
                    for a in range(gdim):
                        Jinv[d, a] = Ainv[c, d, a]
            else:
                _jacobian(c, xi, geom_x, geom_dofs, Cg, Eg, mg, dmg, N, dN, J, xphys)
                _invert(J, Jinv, tdim)
        for j in range(nd):
            dof = dofs[c, j]
            if want_grad:
                for a in range(gdim):
                    s = 0.0
                    for d in range(tdim):
                        s += dpsi[j, d] * Jinv[d, a]
                    dpx[a] = s
            for b in range(bs):
                fv = f[dof * bs + b]
                val[i, b] += psi[j] * fv
                if want_grad:
                    for a in range(gdim):
                        grad[i, b, a] += dpx[a] * fv


# ---------------------------------------------------------------------------------------------
# particles → mesh: cell kernel (lumped L2 projection of Σ q_i δ(x − x_i))


@numba.njit(cache=True)
def cell_scatter(cells, xi_all, mask, E, C, dofs, q, F):
    """F[dof, :] += q[i, :] ψ_dof(ξ_i) / Σ_j ψ_j(ξ_i) over the cell of each particle with mask[i]."""
    npart, nq = q.shape
    tdim = E.shape[1]
    nm = E.shape[0]
    nd = dofs.shape[1]
    m = np.zeros(nm)
    dm = np.zeros((nm, tdim))
    psi = np.zeros(nd)
    dpsi = np.zeros((nd, tdim))
    for i in range(npart):
        if not mask[i]:
            continue
        c = cells[i]
        _monomials(E, xi_all[i], m, dm, np.bool_(False))
        _basis(C, m, dm, psi, dpsi, np.bool_(False))
        s = 0.0
        for j in range(nd):
            s += psi[j]
        for j in range(nd):
            w = psi[j] / s
            dof = dofs[c, j]
            for k in range(nq):
                F[dof, k] += q[i, k] * w


@numba.njit(cache=True)
def cell_gather(cells, xi_all, mask, E, C, dofs, F, G):
    """G[i, :] += Σ_j F[dof_j, :] ψ_j(ξ_i) / Σ_j ψ_j(ξ_i): the transpose of `cell_scatter`."""
    npart = cells.shape[0]
    nq = F.shape[1]
    tdim = E.shape[1]
    nm = E.shape[0]
    nd = dofs.shape[1]
    m = np.zeros(nm)
    dm = np.zeros((nm, tdim))
    psi = np.zeros(nd)
    dpsi = np.zeros((nd, tdim))
    for i in range(npart):
        if not mask[i]:
            continue
        c = cells[i]
        _monomials(E, xi_all[i], m, dm, np.bool_(False))
        _basis(C, m, dm, psi, dpsi, np.bool_(False))
        s = 0.0
        for j in range(nd):
            s += psi[j]
        for j in range(nd):
            w = psi[j] / s
            dof = dofs[c, j]
            for k in range(nq):
                G[i, k] += F[dof, k] * w


# ---------------------------------------------------------------------------------------------
# particles → mesh: Gaussian kernel


@numba.njit(cache=True, inline="always")
def _gap(lo, hi, x):
    """Distance from x to the interval [lo, hi] (0 inside)."""
    return max(lo - x, x - hi, 0.0)


@numba.njit(cache=True)
def _support(
    x, shifts, R, inv2s2, shift_value, xq, wq, qlo, qhi, ext, origin, h, nb, bptr, bidx, sc_c, sc_q, sc_k
):
    """Kernel values at the quadrature points in the support of the particle at x.

    The kernel value at a quadrature point x_q of cell c is
    k = w_q (exp(−|x_q − x − s|² / 2σ²) − shift_value) for |x_q − x − s| < R (s a periodic shift),
    with w_q the quadrature weight times |det J|. Cells are binned by centroid; ``qlo``/``qhi``
    (n_cells, gdim) bound each cell's quadrature points and ``ext[d]`` the distance of any of them
    from its centroid along d, so bins and cells whose boxes lie beyond R are skipped. Fills (cell,
    point, k) into the scratch arrays sc_c, sc_q, sc_k (grown when full); returns (count, sc_c,
    sc_q, sc_k).
    """
    gdim = x.shape[0]
    nshift = shifts.shape[0]
    nqp = xq.shape[1]
    R2 = R * R
    xs = np.zeros(3)
    blo = np.zeros(3, dtype=np.int64)
    bhi = np.zeros(3, dtype=np.int64)
    n1 = nb[0]
    n2 = nb[0] * nb[1] if gdim > 1 else 0
    count = 0
    for s in range(nshift):
        empty = False
        for d in range(3):
            blo[d] = 0
            bhi[d] = 0
            xs[d] = 0.0
        for d in range(gdim):
            xs[d] = x[d] + shifts[s, d]
            lo = int(math.floor((xs[d] - R - ext[d] - origin[d]) / h[d]))
            hi = int(math.floor((xs[d] + R + ext[d] - origin[d]) / h[d]))
            if hi < 0 or lo >= nb[d]:
                empty = True
                break
            blo[d] = max(lo, 0)
            bhi[d] = min(hi, nb[d] - 1)
        if empty:
            continue
        for k2 in range(blo[2], bhi[2] + 1):
            d2 = 0.0
            if gdim > 2:
                t = _gap(origin[2] + k2 * h[2] - ext[2], origin[2] + (k2 + 1) * h[2] + ext[2], xs[2])
                d2 = t * t
            for k1 in range(blo[1], bhi[1] + 1):
                t = _gap(origin[1] + k1 * h[1] - ext[1], origin[1] + (k1 + 1) * h[1] + ext[1], xs[1])
                d1 = d2 + t * t
                if d1 >= R2:
                    continue
                for k0 in range(blo[0], bhi[0] + 1):
                    t = _gap(origin[0] + k0 * h[0] - ext[0], origin[0] + (k0 + 1) * h[0] + ext[0], xs[0])
                    if d1 + t * t >= R2:
                        continue
                    b = k0 + n1 * k1 + n2 * k2
                    for sb in range(bptr[b], bptr[b + 1]):
                        c = bidx[sb]
                        r2c = 0.0
                        for d in range(gdim):
                            t = max(qlo[c, d] - xs[d], xs[d] - qhi[c, d], 0.0)
                            r2c += t * t
                        if r2c >= R2:
                            continue
                        for iq in range(nqp):
                            r2 = 0.0
                            for d in range(gdim):
                                t = xq[c, iq, d] - xs[d]
                                r2 += t * t
                            if r2 >= R2:
                                continue
                            if count == sc_k.shape[0]:
                                cap = 2 * count
                                nc_ = np.empty(cap, dtype=np.int64)
                                nq_ = np.empty(cap, dtype=np.int64)
                                nk_ = np.empty(cap)
                                nc_[:count] = sc_c[:count]
                                nq_[:count] = sc_q[:count]
                                nk_[:count] = sc_k[:count]
                                sc_c, sc_q, sc_k = nc_, nq_, nk_
                            sc_c[count] = c
                            sc_q[count] = iq
                            sc_k[count] = wq[c, iq] * (math.exp(-r2 * inv2s2) - shift_value)
                            count += 1
    return count, sc_c, sc_q, sc_k


@numba.njit(cache=True)
def gaussian_weights(
    xp,
    shifts,
    R,
    inv2s2,
    shift_value,
    xq,
    wq,
    qlo,
    qhi,
    ext,
    T,
    dofs,
    ndofs,
    origin,
    h,
    nb,
    bptr,
    bidx,
    max_entries,
):
    """Per-particle kernel weights on the dofs, as CSR: (ok, ptr, tgt, w, Z).

    w[p] = Σ_{c, q} k_cq T[q, j] over the (cell, point, local dof j) of the support whose dof is
    tgt[p] (each dof once per particle), k_cq as in `_support`; Z[i] = the sum of the particle's
    contributions (this rank). ok is False (arrays incomplete) when entries + ndofs would pass max_entries.
    The traversal is `_support`'s, inlined here (this is the hot loop of the projection).
    """
    npart, gdim = xp.shape
    nshift = shifts.shape[0]
    nqp = xq.shape[1]
    nd = dofs.shape[1]
    R2 = R * R
    ptr = np.zeros(npart + 1, dtype=np.int64)
    cap = min(max(16 * npart, 1024), max_entries)
    tgt = np.empty(cap, dtype=np.int32)
    w = np.empty(cap)
    Z = np.zeros(npart)
    marker = np.full(ndofs, -1, dtype=np.int64)
    acc = np.zeros(nd)
    xs = np.zeros(3)
    blo = np.zeros(3, dtype=np.int64)
    bhi = np.zeros(3, dtype=np.int64)
    n1 = nb[0]
    n2 = nb[0] * nb[1] if gdim > 1 else 0
    nnz = 0
    for i in range(npart):
        start = nnz
        z = 0.0
        # grow once per particle (a particle has at most ndofs entries), never in the hot loop
        if cap - nnz < ndofs:
            if nnz + ndofs > max_entries:
                return False, ptr, tgt, w, Z
            cap = min(max(2 * cap, nnz + ndofs), max_entries)
            t2 = np.empty(cap, dtype=np.int32)
            w2 = np.empty(cap)
            t2[:nnz] = tgt[:nnz]
            w2[:nnz] = w[:nnz]
            tgt = t2
            w = w2
        for s in range(nshift):
            empty = False
            for d in range(3):
                blo[d] = 0
                bhi[d] = 0
                xs[d] = 0.0
            for d in range(gdim):
                xs[d] = xp[i, d] + shifts[s, d]
                lo = int(math.floor((xs[d] - R - ext[d] - origin[d]) / h[d]))
                hi = int(math.floor((xs[d] + R + ext[d] - origin[d]) / h[d]))
                if hi < 0 or lo >= nb[d]:
                    empty = True
                    break
                blo[d] = max(lo, 0)
                bhi[d] = min(hi, nb[d] - 1)
            if empty:
                continue
            for k2 in range(blo[2], bhi[2] + 1):
                d2 = 0.0
                if gdim > 2:
                    t = _gap(origin[2] + k2 * h[2] - ext[2], origin[2] + (k2 + 1) * h[2] + ext[2], xs[2])
                    d2 = t * t
                for k1 in range(blo[1], bhi[1] + 1):
                    t = _gap(origin[1] + k1 * h[1] - ext[1], origin[1] + (k1 + 1) * h[1] + ext[1], xs[1])
                    d1 = d2 + t * t
                    if d1 >= R2:
                        continue
                    for k0 in range(blo[0], bhi[0] + 1):
                        t = _gap(origin[0] + k0 * h[0] - ext[0], origin[0] + (k0 + 1) * h[0] + ext[0], xs[0])
                        if d1 + t * t >= R2:
                            continue
                        b = k0 + n1 * k1 + n2 * k2
                        for sb in range(bptr[b], bptr[b + 1]):
                            c = bidx[sb]
                            r2c = 0.0
                            for d in range(gdim):
                                t = max(qlo[c, d] - xs[d], xs[d] - qhi[c, d], 0.0)
                                r2c += t * t
                            if r2c >= R2:
                                continue
                            hit = False
                            for j in range(nd):
                                acc[j] = 0.0
                            for iq in range(nqp):
                                r2 = 0.0
                                for d in range(gdim):
                                    t = xq[c, iq, d] - xs[d]
                                    r2 += t * t
                                if r2 >= R2:
                                    continue
                                k = wq[c, iq] * (math.exp(-r2 * inv2s2) - shift_value)
                                hit = True
                                for j in range(nd):
                                    acc[j] += k * T[iq, j]
                            if not hit:
                                continue
                            for j in range(nd):
                                dof = dofs[c, j]
                                pos = marker[dof]
                                if pos < 0:
                                    pos = nnz
                                    marker[dof] = pos
                                    tgt[pos] = dof
                                    w[pos] = 0.0
                                    nnz += 1
                                w[pos] += acc[j]
                                z += acc[j]
        Z[i] = z
        for p in range(start, nnz):
            marker[tgt[p]] = -1
        ptr[i + 1] = nnz
    return True, ptr, tgt[:nnz].copy(), w[:nnz].copy(), Z


@numba.njit(cache=True)
def csr_scatter(ptr, tgt, w, Z, active, q, F):
    """F[tgt[p], :] += q[i, :] w[p] / Z[i] for the entries p of each active particle with Z > 0."""
    ncol = q.shape[1]
    for i in range(ptr.shape[0] - 1):
        if not active[i] or Z[i] <= 0.0:
            continue
        s = 1.0 / Z[i]
        for p in range(ptr[i], ptr[i + 1]):
            wp = w[p] * s
            dof = tgt[p]
            for col in range(ncol):
                F[dof, col] += q[i, col] * wp


@numba.njit(cache=True)
def csr_gather(ptr, tgt, w, Z, active, F, G):
    """G[i, :] += Σ_p F[tgt[p], :] w[p] / Z[i]: the transpose of `csr_scatter`."""
    ncol = F.shape[1]
    for i in range(ptr.shape[0] - 1):
        if not active[i] or Z[i] <= 0.0:
            continue
        s = 1.0 / Z[i]
        for p in range(ptr[i], ptr[i + 1]):
            wp = w[p] * s
            dof = tgt[p]
            for col in range(ncol):
                G[i, col] += F[dof, col] * wp


@numba.njit(cache=True)
def gaussian_pass(
    mode,
    xp,
    active,
    shifts,
    R,
    inv2s2,
    shift_value,
    Z,
    xq,
    wq,
    qlo,
    qhi,
    ext,
    T,
    dofs,
    origin,
    h,
    nb,
    bptr,
    bidx,
    q,
    F,
    G,
):
    """Streaming sweep (no stored weights, for supports too large to keep), recomputing the kernel.

    mode 0: Z[i] += Σ k T[q, j] (the particle's discrete kernel integral on this rank).
    mode 1: F[dof, :] += q[i, :] k T[q, j] / Z[i] (scatter; Z is the global total).
    mode 2: G[i, :] += F[dof, :] k T[q, j] / Z[i] (gather: the transpose of mode 1).
    Only particles with active[i] and Z[i] > 0 (modes 1, 2) take part.
    """
    npart = xp.shape[0]
    nd = dofs.shape[1]
    ncol = q.shape[1] if mode == 1 else F.shape[1]
    sc_c = np.empty(256, dtype=np.int64)
    sc_q = np.empty(256, dtype=np.int64)
    sc_k = np.empty(256)
    acc = np.zeros(nd)
    for i in range(npart):
        if not active[i]:
            continue
        invZ = 0.0
        if mode != 0:
            if Z[i] <= 0.0:
                continue
            invZ = 1.0 / Z[i]
        count, sc_c, sc_q, sc_k = _support(
            xp[i],
            shifts,
            R,
            inv2s2,
            shift_value,
            xq,
            wq,
            qlo,
            qhi,
            ext,
            origin,
            h,
            nb,
            bptr,
            bidx,
            sc_c,
            sc_q,
            sc_k,
        )
        # the support lists the points of a cell consecutively: sum them per cell, then spread
        e = 0
        while e < count:
            c = sc_c[e]
            for jj in range(nd):
                acc[jj] = 0.0
            while e < count and sc_c[e] == c:
                for jj in range(nd):
                    acc[jj] += sc_k[e] * T[sc_q[e], jj]
                e += 1
            for jj in range(nd):
                kj = acc[jj]
                if mode == 0:
                    Z[i] += kj
                elif mode == 1:
                    dof = dofs[c, jj]
                    kj *= invZ
                    for col in range(ncol):
                        F[dof, col] += q[i, col] * kj
                else:
                    dof = dofs[c, jj]
                    kj *= invZ
                    for col in range(ncol):
                        G[i, col] += F[dof, col] * kj


@numba.njit(cache=True)
def csr_merge(ptr_a, tgt_a, w_a, index, ptr_b, tgt_b, w_b):
    """Rows of (ptr_a, tgt_a, w_a), with row i replaced by row index[i] of b where index[i] >= 0."""
    n = ptr_a.shape[0] - 1
    ptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        k = index[i]
        ptr[i + 1] = ptr[i] + (ptr_b[k + 1] - ptr_b[k] if k >= 0 else ptr_a[i + 1] - ptr_a[i])
    tgt = np.empty(ptr[n], dtype=tgt_a.dtype)
    w = np.empty(ptr[n])
    for i in range(n):
        k = index[i]
        p = ptr[i]
        if k >= 0:
            for q in range(ptr_b[k], ptr_b[k + 1]):
                tgt[p] = tgt_b[q]
                w[p] = w_b[q]
                p += 1
        else:
            for q in range(ptr_a[i], ptr_a[i + 1]):
                tgt[p] = tgt_a[q]
                w[p] = w_a[q]
                p += 1
    return ptr, tgt, w
