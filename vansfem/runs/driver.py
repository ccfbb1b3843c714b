"""The one collapse driver: prepare, release, record–advance to rest, summarise — dry, VANS or IBM.

`run` prepares (or loads, or cuts) the column (`vansfem.runs.preparation`), builds the scene's fluid
model (`vansfem.runs.fluid_models`: none, VANS/DEM or IBM/DEM), brings it to its initial state with
the gate closed, releases the gate at t = 0, and records and advances until the collapse is at rest,
``time.end_time`` or ``max_steps`` steps. Everything goes into one folder (`vansfem.runs.outputs`):

``status`` (``running`` until the run ends, then ``finished``, ``unstable: …`` or ``failed: …``),
``scene.toml`` (the scene as run), ``si.json`` (its SI values), ``timeseries.csv`` and
``timeseries_profiles.csv`` (diagnostics, flushed row by row), ``collapse.png`` (the layout of the seed's
figure 7), ``paraview/`` (grains, .pvd), ``fluid/`` (VTX of the fluid), ``pressure_snapshots.png``
(figure 8), ``final_positions.npy`` and ``summary.json`` (runout, T95, n_particles, n_ranks,
wall_time_s, code version, time split, every warning of the run).

A run that goes unstable, at any step (the first included), stops with a message; everything written so
far is kept, summary.json says ``status = "unstable: …"`` and the command exits non-zero. A failure on
one MPI rank ends every rank (`vansfem.runs.failure`). A scene without fluid never imports dolfinx.
"""

from __future__ import annotations

import math
import signal
import subprocess
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dem.diagnostics import TimeSeriesRecorder, load_profiles, t95
from dem.output import ParaViewWriter
from dem.simulation import Simulation, SimulationUnstable
from vansfem.runs.checkpoint import (
    CHECKPOINT_NAME,
    Interrupted,
    read_checkpoint,
    reinstall_stop_handlers,
    stop_requests,
    write_checkpoint,
)
from vansfem.runs.failure import RunError, abort_on_error, collective, inject_fault, unwrap_interrupt
from vansfem.runs.figures import Snapshot, collapse_figure, pressure_snapshots_figure
from vansfem.runs.fluid_models import FluidModel, fluid_model_name, make_fluid_model
from vansfem.runs.outputs import RunFolder
from vansfem.runs.preparation import CollapseSetup, prepare
from vansfem.runs.progress import Progress
from vansfem.runs.scene import Scene, SceneError, load_scene

__all__ = ["RECORD_INTERVAL", "WarningLog", "code_version", "collapse_numbers", "is_instability", "run",
           "summary_status"]

RECORD_INTERVAL = 0.05
"""Diagnostics every 0.05 √(H_i/g) (rounded to whole steps)."""


