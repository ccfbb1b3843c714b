"""The drag error of the speed–accuracy study: per-grain hydrodynamic forces of two runs, compared.

`vansfem.speed_accuracy.drag_error` against hand-made pairs of ``hydro_forces/`` folders whose error is
known in closed form, its refusals (other grains, another column), and its column in the study's table
(a stand-in runner writes the run folders; no dolfinx). The runs that write the forces are checked where
they already run: tests/runs/test_checkpoint.py (VANS, 1 rank), tests/demos/test_ibm_collapse_demo.py (IBM,
1 and 2 ranks), tests/coupling/test_coupling_mpi.py (the distributed DEM, 2 ranks).
"""

import csv
import json
import math

import numpy as np
import pytest

from vansfem.runs.outputs import HydroForceWriter, read_hydro_forces
from vansfem.runs.scene import Scene
from vansfem.speed_accuracy import SA_COLUMNS, drag_error, speed_accuracy

D = 1e-4            # grain diameter of the hand-made runs [m]


def _forces(folder, t_star, F, ids=None, x=None):
    """Write F[k] (N, 3) at the records t_star[k] into ``folder/hydro_forces`` (the driver's format)."""
    n = F.shape[1]
    ids = np.arange(n) if ids is None else ids
    x = np.zeros((n, 3)) if x is None else x
    writer = HydroForceWriter(folder)
    for k, ts in enumerate(t_star):
        writer.write(k, ts * 0.01, ts, ids, x, np.full(n, D / 2), F[k])


def _linear(t_star, a, b):
    """F_i(t) = a_i + b_i t: linear in time, so the per-grain interpolation of `drag_error` is exact."""
    return a[None] + b[None] * np.asarray(t_star)[:, None, None]


def test_drag_error_of_a_known_offset_on_other_record_times(tmp_path):
    rng = np.random.default_rng(1)
    n = 7
    a, b, c = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    t_ref = np.linspace(0.0, 1.0, 21)             # the reference records every 0.05
    t_run = np.linspace(0.0, 0.8, 5)              # the run: coarser, and it ends at 0.8
    _forces(tmp_path / "ref", t_ref, _linear(t_ref, a, b))
    _forces(tmp_path / "run", t_run, _linear(t_run, a, b) + c[None])
    # by hand: only the reference's times 0 … 0.8 are common; there F − F_ref = c_i exactly, so the error
    # is sqrt(mean_i |c_i|²) over the RMS of |a_i + b_i t_k| on those 17 times
    common = t_ref[t_ref <= 0.8 + 1e-12]
    expected = math.sqrt(np.mean(np.sum(c**2, axis=1))) / math.sqrt(
        np.mean(np.sum(_linear(common, a, b) ** 2, axis=2)))
    assert drag_error(tmp_path / "run", tmp_path / "ref", D) == pytest.approx(expected, rel=1e-12)
    # a run against itself: zero exactly; against a reference scaled by 1 + ε: ε / (1 + ε)
    assert drag_error(tmp_path / "ref", tmp_path / "ref", D) == 0.0
    _forces(tmp_path / "scaled", t_ref, 1.1 * _linear(t_ref, a, b))
    assert drag_error(tmp_path / "ref", tmp_path / "scaled") == pytest.approx(0.1 / 1.1, rel=1e-12)
    # the records are read back in time order with their grains
    h = read_hydro_forces(tmp_path / "run")
    assert h.F.shape == (5, n, 3) and np.array_equal(h.t_star, t_run) and np.array_equal(h.ids, np.arange(n))


