"""The VANS/DEM coupling on the distributed DEM agrees with the replicated one (one ``mpiexec -n 2`` spawn).

mpi_coupling_cases.py runs a thrown, settling cloud of 120 grains for 12 fluid steps (semi-implicit and
implicit exchange) on a 2-rank mesh: with every grain on every rank (`dem.simulation.Simulation`, the
reference), on the distributed DEM (`dem.parallel.DistributedSimulation`, slab bound in the cloud, so grains
migrate; DOLFINx's mesh parts are not the slabs, so grains are routed to other mesh ranks), the reference
with the grains given in another order, and the reference on one rank (another mesh partition).

Tolerance: the distributed run sums the same terms in another order (the DEM's contact forces, the per-grain
kernel sums over the mesh ranks), so it can equal the reference only to round-off amplified by the dynamics.
Its size is measured in the same spawn: the reference with shuffled grains differs from itself by δ_order
(another summation order of the same physics); the distributed run must be within 10 δ_order plus a floor of
10⁻¹³ d (positions) and 10⁻¹² U (velocities). A grain array left behind at a migration or a cell sort (ũ_i,
the debt, v̄_i) or a grain missing from a mesh rank shows up far above that (measured on one rank, where
only the DEM's cell sort permutes the grains: not carrying the arrays gives Δx = 0.04 d and Δv = 0.05 U
after 12 steps; on two ranks the arrays no longer match the owned grains in size). The exchange ledger
(fluid loss = grain gain + pending, module docstring of vansfem/coupling/step.py) must close to round-off on
both. The same spawn runs the replicated cloud in the 3D VANS periodic in z on 2 ranks and on 1
(the 1-rank check of the 3D periodic coupled run is tests/coupling/test_vans_3d_periodic.py).
"""

import json
from pathlib import Path

import pytest

HERE = Path(__file__).parent

pytestmark = [pytest.mark.fluid, pytest.mark.mpi]

FLOOR_X, FLOOR_V = 1e-13, 1e-12      # d, U
EXCHANGES = ("semi-implicit", "implicit")


@pytest.fixture(scope="module")
def res(run_mpi):
    proc = run_mpi(HERE / "mpi_coupling_cases.py", n=2, timeout=600)
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("exchange", EXCHANGES)
def test_mpi_distributed_dem_coupling_agrees_with_replicated(res, exchange):
    r = res[exchange]
    dist, order = r["distributed"], r["shuffled"]
    assert dist["dx_d"] <= 10 * order["dx_d"] + FLOOR_X, r
    assert dist["dv"] <= 10 * order["dv"] + FLOOR_V, r
    # the momentum exchanged (the ledger's two sides, summed over the run)
    for key in ("dloss", "dgain"):
        assert dist[key] <= 10 * order[key] + 1e-14, (key, r)


@pytest.mark.parametrize("exchange", EXCHANGES)
def test_mpi_distributed_dem_coupling_migrates_rebalances_routes_and_keeps_the_ledger(res, exchange):
    r = res[exchange]
    assert r["migrated"] > 0                         # grains crossed the slab bound with their arrays
    assert r["rebalances"] > 0                       # and new slabs were drawn with them
    assert sum(r["owned"]) == 120 and min(r["owned"]) > 0
    # grains whose kernel reaches both mesh parts are on both: the routing did something
    assert sum(r["visitors"]) > sum(r["owned"])
    assert r["travel_d"] > 2.0
    for residual in r["residual"]:                   # fluid loss = grain gain + pending, to round-off
        assert residual < 1e-13


def test_mpi_distributed_dem_coupling_2_ranks_agrees_with_1_rank(res):
    # another mesh partition (1 rank) sums the fluid in another order too: the reference on 2 ranks
    # against the same on 1 rank is that sensitivity
    r = res["semi-implicit"]
    d1, partition = r["distributed_vs_1_rank"], r["replicated_vs_1_rank"]
    sens = max(partition["dx_d"], r["shuffled"]["dx_d"])
    assert d1["dx_d"] <= 10 * sens + FLOOR_X, r
    assert d1["dv"] <= 10 * max(partition["dv"], r["shuffled"]["dv"]) + FLOOR_V, r


