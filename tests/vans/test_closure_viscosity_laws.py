"""The selectable viscosity laws against their papers' limits, by name, with their errors; the new laws'
numpy and UFL paths agree (the UFL one only with dolfinx, marked `fluid`)."""

import warnings

import numpy as np
import pytest

from vansfem.vans import closures as C


def _slope_at_zero(law, h=1e-7):
    return (law(h) - 1.0) / h


def test_closure_series_orders_0_to_3():
    # (3.2): 1 + 5/2 φ (Einstein 1906/1911) + 7.6 φ² (Batchelor & Green 1972) + ζ φ³ (seed, ζ = 16);
    # by hand at φ = 0.4: order 1: 2.0, order 2: 2.0 + 1.216 = 3.216, order 3: 3.216 + 1.024 = 4.24
    expected = {0: 1.0, 1: 2.0, 2: 3.216, 3: 4.24}
    for order, value in expected.items():
        law = C.viscosity_law("series", order=order)
        assert law(0.4) == pytest.approx(value, rel=1e-14)
    assert C.viscosity_law("series", order=3, zeta=0.0)(0.4) == pytest.approx(3.216, rel=1e-14)
    assert C.viscosity_law("series", order=0) == C.ViscosityLaw("series", order=0)
    # the runner's order-0 choice today, ViscosityLaw("constant"), is the same function
    phi = np.linspace(0, 0.6, 7)
    np.testing.assert_array_equal(C.ViscosityLaw("constant")(phi), C.viscosity_law("series", order=0)(phi))


def test_closure_krieger_dougherty_einstein_limit_and_its_equation():
    # Krieger & Dougherty (1959): (1 − φ/φ_m)^(−[η]φ_m) → 1 + [η]φ as φ → 0 (Einstein, [η] = 5/2) ...
    for phi_max in (0.58, 0.64, 0.71):
        law = C.viscosity_law("krieger-dougherty", phi_max=phi_max)
        assert _slope_at_zero(law) == pytest.approx(2.5, rel=1e-5)
    # ... and it solves their crowding equation d ln η_r/dφ = [η]/(1 − φ/φ_m) (the paper's derivation),
    # checked by a centred difference at φ = 0.3 and 0.5 with [η] = 2.5 and 3.0
    for intrinsic in (2.5, 3.0):
        law = C.viscosity_law("kd", phi_max=0.64, intrinsic=intrinsic)
        for phi in (0.3, 0.5):
            h = 1e-6
            dlog = (np.log(law(phi + h)) - np.log(law(phi - h))) / (2 * h)
            assert dlog == pytest.approx(intrinsic / (1 - phi / 0.64), rel=1e-8)
    # [η] φ_m = 2 is the Maron–Pierce/Quemada form (1 − φ/φ_m)^−2: at φ = φ_m/2 it is 4 (by hand)
    law = C.viscosity_law("krieger-dougherty", phi_max=0.64, intrinsic=2 / 0.64)
    assert law(0.32) == pytest.approx(4.0, rel=1e-13)


def test_closure_eilers_limits():
    # Eilers (1941): (1 + 1.25 φ/(1 − φ/φ_m))² → 1 + 2.5 φ as φ → 0 (Einstein) ...
    law = C.viscosity_law("eilers", phi_max=0.64)
    assert _slope_at_zero(law) == pytest.approx(2.5, rel=1e-5)
    # ... its φ² coefficient is 1.25² + 2.5/φ_m = 1.5625 + 3.90625 = 5.46875 at φ_m = 0.64 (by hand)
    h = 1e-4
    second = (law(2 * h) - 2 * law(h) + law(0.0)) / (2 * h**2)      # f''(0)/2 by a forward difference
    assert second == pytest.approx(5.46875, rel=1e-3)
    # ... and it diverges as (1 − φ/φ_m)^−2: (1 − φ/φ_m)² η_r → (1.25 φ_m)² = 0.64 at φ_m = 0.64
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        near = 0.64 * (1 - 1e-7)
        assert (1 - near / 0.64) ** 2 * law(near) == pytest.approx(0.64, rel=1e-6)


def test_closure_viscosity_ranges_warn():
    with pytest.warns(C.ClosureRangeWarning, match="Eilers"):
        C.viscosity_law("eilers", phi_max=0.6)(np.array([0.3, 0.62]))
    with pytest.warns(C.ClosureRangeWarning, match="Krieger"):
        C.viscosity_law("krieger-dougherty", phi_max=0.6)(0.61)
    with pytest.warns(C.ClosureRangeWarning, match="order 0"):
        C.viscosity_law("series", order=0)(0.7)


def test_closure_viscosity_law_by_name_errors():
    with pytest.raises(ValueError, match="unknown: allowed"):
        C.viscosity_law("mooney")
    with pytest.raises(ValueError, match="takes no parameter"):
        C.viscosity_law("eilers", order=2)
    with pytest.raises(ValueError, match=r"order = 4 is out of range: allowed 0, 1, 2 or 3"):
        C.viscosity_law("series", order=4)
    with pytest.raises(ValueError, match=r"phi_max = 0.8 is out of range: allowed \(0, 0.74\]"):
        C.viscosity_law("krieger-dougherty", phi_max=0.8)
    with pytest.raises(ValueError, match="intrinsic = -1"):
        C.viscosity_law("eilers", intrinsic=-1.0)
    with pytest.raises(ValueError, match="phi_max"):
        C.viscosity_law("eilers", phi_max=float("nan"))
    assert C.viscosity_law("KD", phi_max=0.64).label == "krieger-dougherty(phi_max=0.64, [eta]=2.5)"


@pytest.mark.fluid
def test_closure_new_laws_ufl_path_equals_numpy_path():
    import dolfinx_solver  # noqa: F401
    import ufl
    from dolfinx import fem, mesh
    from mpi4py import MPI

    msh = mesh.create_unit_square(MPI.COMM_SELF, 1, 1)
    eta, d, rho = 1e-3, 2e-4, 1000.0
    for phi_v, slip_v in ((0.37, 3e-3), (0.1, 1e-2), (0.1, 2e0)):   # Ergun, Wen–Yu, Wen–Yu Newton branch
        phi, slip = fem.Constant(msh, phi_v), fem.Constant(msh, slip_v)
        cases = [
            (C.drag_beetstra(phi, eta, d, rho, slip), C.drag_beetstra(phi_v, eta, d, rho, slip_v)),
            (C.drag_gidaspow(phi, eta, d, rho, slip), C.drag_gidaspow(phi_v, eta, d, rho, slip_v)),
            (C.viscosity_law("eilers", phi_max=0.64)(phi), C.viscosity_ratio_eilers(phi_v, 0.64)),
            (C.viscosity_law("krieger-dougherty", phi_max=0.64, intrinsic=3.0)(phi),
             C.viscosity_ratio_krieger_dougherty(phi_v, 0.64, 3.0)),
            (C.viscosity_law("series", order=0)(phi), 1.0),
        ]
        for expr, value in cases:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", C.ClosureRangeWarning)
                got = fem.assemble_scalar(fem.form(expr * ufl.dx(domain=msh)))
            assert got == pytest.approx(float(value), rel=1e-12)
