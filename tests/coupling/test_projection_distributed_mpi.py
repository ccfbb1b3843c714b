"""`Projector(distributed=True)` on one rank (in-process) equals the replicated projection.

On one rank every grain is routed to the one mesh rank (`vansfem.coupling.exchange.GrainExchange`) and the
visitors are sorted by global id; given in a shuffled order with their ids, the distributed projection sums
over the grains in id order, so it must equal the replicated projection of the id-ordered grains to the
last bit (the fields, the kernel averages returned in the caller's order), in 2D (spanwise-averaged) and in
3D periodic in z (the kernel's images across the period; the boxes are unbounded along a periodic axis).
The 2-rank routing is tested in test_coupling_mpi.py.
"""

import dolfinx_solver  # noqa: F401
import numpy as np
import pytest
from mpi4py import MPI

from meshes.box import box_mesh
from vansfem.coupling.projection import Projector

pytestmark = pytest.mark.fluid

D = 1e-3


@pytest.mark.parametrize("dim", [2, 3])
def test_mpi_distributed_projection_on_one_rank_equals_the_replicated_one(dim):
    rng = np.random.default_rng(11)
    n = 60
    size = np.array([8 * D, 6 * D, 4 * D])
    x = rng.uniform(0.0, 1.0, (n, 3)) * (size - 1.6 * D) + 0.8 * D     # 0.8 d from the walls
    r = rng.uniform(0.45, 0.5, n) * D
    v = rng.normal(size=(n, 3))
    beta = rng.uniform(0.5, 1.0, n)
    if dim == 2:
        tm = box_mesh(MPI.COMM_SELF, (8, 6), (0.0, 0.0), tuple(size[:2]))
        kw = {"spanwise_depth": float(size[2])}
    else:
        tm = box_mesh(MPI.COMM_SELF, (8, 6, 4), (0.0, 0.0, 0.0), tuple(size))
        kw = {"periodic_lengths": (None, None, float(size[2]))}
    common = dict(kernel="gaussian", width=D, space="DG0", warn=False, quadrature_degree=1, **kw)
    ref = Projector(tm.mesh, **common)
    dist = Projector(tm.mesh, distributed=True, **common)
    perm = rng.permutation(n)
    f_ref = ref.project(x, r, v=v, drag_coefficient=beta)
    fields_ref = [f.x.array.copy() for f in (f_ref.phi, f_ref.vp, f_ref.beta, f_ref.beta_v)]
    f_d = dist.project(x[perm], r[perm], v=v[perm], drag_coefficient=beta[perm], ids=perm)
    for a, f in zip(fields_ref, (f_d.phi, f_d.vp, f_d.beta, f_d.beta_v), strict=True):
        np.testing.assert_array_equal(f.x.array, a)
    assert dist.exchange.n_visitors == n and f_d.report.n_particles == n
    assert f_d.report.volume_particles == pytest.approx(f_ref.report.volume_particles, rel=1e-15)
    # the kernel average (transpose of the projection) in the caller's (owned) order
    np.testing.assert_array_equal(dist.kernel_average(dist.phi), ref.kernel_average(ref.phi)[perm])
    with pytest.raises(ValueError, match="ids: distributed = True needs the global ids of the 60 grains"):
        dist.project(x, r)
