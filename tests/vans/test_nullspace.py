"""vansfem.vans.nullspace: the rigid-body modes span the kernel of the symmetric-gradient operator.

Reference: D(t + ω × x) = sym ∇(t + ω × x) = 0 for every translation t and rotation ω, so the
assembled a(u, v) = ∫ 2η D(u):D(v) dx without Dirichlet rows maps each mode to zero; P2 represents the
(linear) modes exactly, so A m = 0 holds to round-off, ‖A m‖_∞ ≤ 1e-12 ‖A‖_∞ ‖m‖_∞ (a few hundred
entries summed per row at ε_mach = 2.2e-16). A stretch u = (x, 0[, 0]) is not rigid: D(u) is constant,
so only the boundary rows see it, an O(h) residual in the same measure (7e-3 on these meshes), which
shows the check can fail. Run on 1 and 2 ranks (the modes are built
from the owned dofs of each rank).
"""

import json
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.fluid]

ROUNDOFF = 1e-12


def _run(run_mpi, n):
    proc = run_mpi(Path(__file__), n=n, timeout=300)
    return json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1][7:])


@pytest.mark.mpi
@pytest.mark.parametrize("ranks", [1, 2])
def test_rigid_body_modes_are_the_kernel_and_orthonormal(run_mpi, ranks):
    res = _run(run_mpi, ranks)
    assert res["ranks"] == ranks
    for dim, n_modes in (("2", 3), ("3", 6)):
        r = res[dim]
        assert r["n_modes"] == n_modes
        assert max(r["kernel"]) < ROUNDOFF, r["kernel"]
        assert r["orthonormal"] < ROUNDOFF, r["orthonormal"]
        assert r["raw_kernel"] < ROUNDOFF, r["raw_kernel"]      # the un-orthonormalised modes too
        assert r["stretch"] > 1e-4, r["stretch"]                 # a non-rigid field is not in the kernel


def test_scalar_space_is_rejected():
    import dolfinx_solver  # noqa: F401
    from dolfinx import fem, mesh
    from mpi4py import MPI

    from vansfem.vans.nullspace import rigid_body_modes

    msh = mesh.create_unit_square(MPI.COMM_SELF, 2, 2)
    with pytest.raises(ValueError, match="block size"):
        rigid_body_modes(fem.functionspace(msh, ("Lagrange", 2)))


def _case(msh):
    import numpy as np
    import ufl
    from dolfinx import fem
    from dolfinx.fem import petsc as fpetsc

    from vansfem.vans.nullspace import near_nullspace, owned_vector, rigid_body_modes

    gdim = msh.geometry.dim
    V = fem.functionspace(msh, ("Lagrange", 2, (gdim,)))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    D = ufl.sym
    A = fpetsc.assemble_matrix(fem.form(2.0 * ufl.inner(D(ufl.grad(u)), D(ufl.grad(v))) * ufl.dx))
    A.assemble()
    norm_a = A.norm(3)   # NORM_INFINITY

    def rel(m):
        y = A.createVecLeft()
        A.mult(m, y)
        return y.norm(3) / (norm_a * m.norm(3))

    modes = near_nullspace(V).getVecs()
    gram = np.array([[a.dot(b) for b in modes] for a in modes])
    raw = rigid_body_modes(V, orthonormal=False)
    stretch = owned_vector(V)
    x = V.tabulate_dof_coordinates()[: V.dofmap.index_map.size_local]
    stretch.array.reshape(-1, gdim)[:, 0] = x[:, 0]
    return {"n_modes": len(modes), "kernel": [rel(m) for m in modes],
            "orthonormal": float(np.abs(gram - np.eye(len(modes))).max()),
            "raw_kernel": max(rel(m) for m in raw), "stretch": rel(stretch)}


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    import dolfinx_solver  # noqa: F401
    from dolfinx import mesh
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    out = {"ranks": comm.size,
           "2": _case(mesh.create_rectangle(comm, [[0.2, -0.1], [1.7, 0.9]], [7, 5])),
           "3": _case(mesh.create_box(comm, [[0.1, 0.0, -0.3], [1.1, 0.8, 0.6]], [3, 3, 2]))}
    if comm.rank == 0:
        print("RESULT " + json.dumps(out))
