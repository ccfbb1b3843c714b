"""`vansfem.study.compare_closures`: one scene, several closures, one table and one overlay figure.

The table mechanics are checked with a stand-in runner whose X_f(t) is known in closed form (fast, no
dolfinx); the real collapse runs at the quick size with ξ = 1 and ξ = 3 (marked `fluid`).
"""

import csv
import math

import numpy as np
import pytest

from vansfem.runs.scene import Scene, SceneError
from vansfem.study import CLOSURE_COLUMNS, compare_closures, parse_closure


def _scene(**time) -> Scene:
    return Scene.from_dict({"name": "quick", "geometry": {"aspect_ratio": 0.5, "column_length": 12.0,
                                                           "depth": 3.0},
                            "fluid": {"model": "A", "stokes": 0.5, "density_ratio": 1.6},
                            "time": {"end_time": 0.5, "rest_energy": 1e-5, **time},
                            "output": {"frames": 1}})


class FakeRun:
    """A runner whose front moves as X_f = L_i (1 + c t*), c = 0.1 ξ: (X_f − L_i)/L_i = 0.1 ξ t*."""

    def __init__(self):
        self.calls = []

    def __call__(self, scene, folder, **options):
        self.calls.append((scene, folder, options))
        si = scene.si()
        t_star = np.linspace(0.0, scene.time.end_time, 11)
        c = 0.1 * scene.fluid.drag_exponent
        folder.mkdir(parents=True, exist_ok=True)
        with (folder / "timeseries.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t", "t_star", "X_f", "runout", "xg_star", "yg_star"])
            for ts in t_star:
                x_f = si.L_i * (1 + c * ts)
                w.writerow([ts * si.time_unit, ts, x_f, c * ts, 0.5 * c * ts, -c * ts])
        return {"status": "at rest", "T95": 0.95 * scene.time.end_time, "wall_time_s": 1.5,
                "fluid_steps": 25, "si": si}


def test_closure_table_and_figure_from_the_runs(tmp_path):
    run = FakeRun()
    table = compare_closures(_scene(fluid_step=0.0037), [{"drag_exponent": 1.0}, "drag_exponent=3"],
                             tmp_path, run=run)
    assert [r["label"] for r in table.rows] == ["drag_exponent=1.0", "drag_exponent=3"]
    # every run got the scene with its closure (and the common fluid step), in its own folder, quietly
    assert [c[0].fluid.drag_exponent for c in run.calls] == [1.0, 3.0]
    assert all(c[2] == {"progress": False} for c in run.calls)
    assert run.calls[0][1] != run.calls[1][1]
    last = table.rows[1]
    assert last["runout"] == pytest.approx(0.3 * 0.5, rel=1e-12)
    assert last["X_f/L_i"] == pytest.approx(1 + 0.3 * 0.5, rel=1e-12)
    assert last["xg_star"] == pytest.approx(0.075) and last["yg_star"] == pytest.approx(-0.15)
    assert last["T95"] == pytest.approx(0.475) and last["wall_time_s"] == 1.5
    # the RMS front gap to the first setting, in d: Δ(X_f)/d = (L_i/d) 0.2 t*, L_i/d = 12, over the 11
    # records t* = 0, 0.05, …, 0.5: RMS(t*) = sqrt(mean(t*²)) = 0.5 sqrt(Σk²/(11·100)) (k = 0…10)
    rms_t = 0.5 * math.sqrt(sum(k * k for k in range(11)) / (11 * 100))
    assert table.rows[0]["front_gap_d"] == 0.0
    assert last["front_gap_d"] == pytest.approx(12 * 0.2 * rms_t, rel=1e-9)
    # the files: CSV with the documented columns, Markdown, the overlay figure
    csv_path, md_path, png_path = table.files
    with csv_path.open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CLOSURE_COLUMNS and len(rows) == 3
    assert "drag_exponent=3" in md_path.read_text() and png_path.stat().st_size > 1000
    assert set(table.series) == {"drag_exponent=1.0", "drag_exponent=3"}


