"""Fixed random arrays of spheres: the drag normalisations, the packing, the IBM samples and the study.

References:
- Carman–Kozeny: −∇p = 180 η φ² U_s/(d²(1 − φ)³) (Carman 1937), which in van der Hoef, Beetstra &
  Kuipers (J. Fluid Mech. 528, 233, 2005) normalisation F = F_d/(3πηdU_s), F_d the drag without the
  mean-pressure-gradient force, is exactly their first term 10φ/(1 − φ)²; their fit → 1 (Stokes) as φ → 0;
- the seed's dimensionless drag |nF_d|d²/(η|Δ|) = 18φ(1 − φ)F (docs/ibm.md §7), and (3.1) → 18φ as φ → 0;
- a fixed bed driven by G: Σ_j F_D,j = G|Ω| exactly (momentum balance of the periodic box), so the
  mean-pressure-gradient part of the force density is φG and the drag density (1 − φ)G;
- a Newtonian fluid in plane Couette flow: S_xy = η du/dy and η_eff = η in (3.7);
- a torque-free grain has a symmetric particle stress (Batchelor 1970): T = −ε : ∫ r ⊗ f_j.
"""

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from vansfem.ibm import upscaling as up
from vansfem.ibm.validation import random_sphere_packing
from vansfem.vans import closures

HERE = Path(__file__).parent
ROOT = HERE.parents[1]


def test_carman_kozeny_is_the_first_term_of_van_der_hoef_and_the_seed_normalisation():
    phi = np.linspace(0.05, 0.6, 12)
    eta, d, Us = 1.3e-3, 2e-4, 0.01
    G = up.carman_kozeny_gradient(phi, eta, d, Us)       # fixed bed: the force density on the grains is G
    n = 6 * phi / (np.pi * d**3)
    Fd = np.array([up.drag_without_pressure_gradient(np.array([[g, 0.0, 0.0]]), np.array([p]), [g, 0.0, 0.0])
                   for p, g in zip(phi, G, strict=True)])[:, 0, 0]
    assert Fd == pytest.approx((1 - phi) * G, rel=1e-14)
    F = Fd / (n * 3 * np.pi * eta * d * Us)
    assert F == pytest.approx(10 * phi / (1 - phi) ** 2, rel=1e-13)
    second = (1 - phi) ** 2 * (1 + 1.5 * np.sqrt(phi))
    assert up.van_der_hoef_drag(phi) - F == pytest.approx(second, rel=1e-12)
    # |n F_d| d²/(η|Δ|) with the interstitial slip Δ = U_s/(1 − φ) equals 18φ(1 − φ)F
    seed = Fd * d**2 / (eta * Us / (1 - phi))
    assert seed == pytest.approx(up.seed_drag_from_normalised_force(phi, F), rel=1e-13)
    # dilute limit: van der Hoef → Stokes (F = 1), and both laws → 18φ
    small = np.array([1e-8])
    assert up.van_der_hoef_drag(small)[0] == pytest.approx(1.0, abs=2e-4)
    assert up.seed_drag_from_normalised_force(small, up.van_der_hoef_drag(small))[0] / (18 * 1e-8) == \
        pytest.approx(closures.drag_lacaze(small, 1.0, 1.0, xi=2.0)[0] / (18 * 1e-8), abs=2e-4)
    with pytest.raises(ValueError, match="phi"):
        up.van_der_hoef_drag(np.array([1.0]))


@pytest.mark.parametrize("phi", [0.1, 0.5])
def test_random_packing_has_no_overlap_and_the_requested_count(phi):
    L = 3.0
    x = random_sphere_packing(phi, L, 1.0, seed=3)
    assert x.shape[0] == round(phi * L**3 / (np.pi / 6))
    r = x[:, None] - x[None]
    r -= L * np.round(r / L)
    dist = np.sqrt(np.sum(r**2, axis=2))[np.triu_indices(x.shape[0], 1)]
    assert dist.min() >= 1.0                                   # non-overlapping (minimum image)
    assert np.all((x >= 0) & (x < L))
    assert np.array_equal(x, random_sphere_packing(phi, L, 1.0, seed=3))
    assert not np.array_equal(x, random_sphere_packing(phi, L, 1.0, seed=4))
    with pytest.raises(ValueError, match="phi"):
        random_sphere_packing(0.6, L)


def _cases(run_mpi, n):
    proc = run_mpi(HERE / "upscaling_cases.py", n=n, timeout=300, in_process=n == 1)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


@pytest.fixture(scope="module")
def cases(run_mpi):
    return _cases(run_mpi, 1), _cases(run_mpi, 2)


def test_couette_flow_gives_the_viscosity(cases):
    for res in cases:
        quiet, inertial = res["couette"]
        assert quiet["eta_eff"] == pytest.approx([0.7, 0.7], rel=1e-12)
        assert quiet["dudy"] == pytest.approx([1.0, 1.0], rel=1e-12)
        # the window's Reynolds stress is a normal stress: S_xy = η du/dy still, η_eff shifted (> η)
        assert inertial["S_xy"] == pytest.approx([0.7, 0.7], rel=1e-12)
        assert all(e > 0.7 * (1 + 1e-5) for e in inertial["eta_eff"])


