"""Checkpoint and restart of a collapse run (issue 10 §5): a resumed run ends equal to one never stopped.

Dry runs: the DEM restarts bit for bit (`dem.simulation.Simulation.state_dict`), so the grains of the
resumed run are those of the uninterrupted run to 1e-12 d (the issue's bar; measured: identical) and
every number of the summary but the wall times is the same.

VANS and IBM runs: the fluid's whole state is saved too (solver, projector with its weight-reuse cache,
coupling ledger and deferred correction, IBM flow with its fractional-step history and Krylov initial
guesses; docs/reliability.md lists it), per rank. The bar is the same: grains within 1e-12 d and every
summary entry but the wall times equal (measured: identical, on 1 and 2 ranks). The quickest size: the
cut column L_i = 6 d, a = 0.5, L_z = 3 d of tests/runs/test_cut_column.py, a few fluid steps with the
checkpoint in the middle.
"""

import contextlib
import io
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
from vansfem.runs.failure import RunError
from vansfem.runs.outputs import read_hydro_forces
from vansfem.runs.scene import FluidParameters, GeometryParameters, OutputParameters, Scene, TimeParameters

ROOT = Path(__file__).resolve().parents[2]
GEOMETRY = GeometryParameters(aspect_ratio=0.75, column_length=8.0, depth=3.0)
needs_restart = pytest.mark.skipif(not hasattr(Simulation, "state_dict"),
                                   reason="needs dem.simulation.Simulation.state_dict (exact DEM restart)")
# the numbers of the summary that depend on the run, not on the machine's speed
SAME = ("status", "runout", "T95", "n_particles", "t_end_star", "n_dem_steps", "dt_dem",
        "final_positions_sum", "warnings", "si", "phi_i")
# the entries of summary.json that are wall times (or the code version): all others must be equal
WALL = ("wall_time_s", "timings_s", "code_version", "seconds_per_fluid_step")
# Dimensionless residuals at round-off (the fluid volume lost per step, the exchange ledger's balance, the
# lag of model A's pressure exchange): the linear solves' summation order moves them in their last bits
# (with the reused LU factors, GMRES on MUMPS; MUMPS on 2 ranks schedules its factorisation dynamically),
# so a resume holds them to 1e-12 absolute, far below the bars the runs check (1e-10, 1e-12).
ROUND_OFF = ("exchange_residual", "max_mass_residual", "pressure_lag_relative", "mass_residual")
# the fluid runs: the cut column of test_cut_column.py (L_i = 6 d, H_i = 3 d, L_z = 3 d); fluid steps of
# 0.02 sqrt(H_i/g) (VANS: a record every 2 steps, IBM at resolution 2 with Lambda = 10: every step of
# 0.092); the checkpoint falls on the record in the middle (VANS: step 6 of 8; IBM: step 2 of 3)
FLUID_GEOMETRY = GeometryParameters(aspect_ratio=0.5, column_length=6.0, depth=3.0)
CASES = {"vans": {"max_steps": 8, "every": 0.1}, "ibm": {"max_steps": 3, "every": 0.15},
         "vans-implicit": {"max_steps": 8, "every": 0.1}}


def _scene(tmp_path: Path, end_time: float) -> Path:
    scene = Scene(name="ck", geometry=GEOMETRY, time=TimeParameters(end_time=end_time),
                  output=OutputParameters(frames=4))
    path = tmp_path / f"scene_{end_time:g}.toml"
    path.write_text(scene.to_toml())
    return path


