"""Runs that fail end cleanly (issue 10 §2–§4): a message, rc ≠ 0, the folder says how it ended.

Each test is one row of the "bad input → outcome" table of docs/coupling.md ("Reliability of runs").
The dry scenes use a small column (a = 0.75, L_i = 8 d, L_z = 3 d, 136 grains; prepared once into the
column cache, then a few seconds).
"""

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from dem.diagnostics import load_timeseries
from dem.packing import Column
from dem.simulation import SimulationUnstable
from vansfem.runs import driver
from vansfem.runs.cli import main
from vansfem.runs.failure import FAULT_ENV, InjectedFault, RunError, collective
from vansfem.runs.fluid_models import DryModel
from vansfem.runs.preparation import cached_column_path, column_spec
from vansfem.runs.scene import GeometryParameters, OutputParameters, Scene, TimeParameters

ROOT = Path(__file__).resolve().parents[2]
GEOMETRY = GeometryParameters(aspect_ratio=0.75, column_length=8.0, depth=3.0)
DRY = Scene(name="dry-small", geometry=GEOMETRY, time=TimeParameters(end_time=0.3),
            output=OutputParameters(frames=1))
QUIET = {"progress": False, "log": lambda *a, **k: None}


def _cli(scene: Scene, tmp_path: Path, *args: str, env: dict | None = None, mpi: int = 0,
         timeout: float = 300) -> tuple[subprocess.CompletedProcess, float]:
    path = tmp_path / "scene.toml"
    path.write_text(scene.to_toml())
    cmd = [sys.executable, "-m", "vansfem.runs.cli", "run", str(path), "--no-progress", *args]
    if mpi:
        cmd = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(mpi), *cmd]
    full_env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", **(env or {}))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=full_env)
    return proc, time.perf_counter() - t0


def test_short_series_never_crash_the_summary():
    # no record at all, then one: the runout needs one record, T95 two (dem.diagnostics.t95)
    assert all(np.isnan(v) for v in driver.collapse_numbers([], 1.0, 1.0)[1:])
    row = {"t": 0.0, "t_star": 0.0, "X_f": 1.2, "runout": 0.2}
    series, runout, T95 = driver.collapse_numbers([row], 1.0, 1.0)
    assert runout == 0.2 and np.isnan(T95) and series["X_f"].shape == (1,)


