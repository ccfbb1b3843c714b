"""vansfem.vans.periodic: the prolongation P and the reduced system PᵀAP x_r = Pᵀb.

Analytic references:
- plane Poiseuille flow driven by a body force G between walls y = 0, 1 (periodic in x and z):
  u = G/(2η) y(1 − y), u_max = G/(8η), flux per unit width G/(12η); quadratic, so P2–P1 is exact
  to round-off;
- steady Stokes Taylor–Green cell, fully periodic: P2 velocity L2 error O(h³);
- scalar Poisson with c* = sin(2πx + 0.3) y(1 − y), periodic in x: P2 L2 error O(h³).
"""

import json
import math
from pathlib import Path

import pytest

HERE = Path(__file__).parent

pytestmark = pytest.mark.fluid


def _run(run_mpi, n_ranks):
    proc = run_mpi(HERE / "periodic_flows.py", "4", n=n_ranks, timeout=300, in_process=n_ranks == 1)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


@pytest.fixture(scope="module")
def results(run_mpi):
    return {n: _run(run_mpi, n) for n in (1, 2)}


@pytest.mark.mpi
@pytest.mark.parametrize("ranks", [1, 2])
def test_poiseuille_exact(results, ranks):
    r = results[ranks]["poiseuille"]
    assert r["rel_l2"] < 1e-12
    assert r["umax"] == pytest.approx(r["umax_exact"], rel=1e-12)
    assert r["flux"] == pytest.approx(r["flux_exact"], rel=1e-12)
    # 5×5 slave nodes per face... counted: P2 nodes 9×9×9, slaves on x = 1 or z = 0.5, 3 components
    # plus P1 nodes 5×5×5 on the same faces
    p2_slaves = 9 * 9 * 9 - 8 * 9 * 8
    p1_slaves = 5 * 5 * 5 - 4 * 5 * 4
    assert r["n_slaves"] == 3 * p2_slaves + p1_slaves
    assert r["n_full"] - r["n_reduced"] == r["n_slaves"]


@pytest.mark.mpi
@pytest.mark.parametrize("ranks", [1, 2])
def test_taylor_green_and_scalar_third_order(results, ranks):
    tg = results[ranks]["taylor_green"]
    rate = math.log2(tg[0]["l2_u"] / tg[1]["l2_u"])
    assert rate > 2.8, rate                      # P2: O(h^3)
    assert tg[1]["l2_p"] < 1e-10                 # p* = 0: the discrete pressure is zero too
    sc = results[ranks]["scalar"]
    assert math.log2(sc[0]["l2"] / sc[1]["l2"]) > 2.8


@pytest.mark.mpi
def test_one_and_two_ranks_agree(results):
    a, b = results[1], results[2]
    for key in ("rel_l2",):
        assert abs(a["poiseuille"][key] - b["poiseuille"][key]) < 1e-12
    for i in range(2):
        assert b["taylor_green"][i]["l2_u"] == pytest.approx(a["taylor_green"][i]["l2_u"], rel=1e-9)
        assert b["scalar"][i]["l2"] == pytest.approx(a["scalar"][i]["l2"], rel=1e-9)


def test_non_periodic_mesh_is_rejected():
    import dolfinx_solver  # noqa: F401
    import numpy as np
    from dolfinx import fem, mesh
    from mpi4py import MPI

    from vansfem.vans.periodic import PeriodicConstraint

    msh = mesh.create_unit_square(MPI.COMM_WORLD, 4, 4)
    # shift the nodes on x = 1 vertically: no master at x = 0 any more
    x = msh.geometry.x
    on = np.isclose(x[:, 0], 1.0) & (x[:, 1] > 0) & (x[:, 1] < 1)
    x[on, 1] += 0.01
    V = fem.functionspace(msh, ("Lagrange", 1))
    with pytest.raises(ValueError, match="not periodic"):
        PeriodicConstraint(V, [0, 0], [1, 1], (True, False))
    with pytest.raises(ValueError, match="at least one axis"):
        PeriodicConstraint(V, [0, 0], [1, 1], (False, False))
    with pytest.raises(ValueError, match=r"upper\[0\]"):
        PeriodicConstraint(V, [0, 0], [0, 1], (True, False))
