"""Bad input to the projection API: a ValueError naming the parameter, before any work."""

import dolfinx_solver  # noqa: F401
import numpy as np
import pytest
from dolfinx import fem, mesh
from mpi4py import MPI

from vansfem.coupling.projection import CellLocator, ParticleInterpolator, Projector

pytestmark = pytest.mark.fluid
COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module")
def m3():
    return mesh.create_box(COMM, [[0, 0, 0], [2, 2, 2]], [2, 2, 2])


@pytest.fixture(scope="module")
def m2():
    return mesh.create_rectangle(COMM, [[0, 0], [2, 2]], [2, 2])


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"kernel": "tophat"}, "kernel = 'tophat'"),
        ({"space": "P2"}, "space = 'P2'"),
        ({"width": -1.0}, "width = -1.0"),
        ({"kernel": "cell", "width": 1.0}, "only the 'gaussian' kernel has a width"),
        ({"cutoff": 0.1}, "cutoff = 0.1"),
        ({"truncation": "soft"}, "truncation = 'soft'"),
        ({"phi_max": 1.5}, "phi_max = 1.5"),
        ({"quadrature_degree": 0}, "quadrature_degree = 0"),
        ({"periodic_lengths": (1.0,)}, "needs one entry per mesh axis"),
        ({"periodic_lengths": (None, None, 3.0)}, "mesh extent along axis 2 is 2.0"),
        ({"spanwise_depth": 1.0}, "only for a 2D mesh"),
    ],
)
def test_projector_arguments_3d(m3, kwargs, match):
    with pytest.raises(ValueError, match=match):
        Projector(m3, **kwargs)


def test_projector_2d_needs_depth(m2):
    with pytest.raises(ValueError, match="spanwise_depth = None"):
        Projector(m2)
    with pytest.raises(ValueError, match="spanwise_depth = -2"):
        Projector(m2, spanwise_depth=-2)


def test_project_arguments(m3):
    P = Projector(m3, width=0.5)
    x = np.full((3, 3), 1.0)
    with pytest.raises(ValueError, match=r"x has shape \(3, 2\)"):
        P.project(x[:, :2], 0.1)
    with pytest.raises(ValueError, match="non-finite"):
        P.project(np.array([[np.nan, 1, 1]]), 0.1)
    with pytest.raises(ValueError, match="radius"):
        P.project(x, np.array([0.1, -0.1, 0.1]))
    with pytest.raises(ValueError, match=r"v has shape \(2, 3\)"):
        P.project(x, 0.1, v=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="drag_coefficient"):
        P.project(x, 0.1, drag_coefficient=-np.ones(3))
    Pc = Projector(m3, kernel="cell")
    with pytest.raises(ValueError, match="outside the mesh"):
        Pc.project(np.array([[1, 1, 1], [3, 1, 1.0]]), 0.1)
    with pytest.raises(ValueError, match="previous project"):
        Projector(m3).kernel_average(np.zeros((1, 1)))


def test_interpolator_arguments(m3, m2):
    with pytest.raises(ValueError, match="tol = 0.5"):
        CellLocator(m3, tol=0.5)
    with pytest.raises(ValueError, match="different mesh"):
        ParticleInterpolator(m3, locator=CellLocator(m2))
    p = fem.Function(fem.functionspace(m2, ("Lagrange", 1)))
    with pytest.raises(ValueError, match="another mesh"):
        ParticleInterpolator(m3).evaluate(np.ones((1, 3)), p=p)
    ned = fem.Function(fem.functionspace(m3, ("N1curl", 1)))
    with pytest.raises(ValueError, match="needs dof transformations"):
        ParticleInterpolator(m3).evaluate(np.ones((1, 3)), p=ned)
