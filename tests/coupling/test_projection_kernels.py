"""The Gaussian and cell kernels against analytic fields.

References:
- analytic convolution: φ(x) = Σ_i (V_i / L_z) K(x − x_i) with the shifted cut Gaussian
  K(r) = (exp(−r²/2σ²) − exp(−c²/2)) / M for r < cσ, whose 2D integral is
  M = 2πσ²(1 − e^{−c²/2}) − π(cσ)² e^{−c²/2} (elementary: ∫_0^R 2πr e^{−r²/2σ²} dr = 2πσ²(1 − e^{−R²/2σ²})).
- finite-element approximation: the best DG0 approximation of a smooth field has L2 error O(h) and
  the P1 (lumped projection / interpolant) one O(h²) (Ciarlet 1978;
  Brenner & Scott, 3rd edn 2008, ch. 4); the cell
  averages of the DG0 field are reproduced to O(h²) by any quadrature of degree ≥ 1 (midpoint rule).
- a lattice of spacing a carries φ = V / a³ (V / (a² L_z) per unit depth in 2D); on a mesh that the
  lattice translations map onto itself, every bulk cell/vertex sees the same lattice, so the
  projected φ there is V / a³ to round-off.
"""

import math

import basix
import dolfinx_solver  # noqa: F401
import numpy as np
import pytest
from dolfinx import mesh
from mpi4py import MPI

from vansfem.coupling.projection import PhiMaxWarning, Projector

pytestmark = pytest.mark.fluid
COMM = MPI.COMM_WORLD
D = 1.0
SIGMA = D
CUT = 3.0
LZ = 1.0
L = 16.0
RNG = np.random.default_rng(3)
XP = np.column_stack([RNG.uniform(4.2, 11.8, (6, 2)), np.zeros(6)])  # ≥ 3σ from the walls
RAD = np.full(6, 0.5 * D)


def phi_exact(X):
    a = CUT**2 / 2
    shift = math.exp(-a)
    M = 2 * np.pi * SIGMA**2 * (1 - math.exp(-a)) - np.pi * (CUT * SIGMA) ** 2 * shift
    out = np.zeros(X.shape[0])
    for x0, r in zip(XP, RAD, strict=True):
        r2 = ((X - x0[:2]) ** 2).sum(axis=1)
        V = 4 / 3 * np.pi * r**3
        out += np.where(r2 < (CUT * SIGMA) ** 2, V / LZ * (np.exp(-r2 / (2 * SIGMA**2)) - shift) / M, 0)
    return out


def cell_quadrature(m, degree=10):
    """Physical quadrature points (nc, nq, 2), weights (nc, nq) and P1 basis (nq, 3|4)."""
    ct = m.basix_cell()
    pts, w = basix.make_quadrature(ct, degree)
    el = basix.create_element(basix.ElementFamily.P, ct, 1)
    tab = el.tabulate(1, pts)
    N, dN = tab[0, :, :, 0], tab[1:, :, :, 0]
    nc = m.topology.index_map(2).size_local
    X = m.geometry.x[m.geometry.dofmaps[0][:nc]][:, :, :2]
    xq = np.einsum("qj,cja->cqa", N, X)
    det = np.abs(np.linalg.det(np.einsum("dqj,cja->cqad", dN, X)))
    return xq, det * w, N


def errors(m, f):
    """Relative L2 error of φ_h and relative L2 error of its cell averages (DG0) vs the analytic φ."""
    xq, wq, N = cell_quadrature(m)
    nc = wq.shape[0]
    dofs = f.function_space.dofmap.list[:nc]
    fv = f.x.array[dofs]
    fh = np.repeat(fv, wq.shape[1], axis=1) if fv.shape[1] == 1 else np.einsum("qj,cj->cq", N, fv)
    fe = phi_exact(xq.reshape(-1, 2)).reshape(fh.shape)
    l2 = math.sqrt(((fh - fe) ** 2 * wq).sum() / (fe**2 * wq).sum())
    vol = wq.sum(axis=1)
    avg = (fe * wq).sum(axis=1) / vol
    cav = math.sqrt(((fh[:, 0] - avg) ** 2 * vol).sum() / (avg**2 * vol).sum())
    return l2, cav


