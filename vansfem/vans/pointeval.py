"""Point evaluation of dolfinx Functions in parallel: every rank gets every value."""

from __future__ import annotations

import dolfinx_solver  # noqa: F401  (must precede dolfinx / petsc4py)
import numpy as np
from dolfinx import fem, geometry
from mpi4py import MPI

__all__ = ["evaluate"]


def evaluate(f: fem.Function, points: np.ndarray) -> np.ndarray:
    """Values of ``f`` at ``points`` (N, 3) (or (N, gdim)), identical on all ranks.

    Each point is evaluated by the lowest rank that owns a cell containing it; points outside the
    mesh give NaN.

    Args:
        f: the Function.
        points: coordinates [m].

    Returns:
        Array (N, value size).
    """
    msh = f.function_space.mesh
    pts = np.zeros((len(points), 3))
    pts[:, : np.asarray(points).shape[1]] = points
    tdim = msh.topology.dim
    n_owned = msh.topology.index_map(tdim).size_local
    tree = geometry.bb_tree(msh, tdim, entities=np.arange(n_owned, dtype=np.int32))
    cand = geometry.compute_collisions_points(tree, pts)
    coll = geometry.compute_colliding_cells(msh, cand, pts)
    vs = int(np.prod(f.ufl_shape)) if f.ufl_shape else 1
    found = np.zeros(len(pts), dtype=bool)
    cells = np.zeros(len(pts), dtype=np.int32)
    for i in range(len(pts)):
        links = coll.links(i)
        if links.size:
            found[i] = True
            cells[i] = links[0]
    rank = msh.comm.rank
    owner = np.where(found, rank, msh.comm.size).astype(np.int64)
    msh.comm.Allreduce(MPI.IN_PLACE, owner, op=MPI.MIN)
    mine = owner == rank
    vals = np.zeros((len(pts), vs))
    if np.any(mine):
        vals[mine] = f.eval(pts[mine], cells[mine]).reshape(-1, vs)
    msh.comm.Allreduce(MPI.IN_PLACE, vals, op=MPI.SUM)
    vals[owner == msh.comm.size] = np.nan
    return vals
