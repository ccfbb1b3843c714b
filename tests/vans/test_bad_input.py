"""Bad input is rejected with a ValueError naming the parameter, before anything is compiled/assembled."""

import numpy as np
import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401
from mpi4py import MPI  # noqa: E402

import vansfem.vans.solver as vans  # noqa: E402
from meshes.box import box_mesh  # noqa: E402
from vansfem.vans.boundary import FreeSlip, NoSlip, Pressure, Velocity  # noqa: E402
from vansfem.vans.solver import VANSSolver  # noqa: E402

WALLS = [NoSlip(k) for k in ("left", "right", "bottom", "top")]


@pytest.fixture(scope="module")
def tm():
    return box_mesh(MPI.COMM_WORLD, [4, 4])


@pytest.fixture(scope="module")
def solver(tm):
    s = VANSSolver(tm, WALLS, rho=1.0, eta=1.0)
    yield s
    s.destroy()


@pytest.fixture
def no_compile(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("forms were compiled before the input was validated")

    monkeypatch.setattr(vans.fem, "form", boom)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rho": -1.0}, "rho"),
        ({"rho": 0.0}, "rho"),
        ({"eta": -1e-3}, "eta"),
        ({"eta": float("nan")}, "eta"),
        ({"model": "C"}, "model"),
        ({"convection": "upwind"}, "convection"),
        ({"time_scheme": "rk4"}, "time_scheme"),
        ({"gravity": (0.0, -9.81, 0.0)}, "gravity"),
        ({"velocity_degree": 1}, "velocity_degree"),
        ({"solver": "hypre"}, "solver name"),
        ({"particle_element": ("Lagrange", 0)}, "particle_element"),
    ],
)
def test_constructor_parameters(tm, no_compile, kwargs, match):
    args = {"rho": 1.0, "eta": 1.0} | kwargs
    with pytest.raises(ValueError, match=match):
        VANSSolver(tm, WALLS, **args)


def test_boundary_tags(tm, no_compile):
    with pytest.raises(ValueError, match="boundary tag 99"):
        VANSSolver(tm, WALLS + [Pressure(99)], rho=1.0, eta=1.0)
    with pytest.raises(ValueError, match="'roof'"):
        VANSSolver(tm, [NoSlip("roof")], rho=1.0, eta=1.0)
    with pytest.raises(ValueError, match="more than one"):
        VANSSolver(tm, WALLS + [FreeSlip("left")], rho=1.0, eta=1.0)
    with pytest.raises(ValueError, match="Velocity value"):
        VANSSolver(tm, [Velocity("left", (1.0, 2.0, 3.0))], rho=1.0, eta=1.0)


def test_free_slip_needs_axis_aligned_plane(no_compile):
    from meshes.dfg import dfg_channel

    dfg = dfg_channel(MPI.COMM_WORLD, 0.02, 0.05, order=1)
    with pytest.raises(ValueError, match="axis-aligned"):
        VANSSolver(dfg, [FreeSlip("cylinder")], rho=1.0, eta=1.0)


def test_particle_fields_and_dt(solver, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("assembled before validation")

    monkeypatch.setattr(solver, "_assemble_operators", boom)
    monkeypatch.setattr(solver, "_assemble_residual", boom)
    for bad in (0.0, -0.1, 1.2, float("nan")):
        with pytest.raises(ValueError, match="eps"):
            solver.set_particle_fields(eps=bad)
    with pytest.raises(ValueError, match="eps"):
        solver.set_particle_fields(eps=lambda x: 1.0 - 1.5 * x[0])  # < 0 near x = 1
    with pytest.raises(ValueError, match="beta"):
        solver.set_particle_fields(eps=0.5, beta=-1.0)
    with pytest.raises(ValueError, match="vp"):
        solver.set_particle_fields(eps=0.5, beta=1.0, vp=(np.inf, 0.0))
    solver.set_particle_fields(eps=0.5, beta=1.0, vp=(0.0, 0.0))
    for bad in (0.0, -1e-3, float("inf")):
        with pytest.raises(ValueError, match="dt"):
            solver.step(bad)
    with pytest.raises(ValueError, match="eps"):
        solver.initialise(eps=2.0)


def test_mumps_ordering_is_icntl_7_and_an_unknown_one_is_refused():
    # the values of ICNTL(7) in the MUMPS users' guide: 0 AMD, 2 AMF, 3 SCOTCH, 4 PORD, 5 METIS,
    # 6 QAMD, 7 automatic; "auto" leaves MUMPS's own choice (no ICNTL(7) option set)
    from vansfem.vans import petsc_options

    assert "mat_mumps_icntl_7" not in petsc_options.mumps()
    expected = {"amd": 0, "amf": 2, "scotch": 3, "pord": 4, "metis": 5, "qamd": 6}
    assert {k: petsc_options.mumps(k)["mat_mumps_icntl_7"] for k in expected} == expected
    with pytest.raises(ValueError, match=r"ordering must be one of .*'amf'.*got 'nd'"):
        petsc_options.mumps("nd")
