"""Momentum exchanged by the drag is conserved by the discrete projection pair.

What is conserved (docs/projection.md, "Momentum consistency"): with B = Σ_i β_i K_i^h and
B_v = Σ_i β_i v_i K_i^h the projected drag fields and ũ_i = ∫ K_i^h u dx (`kernel_average`, the
transpose of the projection), the momentum the particles receive per unit time equals the momentum
the fluid loses, for every u of the fluid space:

    Σ_i β_i (ũ_i − v_i) = ∫_Ω (B u − B_v) dx            (3D)
    Σ_i β_i (ũ_i − v_i) = L_z ∫_A (B u − B_v) dA        (2D spanwise-averaged)

The right-hand side is assembled by dolfinx with an exact quadrature (independent of the projector);
the identity holds to round-off for the Gaussian and cell kernels, DG0 and P1.
"""

import dolfinx_solver  # noqa: F401
import numpy as np
import pytest
import ufl
from dolfinx import fem, mesh
from mpi4py import MPI

from vansfem.coupling.projection import ParticleInterpolator, Projector

pytestmark = pytest.mark.fluid
COMM = MPI.COMM_WORLD


def fluid_drag(fields, u, gdim):
    dx = ufl.dx(metadata={"quadrature_degree": 6})
    return np.array(
        [
            COMM.allreduce(
                fem.assemble_scalar(fem.form((fields.beta * u[k] - fields.beta_v[k]) * dx)), op=MPI.SUM
            )
            for k in range(gdim)
        ]
    )


@pytest.mark.parametrize("kernel", ["gaussian", "cell"])
@pytest.mark.parametrize("space", ["DG0", "P1"])
@pytest.mark.parametrize("dim", [2, 3])
def test_drag_momentum_balance(kernel, space, dim):
    rng = np.random.default_rng(21)
    npart = 40
    if dim == 3:
        m = mesh.create_box(COMM, [[0, 0, 0], [4, 3, 3]], [5, 4, 4], mesh.CellType.tetrahedron)
        hi = np.array([4.0, 3.0, 3.0])
        depth = None
    else:
        m = mesh.create_rectangle(COMM, [[0, 0], [4, 3]], [5, 4], mesh.CellType.quadrilateral)
        hi = np.array([4.0, 3.0, 6.0])
        depth = 6.0
    x = rng.uniform(0.0, 1.0, (npart, 3)) * hi
    x[:4, 0] = [0.25, 3.75, 0.3, 3.9]  # near walls: the Gaussian is cut and renormalised
    r = rng.uniform(0.2, 0.4, npart)
    v = rng.normal(size=(npart, 3))
    beta = rng.uniform(0.5, 3.0, npart)
    V = fem.functionspace(m, ("Lagrange", 2, (dim,)))
    u = fem.Function(V)
    u.interpolate(lambda X: np.stack([np.sin(X[0] + 2 * X[1]), np.cos(X[0] * X[1]), X[0] * X[1] ** 2][:dim]))
    width = 0.8 if kernel == "gaussian" else None
    P = Projector(m, kernel=kernel, width=width, spanwise_depth=depth, space=space)
    f = P.project(x, r, v=v, drag_coefficient=beta)
    ut = P.kernel_average(u)
    particle_side = (beta[:, None] * (ut - v[:, :dim])).sum(axis=0)
    fluid_side = (1.0 if depth is None else depth) * fluid_drag(f, u, dim)
    scale = np.abs(beta[:, None] * ut).sum() + np.abs(beta[:, None] * v[:, :dim]).sum()
    np.testing.assert_allclose(particle_side, fluid_side, rtol=0, atol=1e-13 * scale)
    # the fluid-side drag B(⟨v⟩_β − u) with ⟨v⟩_β = B_v / B: for uniform particles' velocity V,
    # B_v = B V exactly, so a fluid moving with the particles feels no drag
    Vel = np.array([0.4, -0.2, 0.1])
    f2 = P.project(x, r, v=np.tile(Vel, (npart, 1)), drag_coefficient=beta)
    np.testing.assert_allclose(P.rows(f2.beta_v), P.rows(f2.beta) * Vel[:dim], rtol=1e-13, atol=1e-300)


def test_point_value_and_kernel_average_agree_for_linear_u():
    # The cell kernel in P1 is the transpose of Q1 interpolation: ũ_i = Σ_v ψ_v(x_i) ū_v with ū_v the
    # lumped projection ∫ψ_v u / ∫ψ_v, which equals u(x_v) for a linear u at vertices whose support
    # is symmetric (interior vertices of a uniform mesh). So ũ_i = u(x_i) exactly for particles in
    # cells without boundary vertices: the kernel average and the point value agree for linear u.
    m = mesh.create_box(COMM, [[0, 0, 0], [4, 4, 4]], [4, 4, 4], mesh.CellType.hexahedron)
    V = fem.functionspace(m, ("Lagrange", 1, (3,)))
    u = fem.Function(V)
    u.interpolate(lambda X: np.stack([X[0] + 2 * X[1], 3 - X[2], X[0] - X[1] + X[2]]))
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 4, (60, 3))
    P = Projector(m, kernel="cell", space="P1")
    P.project(x, 0.3)
    ut = P.kernel_average(u)
    up = ParticleInterpolator(m).evaluate(x, u=u).u
    interior = np.all((x > 1) & (x < 3), axis=1)
    assert interior.sum() > 0
    np.testing.assert_allclose(ut[interior], up[interior], rtol=0, atol=1e-13)
