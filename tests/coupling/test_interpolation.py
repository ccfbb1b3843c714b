"""Mesh → particles: u, ∇p, ε at the particle centres, with the cached cell of each particle.

References: a P2 (Q2) Lagrange space contains every quadratic polynomial and P1 (Q1) every linear
one, so the interpolant of an exactly quadratic u and of a linear p is the field itself and its value
(gradient) at any point is exact to round-off (Ciarlet 1978, §2.2). The point-in-cell checks of the
cache are independent: dolfinx's own bounding-box tree and collision test.
"""

import dolfinx_solver  # noqa: F401
import numpy as np
import pytest
from dolfinx import fem, geometry, mesh
from mpi4py import MPI

from vansfem.coupling.projection import CellLocator, ParticleInterpolator

pytestmark = pytest.mark.fluid
COMM = MPI.COMM_WORLD


def make_mesh(cell):
    ct = getattr(mesh.CellType, cell)
    if cell in ("triangle", "quadrilateral"):
        return mesh.create_rectangle(COMM, [[0.0, 0.0], [3.0, 2.0]], [6, 5], ct)
    return mesh.create_box(COMM, [[0.0, 0.0, 0.0], [3.0, 2.0, 2.5]], [5, 4, 4], ct)


def u_exact(X):
    x, y = X[0], X[1]
    z = X[2] if X.shape[0] > 2 else 0.0 * x
    return np.stack(
        [x * x - 2.0 * x * y + 0.5 * z * z + 1.0, 3.0 * y * y - x * z + y, x * y - z * z + 2.0 * z]
    )


def p_exact(X):
    z = X[2] if X.shape[0] > 2 else 0.0
    return 2.0 * X[0] - 3.0 * X[1] + 0.5 * z + 7.0


@pytest.mark.parametrize("cell", ["triangle", "quadrilateral", "tetrahedron", "hexahedron"])
def test_quadratic_u_and_linear_p_exact(cell):
    m = make_mesh(cell)
    gdim = m.geometry.dim
    V = fem.functionspace(m, ("Lagrange", 2, (gdim,)))
    Q = fem.functionspace(m, ("Lagrange", 1))
    E = fem.functionspace(m, ("DG", 0))
    u = fem.Function(V)
    u.interpolate(lambda X: u_exact(X)[:gdim])
    p = fem.Function(Q)
    p.interpolate(p_exact)
    eps = fem.Function(E)
    eps.x.array[:] = 0.6
    rng = np.random.default_rng(2)
    hi = [3.0, 2.0, 2.5]
    x = rng.uniform(0.0, 1.0, (200, 3)) * hi
    corners = np.array([[0.0, 0.0, 0.0], hi, [1.5, 1.0, 1.25], [0.6, 0.4, 0.5], [3.0, 0.0, 2.5]])
    x[:5, :gdim] = corners[:, :gdim]
    ip = ParticleInterpolator(m)
    res = ip.evaluate(x, u=u, p=p, eps=eps)
    X = x.T if gdim == 3 else np.vstack([x[:, 0], x[:, 1]])
    ue = u_exact(X)[:gdim].T
    np.testing.assert_allclose(res.u, ue, rtol=0, atol=1e-12 * np.abs(ue).max())
    gp = np.array([2.0, -3.0, 0.5])[:gdim]
    np.testing.assert_allclose(res.grad_p, np.broadcast_to(gp, res.grad_p.shape), rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.eps, 0.6, rtol=1e-15)
    assert res.n_relocated == 200  # first call: every particle located


@pytest.mark.parametrize("cell", ["tetrahedron", "quadrilateral"])
def test_matches_dolfinx_eval_for_a_general_field(cell):
    # random dofs (not a polynomial): compare with dolfinx's own Function.eval in the same cells
    m = make_mesh(cell)
    gdim = m.geometry.dim
    V = fem.functionspace(m, ("Lagrange", 2, (gdim,)))
    u = fem.Function(V)
    rng = np.random.default_rng(4)
    u.x.array[:] = rng.normal(size=u.x.array.shape)
    u.x.scatter_forward()
    x = rng.uniform(0.0, 1.0, (100, 3)) * [3.0, 2.0, 2.5]
    if gdim == 2:
        x[:, 2] = 0.0
    ip = ParticleInterpolator(m)
    ((val, _),) = ip.interpolate(x, [u])
    loc = ip.locator
    own = np.flatnonzero(loc.owned)
    ref = u.eval(x[own], loc.cells[own].astype(np.int32))
    np.testing.assert_allclose(val[own], ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_cache_updated_only_when_particle_leaves():
    m = mesh.create_box(COMM, [[0, 0, 0], [2, 2, 2]], [4, 4, 4], mesh.CellType.tetrahedron)
    loc = CellLocator(m)
    tree = geometry.bb_tree(m, 3)
    x = np.array([[0.61, 0.37, 0.88], [1.3, 1.6, 0.2]])
    assert loc.update(x) == 2
    cells0 = loc.cells.copy()

    def contains(points):
        coll = geometry.compute_colliding_cells(m, geometry.compute_collisions_points(tree, points), points)
        return [set(coll.links(i).tolist()) for i in range(points.shape[0])]

    for i, s in enumerate(contains(x)):
        assert (cells0[i] in s) == (cells0[i] >= 0)
    # a small move inside the same cell: no relocation, same cell, reference coordinates updated
    xi0 = loc.xi.copy()
    x1 = x + [[1e-3, 0, 0], [0, 0, 0]]
    assert loc.update(x1) == 0
    assert np.array_equal(loc.cells, cells0)
    if cells0[0] >= 0:
        assert not np.allclose(loc.xi[0], xi0[0])
    # particle 0 crosses into another cell (0.5 further in x): exactly one relocation
    x2 = x1 + [[0.5, 0, 0], [0, 0, 0]]
    assert loc.update(x2) == 1
    assert loc.n_relocated == 1
    if COMM.allreduce(int(loc.owned[0])) and loc.owned[0]:
        assert loc.cells[0] != cells0[0]
        assert loc.cells[0] in contains(x2)[0]
    assert COMM.allreduce(int(loc.owned[0])) == 1 and COMM.allreduce(int(loc.owned[1])) == 1


def test_particle_on_a_facet_owned_once():
    # a particle exactly on shared facets/vertices is given to exactly one cell on one rank
    m = mesh.create_box(COMM, [[0, 0, 0], [2, 2, 2]], [2, 2, 2], mesh.CellType.hexahedron)
    loc = CellLocator(m)
    x = np.array([[1.0, 1.0, 1.0], [1.0, 0.5, 0.5], [0.0, 0.0, 0.0], [2.0, 2.0, 2.0]])
    loc.update(x)
    owners = COMM.allreduce(loc.owned.astype(int), op=MPI.SUM)
    assert np.array_equal(owners, [1, 1, 1, 1])


def test_outside_particle_raises():
    m = make_mesh("triangle")
    Q = fem.functionspace(m, ("Lagrange", 1))
    p = fem.Function(Q)
    ip = ParticleInterpolator(m)
    with pytest.raises(ValueError, match="outside the mesh, first: particle 1"):
        ip.evaluate(np.array([[1.0, 1.0, 0.0], [3.5, 1.0, 0.0]]), p=p)
