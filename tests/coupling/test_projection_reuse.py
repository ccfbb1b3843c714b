"""Reuse of the Gaussian weights of particles that did not move (Projector(reuse_tolerance=...))."""

import dolfinx_solver  # noqa: F401
import numpy as np
import pytest
from dolfinx import fem
from dolfinx.mesh import create_rectangle
from mpi4py import MPI

from vansfem.coupling.projection import Projector

D = 1e-3


def _setup(reuse, msh=None):
    if msh is None:
        msh = create_rectangle(MPI.COMM_WORLD, [[0.0, 0.0], [20 * D, 12 * D]], [20, 12])
    return msh, Projector(msh, kernel="gaussian", width=D, spanwise_depth=4 * D, space="DG0",
                          reuse_tolerance=reuse, warn=False)


def _particles(seed=0, n=300):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(0.5, 19.5, n), rng.uniform(0.5, 11.5, n), rng.uniform(0, 4, n)]) * D
    return x, np.full(n, 0.5 * D), rng.normal(size=(n, 3)), rng.uniform(1.0, 2.0, n)


def test_reused_weights_equal_recomputed_ones_for_unmoved_particles():
    msh, fresh = _setup(None)
    _, reuse = _setup(0.0, msh)
    x, r, v, b = _particles()
    for p in (fresh, reuse):
        p.project(x, r, v=v, drag_coefficient=b)
    moved = np.arange(0, x.shape[0], 7)
    x = x.copy()
    x[moved, :2] += 0.1 * D
    f1 = fresh.project(x, r, v=v, drag_coefficient=b)
    a = {k: getattr(f1, k).x.array.copy() for k in ("phi", "beta", "beta_v")}
    f2 = reuse.project(x, r, v=v, drag_coefficient=b)
    # δ = 0: only the moved particles are recomputed, and the fields are those of a full recomputation
    assert reuse.n_recomputed == moved.size
    for k in a:
        assert np.allclose(getattr(f2, k).x.array, a[k], rtol=1e-13, atol=1e-13 * np.abs(a[k]).max())
    u = fem.Function(fem.functionspace(msh, ("Lagrange", 2, (2,))))
    u.interpolate(lambda y: np.vstack([np.sin(300 * y[0]), y[1] ** 2]))
    assert np.allclose(reuse.kernel_average(u), fresh.kernel_average(u), rtol=1e-13, atol=1e-16)


def test_reuse_within_tolerance_keeps_volume_exact():
    _, reuse = _setup(0.1 * D)
    x, r, v, b = _particles(1)
    reuse.project(x, r, v=v, drag_coefficient=b)
    x2 = x + 0.05 * D                          # everyone moves less than δ = 0.1 d: nothing recomputed
    f = reuse.project(x2, r, v=v, drag_coefficient=b)
    assert reuse.n_recomputed == 0
    # ∫φ dA = Σ V_i / L_z still exact (the weights are normalised per particle)
    assert f.report.relative_volume_error < 1e-12


def test_bad_reuse_tolerance():
    msh = create_rectangle(MPI.COMM_WORLD, [[0.0, 0.0], [1.0, 1.0]], [2, 2])
    with pytest.raises(ValueError, match="reuse_tolerance = -1"):
        Projector(msh, spanwise_depth=1.0, reuse_tolerance=-1.0)
