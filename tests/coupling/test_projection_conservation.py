"""Particles → mesh conserve the solid volume: ∫φ dx = Σ_i V_i to 1e-12 relative.

Conservation law (docs/design.md §5): φ(x) = Σ_i V_i K_i(x) with ∫K_i dx = 1 on the fluid domain, so
∫φ dx = Σ_i V_i (3D) or ∫φ dA = Σ_i V_i / L_z (2D spanwise-averaged mode), also for particles that
touch the walls (kernel cut by the wall and renormalised) and across periodic boundaries (images).
The integrals below are assembled by dolfinx, independently of the projector's own sums.
"""

import dolfinx_solver  # noqa: F401
import numpy as np
import pytest
import ufl
from dolfinx import fem, mesh
from mpi4py import MPI

from vansfem.coupling.projection import Projector

pytestmark = pytest.mark.fluid
COMM = MPI.COMM_WORLD
D = 1.0  # grain diameter [m]


def integral(f):
    return COMM.allreduce(fem.assemble_scalar(fem.form(f * ufl.dx)), op=MPI.SUM)


def wall_particles_3d(L, rng):
    """Particles touching each of the 6 walls and the corners, plus a few in the bulk."""
    r = 0.5 * D
    pts = [
        [r, L[1] / 2, L[2] / 2],
        [L[0] - r, 1.3, 1.1],
        [2.1, r, 1.7],
        [3.3, L[1] - r, 2.2],
        [1.9, 2.4, r],
        [2.6, 1.2, L[2] - r],
        [r, r, r],
        [L[0] - r, L[1] - r, L[2] - r],
        [r, L[1] - r, r],
    ]
    bulk = rng.uniform([r, r, r], np.array(L) - r, (12, 3))
    return np.vstack([pts, bulk])


@pytest.fixture(scope="module")
def meshes_3d():
    L = (6.0, 5.0, 4.0)
    return L, {
        ct: mesh.create_box(COMM, [[0, 0, 0], list(L)], [6, 5, 4], ct)
        for ct in (mesh.CellType.tetrahedron, mesh.CellType.hexahedron)
    }


@pytest.mark.parametrize("cell", ["tetrahedron", "hexahedron"])
@pytest.mark.parametrize("space", ["DG0", "P1"])
@pytest.mark.parametrize(
    "kernel,truncation,width",
    [
        ("gaussian", "shifted", D),
        ("gaussian", "sharp", D),
        ("gaussian", "shifted", 2.5 * D),
        ("cell", "shifted", None),
    ],
)
def test_volume_conserved_3d_walls(meshes_3d, cell, space, kernel, truncation, width):
    L, ms = meshes_3d
    m = ms[getattr(mesh.CellType, cell)]
    rng = np.random.default_rng(7)
    x = wall_particles_3d(L, rng)
    radius = rng.uniform(0.3, 0.5, x.shape[0]) * D
    P = Projector(m, kernel=kernel, width=width, truncation=truncation, space=space)
    f = P.project(x, radius)
    vol = np.sum(4.0 / 3.0 * np.pi * radius**3)
    assert integral(f.phi) == pytest.approx(vol, rel=1e-12, abs=0)
    # number density: ∫ n dx = N
    assert integral(f.n) == pytest.approx(x.shape[0], rel=1e-12, abs=0)
    assert f.report.relative_volume_error < 1e-12
    # the Gaussian of a wall particle is cut by the wall: the field is not just the free kernel
    assert f.report.n_cell_fallback == 0


@pytest.mark.parametrize("cell", ["triangle", "quadrilateral"])
@pytest.mark.parametrize("space", ["DG0", "P1"])
@pytest.mark.parametrize("kernel", ["gaussian", "cell"])
def test_volume_conserved_2d_spanwise_average(cell, space, kernel):
    # 2D mesh in (x, y), particles in a slab of periodic depth L_z: ∫φ dA = Σ V_i / L_z
    Lx, Ly, Lz = 8.0, 5.0, 10.0
    m = mesh.create_rectangle(COMM, [[0, 0], [Lx, Ly]], [8, 5], getattr(mesh.CellType, cell))
    rng = np.random.default_rng(11)
    r = 0.5 * D
    walls = np.array([[r, 2.0], [Lx - r, 3.1], [4.2, r], [5.5, Ly - r], [r, r], [Lx - r, Ly - r]])
    xy = np.vstack([walls, rng.uniform([r, r], [Lx - r, Ly - r], (20, 2))])
    z = rng.uniform(0, Lz, xy.shape[0])
    x = np.column_stack([xy, z])
    radius = rng.uniform(0.35, 0.5, x.shape[0])
    P = Projector(m, kernel=kernel, width=D if kernel == "gaussian" else None, spanwise_depth=Lz, space=space)
    f = P.project(x, radius)
    vol = np.sum(4.0 / 3.0 * np.pi * radius**3)
    assert integral(f.phi) == pytest.approx(vol / Lz, rel=1e-12, abs=0)
    assert integral(f.n) == pytest.approx(x.shape[0] / Lz, rel=1e-12, abs=0)
    # spanwise invariance: the z of each particle does not matter in the 2D-averaged mode
    phi1 = f.phi.x.array.copy()
    x[:, 2] = rng.uniform(0, Lz, x.shape[0])
    f2 = P.project(x, radius)
    assert np.array_equal(f2.phi.x.array, phi1)