def fluid_scene(kind: str, end_time: float = 5.0) -> Scene:
    """The quickest VANS ("vans", "vans-implicit": the implicit exchange) or IBM ("ibm") collapse."""
    fluid = (FluidParameters(model="A", stokes=0.5, density_ratio=1.6) if kind == "vans" else
             FluidParameters(model="A", stokes=0.5, density_ratio=1.6, exchange="implicit")
             if kind == "vans-implicit" else
             FluidParameters(model="ibm", stokes=0.5, density_ratio=1.6, resolution=2, interface="Ro",
                             sigma_over_d=0.25, penalty_number=10.0))
    return Scene(name=f"ck-{kind}", geometry=FLUID_GEOMETRY, fluid=fluid,
                 time=TimeParameters(end_time=end_time, fluid_step=0.02), output=OutputParameters(frames=2))


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "vansfem.runs.cli", "run", "--no-progress", *args]


def _run(*args: str, mpi: int = 0, timeout: float = 600) -> subprocess.CompletedProcess:
    cmd = _cmd(*args)
    if mpi:
        cmd = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(mpi), *cmd]
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env)


def _cli(*args: str) -> subprocess.CompletedProcess:
    """``vansfem run --no-progress args`` in this process (`vansfem.runs.cli.main`): its exit status and
    what it printed, as `_run` gives them, without a spawn's start-up (python, vansfem: ≈ 2 CPU-s)."""
    from vansfem.runs.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["run", "--no-progress", *args])
    return subprocess.CompletedProcess(["vansfem", "run", *args], code, out.getvalue(), err.getvalue())


def _stop_with_signal(scene: Path, out: Path, sig: int, rows: int,
                      mpi: int = 0) -> tuple[subprocess.Popen, str]:
    """Start ``vansfem run scene --out out`` (under ``mpiexec -n mpi``), send ``sig`` once its time series
    has ``rows`` lines (to mpiexec, which passes it on to the ranks)."""
    cmd = _cmd(str(scene), "--out", str(out))
    if mpi:
        cmd = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(mpi), *cmd]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1"))
    csv = out / "timeseries.csv"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if csv.exists() and len(csv.read_text().splitlines()) >= rows:
            break
        time.sleep(0.1)
    assert proc.poll() is None, "the run ended before the signal"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc, err


def _same_run(a: Path, b: Path) -> None:
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
    assert {k: sa[k] for k in SAME} == {k: sb[k] for k in SAME}
    skip = WALL + ROUND_OFF
    assert {k: v for k, v in sa.items() if k not in skip} == {k: v for k, v in sb.items() if k not in skip}
    for k in ROUND_OFF:
        assert (k in sa) == (k in sb) and abs(sa.get(k, 0.0) - sb.get(k, 0.0)) <= 1e-12, k
    d = sa["si"]["d"]
    xa, xb = np.load(a / "final_positions.npy"), np.load(b / "final_positions.npy")
    assert np.abs(xa - xb).max() <= 1e-12 * d

    # the time series but its wall-clock column, and the surface profiles, are the same files
    def strip(folder):
        rows = [line.split(",") for line in (folder / "timeseries.csv").read_text().splitlines()]
        drop = [rows[0].index(c) for c in ("wall_s", "mass_residual") if c in rows[0]]
        kept = [[v for j, v in enumerate(r) if j not in drop] for r in rows]
        res = [[float(r[j]) for j in drop[1:]] for r in rows[1:]]
        return kept, np.array(res)

    (ka, ra), (kb, rb) = strip(a), strip(b)
    assert ka == kb
    assert ra.shape == rb.shape and (ra.size == 0 or np.abs(ra - rb).max() <= 1e-12)
    assert (a / "timeseries_profiles.csv").read_bytes() == (b / "timeseries_profiles.csv").read_bytes()
    assert (a / "paraview" / "particles.pvd").read_text() == (b / "paraview" / "particles.pvd").read_text()
    # the hydrodynamic force on each grain (fluid runs): one file per row of the time series, numbered and
    # timed as the uninterrupted run's, the same forces (to the round-off bar of the positions)
    fa, fb = read_hydro_forces(a), read_hydro_forces(b)
    assert (fa is None) == (fb is None) == (sa["fluid_model"] == "none")
    if fa is not None:
        assert np.array_equal(fa.t_star, fb.t_star) and np.array_equal(fa.ids, fb.ids)
        assert fa.F.shape[0] == len(ka) - 1
        assert np.abs(fa.F - fb.F).max() <= 1e-12 * np.abs(fa.F).max()