def test_mpi_3d_periodic_coupling_on_two_ranks_agrees_with_1_rank(res):
    # the cloud in the 3D VANS periodic in z (tests/coupling/test_vans_3d_periodic.py on 1 rank): on 2
    # ranks the exchange ledger closes and the fluid volume is conserved to round-off, and the grains
    # agree with the 1-rank run within 10x the summation-order sensitivity δ_order (shuffled grains)
    r = res["3d_periodic"]
    assert r["travel_d"] > 1.0, r
    for residual in r["residual"]:
        assert residual < 1e-13, r
    for mass in r["mass_residual"]:
        assert mass < 1e-12, r
    assert r["vs_1_rank"]["dx_d"] <= 10 * r["shuffled"]["dx_d"] + FLOOR_X, r
    assert r["vs_1_rank"]["dv"] <= 10 * r["shuffled"]["dv"] + FLOOR_V, r


def test_mpi_scene_key_dem_distributed_is_refused_where_not_supported(tmp_path):
    # in-process, no run: the distributed DEM is for VANS scenes, and its coupled runs have no checkpoints
    from vansfem.runs.driver import run
    from vansfem.runs.scene import Scene, SceneError

    with pytest.raises(SceneError, match=r"dem.distributed = True is out of range: allowed false for "
                                         r"fluid.model = 'none'"):
        Scene.from_dict({"dem": {"distributed": True}})
    scene = Scene.from_dict({"fluid": {"model": "A", "stokes": 0.5, "density_ratio": 1.6},
                             "dem": {"distributed": True}})
    with pytest.raises(ValueError, match=r"checkpoint_every = 1.0 is out of range for dem.distributed = "
                                         r"true: allowed None"):
        run(scene, tmp_path / "run", checkpoint_every=1.0, progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_mpi_quick_demo_on_the_distributed_dem(tmp_path, run_mpi):
    """`demos/immersed_collapse.py --quick --distributed-dem` on 2 ranks against the replicated run on 1.

    Both runs of the reduced column (207 grains, to t√(g/H_i) = 1.5) are summed in different orders; the
    quick collapse is slow enough that this stays at round-off: measured 4.3·10⁻⁹ d on the front curve
    (the replicated 2-rank run: 5.5·10⁻⁹ d). Bar: the existing 1-vs-2-rank test's 10⁻⁶ on the runout and
    10⁻⁶ d on the front curve.
    """
    import subprocess
    import sys

    from dem.diagnostics import load_timeseries

    root = HERE.parents[1]
    demo = root / "demos" / "immersed_collapse.py"
    one = tmp_path / "one"
    proc = subprocess.run([sys.executable, str(demo), "--quick", "--out", str(one)], capture_output=True,
                          text=True, timeout=900, cwd=root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    two = tmp_path / "two"
    run_mpi(demo, "--quick", "--distributed-dem", "--out", str(two), n=2, timeout=900)
    s1, s2 = (json.loads((p / "summary.json").read_text()) for p in (one, two))
    assert s2["n_ranks"] == 2 and abs(s2["runout"] - s1["runout"]) < 1e-6
    ranks = s2["distributed_dem"]["per_rank"]
    assert sum(r["n_owned"] for r in ranks) == s2["n_particles"] and all(r["n_owned"] > 0 for r in ranks)
    assert s2["exchange_residual"] < 1e-13
    x1, x2 = (load_timeseries(p / "timeseries.csv")["X_f"] for p in (one, two))
    assert x1.shape == x2.shape
    assert abs(x1 - x2).max() / s1["si"]["d"] < 1e-6
