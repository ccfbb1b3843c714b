"""Manufactured solutions (vansfem.vans.mms): observed orders of Taylor–Hood P2–P1 for VANS model A and B.

ε ∈ [0.4, 0.9] smooth and varying, β > 0 varying, ⟨v⟩_p ≠ 0, gravity, viscosity (3.2) order 3, full
convection by Newton. Expected (Taylor–Hood, smooth data): L2(u) 3, H1(u) 2, L2(p) 2; required
≥ 2.8, ≥ 1.8, ≥ 1.8 (fitted with np.polyfit on log h, log e). The transient case checks BDF2 in time.
"""

import pytest

pytestmark = pytest.mark.fluid

import dolfinx_solver  # noqa: E402, F401

from vansfem.study import convergence_study  # noqa: E402
from vansfem.vans.mms import run_mms  # noqa: E402


def _check_space_rates(table):
    assert table.rates["L2_u"] >= 2.8, table.to_markdown()
    assert table.rates["H1_u"] >= 1.8, table.to_markdown()
    assert table.rates["L2_p"] >= 1.8, table.to_markdown()
    for row in table.rows:  # the manufactured velocity satisfies the mass equation exactly
        assert abs(row["mass_residual"]) < 1e-12


@pytest.mark.parametrize("model", ["A", "B"])
def test_mms_2d(model, tmp_path):
    table = convergence_study(lambda n: run_mms(n, dim=2, model=model), [4, 8, 16, 32],
                              f"mms_2d_{model}", tmp_path, ["L2_u", "H1_u", "L2_p"])
    _check_space_rates(table)
    assert all(f.exists() for f in table.files)


@pytest.mark.parametrize(("model", "convection"), [("A", "newton"), ("B", "none")])
def test_mms_3d(model, convection, tmp_path):
    # (model B's convective term is the same code as model A's: Stokes–VANS keeps the default run short)
    # n = 3, 4, 5 (the finer levels 4–10 are test_mms_3d_fine's): model A, Newton measured L2_u 3.02,
    # H1_u 1.91, L2_p 3.41 here against 3.03, 1.92, 3.46 on n = 3, 5, 7, at 0.44 of the cost (Σ n³).
    table = convergence_study(
        lambda n: run_mms(n, dim=3, model=model, convection=convection, quadrature_degree=6),
        [3, 4, 5], f"mms_3d_{model}", tmp_path, ["L2_u", "H1_u", "L2_p"])
    _check_space_rates(table)


def test_mms_2d_picard_and_stokes_vans(tmp_path):
    # Other convection treatments converge to their own PDE at the same orders: Picard iteration
    # ("extrapolated" in a steady solve) to Navier–Stokes, "none" to the Stokes–VANS problem.
    for conv in ("extrapolated", "none"):
        table = convergence_study(lambda n, c=conv: run_mms(n, dim=2, model="A", convection=c),
                                  [4, 8, 16], f"mms_2d_{conv}", None, ["L2_u", "H1_u", "L2_p"])
        _check_space_rates(table)


def test_bdf2_temporal_order(tmp_path):
    # Time-dependent ε (a(t) ∇·G) and u; semi-implicit (extrapolated) convection; error at t = 0.5.
    # n = 16 keeps the spatial error (≈ 1e-4 in L2(u), 3e-5 at n = 24) well below the temporal one
    # (1.1e-3 at Δt = 1/40): measured rates L2_u 1.913, L2_p 1.857 at n = 16 against 1.915, 1.860 at n = 24.
    table = convergence_study(
        lambda dt: run_mms(16, dim=2, model="A", convection="extrapolated", transient=True, dt=dt,
                           t_end=0.5) | {"dt": dt},
        [1 / 10, 1 / 20, 1 / 40], "bdf2_time", tmp_path, ["L2_u", "L2_p"], x_key="dt")
    assert table.rates["L2_u"] >= 1.8, table.to_markdown()
    assert table.rates["L2_p"] >= 1.8, table.to_markdown()
    for row in table.rows:
        assert abs(row["mass_residual"]) < 1e-12


@pytest.mark.slow
def test_bdf2_temporal_order_newton_model_b(tmp_path):
    table = convergence_study(
        lambda dt: run_mms(24, dim=2, model="B", convection="newton", transient=True, dt=dt,
                           t_end=0.5) | {"dt": dt},
        [1 / 10, 1 / 20, 1 / 40, 1 / 80], "bdf2_time_B", tmp_path, ["L2_u", "L2_p"], x_key="dt")
    assert table.rates["L2_u"] >= 1.8 and table.rates["L2_p"] >= 1.8, table.to_markdown()


@pytest.mark.slow
@pytest.mark.parametrize("model", ["A", "B"])
def test_mms_3d_fine(model, tmp_path):
    table = convergence_study(lambda n: run_mms(n, dim=3, model=model, quadrature_degree=6),
                              [4, 6, 8, 10], f"mms_3d_fine_{model}", tmp_path, ["L2_u", "H1_u", "L2_p"])
    _check_space_rates(table)


@pytest.mark.parametrize(("dim", "cell", "levels"), [(2, "quadrilateral", [4, 8, 16]),
                                                      (3, "hexahedron", [2, 3, 4])])
def test_mms_quadrilaterals_and_hexahedra(dim, cell, levels):
    # Q2–Q1 Taylor–Hood on tensor-product cells: the same orders (Stokes–VANS keeps it short).
    table = convergence_study(
        lambda n: run_mms(n, dim=dim, model="A", convection="none", quadrature_degree=6, cell=cell),
        levels, f"mms_{cell}", None, ["L2_u", "H1_u", "L2_p"])
    _check_space_rates(table)