def rates(e):
    return [math.log2(e[i] / e[i + 1]) for i in range(len(e) - 1)]


@pytest.mark.skipif(COMM.size > 1, reason="serial error norms")
@pytest.mark.parametrize("cell", ["triangle", "quadrilateral"])
def test_gaussian_width_independent_of_mesh(cell):
    # The same σ = d on Δx = 2d, d, d/2, d/4: the projected field converges to the analytic
    # convolution of the fixed kernel (its width does not follow the cell size).
    hs = [2.0, 1.0, 0.5, 0.25]
    res = {"DG0": [], "P1": [], "DG0-avg": [], "DG0-avg-q1": []}
    for h in hs:
        n = int(L / h)
        m = mesh.create_rectangle(COMM, [[0, 0], [L, L]], [n, n], getattr(mesh.CellType, cell))
        for space in ("DG0", "P1"):
            P = Projector(m, width=SIGMA, spanwise_depth=LZ, space=space)
            l2, cav = errors(m, P.project(XP, RAD).phi)
            res[space].append(l2)
            if space == "DG0":
                res["DG0-avg"].append(cav)
        P1q = Projector(m, width=SIGMA, spanwise_depth=LZ, quadrature_degree=1)
        res["DG0-avg-q1"].append(errors(m, P1q.project(XP, RAD).phi)[1])
    r = {k: rates(v) for k, v in res.items()}
    # DG0: L2 error O(h) (measured rates 0.8, 0.97, 0.99); P1 lumped: O(h²) (1.3, 1.7, 1.9)
    assert all(a > b for a, b in zip(res["DG0"], res["DG0"][1:], strict=False))
    assert r["DG0"][-1] > 0.9 and r["DG0"][-2] > 0.9
    assert r["P1"][-1] > 1.8 and r["P1"][-2] > 1.6
    # DG0 cell averages: O(h²) with the midpoint rule (measured 1.94–2.0) ...
    assert min(r["DG0-avg-q1"]) > 1.85
    # ... and with the default degree-2 rule within 1 % of the exact cell averages even at
    # Δx = 2σ (measured 0.8–0.9 %), i.e. the coarse mesh does not narrow the kernel
    assert max(res["DG0-avg"][:3]) < 1e-2
    assert res["DG0-avg"][0] < 0.1 * res["DG0-avg-q1"][0]


def test_lattice_gives_analytic_phi_in_bulk_3d():
    # Lattice of spacing a = 1 offset by δ in a box of 16³ hex cells (h = 1), walls all round.
    # Bulk: a DG0 dof (centroid) ≥ 2R + h/2 = 6.5 from every wall, a P1 dof (vertex) ≥ 2R + h = 7,
    # sees only particles whose whole support (radius R = 3σ) lies inside the box, so φ = V / a³
    # there, for the Gaussian kernel; the cell kernel gives it in every cell / interior vertex.
    n = 16
    m = mesh.create_box(COMM, [[0, 0, 0], [n, n, n]], [n, n, n], mesh.CellType.hexahedron)
    g = np.arange(n) + np.array([[0.31], [0.22], [0.13]])
    x = np.stack(np.meshgrid(*g, indexing="ij"), axis=-1).reshape(-1, 3)
    r = 0.45
    phi0 = 4 / 3 * np.pi * r**3  # / a³ with a = 1
    for kernel, space, margin in [
        ("gaussian", "DG0", 6.4),
        ("gaussian", "P1", 6.9),
        ("cell", "DG0", 0.0),
        ("cell", "P1", 0.9),
    ]:
        P = Projector(m, kernel=kernel, width=SIGMA if kernel == "gaussian" else None, space=space)
        phi = P.project(x, r).phi
        xd = P.V.tabulate_dof_coordinates()[:, :3]
        dist = np.minimum(xd, n - xd).min(axis=1)
        bulk = dist > margin
        assert COMM.allreduce(int(bulk.sum())) > 0
        vals = phi.x.array[bulk]
        np.testing.assert_allclose(vals, phi0, rtol=1e-12, atol=0, err_msg=f"{kernel} {space}")


