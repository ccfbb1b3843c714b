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
both.

Checkpoint of the distributed run: the state at step 9 of 12 (the DEM's, solver's, projector's and coupling's
``state_dict`` through an in-memory .npz), restored into a new DEM, mesh, solver, projector and coupling and
run to step 12 (with a rebalancing), against the uninterrupted run. The DEM's layout must come back as saved
(then the DEM and the coupling's per-grain arrays are restored bit for bit); the resumed run must agree to
the same bar as the distributed run with the replicated one (10 δ_order plus the floors): a 2-rank coupled
run is not bit-reproducible itself (MUMPS; docs/reliability.md, "Checkpoints"), so the fluid of the resumed
run may differ in the last bits. The control, resumed with ũ_i dropped, must be far off.
The same spawn runs the replicated cloud in the 3D VANS periodic in z on 2 ranks and on 1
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
def res(run_mpi, tmp_path_factory):
    # with a work folder the spawn also runs the driver cases (`driver_cases`: admitted scene, extreme point)
    work = tmp_path_factory.mktemp("mpi_driver_cases")
    proc = run_mpi(HERE / "mpi_coupling_cases.py", str(work), n=2, timeout=600)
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


@pytest.mark.parametrize("exchange", EXCHANGES)
def test_mpi_distributed_dem_hydro_force_per_grain_agrees_and_sums_to_the_ledger(res, exchange):
    # `VANSDEMCoupling.hydro_force`, the force each grain was given over the last step (what the runs write
    # in hydro_forces/): by global id on the distributed DEM, the replicated run's to the same round-off
    # bar as the velocities (the held force travels with its grain through the migrations) ...
    r = res[exchange]
    assert r["distributed"]["dF"] <= 10 * r["shuffled"]["dF"] + 1e-12, r
    # ... and Σ_steps Δt_f Σ_i F_i is the grains' side of the exchange ledger (drag gain + pressure impulse),
    # summed from the same terms in another order: round-off
    for mismatch in r["force_vs_ledger"]:
        assert mismatch < 1e-12, r


def test_mpi_distributed_dem_coupling_2_ranks_agrees_with_1_rank(res):
    # another mesh partition (1 rank) sums the fluid in another order too: the reference on 2 ranks
    # against the same on 1 rank is that sensitivity
    r = res["semi-implicit"]
    d1, partition = r["distributed_vs_1_rank"], r["replicated_vs_1_rank"]
    sens = max(partition["dx_d"], r["shuffled"]["dx_d"])
    assert d1["dx_d"] <= 10 * sens + FLOOR_X, r
    assert d1["dv"] <= 10 * max(partition["dv"], r["shuffled"]["dv"]) + FLOOR_V, r


def test_mpi_closure_values_on_a_two_rank_mesh_equal_the_numpy_path(res):
    # the closure laws (tests/vans/test_closure_*.py: each against its paper on 1 rank) assembled as UFL over
    # a mesh shared by 2 ranks equal their numpy values cell by cell (72 terms summed: round-off)
    assert set(res["closures"]) == {"lacaze xi=3", "di felice", "beetstra", "gidaspow", "series order 3",
                                    "krieger-dougherty", "eilers"}
    for law, rel in res["closures"].items():
        assert rel < 1e-12, (law, rel)


def test_mpi_admitted_vans_scene_starts_running_on_two_ranks(res):
    # the property test's VANS scene (tests/runs/test_scene_admitted.py, seed 5; 1 rank: slow) on 2 ranks and
    # the distributed DEM: it starts running, and the per-grain forces gathered by id are every grain once,
    # each the buoyancy ρ_f g V_i of a grain at rest in the hydrostatic fluid at the release (to round-off:
    # a row of F paired with another grain's radius would be off by the polydispersity, here up to ±30 %)
    r = res["driver"]["admitted"]
    assert r["n_ranks"] == 2 and r["distributed"]
    assert r["status"] == "stopped after 1 fluid steps (not at rest)" and r["finite"], r
    assert r["ids_complete"] and r["force_records"] == r["records"] and r["forces_finite"], r
    assert r["archimedes_y"] < 1e-12 and r["archimedes_xz"] < 1e-12, r


def test_mpi_extreme_point_st_1e_3_runs_stably_on_two_ranks(res):
    # the extremes map's St = 10⁻³ point (model B, implicit exchange; its run to t√(g/H_i) = 2 on 1 rank is
    # the slow tests/runs/test_extremes.py) over its first record on 2 ranks, by the map's own criteria
    r = res["driver"]["extreme"]
    assert r["n_ranks"] == 2 and not r["status"].startswith("unstable"), r
    assert r["finite"] and r["ek_max"] <= 1.0 and r["records"] == 2, r
    assert r["ids_complete"] and r["archimedes_y"] < 1e-12, r


@pytest.mark.parametrize("exchange", EXCHANGES)
def test_mpi_distributed_coupled_checkpoint_resumes_as_the_uninterrupted_run(res, exchange):
    r = res[exchange]
    assert r["restored_exactly"], r                  # the DEM's slabs and owned orders as saved
    back, order = r["resumed"], r["shuffled"]
    assert back["dx_d"] <= 10 * order["dx_d"] + FLOOR_X, r
    assert back["dv"] <= 10 * order["dv"] + FLOOR_V, r
    for key in ("dloss", "dgain"):
        assert back[key] <= 10 * order[key] + 1e-14, (key, r)
    if exchange == "semi-implicit":
        # the bar discriminates: without the lagged ũ_i the resumed run is far off (measured 0.12 d)
        assert r["resumed_without_u_tilde"]["dx_d"] > 1e3 * (10 * order["dx_d"] + FLOOR_X), r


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


def test_mpi_scene_key_dem_distributed_default_and_refusal():
    # in-process, no run: the distributed DEM is for VANS scenes; omitted, it is the multi-rank default
    from vansfem.runs.preparation import uses_distributed_dem
    from vansfem.runs.scene import Scene, SceneError

    with pytest.raises(SceneError, match=r"dem.distributed = True is out of range: allowed false for "
                                         r"fluid.model = 'none'"):
        Scene.from_dict({"dem": {"distributed": True}})
    vans = {"fluid": {"model": "A", "stokes": 0.5, "density_ratio": 1.6}}
    assert [uses_distributed_dem(Scene.from_dict(vans), n) for n in (1, 2, 4)] == [False, True, True]
    assert not uses_distributed_dem(Scene.from_dict({**vans, "dem": {"distributed": False}}), 2)
    assert uses_distributed_dem(Scene.from_dict({**vans, "dem": {"distributed": True}}), 1)
    assert not uses_distributed_dem(Scene.from_dict({}), 2)                  # dry: replicated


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