def _quiet(*a, **k) -> None:
    pass


def _interrupt_and_resume(tmp_path: Path, kind: str) -> tuple[Path, Path]:
    """A fluid run with a checkpoint in its middle, and a copy of its folder resumed from it (in-process)."""
    from vansfem.runs.driver import run

    case = CASES[kind]
    full, resumed = tmp_path / "full", tmp_path / "resumed"
    run(fluid_scene(kind), full, progress=False, log=_quiet, max_steps=case["max_steps"],
        checkpoint_every=case["every"], warmup_steps=1)
    subprocess.run(["cp", "-r", str(full), str(resumed)], check=True)
    logged = []
    run(None, progress=False, log=lambda *a, **k: logged.append(" ".join(map(str, a))), resume=resumed)
    assert any(line.startswith("resumed from") for line in logged)
    return full, resumed


@needs_restart
def test_resumed_dry_run_ends_equal_to_the_uninterrupted_one(tmp_path):
    scene = _scene(tmp_path, 1.0)
    full = tmp_path / "full"
    # the command line in this process (a spawned `vansfem run --resume` is the signal test's)
    proc = _cli(str(scene), "--out", str(full), "--checkpoint-every", "0.4")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (full / CHECKPOINT_NAME).exists()           # the last one, written at t√(g/H_i) ≈ 0.8
    # a copy of the folder as it was at the checkpoint: resume it alone (no scene file given)
    resumed = tmp_path / "resumed"
    subprocess.run(["cp", "-r", str(full), str(resumed)], check=True)
    proc = _cli("--resume", str(resumed))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "resumed from" in proc.stdout
    _same_run(full, resumed)


@needs_restart
@pytest.mark.parametrize("sig, code", [pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow),
                                       (signal.SIGTERM, 143)])
def test_a_signal_writes_a_checkpoint_and_the_run_resumes(tmp_path, sig, code):
    scene = _scene(tmp_path, 3.0)
    stopped = tmp_path / "stopped"
    proc, err = _stop_with_signal(scene, stopped, sig, rows=6)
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
    assert _cli(str(scene), "--out", str(full)).returncode == 0      # the uninterrupted run, in this process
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
    assert proc.stderr.strip().endswith("this run has 1: resume it on as many (mpiexec -n 2)")


def test_resume_needs_a_readable_checkpoint(tmp_path):
    proc = _cli("--resume", str(tmp_path))
    assert proc.returncode == 1
    assert proc.stderr.strip() == (
        f"vansfem: run failed: no checkpoint in '{tmp_path}' (expected {CHECKPOINT_NAME}; write one with "
        "vansfem run SCENE --checkpoint-every T)")
    (tmp_path / CHECKPOINT_NAME).write_bytes(b"not an npz")
    proc = _cli("--resume", str(tmp_path))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    path = tmp_path / CHECKPOINT_NAME
    assert proc.stderr.startswith(f"vansfem: run failed: checkpoint '{path}' cannot be read")


