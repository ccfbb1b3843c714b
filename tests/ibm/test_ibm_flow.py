"""vansfem.ibm.fluid: the penalised fluid, the force balance and the drag of a periodic array.

References:
- Sangani & Acrivos, Int. J. Multiphase Flow 8, 193 (1982), table 1: square array of cylinders at
  c = 0.2, F/(ηU) = 51.53 (U the superficial velocity);
- discrete momentum conservation on a periodic box (the conservative convection form and the
  Galerkin test function w = const): ρ d/dt ∫ u dV = ∫ f dV exactly, so the grains receive −∫ f;
- steady periodic cell: F = G |Ω| (the whole driving force is carried by the obstacle);
- the P1 interpolant of α integrates to the exact V_solid of the profile (vansfem.ibm.indicator).
"""

import json
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).parent

pytestmark = [pytest.mark.fluid]


def _run(run_mpi, n_ranks, *which):
    proc = run_mpi(HERE / "ibm_cases.py", *which, n=n_ranks, timeout=600, in_process=n_ranks == 1)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


@pytest.fixture(scope="module")
def serial(run_mpi):
    return _run(run_mpi, 1)


@pytest.fixture(scope="module")
def parallel(run_mpi):
    return _run(run_mpi, 2, "array2d", "array3d", "transient")


def test_cylinder_array_converges_first_order_to_sangani_acrivos(serial):
    rows = serial["array2d"]
    h = np.array([1 / r["d_over_dx"] for r in rows])
    val = np.array([r["value"] for r in rows])
    ref = rows[0]["reference"]
    assert ref == 51.53
    err = val / ref - 1
    # monotone convergence from above (R_o with a strong penalty: the grain looks larger by O(σ))
    assert np.all(err > 0) and np.all(np.diff(err) < 0)
    p = np.log(err[:-1] / err[1:]) / np.log(h[:-1] / h[1:])
    assert np.all((p > 0.8) & (p < 1.5)), p          # first order: σ = Δx → 0
    # Richardson extrapolation of the two finest with the formal order 1 (σ ∝ Δx)
    extrap = val[2] + (val[2] - val[1]) * h[2] / (h[1] - h[2])
    assert abs(extrap / ref - 1) < 0.02, extrap
    for r in rows:
        assert r["balance"] < 1e-10                     # F = G |Ω| to solver precision


def test_transient_momentum_balance_is_exact(serial):
    for k, s in enumerate(serial["transient"]):
        scale = max(abs(np.array(s["dPdt"])).max(), 1e-30)
        # the grains receive exactly what the fluid's momentum loses, step by step
        assert np.allclose(np.array(s["F_no_rate"]), -np.array(s["dPdt"]), atol=1e-10 * scale), k
        assert np.allclose(np.array(s["forcing"]), np.array(s["dPdt"]), atol=1e-10 * scale), k
        # a grain dragged through fluid at rest is resisted: F opposes its velocity (0.3, 0.1)
        assert np.dot(s["F"], [0.3, 0.1]) < 0
        assert s["T"] < 0                               # ... and its rotation (ω_z = 1.5)


def test_alpha_volume_of_the_p1_interpolant(serial):
    rows = serial["volume"]
    errs = [abs(r["volume"] / r["exact"] - 1) for r in rows]
    assert max(errs) < 2e-5
    assert errs[-1] < errs[0] / 100                     # at least O(h²) over a factor 8 in h


@pytest.mark.mpi
def test_two_ranks_give_the_same_drag(serial, parallel):
    for a, b in zip(serial["array2d"], parallel["array2d"], strict=True):
        assert b["value"] == pytest.approx(a["value"], rel=1e-8)
        assert b["dofs"] == a["dofs"]
    a, b = serial["array3d"], parallel["array3d"]
    assert b["value"] == pytest.approx(a["value"], rel=1e-8)
    assert b["balance"] < 1e-10
    for s1, s2 in zip(serial["transient"], parallel["transient"], strict=True):
        assert np.allclose(s1["F"], s2["F"], rtol=1e-8, atol=1e-12)
        assert s2["T"] == pytest.approx(s1["T"], rel=1e-8)


def test_bad_input_is_rejected_before_assembly():
    import dolfinx_solver  # noqa: F401
    from dolfinx import mesh
    from mpi4py import MPI

    from vansfem.ibm.fluid import IBMFlow
    from vansfem.ibm.indicator import InterfaceModel

    msh = mesh.create_unit_square(MPI.COMM_SELF, 4, 4)
    ok = {"rho": 1.0, "eta": 1.0, "interface": InterfaceModel.ro(0.1), "dt": 0.1}
    for key, bad in (("rho", 0.0), ("eta", -1.0), ("dt", float("nan"))):
        with pytest.raises(ValueError, match=key):
            IBMFlow(msh, **{**ok, key: bad})
    with pytest.raises(ValueError, match="bdf"):
        IBMFlow(msh, **ok, bdf=3)
    with pytest.raises(ValueError, match="periodic"):
        IBMFlow(msh, **ok, periodic=(False, False, True))
