"""Projection and interpolation on any number of ranks (run by test_projection_mpi.py).

Every rank holds the same particles. Prints one line `RESULT {json}` on rank 0 with the projected
fields (owned dofs gathered and sorted by coordinates, so the numbers do not depend on the
partition), the kernel averages and the fluid values at the particles, before and after a move
that takes some particles into other cells (and across the rank boundary).
"""

import json

import dolfinx_solver  # noqa: F401
import numpy as np
from dolfinx import fem, mesh
from mpi4py import MPI

from vansfem.coupling.projection import ParticleInterpolator, Projector

comm = MPI.COMM_WORLD


def gathered(P, f):
    no = P.V.dofmap.index_map.size_local
    xd = P.V.tabulate_dof_coordinates()[:no, : P.mesh.geometry.dim]
    vals = P.rows(f)[:no]
    xd = np.concatenate(comm.allgather(xd))
    vals = np.concatenate(comm.allgather(vals))
    order = np.lexsort(np.round(xd, 8).T[::-1])
    return vals[order].reshape(-1).tolist()


def fields(P, f):
    out = {"phi": gathered(P, f.phi), "n": gathered(P, f.n), "report_volume": f.report.volume_projected}
    for name in ("vp", "beta", "beta_v"):
        g = getattr(f, name)
        if g is not None:
            out[name] = gathered(P, g)
    return out


def main():
    rng = np.random.default_rng(12345)
    res = {}
    # 3D: tetrahedra; particles random plus some exactly on the mid-plane x = 3 (a likely rank
    # boundary) and on mesh vertices
    m = mesh.create_box(comm, [[0, 0, 0], [6, 4, 4]], [6, 4, 4], mesh.CellType.tetrahedron)
    n = 60
    x = rng.uniform(0.0, 1.0, (n, 3)) * [6, 4, 4]
    x[:6] = [[3.0, 1.3, 2.2], [3.0, 2.0, 2.0], [3.0, 0.5, 3.7], [2.0, 2.0, 1.0], [0, 0, 0], [6.0, 4.0, 4.0]]
    r = rng.uniform(0.2, 0.45, n)
    v = rng.normal(size=(n, 3))
    beta = rng.uniform(0.5, 2.0, n)
    V = fem.functionspace(m, ("Lagrange", 2, (3,)))
    u = fem.Function(V)
    u.interpolate(lambda X: np.stack([np.sin(X[0]) * X[1], np.cos(X[2] + X[0]), X[0] * X[1] * X[2]]))
    Q = fem.functionspace(m, ("Lagrange", 1))
    p = fem.Function(Q)
    p.interpolate(lambda X: np.sin(X[0] * X[1]) + X[2] ** 2)
    for kernel in ("gaussian", "cell"):
        for space in ("DG0", "P1"):
            P = Projector(
                m,
                kernel=kernel,
                width=1.0 if kernel == "gaussian" else None,
                space=space,
                periodic_lengths=(None, None, 4.0) if kernel == "gaussian" else None,
            )
            f = P.project(x, r, v=v, drag_coefficient=beta)
            out = fields(P, f)
            out["kernel_average_u"] = P.kernel_average(u).reshape(-1).tolist()
            res[f"3d_{kernel}_{space}"] = out
    Pe = Projector(m, width=1.0, space="P1")
    eps = fem.Function(Pe.V)
    eps.x.array[:] = 1.0 - Pe.project(x, r).phi.x.array
    ip = ParticleInterpolator(m)
    for step in range(2):
        val = ip.evaluate(x, u=u, p=p, eps=eps)
        res[f"interp_{step}"] = {
            "u": val.u.reshape(-1).tolist(),
            "grad_p": val.grad_p.reshape(-1).tolist(),
            "eps": val.eps.tolist(),
            "n_relocated": val.n_relocated,
        }
        x = np.clip(x + rng.normal(scale=0.3, size=x.shape), 0.0, [6, 4, 4])
    # 2D spanwise-averaged: quadrilaterals, Gaussian periodic in x, P1 and DG0
    m2 = mesh.create_rectangle(comm, [[0, 0], [8, 4]], [8, 4], mesh.CellType.quadrilateral)
    x2 = rng.uniform(0.0, 1.0, (50, 3)) * [8, 4, 10]
    for space in ("DG0", "P1"):
        P2 = Projector(m2, width=1.0, spanwise_depth=10.0, space=space, periodic_lengths=(8.0, None))
        f2 = P2.project(x2, 0.5, v=rng.normal(size=(50, 3)), drag_coefficient=np.ones(50))
        res[f"2d_{space}"] = fields(P2, f2)
    if comm.rank == 0:
        print("RESULT " + json.dumps(res))


if __name__ == "__main__":
    main()