def test_samples_match_the_flow_and_balance_the_driving_force(cases):
    for res in cases:
        a = res["array"]
        assert a["force_vs_flow"] < 1e-12 and a["entries_vs_drag"] < 1e-12
        assert a["moment_vs_torque"] < 1e-12        # the antisymmetric part of ∫ r ⊗ f_j is IBMFlow's torque
        assert a["balance"] < 1e-12                           # Σ F_D,j = G|Ω|
        assert a["u_integral"] == pytest.approx(a["u_integral_flow"], rel=1e-12)
        assert a["alpha_volume"] == pytest.approx(a["phi_alpha"], rel=1e-12)
    s, p = cases[0]["array"], cases[1]["array"]
    assert p["n_nodes"] == s["n_nodes"]
    for key in ("phi_grains", "drag_density", "u_f", "S_p", "S_f"):
        assert np.allclose(p[key], s[key], rtol=1e-8, atol=1e-12), key
    assert p["dimensionless"]["F"] == pytest.approx(s["dimensionless"]["F"], rel=1e-8)


def test_torque_free_sphere_in_shear_has_a_symmetric_particle_stress(cases):
    # Stokes is linear in ω: one correction gives T_z = 0; the point symmetry of the Couette cell gives
    # F = 0; T = 0 makes the particle stress of (3.5b) symmetric (T = −ε : ∫ r ⊗ f)
    for res in cases:
        sh = res["shear"]
        assert sh["torque_residual"] < 1e-10
        assert sh["force"] < 1e-10
        assert sh["Sp_xy"] == pytest.approx(sh["Sp_yx"], rel=1e-10)
        assert sh["eta_cell"] > 1 + 2.5 * sh["phi"]             # a rigid inclusion stiffens the cell
    assert cases[1]["shear"]["eta_cell"] == pytest.approx(cases[0]["shear"]["eta_cell"], rel=1e-8)


def test_demo_smallest_size_writes_its_table_and_figures(tmp_path):
    sys.path.insert(0, str(ROOT / "demos"))
    try:
        import ibm_upscaling
    finally:
        sys.path.pop(0)
    ibm_upscaling.main(["--size", "small", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "ibm_drag_vs_phi.csv")))
    assert len(rows) == 1
    r = rows[0]
    assert int(r["dofs"]) > 0 and float(r["solve_s"]) > 0 and float(r["peak_rss_gb"]) > 0
    assert float(r["balance"]) < 1e-12                        # Σ F_D,j = G|Ω|
    phi = float(r["phi"])
    # the whole force is the drag plus the ∇⟨p⟩ part: total = drag/(1 − φ); F = drag/(18φ(1 − φ))
    assert float(r["total"]) * (1 - phi) == pytest.approx(float(r["drag"]), rel=1e-5)
    assert float(r["F"]) * 18 * phi * (1 - phi) == pytest.approx(float(r["drag"]), rel=1e-5)
    assert float(r["F_vdH"]) == pytest.approx(float(up.van_der_hoef_drag(phi)), rel=1e-5)
    for name in ("ibm_drag_vs_phi.png", "ibm_fig6.png", "ibm_fig10.png", "ibm_drag_local.csv"):
        assert (tmp_path / name).stat().st_size > 0
    local = list(csv.DictReader(open(tmp_path / "ibm_drag_local.csv")))
    assert len(local) == 9
    # the local window averages of a periodic box scatter about the box value (3 × 3 centres)
    ld = np.array([float(x["drag_local"]) for x in local])
    assert abs(ld.mean() / float(r["drag"]) - 1) < 0.1


@pytest.mark.slow
def test_full_study_against_van_der_hoef_and_zick_homsy(tmp_path):
    # the study of docs/ibm.md §7 (≈ 40 min on 2 busy cores): every run balances G|Ω|; the simple cubic
    # array at the same resolution is within 20 % of Zick & Homsy (1982) for R_i (measured +2 to +16 %);
    # the R_i random arrays lie between 0.9 and 1.6 × van der Hoef et al. (2005) (measured 1.2–1.4 on average)
    sys.path.insert(0, str(ROOT / "demos"))
    try:
        import ibm_upscaling
    finally:
        sys.path.pop(0)
    ibm_upscaling.main(["--size", "full", "--isolate", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "ibm_drag_vs_phi.csv")))
    assert all(float(r["balance"]) < 1e-12 for r in rows)
    sc = [r for r in rows if r["case"] == "sc" and r["interface"] == "Ri"]
    assert len(sc) == 3 and all(abs(float(r["F_error"])) < 0.2 for r in sc)
    ri = [r for r in rows
          if r["case"] == "random" and r["interface"] == "Ri" and float(r["d_over_dx"]) == 4.0]
    for pt in {r["phi_target"] for r in ri}:
        ratio = np.mean([float(r["F"]) / float(r["F_vdH"]) for r in ri if r["phi_target"] == pt])
        assert 0.9 < ratio < 1.6, (pt, ratio)
    visc = list(csv.DictReader(open(tmp_path / "ibm_viscosity_vs_phi.csv")))
    assert all(float(r["torque_residual"]) < 1e-10 for r in visc)
    assert all(float(r["eta_ratio_cell"]) > float(r["einstein"]) for r in visc)
