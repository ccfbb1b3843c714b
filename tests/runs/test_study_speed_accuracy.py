"""`vansfem.study.speed_accuracy`: cost and error per setting, the Pareto set, resuming a study.

The tool runs a tiny dry scene (136 grains to t√(g/H_i) = 0.3, no dolfinx) through the real driver; the
Pareto set is checked on a synthetic table whose front is known by construction.
"""

import csv
import json
import math

import numpy as np
import pytest

from vansfem.runs.driver import run as driver_run
from vansfem.runs.scene import Scene, SceneError
from vansfem.speed_accuracy import pareto_front, series_gap, study_settings
from vansfem.study import speed_accuracy


def _dry() -> Scene:
    return Scene.from_dict({"name": "tiny-dry", "geometry": {"aspect_ratio": 0.75, "column_length": 8.0,
                                                             "depth": 3.0},
                            "time": {"end_time": 0.3, "rest_energy": 1e-5}, "output": {"frames": 0}})


class Counting:
    """The driver, counting its runs."""

    def __init__(self):
        self.labels = []

    def __call__(self, scene, folder, **options):
        self.labels.append(folder.name)
        return driver_run(scene, folder, **options)


def test_speed_accuracy_errors_costs_files_and_resume(tmp_path, monkeypatch):
    # the run's own figures (collapse.png, figure 8) are the driver's business and most of a tiny run's
    # time: not drawn here
    import vansfem.runs.driver as driver

    monkeypatch.setattr(driver, "collapse_figure", lambda *a, **k: None)
    monkeypatch.setattr(driver, "pressure_snapshots_figure", lambda *a, **k: None)
    run = Counting()
    vary = {"contact.dt_safety": [10.0, 40.0]}
    table = speed_accuracy(_dry(), vary, tmp_path, reference="contact.dt_safety=40.0", grid=True, run=run)
    assert len(run.labels) == 2 and table.reference == "contact.dt_safety=40.0"
    ref, coarse = table.rows[1], table.rows[0]
    # the reference against itself: every gap is zero exactly (same series, same numbers)
    for key in ("xf_rms_d", "yg_rms_d", "runout_err", "T95_err", "ek_peak_err"):
        assert ref[key] == 0.0, key
    # the coarser DEM step is a different run: its X_f(t) gap is positive and below the front's motion
    assert 0.0 < coarse["xf_rms_d"] < 8.0 and math.isfinite(coarse["yg_rms_d"])
    # the cost: wall time from the driver, one rank, core-seconds = wall × ranks, a positive peak RSS
    for r in table.rows:
        assert r["ranks"] == 1 and r["core_s"] == r["wall_s"] > 0 and r["peak_rss_MB"] > 50 and r["cpu_s"] > 0
    assert ref["dem_steps"] > coarse["dem_steps"]
    csv_path, md_path, png_path = table.files
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and float(rows[1]["xf_rms_d"]) == 0.0
    # dry runs write no hydrodynamic forces: the drag error is blank (tests/runs/test_study_drag_error.py)
    assert ref["drag_err"] is None and rows[0]["drag_err"] == rows[1]["drag_err"] == ""
    assert "(reference)" in md_path.read_text() and png_path.stat().st_size > 1000
    # resume: nothing to run again; then a half-finished setting (no summary.json) is run again alone
    again = speed_accuracy(_dry(), vary, tmp_path, reference="contact.dt_safety=40.0", grid=True, run=run)
    assert len(run.labels) == 2 and again.ran == []
    assert [r["xf_rms_d"] for r in again.rows] == [r["xf_rms_d"] for r in table.rows]
    (tmp_path / "contact.dt_safety_10.0" / "summary.json").unlink()
    third = speed_accuracy(_dry(), vary, tmp_path, reference="contact.dt_safety=40.0", grid=True, run=run)
    assert run.labels[2:] == ["contact.dt_safety_10.0"] and third.ran == ["contact.dt_safety=10.0"]
    assert json.loads((tmp_path / "contact.dt_safety_10.0" / "cost.json").read_text())["ranks"] == 1


def test_pareto_front_on_a_synthetic_table():
    # (cost, error): A (1, 5) and C (4, 1) and E (9, 0) are non-dominated; B (2, 6) is dominated by A;
    # D (5, 1) ties C's error at a larger cost; F has no error (NaN) and is never on the front
    cost = [1, 2, 4, 5, 9, 0.5]
    error = [5, 6, 1, 1, 0, math.nan]
    assert pareto_front(cost, error) == [True, False, True, False, True, False]
    # equal points do not dominate each other
    assert pareto_front([1, 1], [2, 2]) == [True, True]


def test_series_gap_interpolates_onto_the_common_times():
    # x = 2t on a coarse grid against x_ref = 2t + 1 on a fine one: the gap is 1 everywhere
    t = np.linspace(0, 1, 5)
    t_ref = np.linspace(0, 2, 41)
    assert series_gap(t, 2 * t, t_ref, 2 * t_ref + 1) == pytest.approx(1.0, rel=1e-12)
    assert math.isnan(series_gap(t, t, t_ref + 5, t_ref))


def test_study_settings_and_refusals(tmp_path):
    # one axis at a time around the base scene; a bare key is the fluid section's
    assert study_settings({"cell_size": [0.5, 2]}) == [{}, {"fluid.cell_size": 0.5}, {"fluid.cell_size": 2}]
    assert len(study_settings({"a.x": [1, 2], "b.y": [3, 4, 5]}, grid=True)) == 6
    with pytest.raises(ValueError, match="reference = 'finest'"):
        speed_accuracy(_dry(), {"contact.dt_safety": [10.0]}, tmp_path, reference="finest", run=None)

    def never(*a, **k):
        raise AssertionError("no run may start")

    # a setting the scene's validator refuses is refused before any run, naming the parameter
    with pytest.raises(SceneError, match="contact.dt_safety"):
        speed_accuracy(_dry(), {"contact.dt_safety": [20.0, 2.0]}, tmp_path, run=never)


def test_study_command_line_refuses_a_setting_before_running(tmp_path, capsys):
    from vansfem.runs.cli import main

    path = tmp_path / "dry.toml"
    path.write_text(_dry().to_toml())
    # dt_safety = 2 is below the schema's [5, 1000]: refused by name, exit 2, no folder of a run
    assert main(["study", str(path), "--vary", "contact.dt_safety=20,2", "--out", str(tmp_path / "s")]) == 2
    assert "contact.dt_safety" in capsys.readouterr().err and not (tmp_path / "s").exists()
    with pytest.raises(SystemExit):          # one study at a time: closures or the speed-accuracy trade
        main(["study", str(path), "--vary", "contact.dt_safety=20", "--closure", "drag_exponent=2",
              "--out", str(tmp_path / "s")])