def test_instability_at_the_first_step_ends_with_a_message_and_keeps_the_outputs(tmp_path, monkeypatch,
                                                                                  capsys):
    # the DEM's own detection at the very first step (as "particle 29 runs away" with e = 1e-6 in
    # issue 10: formerly a t95 ValueError, rc 1, a traceback and no summary)
    def unstable(self, n):
        raise SimulationUnstable("simulation unstable at step 1: particle 29 runs away")

    monkeypatch.setattr(DryModel, "advance", unstable)
    path = tmp_path / "scene.toml"
    path.write_text(DRY.to_toml())
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err.strip().splitlines() == ["vansfem: run unstable: simulation unstable at step 1: particle 29 "
                                        "runs away"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "unstable: simulation unstable at step 1: particle 29 runs away"
    assert (out / "status").read_text().strip() == summary["status"]
    assert np.isnan(summary["T95"]) and summary["t_end_star"] == 0.0
    # everything written so far is kept: the state at the release
    assert load_timeseries(out / "timeseries.csv")["t"].tolist() == [0.0]
    assert (out / "paraview" / "particles.pvd").exists() and (out / "scene.toml").exists()


def test_a_contact_law_the_dem_cannot_run_is_refused_in_one_line(tmp_path):
    # e = 1e-6 at dt_safety = 20: the linear dashpot is outside the stable range of the DEM step
    # (dem.stability); the scene refuses it before anything runs: one line, rc != 0, no traceback, no run
    base = Scene(name="e-tiny", geometry=GEOMETRY, time=TimeParameters(end_time=0.5),
                 output=OutputParameters(frames=1)).to_toml()
    path = tmp_path / "scene.toml"
    path.write_text(base.replace("restitution = 0.9", "restitution = 1e-06"))
    assert "restitution = 1e-06" in path.read_text()
    cmd = [sys.executable, "-m", "vansfem.runs.cli", "run", str(path), "--no-progress", "--out",
           str(tmp_path / "out")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "contact.restitution = 1e-06" in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()


def test_every_warning_of_the_run_is_in_the_summary(tmp_path, monkeypatch):
    advance = DryModel.advance

    def warn_once(self, n):
        if self.sim.n_steps == 0:
            warnings.warn("Re_p = 3 > 1: outside the range of (3.1)", UserWarning, stacklevel=1)
        advance(self, n)

    monkeypatch.setattr(DryModel, "advance", warn_once)
    summary = driver.run(DRY, tmp_path, **QUIET)
    assert summary["warnings"] == [{"category": "UserWarning", "message": "Re_p = 3 > 1: outside the range "
                                    "of (3.1)", "t_star": 0.0}]
    assert json.loads((tmp_path / "summary.json").read_text())["warnings"] == summary["warnings"]


def _old_finished_run(folder: Path) -> None:
    (folder / "paraview").mkdir(parents=True)
    (folder / "paraview" / "old_0099.vtp").write_text("old")
    (folder / "summary.json").write_text(json.dumps({"status": "at rest", "runout": 9.9}))
    (folder / "collapse.png").write_bytes(b"old")
    (folder / "checkpoint.npz").write_bytes(b"old")
    (folder / "status").write_text("finished\n")
    (folder / "notes.txt").write_text("the user's own file")


def test_a_failed_rerun_clears_the_old_outputs_and_says_failed(tmp_path, monkeypatch):
    _old_finished_run(tmp_path)
    monkeypatch.setenv(FAULT_ENV, "loop@0")
    with pytest.raises(InjectedFault):
        driver.run(DRY, tmp_path, **QUIET)
    assert (tmp_path / "status").read_text().startswith("failed: InjectedFault")
    assert json.loads((tmp_path / "summary.json").read_text())["status"].startswith("failed: ")
    for old in ("collapse.png", "checkpoint.npz", "paraview/old_0099.vtp"):
        assert not (tmp_path / old).exists(), old
    assert (tmp_path / "notes.txt").read_text() == "the user's own file"


def test_a_killed_rerun_is_never_mistaken_for_a_finished_run(tmp_path):
    _old_finished_run(tmp_path / "out")
    scene = Scene(name="long", geometry=GEOMETRY, time=TimeParameters(end_time=30.0),
                  output=OutputParameters(frames=1))
    path = tmp_path / "scene.toml"
    path.write_text(scene.to_toml())
    proc = subprocess.Popen([sys.executable, "-m", "vansfem.runs.cli", "run", str(path), "--no-progress",
                             "--out", str(tmp_path / "out")], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    csv = tmp_path / "out" / "timeseries.csv"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if csv.exists() and len(csv.read_text().splitlines()) >= 4:   # the header and 3 records
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert (tmp_path / "out" / "status").read_text().strip() == "running"
    assert not (tmp_path / "out" / "summary.json").exists()
    assert not (tmp_path / "out" / "collapse.png").exists()


def test_an_unwritable_output_folder_is_one_line(tmp_path):
    (tmp_path / "a_file").write_text("")
    proc, _ = _cli(DRY, tmp_path, "--out", str(tmp_path / "a_file" / "run"))
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        f"vansfem: run failed: output folder '{tmp_path / 'a_file' / 'run'}' is not writable: "
        "Not a directory (choose another with --out)"]


def test_a_corrupted_column_cache_is_rebuilt_with_a_note(tmp_path):
    spec, contact = column_spec(DRY)
    path = cached_column_path(spec, contact, tmp_path / "cache" / "columns")
    path.parent.mkdir(parents=True)
    path.write_bytes(b"PK\x03\x04 not a zip file")      # formerly a bare zipfile.BadZipFile
    proc, _ = _cli(DRY, tmp_path, "--out", str(tmp_path / "out"),
                   env={"VANSFEM_CACHE": str(tmp_path / "cache")})
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert f"note: the cached column {path} cannot be read (BadZipFile" in proc.stdout
    assert Column.load(path).n_particles == json.loads((tmp_path / "out" / "summary.json").read_text())[
        "n_particles"]


def test_collective_raises_the_failing_ranks_message_on_every_rank():
    class TwoRanks:            # what allgather returns when rank 1 failed and rank 0 did not
        size, rank = 2, 0

        def allgather(self, value):
            return [value, ("OSError: disk full", False, 0)]

    with pytest.raises(RunError, match="^writing the results failed on rank 1: OSError: disk full$"):
        with collective(TwoRanks(), "writing the results"):
            pass


@pytest.mark.mpi
@pytest.mark.parametrize("fault, message", [
    # rank 0 fails alone where the other rank waits in a broadcast of the run: MPI_Abort
    ("prepare@0", "vansfem: aborting every rank (MPI_Abort)"),
    # rank 0 fails alone in the column preparation: the collective check raises on every rank
    ("column@0", "vansfem: run failed: column preparation failed on rank 0: InjectedFault"),
])
def test_a_fault_on_rank_0_alone_ends_every_rank_within_seconds(tmp_path, fault, message):
    proc, elapsed = _cli(DRY, tmp_path, "--out", str(tmp_path / "out"), env={FAULT_ENV: fault}, mpi=2,
                         timeout=120)
    assert proc.returncode != 0
    # a hang would run into the timeout; the run itself takes a few seconds (imports, cached column)
    assert elapsed < 60, elapsed
    # the marker says why (written by rank 0 before it stops); mpiexec forwards the message too
    assert (tmp_path / "out" / "status").read_text().startswith("failed: ")
    assert "InjectedFault: fault injected on rank 0" in (tmp_path / "out" / "status").read_text()
    assert message in proc.stderr, proc.stderr[-3000:]


@pytest.mark.mpi
def test_an_unwritable_output_folder_on_two_ranks_is_one_line(tmp_path):
    (tmp_path / "a_file").write_text("")
    proc, elapsed = _cli(DRY, tmp_path, "--out", str(tmp_path / "a_file" / "run"), mpi=2, timeout=120)
    assert proc.returncode != 0 and elapsed < 60
    assert [ln for ln in proc.stderr.splitlines() if ln.startswith("vansfem:")] == [
        f"vansfem: run failed: output folder '{tmp_path / 'a_file' / 'run'}' is not writable: "
        "Not a directory (choose another with --out)"]
