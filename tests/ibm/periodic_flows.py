"""Periodic flows solved through vansfem.vans.periodic, on any number of ranks (run by test_periodic.py).

Prints one JSON line on rank 0 with the errors and integrals that the test asserts.

Cases:
- poiseuille: 3D channel, walls y = 0, 1, periodic in x and z, body force G e_x. Exact:
  u = G/(2η) y (1 − y) e_x, p = const — quadratic, so P2–P1 reproduces it to round-off.
- taylor_green: 2D fully periodic steady Stokes with f = 8π²η u*, u* = (sin 2πx cos 2πy,
  −cos 2πx sin 2πy), p* = 0; L2 errors on n and 2n cells (rate ≈ 3 for P2).
- scalar: −Δc = 4π² sin(2πx) on the unit square periodic in x, c = 0 at y = 0, 1 would not be exact,
  so use c* = sin(2πx) y(1 − y)... (c* with f = −Δc*); L2 error rate ≈ 3 for P2.
"""

import json
import sys

import basix.ufl
import dolfinx_solver  # noqa: F401
import numpy as np
import ufl
from dolfinx import fem, mesh
from mpi4py import MPI

from vansfem.vans.periodic import PeriodicConstraint, PeriodicLinearSolver

comm = MPI.COMM_WORLD


def l2(e):
    return np.sqrt(comm.allreduce(fem.assemble_scalar(fem.form(ufl.inner(e, e) * ufl.dx)), op=MPI.SUM))


def taylor_hood(msh):
    gdim = msh.geometry.dim
    P2 = basix.ufl.element("Lagrange", msh.basix_cell(), 2, shape=(gdim,))
    P1 = basix.ufl.element("Lagrange", msh.basix_cell(), 1)
    return fem.functionspace(msh, basix.ufl.mixed_element([P2, P1]))


def stokes_forms(W, f, eta=1.0):
    (u, p) = ufl.TrialFunctions(W)
    (w, q) = ufl.TestFunctions(W)
    a = (2 * eta * ufl.inner(ufl.sym(ufl.grad(u)), ufl.sym(ufl.grad(w))) - p * ufl.div(w)
         - q * ufl.div(u)) * ufl.dx
    L = ufl.inner(f, w) * ufl.dx
    return a, L


def pressure_mask(W):
    n = (W.dofmap.index_map.size_local + W.dofmap.index_map.num_ghosts) * W.dofmap.bs
    mask = np.zeros(n, bool)
    _, m = W.sub(1).collapse()
    mask[np.asarray(m).reshape(-1)] = True
    return mask


def velocity_masks(W):
    n = (W.dofmap.index_map.size_local + W.dofmap.index_map.num_ghosts) * W.dofmap.bs
    out = []
    for i in range(W.mesh.geometry.dim):
        mask = np.zeros(n, bool)
        _, m = W.sub(0).sub(i).collapse()
        mask[np.asarray(m).reshape(-1)] = True
        out.append(mask)
    return out


def poiseuille(n):
    msh = mesh.create_box(comm, [[0, 0, 0], [1.0, 1.0, 0.5]], [n, n, n], mesh.CellType.tetrahedron)
    W = taylor_hood(msh)
    G, eta = 3.0, 0.7
    c = PeriodicConstraint(W, [0, 0, 0], [1.0, 1.0, 0.5], (True, False, True))
    V, _ = W.sub(0).collapse()
    zero = fem.Function(V)
    fdim = msh.topology.dim - 1
    facets = mesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[1], 0) | np.isclose(x[1], 1))
    dofs = fem.locate_dofs_topological((W.sub(0), V), fdim, facets)
    bc = fem.dirichletbc(zero, dofs, W.sub(0))
    a, L = stokes_forms(W, ufl.as_vector((G, 0, 0)), eta)
    s = PeriodicLinearSolver(a, L, c, [bc], prefix="poi_", nullspace_masks=[pressure_mask(W)])
    wh = fem.Function(W)
    s.solve(wh)
    uh = wh.sub(0).collapse()
    x = ufl.SpatialCoordinate(msh)
    ue = ufl.as_vector((G / (2 * eta) * x[1] * (1 - x[1]), 0, 0))
    err = l2(uh - ue) / l2(ue)
    umax = comm.allreduce(np.max(np.abs(uh.x.array[: V.dofmap.index_map.size_local * 3])), op=MPI.MAX)
    flux = comm.allreduce(fem.assemble_scalar(fem.form(uh[0] * ufl.dx)), op=MPI.SUM)
    return {"rel_l2": err, "umax": umax, "umax_exact": G / (8 * eta), "flux": flux / 0.5,
            "flux_exact": G / (12 * eta), "n_slaves": c.n_slaves, "n_reduced": c.n_reduced,
            "n_full": c.n_full, "periodic_error": c.periodic_error(wh.x.array)}


def taylor_green(n):
    msh = mesh.create_unit_square(comm, n, n, diagonal=mesh.DiagonalType.crossed)
    W = taylor_hood(msh)
    x = ufl.SpatialCoordinate(msh)
    k = 2 * np.pi
    ue = ufl.as_vector((ufl.sin(k * x[0]) * ufl.cos(k * x[1]), -ufl.cos(k * x[0]) * ufl.sin(k * x[1])))
    eta = 1.0
    a, L = stokes_forms(W, 2 * k**2 * eta * ue, eta)
    c = PeriodicConstraint(W, [0, 0], [1, 1], (True, True))
    masks = [pressure_mask(W)] + velocity_masks(W)
    s = PeriodicLinearSolver(a, L, c, [], prefix=f"tg{n}_", nullspace_masks=masks)
    wh = fem.Function(W)
    s.solve(wh)
    uh = wh.sub(0).collapse()
    ph = wh.sub(1).collapse()
    vol = 1.0
    pmean = comm.allreduce(fem.assemble_scalar(fem.form(ph * ufl.dx)), op=MPI.SUM) / vol
    umean = [comm.allreduce(fem.assemble_scalar(fem.form(uh[i] * ufl.dx)), op=MPI.SUM) for i in range(2)]
    return {"l2_u": l2(uh - ufl.as_vector(umean) - ue), "l2_p": l2(ph - pmean),
            "periodic_error": c.periodic_error(wh.x.array)}


def scalar(n):
    msh = mesh.create_unit_square(comm, n, n)
    V = fem.functionspace(msh, ("Lagrange", 2))
    x = ufl.SpatialCoordinate(msh)
    ce = ufl.sin(2 * np.pi * x[0] + 0.3) * x[1] * (1 - x[1])
    c_, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    a = ufl.inner(ufl.grad(c_), ufl.grad(v)) * ufl.dx
    L = -ufl.div(ufl.grad(ce)) * v * ufl.dx
    fdim = 1
    facets = mesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[1], 0) | np.isclose(x[1], 1))
    bc = fem.dirichletbc(0.0, fem.locate_dofs_topological(V, fdim, facets), V)
    con = PeriodicConstraint(V, [0, 0], [1, 1], (True, False))
    s = PeriodicLinearSolver(a, L, con, [bc], prefix=f"sc{n}_")
    ch = fem.Function(V)
    s.solve(ch)
    return {"l2": l2(ch - ce), "periodic_error": con.periodic_error(ch.x.array)}


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    out = {"ranks": comm.size, "poiseuille": poiseuille(n),
           "taylor_green": [taylor_green(m) for m in (4 * n, 8 * n)],
           "scalar": [scalar(m) for m in (4 * n, 8 * n)]}
    if comm.rank == 0:
        print("RESULT " + json.dumps(out))