def code_version() -> str:
    """``git describe`` of the source tree (or "unknown")."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                             text=True, cwd=Path(__file__).resolve().parent, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def is_instability(exc: BaseException) -> bool:
    """Whether ``exc`` says the simulation went unstable (DEM or coupling), not that the code failed."""
    # CouplingUnstable by name: a dry run must not import vansfem.coupling.step (and dolfinx)
    return isinstance(exc, SimulationUnstable) or type(exc).__name__ == "CouplingUnstable"


def summary_status(status: str) -> str:
    """The folder's status marker for a run's final status: ``finished`` or the ``unstable: …`` line."""
    return status if status.startswith(("unstable", "failed", "interrupted")) else "finished"


def collapse_numbers(rows: list[dict[str, float]], L_i: float,
                     t_unit: float) -> tuple[dict[str, np.ndarray], float, float]:
    """The recorded rows as arrays, the runout (X_f − L_i)/L_i and T95·√(g/H_i) at the end.

    A short series never raises: no row gives NaN for both, one row NaN for T95 (a spreading time
    needs two records).
    """
    if not rows:
        return {}, float("nan"), float("nan")
    series = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    runout = float(series["runout"][-1])
    if len(rows) < 2 or not np.all(np.isfinite(series["X_f"])):
        return series, runout, float("nan")
    return series, runout, t95(series["t"], series["X_f"], L_i) / t_unit


class WarningLog:
    """Every warning raised while active, recorded once (category, message, t√(g/H_i)) and still shown.

    Args:
        clock: returns the run's t√(g/H_i) now (None before the release).
    """

    def __init__(self, clock) -> None:
        self.clock = clock
        self.items: list[dict[str, Any]] = []
        self._seen: set[tuple[str, str]] = set()

    def add(self, category: str, message: str) -> None:
        """Record one warning (once per category and message)."""
        key = (category, message)
        if key not in self._seen:
            self._seen.add(key)
            self.items.append({"category": category, "message": message, "t_star": self.clock()})

    def __enter__(self) -> WarningLog:
        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            self.add(category.__name__, str(message))
            shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        return self

    def __exit__(self, *exc: object) -> None:
        self._cm.__exit__(*exc)


@dataclass
class LoopState:
    """What the record–advance loop carries from one record to the next (and a checkpoint stores)."""

    steps: int = 0
    """Steps of the model since the release (fluid steps, or DEM steps when dry)."""
    next_frame: float = 0.0
    """Run time of the next ParaView/fluid frame [s]."""
    snaps: list[float] = field(default_factory=list)
    """t√(g/H_i) of the figure-8 snapshots still to take."""
    snapshots: list[Snapshot] = field(default_factory=list)
    """The snapshots taken (rank 0)."""
    t_output: float = 0.0
    """Wall time spent writing [s]."""


def _world():
    from mpi4py import MPI

    return MPI.COMM_WORLD


def _rank0_log(rank: int):
    def log(*a, **k):
        if rank == 0:
            print(*a, **k, flush=True)

    return log


def _mpi_max():
    from mpi4py import MPI

    return MPI.MAX


def _stored_options(opt: dict[str, Any]) -> dict[str, Any]:
    """The options a resumed run takes from its checkpoint (what changes the run's result)."""
    return {k: opt[k] for k in ("snapshot_times", "fluid_model", "max_steps", "warmup_steps",
                                "checkpoint_every")}


def _restore_recorder(recorder: TimeSeriesRecorder, writer: ParaViewWriter, ckpt: dict[str, Any],
                      rows: list[dict[str, float]]) -> None:
    """Put the time series and the ParaView index back as they were at the checkpoint (rank 0).

    The recorder has just truncated both CSV files and written their headers; the checkpoint holds the
    files as they were, headers included, so they are written again whole (rows appended after the
    checkpoint by a killed run are dropped: the resumed run records them again).
    """
    texts = ckpt["texts"]
    for fh, text in ((recorder._file, texts["timeseries"]), (recorder._pfile, texts["profiles"])):
        fh.seek(0)
        fh.truncate()
        fh.write(text)
        fh.flush()
    recorder.rows = list(rows)
    writer.frames = [(float(t), str(f)) for t, f in ckpt["driver"]["frames"]]
    writer._write_pvd()


def _adaptive(model: FluidModel) -> bool:
    """Whether the model chooses its own fluid steps (``time.cfl``): then it advances to record times."""
    return bool(getattr(model, "adaptive", False))


def _describe(model: FluidModel, setup: CollapseSetup) -> str:
    si, sim = setup.si, setup.sim
    if model.name == "none":
        return f"dry DEM: dt = {sim.dt:.4g} s"
    if model.name == "vans" and _adaptive(model):
        c = model.controller
        cap = "the coupling's bound" if c.cap_name == "coupling" else "the end time: the implicit exchange"
        return (f"VANS fluid: {model.num_dofs} dofs, adaptive dt_f: CFL {c.cfl:g}, first step "
                f"{si.dt_fluid:.4g} s, at most {c.dt_max:.4g} s ({cap}), "
                f"N_sub = ceil(dt_f/{sim.dt:.4g} s)")
    if model.name == "vans":
        return (f"VANS fluid: {model.num_dofs} dofs, dt_f = {si.dt_fluid:.4g} s, N_sub = {model.n_sub}, "
                f"dt_p = {sim.dt:.4g} s")
    c = model.cells
    return (f"IBM fluid: {model.num_dofs} dofs ({c[0]} x {c[1]} x {c[2]} cells), dt_f = {si.dt_fluid:.4g} s "
            f"= {si.dt_fluid / si.time_unit:.4g} sqrt(H_i/g), Lambda = {si.penalty_number:.3g}, "
            f"N_sub = {model.n_sub}, dt_p = {sim.dt:.4g} s")


class _Run:
    """One run of `run` (the state shared by its phases); ``ckpt`` a read checkpoint to resume from."""

    def __init__(self, scene: Scene, folder: RunFolder, comm: Any, log, options: dict[str, Any],
                 ckpt: dict[str, Any] | None = None) -> None:
        self.scene = scene
        self.folder = folder
        self.comm = comm
        self.rank = comm.rank
        self.log = log
        self.options = options
        self.ckpt = ckpt
        self.wall0 = time.perf_counter()
        self.wall_before = 0.0 if ckpt is None else float(ckpt["driver"]["wall_time_s"])
        self.t_release: float | None = None
        self.sim = None
        self.warnings = WarningLog(self._t_star)
        every = options.get("checkpoint_every")
        self.next_checkpoint = (math.inf if every is None else
                                float(ckpt["driver"]["next_checkpoint"]) if ckpt is not None else every)
        self.phase = ["start"]

    def _t_star(self) -> float | None:
        if self.sim is None or self.t_release is None:
            return None
        return (self.sim.time - self.t_release) / self.scene.si().time_unit

    def _wall(self) -> float:
        """Wall time of the run [s] (the sessions before a resume included)."""
        return self.wall_before + time.perf_counter() - self.wall0

    # -- the phases -----------------------------------------------------------------------------
    def execute(self) -> dict[str, Any]:
        try:
            with self.warnings, stop_requests(self.phase) as requests:
                self.requests = requests
                return self._execute()
        except BaseException as exc:
            stop = unwrap_interrupt(exc)        # a second signal inside a numba kernel
            if isinstance(stop, Interrupted):
                self._write_failure(f"interrupted: {stop}")
                if stop is exc:
                    raise
                raise stop from None
            msg = "interrupted" if isinstance(exc, KeyboardInterrupt) else (
                str(exc) if isinstance(exc, RunError) else f"{type(exc).__name__}: {exc}")
            self._write_failure(f"failed: {msg}")
            raise

    def _write_failure(self, status: str) -> None:
        """Best effort: the marker and a summary.json that says how the run ended (rank 0)."""
        if self.rank != 0:
            return
        try:
            self.folder.write_json("summary.json", {
                "scene": self.scene.name, "status": status, "n_ranks": self.comm.size,
                "wall_time_s": self._wall(), "warnings": self.warnings.items,
                "code_version": code_version()})
            self.folder.status(status)
        except OSError:
            pass

    def _execute(self) -> dict[str, Any]:
        scene, comm, rank, log, opt, ckpt = (self.scene, self.comm, self.rank, self.log, self.options,
                                             self.ckpt)
        si = scene.si()
        with collective(comm, "writing the scene"):
            self.folder.write_text("scene.toml", scene.to_toml())
            self.folder.write_json("si.json", si.as_dict())
        log("scene " + scene.name + ": " + ", ".join(f"{k} = {v:.6g}" for k, v in si.as_dict().items()))
        # the column and the DEM: a refused input (e.g. a contact law the DEM step cannot integrate) is
        # one line on every rank
        with collective(comm, "preparation"):
            setup = prepare(scene, comm, log, opt["cache"])
        self._stop_before_start()
        inject_fault("prepare", rank)
        sim = self.sim = setup.sim
        t_unit = si.time_unit
        model_options = {"warmup_steps": opt["warmup_steps"]} if scene.fluid.model == "ibm" else {}
        model = make_fluid_model(setup, comm, self.folder.path, opt["fluid_model"], **model_options)
        reinstall_stop_handlers()       # petsc4py's import (a fluid model) put PETSc's own handler on them
        log(_describe(model, setup))
        status = "at rest"
        loop = LoopState(snaps=list(opt["snapshot_times"]))
        rows: list[dict[str, float]] = []
        if ckpt is None:
            try:
                model.setup()
            except Exception as exc:
                if not is_instability(exc):
                    raise
                status = f"unstable before the release: {exc}"
            if model.name == "ibm" and model.load_check:
                lc = model.load_check
                log(f"at rest after {lc['warmup_steps']} fluid steps, gate closed: the walls carry "
                    f"{lc['wall_load']:.5g} N (floor {lc['floor_load']:.5g} N) against the buoyant weight "
                    f"{lc['buoyant_weight']:.5g} N; the fluid pushes the grains up by "
                    f"{lc['hydro_force_y']:.5g} N (buoyancy rho g sum V^alpha = {lc['buoyancy']:.5g} N)")
            self._stop_before_start()
            self.t_release = sim.time
            sim.remove_wall("gate")
        else:
            # the gate was lifted before the checkpoint: the same walls, then the saved state over them
            sim.remove_wall("gate")
            with collective(comm, "restoring the checkpoint"):
                sim.load_state_dict(ckpt["dem"])
                model.load_state_dict(ckpt["fluid"])
            drv = ckpt["driver"]
            self.t_release = float(drv["t_release"])
            loop = LoopState(steps=int(drv["steps"]), next_frame=float(drv["next_frame"]),
                             snaps=[float(t) for t in drv["snaps"]], snapshots=list(ckpt["snapshots"]),
                             t_output=float(drv["t_output"]))
            rows = [dict(r) for r in drv["rows"]]
            for w in drv["warnings"]:
                self.warnings.items.append(w)
                self.warnings._seen.add((w["category"], w["message"]))
            log(f"resumed from {self.folder.path / CHECKPOINT_NAME} at t sqrt(g/H_i) = "
                f"{rows[-1]['t_star']:.4g} ({loop.steps} steps after the release)")

        steps_per_record = max(1, round(RECORD_INTERVAL * t_unit / model.step_size))
        coarse = steps_per_record * model.step_size > 2.0 * RECORD_INTERVAL * t_unit
        if ckpt is None and not _adaptive(model) and coarse:
            warnings.warn(f"the record interval is one step of {model.step_size / t_unit:.3g} sqrt(H_i/g) "
                          f"(> {2 * RECORD_INTERVAL:g}): X_f(t) and T95 are resolved to that step only",
                          RuntimeWarning, stacklevel=1)
        recorder = writer = None
        with collective(comm, "opening the time series"):
            if rank == 0:
                columns = ("contacts", "E_el", "wall_s", *model.extra_columns)
                recorder = TimeSeriesRecorder(self.folder.path / "timeseries.csv", setup.geometry,
                                              extra_columns=columns,
                                              E_p0=None if ckpt is None else ckpt["driver"]["E_p0"])
                writer = ParaViewWriter(self.folder.path / "paraview", "particles")
                if ckpt is not None:
                    _restore_recorder(recorder, writer, ckpt, rows)
        frame_every = scene.time.end_time * t_unit / max(scene.output.frames, 1)
        bar = Progress(scene.time.end_time, label=scene.name, enabled=opt["progress"] and rank == 0)

        def record() -> dict[str, float]:
            t0 = time.perf_counter()
            t_run = sim.time - self.t_release
            extra = model.record()
            row: dict[str, float] = {}
            if rank == 0:
                row = recorder.record_state(t_run, sim.state, step=sim.n_steps, contacts=sim.contacts(),
                                            E_el=sim.elastic_energy(),
                                            wall_s=self._wall(), **extra)
            if comm.size > 1:
                row = comm.bcast(row, root=0)
            rows.append(row)
            if t_run >= loop.next_frame - 1e-12 * t_unit:
                if rank == 0:
                    writer.write_state(t_run, sim.state)
                model.write(t_run)
                loop.next_frame += frame_every
            while loop.snaps and row["t_star"] >= loop.snaps[0] - 1e-9:
                snap = model.snapshot(loop.snaps.pop(0))
                if snap is not None:
                    loop.snapshots.append(snap)
            loop.t_output += time.perf_counter() - t0
            return row

        def checkpoint() -> None:
            with collective(comm, "writing a checkpoint"):
                fluid_state = model.state_dict()
                # the distributed DEM gathers its grains on rank 0 by global id (every rank takes part)
                dem_state = (sim.state_dict() if rank == 0 or getattr(sim, "collective_state", False)
                             else None)
                if rank == 0:
                    driver_state = {
                        "t_release": self.t_release, "steps": loop.steps, "next_frame": loop.next_frame,
                        "snaps": loop.snaps, "t_output": loop.t_output, "rows": rows,
                        "warnings": self.warnings.items, "frames": writer.frames, "E_p0": recorder.E_p0,
                        "next_checkpoint": self.next_checkpoint, "wall_time_s": self._wall(),
                        "n_ranks": comm.size, "options": _stored_options(opt)}
                    texts = {}
                    for key, path in (("timeseries", recorder.path), ("profiles", recorder.profile_path)):
                        with open(path, newline="") as fh:      # the csv module's own line ends
                            texts[key] = fh.read()
                    write_checkpoint(self.folder.path, driver_state, texts, dem_state, fluid_state,
                                     loop.snapshots)

        if not status.startswith("unstable"):
            status = self._march(model, record, checkpoint, rows, loop, bar, steps_per_record)
        bar.close(rows[-1]["t_star"] if rows else 0.0)
        if rank == 0:
            recorder.close()
            writer.write_state(sim.time - self.t_release, sim.state)
        return self._finish(setup, model, rows, loop, status)

    def _stop_before_start(self) -> None:
        """Raise `Interrupted` (on every rank) if a signal came before the gate opened."""
        signum = self._stop_requested()
        if signum:
            raise Interrupted(f"interrupted by {signal.Signals(signum).name} before the collapse started "
                              "(nothing to resume)", signum)

    def _stop_requested(self) -> int:
        """The signal that asks the run to stop (0 if none), agreed by every rank."""
        signum = self.requests[0] if self.requests else 0
        if self.comm.size > 1:
            signum = self.comm.allreduce(signum, op=_mpi_max())
        return int(signum)

    def _march(self, model: FluidModel, record, checkpoint, rows, loop: LoopState, bar,
               steps_per_record: int) -> str:
        """Record and advance until at rest, ``time.end_time`` or ``max_steps`` steps; return the status.

        At rest: t√(g/H_i) ≥ 2, the front moved < 0.1 d over the last time unit and E_k/E_p⁰ <
        ``time.rest_energy``. An instability (at the first step too) ends the loop with its message. A
        checkpoint is written at the first record at or after each multiple of ``checkpoint_every``, and
        when a signal asks the run to stop (then `Interrupted` is raised).
        """
        sim = self.sim
        every = self.options.get("checkpoint_every")
        try:
            if self.ckpt is None:
                record()
            else:
                # a checkpoint written at the run's last record (e.g. a signal then) ends here too
                ended = self._end_status(model, rows, loop)
                if ended:
                    return ended
            self.phase[0] = "loop"
            record_dt = RECORD_INTERVAL * self.scene.si().time_unit
            while True:
                inject_fault("loop", self.rank)
                if _adaptive(model):
                    # the adaptive fluid step lands on every record time t_release + k·0.05 √(H_i/g)
                    k = math.floor((sim.time - self.t_release) / record_dt + 1e-6) + 1
                    loop.steps += model.advance_to(self.t_release + k * record_dt)
                else:
                    model.advance(steps_per_record)
                    loop.steps += steps_per_record
                row = record()
                if not math.isfinite(row["E_k"]):
                    raise SimulationUnstable(f"kinetic energy is {row['E_k']} at t = {sim.time:.4g} s")
                t_star = row["t_star"]
                bar.update(t_star, sim.n_steps)
                signum = self._stop_requested()
                if signum and not model.can_checkpoint:
                    raise Interrupted(f"stopped by {signal.Signals(signum).name} at t sqrt(g/H_i) = "
                                      f"{t_star:.4g}; no checkpoint ({model.name} runs cannot be resumed "
                                      "yet)", signum)
                if signum or t_star >= self.next_checkpoint - 1e-9:
                    while every is not None and self.next_checkpoint <= t_star + 1e-9:
                        self.next_checkpoint += every
                    checkpoint()
                    if signum:
                        raise Interrupted(
                            f"stopped by {signal.Signals(signum).name} at t sqrt(g/H_i) = {t_star:.4g}; "
                            f"checkpoint written, continue with: vansfem run --resume {self.folder.path}",
                            signum)
                ended = self._end_status(model, rows, loop)
                if ended:
                    return ended
        except Exception as exc:  # noqa: BLE001 — an instability keeps what was written
            if not is_instability(exc):
                raise
            self.log(f"the run went unstable and was stopped; everything written so far is kept: {exc}")
            return f"unstable: {exc}"
        finally:
            self.phase[0] = "finish"

    def _end_status(self, model: FluidModel, rows, loop: LoopState) -> str:
        """The run's status if it ends at the last record ``rows[-1]`` (see `_march`), else ""."""
        scene, d, max_steps = self.scene, self.scene.si().d, self.options["max_steps"]
        row = rows[-1]
        t_star = row["t_star"]
        back = [r for r in rows if r["t_star"] >= t_star - 1.0]
        front_still = (max(r["X_f"] for r in back) - min(r["X_f"] for r in back)) < 0.1 * d
        if t_star >= 2.0 and front_still and row["ek_star"] < scene.time.rest_energy:
            return "at rest"
        if t_star >= scene.time.end_time:
            return f"stopped at t sqrt(g/H_i) = {scene.time.end_time:g} (not at rest)"
        if max_steps is not None and loop.steps >= max_steps:
            kind = "fluid" if model.is_fluid else "DEM"
            return f"stopped after {loop.steps} {kind} steps (not at rest)"
        return ""

    def _finish(self, setup: CollapseSetup, model: FluidModel, rows, loop: LoopState,
                status: str) -> dict[str, Any]:
        scene, si, sim, comm, rank = self.scene, setup.si, self.sim, self.comm, self.rank
        series, runout, T95 = collapse_numbers(rows, si.L_i, si.time_unit)
        timings = {"output": loop.t_output, **model.timings()}
        model.finish()
        extra = model.summary()
        if model.name == "vans":
            n_above = extra["cells_above_phi_max"]["count"]
            if n_above:
                c = extra["cells_above_phi_max"]
                warnings.warn(f"the projected solid fraction exceeded phi_max = {extra['phi_max']} in up to "
                              f"{n_above} cells (peak {c['phi_peak']:.4f} at {c['where']}, t sqrt(g/H_i) = "
                              f"{c['t_star']:.3g})", RuntimeWarning, stacklevel=1)
            if "mass_residual" in series:
                # the fluid volume balance: the largest relative volume lost in one step
                extra["max_mass_residual"] = float(np.abs(series["mass_residual"]).max())
        wall = self._wall()
        summary: dict[str, Any] = {
            "scene": scene.name,
            "fluid_model": model.name,
            "status": status,
            "runout": runout,
            "T95": T95,
            "n_particles": setup.n_particles,
            "n_ranks": comm.size,
            "wall_time_s": wall,
            "phi_i": setup.column.phi,
            "coordination_i": setup.column.coordination,
            "t_end_star": float(series["t_star"][-1]) if rows else float("nan"),
            "n_dem_steps": sim.n_steps,
            "dt_dem": sim.dt,
            "k_n": setup.contact.stiffness_normal,
            "code_version": code_version(),
            "timings_s": timings,
        }
        if model.is_fluid:
            summary["fluid_steps"] = loop.steps
        if getattr(scene.fluid, "auto_choice", None) is not None:
            summary["fluid_auto"] = scene.fluid.auto_choice     # what fluid.model = "auto" chose, and why
        summary.update(extra)
        if setup.cut:
            summary.update(cut=True, phi_i_parent=setup.column.phi, phi_i_whole_column=setup.phi_whole_column,
                           parent_column_length=setup.parent_length)
        summary["final_positions_sum"] = float(np.sum(sim.state.x))
        summary["warnings"] = self.warnings.items
        summary["si"] = si.as_dict()
        self.log(f"runout (X_f - L_i)/L_i = {runout:.3f}, T95 sqrt(g/H_i) = {T95:.3f} ({status}), "
                 f"{wall:.1f} s on {comm.size} rank(s)"
                 + (f", {loop.steps} fluid steps" if model.is_fluid else ""))
        with collective(comm, "writing the results"):
            inject_fault("finish", rank)
            if rank == 0:
                self._write_results(setup, model, series, loop, summary, status)
        return summary

    def _write_results(self, setup: CollapseSetup, model: FluidModel, series, loop: LoopState,
                       summary: dict[str, Any], status: str) -> None:
        scene, si, path = self.scene, setup.si, self.folder.path
        geo = scene.geometry
        title = (f"{scene.name}" + (f" ({model.name})" if setup.cut else "")
                 + f": a = {geo.aspect_ratio}, L_i/d = {geo.column_length:g}, L_z/d = {geo.depth:g}, "
                 + (f"N = {setup.n_particles}" if setup.cut else f"phi_i = {setup.column.phi:.3f}"))
        profile_path = path / "timeseries_profiles.csv"
        profiles = load_profiles(profile_path) if len(series.get("t", ())) >= 2 else None
        collapse_figure(series, setup.geometry, path / "collapse.png", profiles=profiles, title=title)
        pressure_snapshots_figure(loop.snapshots, path / "pressure_snapshots.png", profiles, si.L_i, si.H_i)
        np.save(path / "final_positions.npy", self.sim.state.x)
        # the summary last, then the marker: a folder with summary.json has ended
        self.folder.write_json("summary.json", summary)
        self.folder.status(summary_status(status))


def run(scene: Scene | None, out: str | Path | None = None, *, progress: bool = True,
        cache: bool | str = True, snapshot_times: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0),
        fluid_model: str | None = None, max_steps: int | None = None, warmup_steps: int = 10, log=None,
        comm: Any = None, checkpoint_every: float | None = None,
        resume: str | Path | None = None) -> dict[str, Any]:
    """Run the collapse of ``scene`` to rest (or ``time.end_time``, or ``max_steps``); return the summary.

    Args:
        scene: the validated scene (dry, VANS or IBM; a column below the preparation's minimum is cut);
            None with ``resume``.
        out: output folder (default ``scene.output.folder``).
        progress: print a progress line (rank 0).
        cache: the column cache (see :func:`dem.packing.prepare_column`).
        snapshot_times: t√(g/H_i) of the p̃/velocity snapshots (figure 8; fluid runs).
        fluid_model: "none", "vans" or "ibm" (default: the scene's; another is refused by name).
        max_steps: stop after this many steps (fluid steps; DEM steps when dry), status "stopped …".
        warmup_steps: IBM: at most this many fluid steps with the gate closed before t = 0, stopping once
            the hydrodynamic force on the grains is their buoyancy to 1 %.
        log: a print-like callable (default: print on rank 0).
        comm: the MPI communicator (default COMM_WORLD; mpi4py only, no dolfinx).
        checkpoint_every: write ``checkpoint.npz`` every this many √(H_i/g) of simulated time, (0, inf);
            None: only on SIGINT/SIGTERM (`vansfem.runs.checkpoint`).
        resume: a run folder with a checkpoint: continue that run (its scene.toml, its options; the
            other arguments but ``progress``, ``cache``, ``log`` and ``comm`` are ignored).

    Raises:
        RunError: on every rank, with a one-line message, when the output folder cannot be written, the
            column cannot be prepared or the checkpoint to resume cannot be read.
        vansfem.runs.checkpoint.Interrupted: SIGINT or SIGTERM stopped the run (after a checkpoint, if
            the collapse had started).
    """
    comm = _world() if comm is None else comm
    rank = comm.rank
    log = _rank0_log(rank) if log is None else log
    ckpt = None
    if resume is not None:
        folder = RunFolder(resume, rank)
        # each rank reads its own part (and rank 0 the distributed DEM's grains)
        ckpt = read_checkpoint(resume, rank=rank)
        try:
            scene = load_scene(folder.path / "scene.toml")
        except SceneError as err:
            raise RunError(f"cannot resume {str(folder.path)!r}: {err}") from err
        stored = ckpt["driver"]["options"]
        snapshot_times, fluid_model = tuple(stored["snapshot_times"]), stored["fluid_model"]
        max_steps, warmup_steps = stored["max_steps"], stored["warmup_steps"]
        checkpoint_every = stored["checkpoint_every"]
        n_saved = int(ckpt["driver"]["n_ranks"])
        if n_saved != comm.size:
            raise RunError(f"the checkpoint in {str(folder.path)!r} was written on {n_saved} rank(s), this "
                           f"run has {comm.size}: resume it on as many (mpiexec -n {n_saved})")
    elif scene is None:
        raise ValueError("scene = None: allowed a Scene, or resume = a run folder")
    own = fluid_model_name(scene)
    if fluid_model is not None and fluid_model != own:
        raise ValueError(f"fluid_model = {fluid_model!r} is out of range for fluid.model = "
                         f"{scene.fluid.model!r}: allowed {own!r}")
    if checkpoint_every is not None:
        if not (isinstance(checkpoint_every, (int, float)) and math.isfinite(checkpoint_every)
                and checkpoint_every > 0):
            raise ValueError(f"checkpoint_every = {checkpoint_every!r} is out of range: allowed (0, inf) "
                             "(in sqrt(H_i/g))")
        checkpoint_every = float(checkpoint_every)
    if checkpoint_every is not None or resume is not None:
        if not hasattr(Simulation, "state_dict"):
            raise RunError("checkpoints need dem.simulation.Simulation.state_dict, which this DEM lacks")
    if resume is None:
        folder = RunFolder(scene.output.folder if out is None else out, rank)
    options = {"progress": progress, "cache": cache, "snapshot_times": tuple(snapshot_times),
               "fluid_model": fluid_model, "max_steps": max_steps, "warmup_steps": warmup_steps,
               "checkpoint_every": checkpoint_every}
    with abort_on_error(comm):
        with collective(comm, "output folder"):
            inject_fault("start", rank)
            folder.start(resume=resume is not None)
        return _Run(scene, folder, comm, log, options, ckpt).execute()
