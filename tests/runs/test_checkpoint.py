"""Checkpoint and restart of a collapse run (issue 10 §5): a resumed run ends equal to one never stopped.

Dry runs: the DEM restarts bit for bit (`dem.simulation.Simulation.state_dict`), so the grains of the
resumed run are those of the uninterrupted run to 1e-12 d (the issue's bar; measured: identical) and
every number of the summary but the wall times is the same.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dem.simulation import Simulation
from vansfem.runs.checkpoint import CHECKPOINT_NAME
from vansfem.runs.scene import FluidParameters, GeometryParameters, OutputParameters, Scene, TimeParameters

ROOT = Path(__file__).resolve().parents[2]
GEOMETRY = GeometryParameters(aspect_ratio=0.75, column_length=8.0, depth=3.0)
needs_restart = pytest.mark.skipif(not hasattr(Simulation, "state_dict"),
                                   reason="needs dem.simulation.Simulation.state_dict (exact DEM restart)")
# the numbers of the summary that depend on the run, not on the machine's speed
SAME = ("status", "runout", "T95", "n_particles", "t_end_star", "n_dem_steps", "dt_dem",
        "final_positions_sum", "warnings", "si", "phi_i")


def _scene(tmp_path: Path, end_time: float) -> Path:
    scene = Scene(name="ck", geometry=GEOMETRY, time=TimeParameters(end_time=end_time),
                  output=OutputParameters(frames=4))
    path = tmp_path / f"scene_{end_time:g}.toml"
    path.write_text(scene.to_toml())
    return path


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "vansfem.runs.cli", "run", "--no-progress", *args]


def _run(*args: str, mpi: int = 0, timeout: float = 600) -> subprocess.CompletedProcess:
    cmd = _cmd(*args)
    if mpi:
        cmd = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(mpi), *cmd]
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env)


def _same_run(a: Path, b: Path) -> None:
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
    assert {k: sa[k] for k in SAME} == {k: sb[k] for k in SAME}
    d = sa["si"]["d"]
    xa, xb = np.load(a / "final_positions.npy"), np.load(b / "final_positions.npy")
    assert np.abs(xa - xb).max() <= 1e-12 * d
    # the time series up to the wall-clock column, and the surface profiles, are the same files
    def strip(folder):
        return [line.rsplit(",", 1)[0] for line in (folder / "timeseries.csv").read_text().splitlines()]

    assert strip(a) == strip(b)
    assert (a / "timeseries_profiles.csv").read_bytes() == (b / "timeseries_profiles.csv").read_bytes()
    assert (a / "paraview" / "particles.pvd").read_text() == (b / "paraview" / "particles.pvd").read_text()


@needs_restart
def test_resumed_dry_run_ends_equal_to_the_uninterrupted_one(tmp_path):
    scene = _scene(tmp_path, 1.0)
    full = tmp_path / "full"
    proc = _run(str(scene), "--out", str(full), "--checkpoint-every", "0.4")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (full / CHECKPOINT_NAME).exists()           # the last one, written at t√(g/H_i) ≈ 0.8
    # a copy of the folder as it was at the checkpoint: resume it alone (no scene file given)
    resumed = tmp_path / "resumed"
    subprocess.run(["cp", "-r", str(full), str(resumed)], check=True)
    proc = _run("--resume", str(resumed))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "resumed from" in proc.stdout
    _same_run(full, resumed)


@needs_restart
@pytest.mark.parametrize("sig, code", [pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow),
                                       (signal.SIGTERM, 143)])
def test_a_signal_writes_a_checkpoint_and_the_run_resumes(tmp_path, sig, code):
    scene = _scene(tmp_path, 3.0)
    stopped = tmp_path / "stopped"
    proc = subprocess.Popen(_cmd(str(scene), "--out", str(stopped)), cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    csv = stopped / "timeseries.csv"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if csv.exists() and len(csv.read_text().splitlines()) >= 6:
            break
        time.sleep(0.1)
    assert proc.poll() is None, "the run ended before the signal"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    # one line, no traceback
    assert err.strip().splitlines() == [err.strip()] and err.startswith(f"vansfem: stopped by {sig.name}")
    assert f"vansfem run --resume {stopped}" in err
    assert (stopped / "status").read_text().startswith("interrupted: ")
    assert (stopped / CHECKPOINT_NAME).exists()
    proc = _run("--resume", str(stopped))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (stopped / "status").read_text().strip() == "finished"
    full = tmp_path / "full"
    assert _run(str(scene), "--out", str(full)).returncode == 0
    _same_run(full, stopped)


@needs_restart
@pytest.mark.mpi
@pytest.mark.slow
def test_resumed_dry_run_on_two_ranks(tmp_path):
    scene = _scene(tmp_path, 1.0)
    full = tmp_path / "full"
    proc = _run(str(scene), "--out", str(full), "--checkpoint-every", "0.4", mpi=2)
    assert proc.returncode == 0, proc.stderr[-2000:]
    resumed = tmp_path / "resumed"
    subprocess.run(["cp", "-r", str(full), str(resumed)], check=True)
    proc = _run("--resume", str(resumed), mpi=2)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _same_run(full, resumed)
    # a checkpoint of 2 ranks is resumed on 2 ranks: said in one line
    proc = _run("--resume", str(resumed))
    assert proc.returncode == 1
    assert proc.stderr.strip().endswith("resume it on as many (mpiexec -n 2)")


def test_resume_needs_a_readable_checkpoint(tmp_path):
    proc = _run("--resume", str(tmp_path))
    assert proc.returncode == 1
    assert proc.stderr.strip() == (
        f"vansfem: run failed: no checkpoint in '{tmp_path}' (expected {CHECKPOINT_NAME}; write one with "
        "vansfem run SCENE --checkpoint-every T)")
    (tmp_path / CHECKPOINT_NAME).write_bytes(b"not an npz")
    proc = _run("--resume", str(tmp_path))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    path = tmp_path / CHECKPOINT_NAME
    assert proc.stderr.startswith(f"vansfem: run failed: checkpoint '{path}' cannot be read")


def test_fluid_checkpoints_are_refused_before_the_run(tmp_path):
    fluid = FluidParameters(model="A", stokes=0.5, density_ratio=1.6)
    scene = Scene(name="vans", geometry=GEOMETRY, fluid=fluid)
    path = tmp_path / "vans.toml"
    path.write_text(scene.to_toml())
    proc = _run(str(path), "--out", str(tmp_path / "out"), "--checkpoint-every", "1")
    assert proc.returncode == 1
    assert proc.stderr.strip() == ("vansfem: run failed: checkpoints of VANS runs are not supported yet "
                                   "(dry runs are)")
    assert not (tmp_path / "out").exists()


def test_a_signal_during_the_preparation_stops_the_run_after_it(tmp_path):
    # an empty column cache: the column is prepared (numba kernels, several seconds); the handler only
    # records the signal (raising inside a kernel would surface as a SystemError), the run stops at
    # the end of the preparation with one line
    scene = _scene(tmp_path, 1.0)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT), VANSFEM_CACHE=str(tmp_path / "cache"))
    proc = subprocess.Popen(_cmd(str(scene), "--out", str(out)), cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "si.json").exists():
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == ("vansfem: interrupted by SIGTERM before the collapse started "
                                            "(nothing to resume)")
    assert (out / "status").read_text().startswith("interrupted: ")
    assert not (out / "timeseries.csv").exists()