@needs_restart
@pytest.mark.fluid
def test_resumed_vans_run_ends_equal_to_the_uninterrupted_one(tmp_path):
    full, resumed = _interrupt_and_resume(tmp_path, "vans")
    with np.load(full / CHECKPOINT_NAME) as ck:
        # the checkpoint (step 6 of 8) holds the fluid: u, the BDF history, the projector's weight cache
        assert np.abs(ck["fluid.r0.solver.field.u"]).max() > 0
        assert np.abs(ck["fluid.r0.solver.field.u_nm1"]).max() > 0
        assert ck["fluid.r0.projector.cache.x0"].shape == np.load(full / "final_positions.npy")[:, :2].shape
        assert int(ck["fluid.r0.solver.n_steps"]) == 6
    _same_run(full, resumed)
    summary = json.loads((resumed / "summary.json").read_text())
    assert summary["fluid_steps"] == 8 and summary["status"] == "stopped after 8 fluid steps (not at rest)"
    # the force on each grain at the release, at rest in the hydrostatic fluid (model A: −V_i (∇p)~_i with
    # ∇p = ρ_f g): Archimedes' ρ_f g V_i upwards, grain by grain, to round-off (measured 7e-16)
    forces, si = read_hydro_forces(full), summary["si"]
    archimedes = si["rho_f"] * si["g"] * 4.0 / 3.0 * np.pi * forces.radius**3
    assert forces.t_star[0] == 0.0 and np.abs(forces.F[0, :, 1] / archimedes - 1.0).max() < 1e-12
    assert np.abs(forces.F[0, :, [0, 2]]).max() < 1e-12 * archimedes.min()
    # the same folder on another mesh (a changed cell size in its scene): refused in one line
    scene = (resumed / "scene.toml").read_text()
    assert "cell_size = 1.0" in scene
    (resumed / "scene.toml").write_text(scene.replace("cell_size = 1.0", "cell_size = 0.9"))
    from vansfem.runs.driver import run

    with pytest.raises(RunError, match=r"^the checkpoint's VANS mesh differs from this run's on rank 0 "):
        run(None, progress=False, log=_quiet, resume=resumed)


@pytest.mark.fluid
def test_resumed_run_with_the_implicit_exchange_ends_equal_to_the_uninterrupted_one(tmp_path):
    # the implicit exchange keeps v̄_i of the last sub-cycle between steps (its continuity predictor)
    full, resumed = _interrupt_and_resume(tmp_path, "vans-implicit")
    _same_run(full, resumed)


@needs_restart
@pytest.mark.slow
@pytest.mark.fluid
def test_each_saved_part_of_the_vans_state_matters(tmp_path):
    # the resume test discriminates: dropping one part of the fluid state at the restore moves the grains
    # far above the 1e-12 d bar within the 2 steps after it (printed for docs/reliability.md)
    from vansfem.coupling.projection import Projector
    from vansfem.coupling.step import VANSDEMCoupling
    from vansfem.runs.driver import run
    from vansfem.vans.solver import VANSSolver

    full, _ = _interrupt_and_resume(tmp_path, "vans")
    xa = np.load(full / "final_positions.npy")
    d = json.loads((full / "summary.json").read_text())["si"]["d"]
    drops = {"the projector's weight-reuse cache": (Projector, lambda s: setattr(s, "_cache", None)),
             "the deferred correction": (VANSDEMCoupling, lambda s: s._debt.fill(0.0)),
             "the lagged fluid velocity at the grains": (VANSDEMCoupling, lambda s: s._u_tilde.fill(0.0)),
             "the BDF2 history u^{n-1}": (VANSSolver, lambda s: s.u_nm1.x.array.__setitem__(
                 slice(None), s.u_n.x.array))}
    for k, (name, (cls, drop)) in enumerate(drops.items()):
        load = cls.load_state_dict

        def patched(self, state, *a, _load=load, _drop=drop, **kw):
            _load(self, state, *a, **kw)
            _drop(self)

        folder = tmp_path / f"drop{k}"
        subprocess.run(["cp", "-r", str(full), str(folder)], check=True)
        cls.load_state_dict = patched
        try:
            run(None, progress=False, log=_quiet, resume=folder)
        finally:
            cls.load_state_dict = load
        dx = np.abs(np.load(folder / "final_positions.npy") - xa).max() / d
        print(f"\nwithout {name}: max |dx| = {dx:.3g} d")
        assert dx > 1e-9