def test_periodic_images_conserve_and_shift():
    # Hex box periodic along z (length 6): a particle at z0 and one at z0 + 3 give fields that map
    # into each other by the shift z → z + 3 (mod 6), and both integrate to V. Without the images,
    # the particle at z0 = 0.3 would have its kernel cut by the z = 0 face instead.
    L = 6.0
    m = mesh.create_box(COMM, [[0, 0, 0], [L, L, L]], [6, 6, 6], mesh.CellType.hexahedron)
    P = Projector(m, width=D, periodic_lengths=(None, None, L))
    V = fem.functionspace(m, ("DG", 0))
    xc = V.tabulate_dof_coordinates()[: V.dofmap.index_map.size_local]
    r = 0.5
    vol = 4.0 / 3.0 * np.pi * r**3
    xa = np.array([[2.9, 3.2, 0.3]])
    xb = xa + [0.0, 0.0, 3.0]
    fa = P.project(xa, r).phi.x.array[: len(xc)].copy()
    assert integral(P.phi) == pytest.approx(vol, rel=1e-12, abs=0)
    fb = P.project(xb, r).phi.x.array[: len(xc)].copy()
    assert integral(P.phi) == pytest.approx(vol, rel=1e-12, abs=0)
    # cell of centroid (x, y, z) in field a  ↔  cell (x, y, z + 3 mod 6) in field b (1 rank)
    if COMM.size == 1:
        key = {tuple(np.round(c, 6)): i for i, c in enumerate(xc)}
        shifted = [key[(c[0], c[1], round((c[2] + 3.0) % L, 6))] for c in np.round(xc, 6)]
        np.testing.assert_allclose(fb[shifted], fa, rtol=0, atol=1e-14 * fa.max())
    # mass reaches the far side through the image: cells at z > 3 carry φ > 0
    far = xc[:, 2] > 4.5
    assert fa[far].max() > 1e-3 * fa.max()
    # the non-periodic projector puts nothing on the far side (support 3σ = 3 from z0 = 0.3)
    Pw = Projector(m, width=D)
    fw = Pw.project(xa, r).phi.x.array[: len(xc)]
    assert fw[far].max() == 0.0


@pytest.mark.parametrize("space", ["DG0", "P1"])
def test_streaming_sweeps_equal_stored_weights(meshes_3d, space):
    # max_weight_entries = 0 forces the recomputing sweeps: the same fields and kernel averages
    # (the same sums in another order: equal to round-off), and the same exact volume
    L, ms = meshes_3d
    m = ms[mesh.CellType.tetrahedron]
    rng = np.random.default_rng(3)
    x = wall_particles_3d(L, rng)
    v = rng.normal(size=x.shape)
    beta = rng.uniform(1, 2, x.shape[0])
    fields = []
    for cap in (10_000_000, 0):
        P = Projector(m, width=D, space=space, max_weight_entries=cap)
        f = P.project(x, 0.4, v=v, drag_coefficient=beta)
        assert integral(f.phi) == pytest.approx(x.shape[0] * 4 / 3 * np.pi * 0.4**3, rel=1e-12, abs=0)
        fields.append((f.phi.x.array.copy(), f.beta_v.x.array.copy(), P.kernel_average(f.vp)))
    for a, b in zip(*fields, strict=True):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-13 * np.abs(a).max())


def test_narrow_gaussian_falls_back_to_cell_kernel(meshes_3d):
    # σ = 0.01 Δx with the centroid rule: no quadrature point lies within 3σ of most particles, which
    # then go to the cell holding their centre (counted in the report); the volume is still exact.
    L, ms = meshes_3d
    m = ms[mesh.CellType.hexahedron]
    rng = np.random.default_rng(9)
    x = rng.uniform(0.1, 0.9, (30, 3)) * L
    P = Projector(m, width=0.01, quadrature_degree=1)
    f = P.project(x, 0.3)
    assert f.report.n_cell_fallback == 30
    assert integral(f.phi) == pytest.approx(30 * 4 / 3 * np.pi * 0.3**3, rel=1e-12, abs=0)
    Pc = Projector(m, kernel="cell")
    np.testing.assert_allclose(f.phi.x.array, Pc.project(x, 0.3).phi.x.array, rtol=1e-14, atol=0)
