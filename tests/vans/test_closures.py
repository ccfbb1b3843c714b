"""Closure laws (3.1), (3.2), Ergun, Di Felice, Krieger–Dougherty: values, limits, ranges, UFL = numpy."""

import subprocess
import sys
import warnings

import numpy as np
import pytest

from vansfem.vans import closures as C

ETA, D = 1e-3, 1e-3


def test_drag_lacaze_values():
    # seed (3.1): 18 η/d² φ (1 − φ)^(−ξ) (1 + Re_p/60), evaluated by hand
    phi = np.array([0.1, 0.4, 0.58])
    for xi in (1.0, 2.0, 3.0):
        expected = 18 * ETA / D**2 * phi / (1 - phi) ** xi
        np.testing.assert_allclose(C.drag_lacaze(phi, ETA, D, xi), expected, rtol=1e-14)
    assert C.drag_lacaze(0.4, ETA, D, 2.0, re_p=0.6) == pytest.approx(
        18 * ETA / D**2 * 0.4 / 0.36 * 1.01, rel=1e-14)
    # φ → 0: the dilute Stokes drag n·3πηd = 18 η φ/d²
    assert C.drag_lacaze(1e-8, ETA, D, 3.0) == pytest.approx(18 * ETA / D**2 * 1e-8, rel=1e-7)


def test_ergun_viscous_reproduces_blake_kozeny_pressure_drop():
    # Ergun (1952) viscous term: Δp/L = 150 η φ² U_s / (ε³ d²), U_s = ε u superficial velocity.
    # Model A fixed bed: ε ∇p = −β u  ⇒  Δp/L = β u / ε = β U_s / ε².
    phi = np.linspace(0.2, 0.6, 5)
    eps = 1 - phi
    U_s = 1e-3
    beta = C.drag_ergun_viscous(phi, ETA, D)
    np.testing.assert_allclose(beta * U_s / eps**2, 150 * ETA * phi**2 * U_s / (eps**3 * D**2),
                               rtol=1e-14)
    full = C.drag_ergun(phi, ETA, D, 1000.0, 0.01)
    np.testing.assert_allclose(full - beta, 1.75 * 1000.0 * phi * 0.01 / D, rtol=1e-13)


def test_di_felice_values():
    # Di Felice (1994): at Re_p = 1, χ = 3.7 − 0.65 e^(−1.125), C_D0 = (0.63 + 4.8)²
    rho, phi = 1000.0, 0.3
    eps = 1 - phi
    w = 1.0 * ETA / (rho * eps * D)  # slip giving Re_p = ρ ε w d / η = 1
    chi = 3.7 - 0.65 * np.exp(-1.125)
    cd = (0.63 + 4.8) ** 2
    expected = 0.75 * cd * rho * phi * eps ** (2 - chi) * w / D
    assert C.drag_di_felice(phi, ETA, D, rho, w) == pytest.approx(expected, rel=1e-12)
    # zero slip: finite limit 17.28 η φ ε^(1−χ)/d² with χ(Re→0) → 3.7
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", C.ClosureRangeWarning)
        b0 = C.drag_di_felice(phi, ETA, D, rho, 0.0)
    assert b0 == pytest.approx(17.28 * ETA * phi * eps ** (1 - 3.7) / D**2, rel=1e-6)


def test_viscosity_series_and_krieger_dougherty():
    phi = 0.5
    assert C.viscosity_ratio_series(phi, 1) == pytest.approx(1 + 2.5 * 0.5, rel=1e-15)
    assert C.viscosity_ratio_series(phi, 2) == pytest.approx(1 + 1.25 + 7.6 * 0.25, rel=1e-15)
    assert C.viscosity_ratio_series(phi, 3) == pytest.approx(1 + 1.25 + 1.9 + 16 * 0.125, rel=1e-15)
    # Krieger–Dougherty → Einstein: d(η_eff/η)/dφ at 0 equals [η] = 5/2
    h = 1e-6
    slope = (C.viscosity_ratio_krieger_dougherty(h) - 1.0) / h
    assert slope == pytest.approx(2.5, rel=1e-5)
    with pytest.raises(ValueError, match="order"):
        C.viscosity_ratio_series(0.1, 4)


def test_range_warnings():
    with pytest.warns(C.ClosureRangeWarning, match="phi"):
        C.drag_lacaze(np.array([0.3, 0.7]), ETA, D, 1.0)
    with pytest.warns(C.ClosureRangeWarning, match="xi"):
        C.drag_lacaze(0.3, ETA, D, 4.0)
    with pytest.warns(C.ClosureRangeWarning):
        C.viscosity_ratio_krieger_dougherty(0.7)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        C.drag_lacaze(np.array([0.0, 0.3, 0.65]), ETA, D, 3.0)  # inside: no warning
    with pytest.raises(ValueError, match="eta"):
        C.drag_lacaze(0.3, -1.0, D)
    with pytest.raises(ValueError, match="d"):
        C.drag_ergun_viscous(0.3, ETA, 0.0)


@pytest.mark.fluid
def test_ufl_path_equals_numpy_path():
    import dolfinx_solver  # noqa: F401
    import ufl
    from dolfinx import fem, mesh
    from mpi4py import MPI

    msh = mesh.create_unit_square(MPI.COMM_SELF, 1, 1)
    phi = fem.Constant(msh, 0.37)
    slip = fem.Constant(msh, 3e-3)
    cases = [
        (C.drag_lacaze(phi, ETA, D, 2.5, re_p=0.5 * phi), C.drag_lacaze(0.37, ETA, D, 2.5, 0.5 * 0.37)),
        (C.drag_ergun(phi, ETA, D, 1000.0, slip), C.drag_ergun(0.37, ETA, D, 1000.0, 3e-3)),
        (C.drag_di_felice(phi, ETA, D, 1000.0, slip), C.drag_di_felice(0.37, ETA, D, 1000.0, 3e-3)),
        (C.viscosity_ratio_series(phi, 3), C.viscosity_ratio_series(0.37, 3)),
        (C.viscosity_ratio_krieger_dougherty(phi), C.viscosity_ratio_krieger_dougherty(0.37)),
        (C.ViscosityLaw("series", 2)(phi), C.ViscosityLaw("series", 2)(0.37)),
    ]
    for expr, value in cases:
        got = fem.assemble_scalar(fem.form(expr * ufl.dx(domain=msh)))
        assert got == pytest.approx(float(value), rel=1e-12)


def test_closures_never_import_dolfinx():
    code = ("import sys, numpy as np; import vansfem.vans.closures as c; c.drag_lacaze(np.array([0.3]), 1e-3,"
            " 1e-3); c.drag_di_felice(0.3, 1e-3, 1e-3, 1e3, 0.01); "
            "assert 'dolfinx' not in sys.modules and 'ufl' not in sys.modules, sorted(sys.modules)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_drag_table_lacaze_vs_ergun():
    # The docs table: (3.1)/(viscous Ergun) = 0.12 ε^(1−ξ)/φ, exact algebra of the two laws.
    phi = np.array([0.2, 0.3, 0.4, 0.5, 0.58, 0.6])
    for xi in (1, 2, 3):
        ratio = C.drag_lacaze(phi, ETA, D, xi) / C.drag_ergun_viscous(phi, ETA, D)
        np.testing.assert_allclose(ratio, 0.12 * (1 - phi) ** (1 - xi) / phi, rtol=1e-13)