# slow (18 s): the default run restores an IBMFlow through tests/ibm/test_ibm_direct_checkpoint.py; the
# IBM collapse's resume on 2 ranks is test_resumed_vans_and_ibm_runs_on_two_ranks (slow too)
@needs_restart
@pytest.mark.slow
@pytest.mark.fluid
def test_resumed_ibm_run_ends_equal_to_the_uninterrupted_one(tmp_path):
    full, resumed = _interrupt_and_resume(tmp_path, "ibm")
    with np.load(full / CHECKPOINT_NAME) as ck:
        assert int(ck["fluid.r0.coupling.flow.steps"]) == 1 + 2      # one warm-up step, then 2 of 3
        assert np.abs(ck["fluid.r0.coupling.flow.frac.xr.pressure"]).max() > 0
    _same_run(full, resumed)
    summary = json.loads((resumed / "summary.json").read_text())
    assert summary["fluid_steps"] == 3 and summary["rest_load"]["warmup_steps"] == 1


def _two_rank_resumes(run_mpi, tmp_path: Path, kinds: list[str]) -> None:
    proc = run_mpi(Path(__file__).with_name("checkpoint_two_ranks.py"), str(tmp_path), *kinds, n=2,
                   timeout=900)
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")][-1]
    result = json.loads(line[len("RESULT "):])
    for kind in kinds:
        case = CASES[kind]
        r = result[kind]
        assert r["n_ranks"] == 2 and r["fluid_steps"] == case["max_steps"]
        assert r["dx_over_d"] <= 1e-12 and r["differ"] == [], r
        # a VANS scene on 2 ranks runs the distributed DEM (dem.distributed omitted), the IBM one does not
        assert r["distributed_dem"] == kind.startswith("vans"), r
    # the 2-rank checkpoint on 1 rank: refused in one line naming both counts
    from vansfem.runs.driver import run

    with pytest.raises(RunError, match=r"written on 2 rank\(s\), this run has 1: resume it on as many "
                                       r"\(mpiexec -n 2\)$"):
        run(None, progress=False, log=_quiet, resume=tmp_path / "vans_resumed")


@needs_restart
@pytest.mark.mpi
@pytest.mark.fluid
def test_resumed_vans_run_on_two_ranks(tmp_path, run_mpi):
    # the default run: the VANS case (928 dofs, 8 steps), one spawn
    _two_rank_resumes(run_mpi, tmp_path, ["vans"])


@needs_restart
@pytest.mark.mpi
@pytest.mark.slow
@pytest.mark.fluid
def test_resumed_vans_and_ibm_runs_on_two_ranks(tmp_path, run_mpi):
    _two_rank_resumes(run_mpi, tmp_path, list(CASES))


@needs_restart
@pytest.mark.slow
@pytest.mark.fluid
def test_sigterm_on_a_vans_run_writes_a_checkpoint_and_the_run_resumes(tmp_path):
    scene = tmp_path / "vans.toml"
    scene.write_text(fluid_scene("vans", end_time=0.5).to_toml())
    stopped = tmp_path / "stopped"
    proc, err = _stop_with_signal(scene, stopped, signal.SIGTERM, rows=5)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == [err.strip()] and err.startswith("vansfem: stopped by SIGTERM")
    assert f"vansfem run --resume {stopped}" in err
    assert (stopped / CHECKPOINT_NAME).exists()
    proc = _run("--resume", str(stopped))
    assert proc.returncode == 0, proc.stderr[-2000:]
    full = tmp_path / "full"
    assert _run(str(scene), "--out", str(full)).returncode == 0
    _same_run(full, stopped)


def _close(x, y, rtol: float = 1e-12) -> bool:
    """x and y equal, numbers to ``rtol`` relative (an absolute floor of 1e-30), recursively."""
    if isinstance(x, dict) and isinstance(y, dict):
        return x.keys() == y.keys() and all(_close(x[k], y[k], rtol) for k in x)
    if isinstance(x, list) and isinstance(y, list):
        return len(x) == len(y) and all(_close(a, b, rtol) for a, b in zip(x, y, strict=True))
    if isinstance(x, float | int) and isinstance(y, float | int) and not isinstance(x, bool):
        return abs(x - y) <= rtol * max(abs(x), abs(y)) + 1e-30
    return x == y