def test_drag_error_refuses_other_grains_and_another_column(tmp_path):
    t = np.array([0.0, 0.5])
    F = np.ones((2, 4, 3))
    _forces(tmp_path / "ref", t, F)
    _forces(tmp_path / "fewer", t, F[:, :3])
    with pytest.raises(ValueError, match=r"\(3\) are not those of the reference .*\(4\): the drag error "
                                         r"compares grain by grain"):
        drag_error(tmp_path / "fewer", tmp_path / "ref")
    _forces(tmp_path / "renumbered", t, F, ids=np.array([0, 1, 2, 5]))
    with pytest.raises(ValueError, match="are not those of the reference"):
        drag_error(tmp_path / "renumbered", tmp_path / "ref")
    # the same ids on another column: one grain 1 d away at the release (allowed 0.25 d)
    x = np.zeros((4, 3))
    x[2, 0] = D
    _forces(tmp_path / "other_column", t, F, x=x)
    with pytest.raises(ValueError, match=r"start up to 1 d from those of the reference .* "
                                         r"\(allowed 0.25 d\)"):
        drag_error(tmp_path / "other_column", tmp_path / "ref", D)
    # a run without forces (dry): no drag error, no refusal
    (tmp_path / "dry").mkdir()
    assert drag_error(tmp_path / "dry", tmp_path / "ref", D) is None


class ForceRun:
    """A stand-in runner: X_f = L_i (1 + 0.1 ξ t*) and F_i = (ξ − 1) e_x + ρ_f g V_i e_y, or no forces.

    ``fluid.drag_exponent`` ξ sets both, so the drag error of ξ against the reference ξ = 1 is known:
    |ΔF_i| = ξ − 1 [N] on every grain, over RMS |F_ref| = the buoyancy 2 [N] (chosen, not physical).
    """

    def __call__(self, scene, folder, **options):
        si = scene.si()
        xi = scene.fluid.drag_exponent
        t_star = np.linspace(0.0, scene.time.end_time, 6)
        folder.mkdir(parents=True, exist_ok=True)
        with (folder / "timeseries.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t", "t_star", "X_f", "Y_g", "ek_star"])
            for ts in t_star:
                w.writerow([ts * si.time_unit, ts, si.L_i * (1 + 0.1 * xi * ts), 0.2 * si.d, 0.01])
        if scene.particles.seed == 1:         # another column (seed 2) would hold other grains
            n = 5
            F = np.zeros((t_star.size, n, 3))
            F[:, :, 0] = xi - 1.0
            F[:, :, 1] = 2.0
            _forces(folder, t_star, F)
        summary = {"status": f"stopped at t sqrt(g/H_i) = {scene.time.end_time:g} (not at rest)",
                   "runout": 0.1 * xi * scene.time.end_time, "T95": 0.3, "wall_time_s": 1.0}
        (folder / "summary.json").write_text(json.dumps(summary))
        return summary


def test_drag_error_column_of_the_study_table(tmp_path, monkeypatch):
    import vansfem.speed_accuracy as sa

    monkeypatch.setattr(sa, "_plot", lambda *a, **k: None)      # the Pareto plot: tested with the dry runs
    scene = Scene.from_dict({"name": "drag", "fluid": {"model": "A", "stokes": 0.5, "density_ratio": 1.6},
                             "time": {"end_time": 0.5, "fluid_step": 0.005}})
    settings = ["label=ref,drag_exponent=1", "label=xi1.5,drag_exponent=1.5", "label=xi2,drag_exponent=2",
                "label=seed2,particles.seed=2,drag_exponent=1"]
    table = speed_accuracy(scene, settings, tmp_path, reference="ref", error="drag_err", run=ForceRun())
    rows = {r["label"]: r for r in table.rows}
    assert rows["ref"]["drag_err"] == 0.0
    # |ΔF_i| = ξ − 1 against RMS |F_ref| = 2 on every grain and record
    assert rows["xi1.5"]["drag_err"] == pytest.approx(0.25, rel=1e-12)
    assert rows["xi2"]["drag_err"] == pytest.approx(0.5, rel=1e-12)
    # another column: blank, not compared grain by grain (nor refused)
    assert rows["seed2"]["drag_err"] is None
    assert "drag_err" in SA_COLUMNS
    with table.files[0].open() as f:
        csv_rows = {r["label"]: r for r in csv.DictReader(f)}
    assert float(csv_rows["xi2"]["drag_err"]) == pytest.approx(0.5, rel=1e-12)
    assert csv_rows["seed2"]["drag_err"] == ""
    assert "drag error [rel]" in table.files[1].read_text()
    # the Pareto set on the drag error: a setting without it is off the set
    assert rows["ref"]["pareto"] and not rows["seed2"]["pareto"]
