"""Rigid-body modes of a vector velocity space: the near-null space that GAMG needs for a viscous block.

The symmetric-gradient operator a(u, v) = ∫ 2η D(u):D(v) (D = sym ∇) vanishes for every rigid motion
u = t + ω × x, D(t + ω × x) = 0: 2 translations and 1 rotation in 2D, 3 and 3 in 3D. Without Dirichlet
rows these are its exact kernel; with them (or with a mass or drag term) they are the smooth,
low-energy modes that smoothed aggregation must interpolate exactly (Vaněk, Mandel & Brezina 1996).

One builder serves both users: the fieldsplit velocity block of :class:`vansfem.vans.solver.VANSSolver`
(an orthonormal :class:`PETSc.NullSpace`) and the velocity sub-problem of the IBM fractional step
(:class:`vansfem.ibm.fractional.ReducedKrylovSolver`, which restricts the raw modes to the periodic
reduced space first and orthonormalises there).

Order of the modes: translations e_x, e_y (, e_z), then the rotations about z (−y, x, 0), y (z, 0, −x)
and x (0, −z, y).
"""

from __future__ import annotations

import dolfinx_solver  # noqa: F401  (must precede dolfinx/petsc4py)
import numpy as np
from dolfinx import fem
from petsc4py import PETSc

__all__ = ["rigid_body_modes", "orthonormalise", "near_nullspace", "owned_vector"]


def owned_vector(V: fem.FunctionSpace) -> PETSc.Vec:
    """A zero PETSc Vec over the owned (unrolled) dofs of V, no ghosts, block size of V's dofmap."""
    imap = V.dofmap.index_map
    bs = V.dofmap.index_map_bs
    v = PETSc.Vec().createMPI((imap.size_local * bs, imap.size_global * bs), bsize=bs, comm=V.mesh.comm)
    v.set(0.0)
    return v


def orthonormalise(vecs: list[PETSc.Vec], drop_tol: float = 1e-12) -> list[PETSc.Vec]:
    """Modified Gram–Schmidt in place; vectors whose remainder has a norm ≤ drop_tol are dropped.

    Args:
        vecs: PETSc Vecs of one layout (modified in place).
        drop_tol: the norm below which a vector counts as dependent on the previous ones (a mode that
            a periodic reduction or a small mesh makes redundant).

    Returns:
        The orthonormal vectors kept, in order.
    """
    out: list[PETSc.Vec] = []
    for v in vecs:
        for q in out:
            v.axpy(-v.dot(q), q)
        nrm = v.norm()
        if nrm > drop_tol:
            v.scale(1.0 / nrm)
            out.append(v)
    return out


def rigid_body_modes(V: fem.FunctionSpace, orthonormal: bool = True) -> list[PETSc.Vec]:
    """The rigid-body motions t + ω × x of a blocked vector space V at its owned dofs.

    Args:
        V: a vector Lagrange space with block size gdim (the velocity of a Taylor–Hood pair).
        orthonormal: orthonormalise (modified Gram–Schmidt, in the order of the module docstring);
            False returns the raw modes (for a caller that restricts them first).

    Returns:
        gdim(gdim + 1)/2 owned-size Vecs: 3 in 2D, 6 in 3D.

    Raises:
        ValueError: if V's block size is not the geometric dimension.
    """
    gdim = V.mesh.geometry.dim
    bs = V.dofmap.index_map_bs
    if bs != gdim:
        raise ValueError(f"V block size = {bs} is out of range: a vector space of {gdim} components")
    n_owned = V.dofmap.index_map.size_local
    x = V.tabulate_dof_coordinates()[:n_owned]
    n_modes = 3 if gdim == 2 else 6
    arrs = np.zeros((n_modes, n_owned, gdim))
    for k in range(gdim):
        arrs[k][:, k] = 1.0
    if gdim == 2:
        arrs[2][:, 0], arrs[2][:, 1] = -x[:, 1], x[:, 0]
    else:
        arrs[3][:, 0], arrs[3][:, 1] = -x[:, 1], x[:, 0]
        arrs[4][:, 0], arrs[4][:, 2] = x[:, 2], -x[:, 0]
        arrs[5][:, 2], arrs[5][:, 1] = x[:, 1], -x[:, 2]
    basis = []
    for m in arrs:
        # setArray (not writes through Vec.array) bumps the Vec's state: a cached norm stays valid
        b = owned_vector(V)
        b.setArray(m.reshape(-1))
        basis.append(b)
    if orthonormal:
        basis = orthonormalise(basis)
    return basis


def near_nullspace(V: fem.FunctionSpace) -> PETSc.NullSpace:
    """The orthonormal rigid-body modes of V as a PETSc NullSpace (for ``setNearNullSpace``)."""
    return PETSc.NullSpace().create(vectors=rigid_body_modes(V), comm=V.mesh.comm)