def _no_wall(x):
    """x without the wall times at any depth (the distributed DEM's per-rank ``timings_s``)."""
    if isinstance(x, dict):
        return {k: _no_wall(v) for k, v in x.items() if k not in WALL}
    if isinstance(x, list):
        return [_no_wall(v) for v in x]
    return x


@needs_restart
@pytest.mark.mpi
@pytest.mark.slow
@pytest.mark.fluid
def test_sigterm_on_a_two_rank_vans_run_on_the_distributed_dem_writes_a_checkpoint_and_resumes(tmp_path):
    """SIGTERM to ``mpiexec -n 2 vansfem run`` of a VANS scene (the distributed DEM, the 2-rank default).

    Bar: the resumed run's grains within 1e-12 d of the uninterrupted run's (the issue's bar) and every
    summary number but the wall times to 1e-12 relative (round-off residuals to 1e-12 absolute): MUMPS on
    two ranks is not bit-reproducible, so two uninterrupted runs differ too. Measured (printed with -s),
    two sessions: the resumed run 1.4e-15 and 5.4e-16 d from the uninterrupted one, a second uninterrupted
    run 1.4e-14 and 5.4e-16 d.
    """
    scene = tmp_path / "vans.toml"
    scene.write_text(fluid_scene("vans", end_time=0.5).to_toml())
    stopped = tmp_path / "stopped"
    proc, err = _stop_with_signal(scene, stopped, signal.SIGTERM, rows=5, mpi=2)
    assert proc.returncode == 143, err[-3000:]
    assert "vansfem: stopped by SIGTERM" in err and f"vansfem run --resume {stopped}" in err
    assert (stopped / CHECKPOINT_NAME).exists()
    proc = _run("--resume", str(stopped), mpi=2)
    assert proc.returncode == 0, proc.stderr[-2000:]
    runs = {}
    for name in ("full", "again"):
        assert _run(str(scene), "--out", str(tmp_path / name), mpi=2).returncode == 0
        runs[name] = tmp_path / name
    sa, sb = (_no_wall(json.loads((p / "summary.json").read_text())) for p in (runs["full"], stopped))
    assert sb["n_ranks"] == 2 and "distributed_dem" in sb
    assert sa.keys() == sb.keys()
    for k in sa:
        if k in ROUND_OFF:
            assert abs(sa[k] - sb[k]) <= 1e-12, k
        else:
            assert _close(sa[k], sb[k]), (k, sa[k], sb[k])
    d = sa["si"]["d"]
    x = {k: np.load(p / "final_positions.npy") for k, p in (*runs.items(), ("resumed", stopped))}
    dx_resumed = float(np.abs(x["resumed"] - x["full"]).max() / d)
    dx_again = float(np.abs(x["again"] - x["full"]).max() / d)
    print(f"2-rank SIGTERM resume: {dx_resumed:.3g} d from the uninterrupted run; a second "
          f"uninterrupted run: {dx_again:.3g} d")
    assert dx_resumed <= 1e-12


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


def test_a_resumed_run_writes_its_fluid_frames_beside_the_earlier_ones(tmp_path):
    # a VTX file is not appended to: the frames before the checkpoint stay where they are
    from mpi4py import MPI

    from vansfem.runs.fluid_models import fluid_frames_folder

    assert fluid_frames_folder(tmp_path, MPI.COMM_WORLD) == tmp_path / "fluid"
    (tmp_path / "fluid" / "u.bp").mkdir(parents=True)
    assert fluid_frames_folder(tmp_path, MPI.COMM_WORLD) == tmp_path / "fluid.resumed1"
    (tmp_path / "fluid.resumed1" / "u.bp").mkdir(parents=True)
    assert fluid_frames_folder(tmp_path, MPI.COMM_WORLD) == tmp_path / "fluid.resumed2"