def test_lattice_periodic_everywhere_and_2d_average():
    # Fully periodic lattice (images on all axes): φ = V / a³ in every cell. 2D-averaged mode on
    # quads: n_z = L_z / a particles per column give φ = V n_z / (a² L_z) = V / a³ everywhere.
    n = 8
    m = mesh.create_box(COMM, [[0, 0, 0], [n, n, n]], [n, n, n], mesh.CellType.hexahedron)
    g = np.arange(n) + 0.37
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    r = 0.4
    phi0 = 4 / 3 * np.pi * r**3
    for space in ("DG0", "P1"):
        P = Projector(m, width=SIGMA, space=space, periodic_lengths=(n, n, n))
        np.testing.assert_allclose(P.project(x, r).phi.x.array, phi0, rtol=1e-12, atol=0)
    lz = 5
    m2 = mesh.create_rectangle(COMM, [[0, 0], [n, n]], [n, n], mesh.CellType.quadrilateral)
    x2 = np.stack(np.meshgrid(g, g, np.arange(lz) + 0.5, indexing="ij"), axis=-1).reshape(-1, 3)
    for space in ("DG0", "P1"):
        P2 = Projector(m2, width=SIGMA, spanwise_depth=float(lz), space=space, periodic_lengths=(n, n))
        np.testing.assert_allclose(P2.project(x2, r).phi.x.array, phi0, rtol=1e-12, atol=0)


@pytest.mark.parametrize("kernel", ["gaussian", "cell"])
@pytest.mark.parametrize("space", ["DG0", "P1"])
def test_particle_velocity_uniform_motion(kernel, space):
    # all particles at the same V: ⟨v⟩_p = Σ V_i v_i K_i / Σ V_i K_i = V wherever φ > 0, 0 elsewhere
    m = mesh.create_box(COMM, [[0, 0, 0], [6, 6, 6]], [6, 6, 6], mesh.CellType.tetrahedron)
    rng = np.random.default_rng(5)
    x = rng.uniform(0.3, 3.0, (25, 3))
    radius = rng.uniform(0.2, 0.5, 25)
    Vel = np.array([0.3, -1.7, 2.9])
    P = Projector(m, kernel=kernel, width=D if kernel == "gaussian" else None, space=space)
    f = P.project(x, radius, v=np.tile(Vel, (25, 1)))
    vp = P.rows(f.vp)
    occupied = f.phi.x.array > 0
    assert COMM.allreduce(int((~occupied).sum())) > 0
    np.testing.assert_allclose(vp[occupied], np.broadcast_to(Vel, vp[occupied].shape), rtol=1e-13)
    assert np.all(vp[~occupied] == 0.0)


def test_particle_velocity_is_volume_weighted():
    # Two particles of radii 0.2 and 0.4 in one hex cell (cell kernel, DG0):
    # ⟨v⟩_p = (V_1 v_1 + V_2 v_2) / (V_1 + V_2), not the number average (v_1 + v_2) / 2.
    m = mesh.create_box(COMM, [[0, 0, 0], [2, 2, 2]], [2, 2, 2], mesh.CellType.hexahedron)
    P = Projector(m, kernel="cell")
    x = np.array([[0.3, 0.4, 0.5], [0.7, 0.6, 0.2]])
    r = np.array([0.2, 0.4])
    v = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    f = P.project(x, r, v=v)
    V = 4 / 3 * np.pi * r**3
    expected = (V[:, None] * v).sum(axis=0) / V.sum()
    vp = P.rows(f.vp)
    hit = f.phi.x.array > 0
    if COMM.allreduce(int(hit.sum())) == 1 and hit.any():
        np.testing.assert_allclose(vp[hit][0], expected, rtol=1e-14)
    assert COMM.allreduce(int(hit.sum())) == 1