def test_closure_settings_refused_before_anything_runs(tmp_path):
    def never(*a, **k):
        raise AssertionError("no run may start")

    # ξ = 3 at the scene's Δt_f = 0.02 breaks the coupling bound: the scene's validator names it
    with pytest.raises(SceneError, match="time.fluid_step"):
        compare_closures(_scene(), ["drag_exponent=1", "drag_exponent=3"], tmp_path, run=never)
    # a key the scene does not have is named
    with pytest.raises(ValueError, match="fluid.drag_lwa: the scene has no such key"):
        compare_closures(_scene(), ["drag_lwa=beetstra"], tmp_path, run=never)
    # Beetstra's drag at φ = 0.64 is larger than (3.1)'s at ξ = 1, so its coupling bound is tighter
    with pytest.raises(SceneError, match="time.fluid_step"):
        compare_closures(_scene(), ["drag_law=beetstra"], tmp_path, run=never)
    with pytest.raises(ValueError, match="not distinct"):
        compare_closures(_scene(), ["drag_exponent=1", {"drag_exponent": 1}], tmp_path, run=never)
    with pytest.raises(ValueError, match="at least one"):
        compare_closures(_scene(), [], tmp_path, run=never)
    with pytest.raises(ValueError, match="fluid_step"):
        compare_closures(_scene(), ["drag_exponent=1"], tmp_path, fluid_step=2.0, run=never)
    with pytest.raises(ValueError, match="VANS scene"):
        compare_closures(Scene(), ["drag_exponent=1"], tmp_path, run=never)
    with pytest.raises(ValueError, match="not key=value"):
        parse_closure("drag_exponent")
    assert parse_closure("viscosity_order=3,label=third,time.fluid_step=0.01,inertia=false") == {
        "viscosity_order": 3, "label": "third", "time.fluid_step": 0.01, "inertia": False}


@pytest.mark.fluid
def test_closure_comparison_of_a_quick_collapse_xi_1_and_3(tmp_path):
    # The quick collapse (L_i = 12 d, L_z = 3 d, St = 0.5, r = 1.6) to t √(g/H_i) = 0.5 with one fluid step
    # 0.0037 (within the coupling bound of ξ = 3) for both: (3.1) with ξ = 3 has the larger β at every φ > 0,
    # so the front must lag the ξ = 1 front (the seed's figure 7: the collapse slows as ξ grows).
    table = compare_closures(_scene(), [{"drag_exponent": 1.0}, {"drag_exponent": 3.0}], tmp_path,
                             fluid_step=0.0037, snapshot_times=())
    xi1, xi3 = table.rows
    for row in table.rows:
        assert row["status"].startswith("stopped at t sqrt(g/H_i) = 0.5")
        assert all(math.isfinite(row[k]) for k in ("runout", "X_f/L_i", "xg_star", "yg_star", "T95"))
    assert 0.0 < xi3["runout"] < xi1["runout"]
    assert xi3["front_gap_d"] > 0.0 == xi1["front_gap_d"]
    t1, r1 = table.series["drag_exponent=1.0"]
    t3, r3 = table.series["drag_exponent=3.0"]
    assert r1[0] == pytest.approx(r3[0], abs=1e-12)               # the same column at t = 0
    assert all(p.exists() for p in table.files)


@pytest.mark.slow          # ~30 s on the shared 2 cores, mostly start-up of three processes
@pytest.mark.mpi
@pytest.mark.fluid
def test_closure_comparison_two_ranks_equal_one_rank(tmp_path, run_mpi):
    # the command-line form on 2 ranks (rank 0 reads and writes, the table is broadcast) against 1 rank:
    # the same runout to solver tolerance (relative 1e-6 of L_i, as tests/demos/test_immersed_collapse.py)
    args = ["--quick", "--end-time", "0.1", "--closure", "drag_exponent=1", "--closure", "drag_exponent=3",
            "--fluid-step", "0.0037"]
    run_mpi("-m", "vansfem.study", *args, "--out", str(tmp_path / "mpi"), n=2, timeout=600)
    from vansfem.study import closures_main

    assert closures_main([*args, "--out", str(tmp_path / "serial")]) == 0
    tables = []
    for name in ("mpi", "serial"):
        with (tmp_path / name / "closures.csv").open() as f:
            tables.append({r["label"]: float(r["runout"]) for r in csv.DictReader(f)})
    assert tables[0].keys() == tables[1].keys() == {"drag_exponent=1", "drag_exponent=3"}
    for label in tables[0]:
        assert tables[0][label] == pytest.approx(tables[1][label], abs=1e-6)