def test_phi_max_reported_not_clipped():
    # A dense lattice φ = V/a³ = 0.905 > φ_max = 0.64: the report counts the dofs above φ_max
    # (checked against an independent count), points at the peak, warns, and leaves φ unclipped.
    n = 8
    m = mesh.create_box(COMM, [[0, 0, 0], [n, n, n]], [n, n, n], mesh.CellType.hexahedron)
    g = np.arange(2, 6) + 0.5
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    r = 0.6
    P = Projector(m, kernel="cell", phi_max=0.64)
    with pytest.warns(PhiMaxWarning) if COMM.rank == 0 else _nullcontext():
        f = P.project(x, r)
    no = P.V.dofmap.index_map.size_local
    count = COMM.allreduce(int((f.phi.x.array[:no] > 0.64).sum()))
    assert f.report.n_exceeding == count == 64
    assert f.report.phi_peak == pytest.approx(4 / 3 * np.pi * r**3, rel=1e-12)
    assert np.all((f.report.phi_peak_location >= 2) & (f.report.phi_peak_location <= 6))
    assert f.report.exceeding_locations.shape == (20, 3)
    assert f.phi.x.array.max() > 0.9  # not clipped
    P.phi_max = 0.95
    assert not P.project(x, r).report.exceeded


def test_default_width_is_mean_diameter():
    m = mesh.create_rectangle(COMM, [[0, 0], [8, 8]], [8, 8])
    P = Projector(m, spanwise_depth=2.0)
    P.project(np.array([[4.0, 4.0, 0.0], [3.0, 3.0, 1.0]]), np.array([0.4, 0.6]))
    assert P.width == pytest.approx(1.0, rel=1e-15)


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def test_anisotropic_width_second_moments():
    # width = (σ_x, σ_y, σ_z): the kernel is the cut Gaussian in x̂ = x / σ, so its variance along
    # axis d is σ_d² m₂ with m₂ = ∫ r⁴ (e^{−r²/2} − e^{−c²/2}) dr / (3 ∫ r² (e^{−r²/2} − e^{−c²/2}) dr)
    # on r < c (radial integral, here by the trapezoidal rule on 2·10⁵ intervals). A DG0 field of
    # exact cell averages adds the cell variance h²/12 per axis; the degree-2 weights reproduce
    # the cell averages to O(h²) (the 2D test above): measured deviation ≤ 8e-5 relative.
    r = np.linspace(0.0, CUT, 200_001)
    k = np.exp(-(r**2) / 2) - np.exp(-(CUT**2) / 2)
    m2 = np.trapezoid(k * r**4, r) / (3 * np.trapezoid(k * r**2, r))
    sig = np.array([1.0, 1.0, 2.5])
    h = 0.5
    L = np.array([12.0, 12.0, 24.0])
    m = mesh.create_box(COMM, [[0, 0, 0], L.tolist()], (L / h).astype(int).tolist(), mesh.CellType.hexahedron)
    P = Projector(m, width=tuple(sig))
    x0 = np.array([[6.1, 5.8, 12.3]])
    phi = P.project(x0, 0.5).phi
    no = P.V.dofmap.index_map.size_local
    xc = P.V.tabulate_dof_coordinates()[:no]
    w = phi.x.array[:no] * h**3
    mass = COMM.allreduce(w.sum())
    mean = np.array([COMM.allreduce((w * xc[:, d]).sum()) for d in range(3)]) / mass
    var = np.array([COMM.allreduce((w * (xc[:, d] - mean[d]) ** 2).sum()) for d in range(3)]) / mass
    np.testing.assert_allclose(mean, x0[0], rtol=0, atol=1e-3 * h)
    np.testing.assert_allclose(var, sig**2 * m2 + h**2 / 12, rtol=1e-3)
    assert var[2] / var[0] > 5.0  # the support really is elongated along z
