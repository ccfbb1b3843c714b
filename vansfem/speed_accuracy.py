"""The speed–accuracy study: one scene run at several numerical settings, each timed and compared.

``speed_accuracy(scene, vary={...}, out=..., reference=...)`` runs the scene once per setting through the
one collapse driver (`vansfem.runs.driver.run`), each in its own folder ``out/<label>/`` (the run's files,
``setting.toml`` and ``cost.json``), and tabulates per setting

- the cost: wall time [s] (the driver's), core-seconds = wall × ranks, the CPU time of the run (user +
  system, summed over the ranks: on a shared, loaded machine steadier than the wall time), peak resident
  memory [MB] summed over the ranks (``resource.getrusage`` max RSS; in one process that is the
  process's high-water mark so far, so give ``isolate=True`` for a per-setting peak), and the 1-min
  load average before and after the run;
- the errors against the reference run: the RMS gap of X_f(t) and of Y_g(t) in d (both interpolated
  onto the reference's record times common to the two runs), and the differences of the runout
  (X_f − L_i)/L_i, of T95·√(g/H_i) and of the E_k peak (relative, E_k/E_p⁰ at its maximum); and, where
  both runs wrote the hydrodynamic force on each grain (the fluid runs' ``hydro_forces/``), the drag
  error `drag_error`: the RMS over grains and record times of |F_i − F_i,ref| over the RMS of |F_i,ref|;

and writes ``speed_accuracy.csv``, ``speed_accuracy.md`` and ``speed_accuracy.png`` (the X_f error
against the core-seconds, the non-dominated settings marked: no other setting is both cheaper and more
accurate). A second call with the same ``out`` resumes: a setting whose folder holds the same scene and
a summary.json of a run that ended (finished, or unstable: a result too) is read, not run again; a
half-finished one (no summary.json, or ``failed``/``interrupted``) is run again. docs/speed_accuracy.md
gives the measured trade and the commands.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import resource
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from vansfem.runs.outputs import HydroForces

__all__ = ["COLUMN_KEYS", "COSTS", "ERRORS", "FINER", "SA_COLUMNS", "SpeedAccuracy", "drag_error",
           "pareto_front", "series_gap", "speed_accuracy", "study_settings"]

FINER: dict[str, int] = {"fluid.cell_size": -1, "fluid.cell_depth": -1, "time.fluid_step": -1,
                         "contact.dt_safety": +1, "contact.max_overlap": -1}
"""Keys with a known direction of accuracy: −1 smaller is finer, +1 larger is finer. The default
reference is the setting with every such varied key at its finest value."""

SA_COLUMNS = ("label", "changes", "status", "wall_s", "ranks", "core_s", "cpu_s", "peak_rss_MB", "load_start",
              "load_end", "fluid_steps",
              "dem_steps", "runout", "T95", "ek_peak", "xf_rms_d", "yg_rms_d", "runout_err", "T95_err",
              "ek_peak_err", "drag_err", "pareto")
"""The columns of speed_accuracy.csv, in order."""

ERRORS = {"xf_rms_d": "RMS gap of X_f(t) to the reference [d]",
          "yg_rms_d": "RMS gap of Y_g(t) to the reference [d]",
          "runout_err": "|runout - reference runout|", "T95_err": "|T95 - reference T95| [sqrt(H_i/g)]",
          "ek_peak_err": "|E_k peak / reference E_k peak - 1|",
          "drag_err": "RMS |F_i - F_i,ref| / RMS |F_i,ref| (hydrodynamic force per grain)"}
"""The error columns a Pareto set may be built on (``error=``), with the plot's axis label."""

COSTS = {"core_s": "cost [core-seconds: wall x ranks]",
         "cpu_s": "cost [CPU-seconds: user + system, all ranks]"}
"""The cost columns a Pareto set may be built on (``cost=``), with the plot's axis label."""

COLUMN_KEYS = ("particles.", "geometry.")
"""A setting that changes a key of these sections runs another column (other grains): its drag error is
left blank rather than compared grain by grain."""

SAME_COLUMN_TOLERANCE = 0.25
"""Largest displacement [d] between two runs' grains at the release for them to be the same column: the
same cached column moves ≪ 0.1 d before the release (the IBM warm-up), another column by ~d."""

ENDED = ("at rest", "stopped", "unstable")
"""Summary statuses of a run that ended with a result (a resumed study does not run it again)."""


def pareto_front(cost: Sequence[float], error: Sequence[float]) -> list[bool]:
    """Which points are non-dominated: no other point has cost ≤ and error ≤, one of them strictly.

    A point with a NaN cost or error is never on the front (and dominates nothing).
    """
    c = np.asarray(cost, dtype=float)
    e = np.asarray(error, dtype=float)
    ok = np.isfinite(c) & np.isfinite(e)
    front = []
    for i in range(c.size):
        if not ok[i]:
            front.append(False)
            continue
        dominated = ok & (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        front.append(not bool(dominated.any()))
    return front


def series_gap(t: np.ndarray, x: np.ndarray, t_ref: np.ndarray, x_ref: np.ndarray) -> float:
    """RMS of x(t) − x_ref(t) over the reference's times inside both runs (x linearly interpolated).

    NaN when the two runs share no record time or a value is not finite.
    """
    t, x, t_ref, x_ref = (np.asarray(a, dtype=float) for a in (t, x, t_ref, x_ref))
    if t.size == 0 or t_ref.size == 0:
        return math.nan
    keep = (t_ref >= max(t[0], t_ref[0])) & (t_ref <= min(t[-1], t_ref[-1]))
    if not keep.any():
        return math.nan
    gap = np.interp(t_ref[keep], t, x) - x_ref[keep]
    return float(np.sqrt(np.mean(gap**2)))


def drag_error(folder: str | Path, reference: str | Path, d: float | None = None,
               reference_forces: HydroForces | None = None) -> float | None:
    """The drag error of a run against a reference run: RMS_{i,k} |F_i − F_i,ref| / RMS_{i,k} |F_i,ref|.

    F_i(t_k) is the hydrodynamic force on grain i [N] written by the fluid model at each record
    (`vansfem.runs.outputs.read_hydro_forces`); the RMS runs over every grain i and the reference's record
    times t_k inside both runs, the run's force linearly interpolated in time per grain onto them. Both
    runs must hold the same grains (the same cached column: the same ids, and with ``d`` the same
    positions at the release to `SAME_COLUMN_TOLERANCE` d).

    Args:
        folder: the run folder.
        reference: the reference's run folder.
        d: the grain diameter [m], for the check of the positions (None: ids only).
        reference_forces: the reference's `read_hydro_forces` when already read (a study compares every
            setting with one reference), None: read from ``reference``.

    Returns:
        The relative error [-]; None if either run wrote no forces (a dry run) or they share no record time.

    Raises:
        ValueError: the two runs' grains differ (naming both folders, the counts or the displacement).
    """
    from vansfem.runs.outputs import read_hydro_forces

    run = read_hydro_forces(folder)
    ref = read_hydro_forces(reference) if reference_forces is None else reference_forces
    if run is None or ref is None:
        return None
    if not np.array_equal(run.ids, ref.ids):
        raise ValueError(f"the grains of {str(folder)!r} ({run.ids.size}) are not those of the reference "
                         f"{str(reference)!r} ({ref.ids.size}): the drag error compares grain by grain, so "
                         "both runs must start from the same cached column")
    if d is not None:
        moved = float(np.max(np.linalg.norm(run.x0 - ref.x0, axis=1), initial=0.0)) / d
        if moved > SAME_COLUMN_TOLERANCE:
            raise ValueError(f"the grains of {str(folder)!r} start up to {moved:.3g} d from those of the "
                             f"reference {str(reference)!r} (allowed {SAME_COLUMN_TOLERANCE} d): not the "
                             "same column, so the drag error cannot compare them grain by grain")
    t, t_ref = run.t_star, ref.t_star
    keep = (t_ref >= max(t[0], t_ref[0]) - 1e-12) & (t_ref <= min(t[-1], t_ref[-1]) + 1e-12)
    if not keep.any():
        return None
    tk = t_ref[keep]
    # per grain, linear in time between the run's bracketing records (one record: that record)
    hi = np.clip(np.searchsorted(t, tk), 1, t.size - 1) if t.size > 1 else np.zeros(tk.size, dtype=int)
    lo = np.maximum(hi - 1, 0)
    span = t[hi] - t[lo]
    w = np.divide(tk - t[lo], span, out=np.zeros_like(tk), where=span > 0)[:, None, None]
    F = (1.0 - w) * run.F[lo] + w * run.F[hi]
    F_ref = ref.F[keep]
    scale = float(np.sqrt(np.mean(np.sum(F_ref**2, axis=2))))
    if not scale > 0:
        return None
    return float(np.sqrt(np.mean(np.sum((F - F_ref) ** 2, axis=2)))) / scale


def _label(changes: Mapping[str, Any]) -> str:
    if "label" in changes:
        return str(changes["label"])
    if not changes:
        return "base"
    return ", ".join(f"{k}={v}" for k, v in changes.items())


def _sectioned(changes: Mapping[str, Any]) -> dict[str, Any]:
    """Changes with every key as ``section.key`` (a bare key is a key of the fluid section)."""
    return {(k if "." in k or k == "label" else f"fluid.{k}"): v for k, v in changes.items()}


def study_settings(vary: Mapping[str, Sequence[Any]] | Sequence[str | Mapping[str, Any]],
                   grid: bool = False) -> list[dict[str, Any]]:
    """The settings of a study, each a dict of scene changes (and an optional ``label``).

    Args:
        vary: either axes, ``{"fluid.cell_size": [0.5, 1, 2], ...}``, or a list of settings (each a
            ``"key=value,..."`` string or a mapping, `vansfem.study.parse_closure`).
        grid: with axes: every combination (Cartesian product); otherwise one axis at a time around
            the base scene, which is the first setting (``{}``, label ``base``).

    Raises:
        ValueError: an empty axis or study, or a malformed setting, naming it.
    """
    from vansfem.study import parse_closure

    if isinstance(vary, Mapping):
        if not vary:
            raise ValueError("vary = {}: give at least one key with its values")
        axes = {}
        for key, values in vary.items():
            vals = list(values) if isinstance(values, (list, tuple)) else [values]
            if not vals:
                raise ValueError(f"vary[{key!r}] = []: give at least one value")
            axes[_sectioned({key: 0}).popitem()[0]] = vals
        if grid:
            return [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*axes.values())]
        return [{}] + [{key: v} for key, vals in axes.items() for v in vals]
    if not vary:
        raise ValueError("vary = []: give at least one setting")
    return [_sectioned(parse_closure(s)) if s else {} for s in vary]


def _finest(settings: list[dict[str, Any]]) -> dict[str, Any]:
    """Every varied key of `FINER` at its finest value (the default reference)."""
    best: dict[str, Any] = {}
    for s in settings:
        for k, v in s.items():
            if k in FINER and isinstance(v, (int, float)) and not isinstance(v, bool):
                if k not in best or FINER[k] * (v - best[k]) > 0:
                    best[k] = v
    return best


@dataclass
class SpeedAccuracy:
    """The result of `speed_accuracy`.

    Attributes:
        rows: one dict per setting, with the keys of `SA_COLUMNS`.
        reference: the label of the reference setting.
        ran: the labels run by this call (the others were read from their folders).
        error: the error column of the Pareto set (`ERRORS`).
        cost: the cost column of the Pareto set (`COSTS`).
        files: the CSV, Markdown and plot written.
    """

    rows: list[dict[str, Any]]
    reference: str
    ran: list[str] = field(default_factory=list)
    error: str = "xf_rms_d"
    cost: str = "core_s"
    files: list[Path] = field(default_factory=list)

    def to_markdown(self) -> str:
        """The table as GitHub Markdown (★: on the Pareto front of the error against core-seconds)."""
        head = ["setting", "status", "wall [s]", "core-s", "CPU-s", "load", "peak RSS [MB]", "fluid steps",
                "(X_f − L_i)/L_i", "T95 √(g/H_i)", "X_f RMS gap [d]", "Y_g RMS gap [d]", "Δ runout",
                "Δ T95", "Δ E_k peak [rel]", "drag error [rel]", "front"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

        def f(v: Any, fmt: str) -> str:
            return "" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

        for r in self.rows:
            name = r["label"] + (" (reference)" if r["label"] == self.reference else "")
            load = (f"{r['load_start']:.1f}–{r['load_end']:.1f}" if "load_start" in r else "")
            cells = [name, r["status"], f(r["wall_s"], ".1f"), f(r["core_s"], ".1f"),
                     f(r.get("cpu_s"), ".1f"), load, f(r["peak_rss_MB"], ".0f"),
                     str(r.get("fluid_steps", "")), f(r["runout"], ".4f"), f(r["T95"], ".3f"),
                     f(r["xf_rms_d"], ".3f"), f(r["yg_rms_d"], ".4f"), f(r["runout_err"], "+.4f"),
                     f(r["T95_err"], "+.3f"), f(r["ek_peak_err"], "+.3f"), f(r.get("drag_err"), ".4f"),
                     "★" if r["pareto"] else ""]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"


def _comm() -> Any:
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover
        return None
    return MPI.COMM_WORLD


def _peak_rss_mb(comm: Any) -> float:
    """Max RSS of this process [MB] (Linux: ru_maxrss in KiB), summed over the ranks."""
    mine = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return float(comm.allreduce(mine)) if comm is not None and comm.size > 1 else mine


def _cpu_s() -> float:
    """CPU time of this process so far, user + system [s] (on a loaded machine steadier than wall)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _ended(folder: Path, scene_text: str) -> bool:
    """Whether ``folder`` holds a run of this very scene that ended (summary.json, cost.json)."""
    try:
        if (folder / "setting.toml").read_text() != scene_text:
            return False
        status = json.loads((folder / "summary.json").read_text()).get("status", "")
        json.loads((folder / "cost.json").read_text())
    except (OSError, ValueError):
        return False
    return status.startswith(ENDED)


def run_setting(scene: Any, folder: str | Path, run: Callable[..., dict[str, Any]] | None = None,
                comm: Any = None, **run_options: Any) -> dict[str, Any]:
    """Run one setting in this process through the driver and write its ``cost.json``; return the summary.

    Args:
        scene: the setting's scene.
        folder: its run folder.
        run: the runner (default `vansfem.runs.driver.run`).
        comm: the MPI communicator (default COMM_WORLD).
        **run_options: passed to the runner (default ``progress=False``).
    """
    from vansfem.runs.outputs import atomic_write_text

    if run is None:
        from vansfem.runs.driver import run
    comm = _comm() if comm is None else comm
    folder = Path(folder)
    run_options.setdefault("progress", False)
    load0 = os.getloadavg()[0]
    cpu0 = _cpu_s()
    summary = run(scene, folder, **run_options)
    ranks = 1 if comm is None else comm.size
    cpu = _cpu_s() - cpu0
    cpu = float(comm.allreduce(cpu)) if comm is not None and comm.size > 1 else cpu
    rss = _peak_rss_mb(comm)
    wall = float(summary.get("wall_time_s", math.nan))
    if comm is None or comm.rank == 0:
        # the machine's 1-min load average before and after: wall times on a shared machine need it
        cost = {"wall_s": wall, "ranks": ranks, "core_s": wall * ranks, "cpu_s": cpu, "peak_rss_MB": rss,
                "load_start": load0, "load_end": os.getloadavg()[0]}
        atomic_write_text(folder / "cost.json", json.dumps(cost, indent=2) + "\n")
    return summary


def _run_isolated(folder: Path, ranks: int) -> None:
    """Run ``folder/setting.toml`` in a fresh process (``mpiexec -n ranks`` when ranks > 1)."""
    cmd = [sys.executable, "-m", "vansfem.speed_accuracy", str(folder)]
    if ranks > 1:
        mpiexec = Path(sys.executable).parent / "mpiexec"
        cmd = [str(mpiexec) if mpiexec.exists() else "mpiexec", "-n", str(ranks)] + cmd
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 and not (folder / "summary.json").exists():
        raise RuntimeError(f"the run of {str(folder)!r} failed (exit {proc.returncode}): "
                           f"{proc.stderr.strip().splitlines()[-1:] or ''}")


def _measures(folder: Path, d: float) -> dict[str, Any]:
    """The results of one run folder: summary numbers, cost and the series in d."""
    from dem.diagnostics import load_timeseries

    summary = json.loads((folder / "summary.json").read_text())
    cost = json.loads((folder / "cost.json").read_text())
    out: dict[str, Any] = {"status": summary.get("status", ""), **cost,
                           "fluid_steps": summary.get("fluid_steps", ""),
                           "dem_steps": summary.get("n_dem_steps", ""),
                           "runout": float(summary.get("runout", math.nan)),
                           "T95": float(summary.get("T95", math.nan))}
    try:
        ts = load_timeseries(folder / "timeseries.csv")
    except (OSError, ValueError, KeyError):
        ts = {}
    if ts and len(ts.get("t_star", ())):
        out["series"] = (ts["t_star"], ts["X_f"] / d, ts["Y_g"] / d)
        out["ek_peak"] = float(np.max(ts["ek_star"]))
    else:
        out["series"] = (np.zeros(0),) * 3
        out["ek_peak"] = math.nan
    return out


def speed_accuracy(scene: Any, vary: Mapping[str, Sequence[Any]] | Sequence[str | Mapping[str, Any]],
                   out: str | Path, *, reference: str | Mapping[str, Any] | None = None, grid: bool = False,
                   isolate: bool = False, ranks: int = 1, error: str = "xf_rms_d", cost: str = "core_s",
                   run: Callable[..., dict[str, Any]] | None = None, **run_options: Any) -> SpeedAccuracy:
    """Run ``scene`` at each setting, time it, compare it with the reference; write the table and plot.

    Every setting (and the reference) is validated by the scene's own validator before the first run.

    Args:
        scene: the base scene (any fluid model the driver runs).
        vary: axes ``{"fluid.cell_size": [0.5, 1, 2], "time.fluid_step": [...]}`` (one at a time
            around the base scene, or every combination with ``grid``) or a list of settings
            (`study_settings`); a bare key is a key of the fluid section.
        out: the study folder: ``out/<label>/`` per setting, the table and plot in ``out``.
        reference: the setting the errors are measured against: a setting's label, or a mapping (or
            ``"key=value,..."`` string) of changes, run too if it is not one of the settings; None:
            every varied key of `FINER` at its finest value (the base scene if none is varied).
        grid: every combination of the axes instead of one axis at a time.
        isolate: run each setting in a fresh process (``mpiexec -n ranks``), so that its peak memory
            is its own; otherwise in this process (on its communicator's ranks).
        ranks: ranks of an isolated run, [1, 1024].
        error: the error of the Pareto set and plot, one of `ERRORS` (its absolute value), against the
            cost.
        cost: the cost of the Pareto set and plot, one of `COSTS` (a setting without it is off the set).
        run: the in-process runner (default `vansfem.runs.driver.run`; tests pass a counting one).
        **run_options: passed to the runner (default ``progress=False``).

    Returns:
        The `SpeedAccuracy` table (on every rank; rank 0 writes the files).

    Raises:
        ValueError: no settings, duplicate labels, an unknown reference label, ``ranks`` out of range,
            ``isolate`` under MPI; `vansfem.runs.scene.SceneError`: a setting the validator refuses.
    """
    from vansfem.study import _apply, _slug, parse_closure

    if error not in ERRORS:
        raise ValueError(f"error = {error!r} is not one of the choices: allowed {sorted(ERRORS)}")
    if cost not in COSTS:
        raise ValueError(f"cost = {cost!r} is not one of the choices: allowed {sorted(COSTS)}")
    if not (isinstance(ranks, int) and 1 <= ranks <= 1024):
        raise ValueError(f"ranks = {ranks!r} is out of range: allowed an integer in [1, 1024]")
    comm = _comm()
    size = 1 if comm is None else comm.size
    rank = 0 if comm is None else comm.rank
    if isolate and size > 1:
        raise ValueError("isolate = True under mpiexec: run the study on one rank, it starts each "
                         f"setting with mpiexec -n ranks (ranks = {ranks})")
    settings = study_settings(vary, grid)
    labels = [_label(s) for s in settings]
    if isinstance(reference, str) and reference in labels:
        ref_label = reference
    else:
        if reference is None:
            ref = _finest(settings)
        elif isinstance(reference, str) and "=" not in reference:
            raise ValueError(f"reference = {reference!r} is not a setting: allowed one of {labels}, or "
                             "changes 'key=value,...'")
        else:
            ref = _sectioned(parse_closure(reference))
        ref_changes = {k: v for k, v in ref.items() if k != "label"}
        match = [lab for s, lab in zip(settings, labels, strict=True)
                 if {k: v for k, v in s.items() if k != "label"} == ref_changes]
        if match:
            ref_label = match[0]
        else:
            ref_label = str(ref.get("label", "reference"))
            settings.append(ref)
            labels.append(ref_label)
    if len(set(labels)) != len(labels):
        raise ValueError(f"setting labels {labels} are not distinct: give each setting a label")
    scenes = [_apply(scene, s) for s in settings]            # validated, all of them, before any run
    out = Path(out)
    texts = [sc.to_toml() for sc in scenes]
    folders = [out / _slug(lab) for lab in labels]
    todo = [not _ended(f, t) for f, t in zip(folders, texts, strict=True)] if rank == 0 else None
    if size > 1:
        todo = comm.bcast(todo, root=0)
    ran = []
    first = labels.index(ref_label)                           # the reference first: every error needs it
    for i in [first] + [i for i in range(len(labels)) if i != first]:
        label, sc, text, folder = labels[i], scenes[i], texts[i], folders[i]
        if not todo[i]:
            continue
        if rank == 0:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "cost.json").unlink(missing_ok=True)
            (folder / "setting.toml").write_text(text)
        if size > 1:
            comm.barrier()
        if isolate:
            _run_isolated(folder, ranks)
        else:
            run_setting(sc, folder, run=run, comm=comm, **run_options)
        ran.append(label)
    rows: list[dict[str, Any]] = []
    table = SpeedAccuracy(rows, ref_label, ran, error=error, cost=cost,
                          files=[out / f"speed_accuracy.{ext}" for ext in ("csv", "md", "png")])
    if rank == 0:
        d = scene.si().d
        found = {lab: _measures(f, d) for lab, f in zip(labels, folders, strict=True)}
        refm = found[ref_label]
        t_r, x_r, y_r = refm["series"]
        from vansfem.runs.outputs import read_hydro_forces

        ref_forces = read_hydro_forces(folders[first])        # once, not once per setting
        for label, setting, folder in zip(labels, settings, folders, strict=True):
            m = found[label]
            t, x, y = m.pop("series")
            row = {"label": label, "changes": {k: v for k, v in setting.items() if k != "label"}, **m,
                   "xf_rms_d": series_gap(t, x, t_r, x_r), "yg_rms_d": series_gap(t, y, t_r, y_r),
                   "runout_err": m["runout"] - refm["runout"], "T95_err": m["T95"] - refm["T95"],
                   "ek_peak_err": m["ek_peak"] / refm["ek_peak"] - 1.0 if refm["ek_peak"] else math.nan,
                   "drag_err": None if _other_column(setting, settings[first]) else
                   drag_error(folder, folders[first], d, reference_forces=ref_forces)}
            rows.append(row)
        front = pareto_front([r.get(cost, math.nan) for r in rows],
                             [math.nan if r[error] is None else abs(r[error]) for r in rows])
        for r, p in zip(rows, front, strict=True):
            r["pareto"] = p
        out.mkdir(parents=True, exist_ok=True)
        _write_csv(table, table.files[0])
        name = getattr(scene, "name", "scene")
        table.files[1].write_text(f"# Speed against accuracy: {name}\n\nReference: {ref_label}\n\n"
                                  + table.to_markdown())
        _plot(table, table.files[2], f"{name}: error against cost")
    if size > 1:
        table.rows = comm.bcast(rows, root=0)
    return table


def _other_column(setting: Mapping[str, Any], reference: Mapping[str, Any]) -> bool:
    """Whether a setting and the reference differ in a key of `COLUMN_KEYS` (they run other grains)."""
    keys = {k for k in (*setting, *reference) if k.startswith(COLUMN_KEYS)}
    return any(setting.get(k) != reference.get(k) for k in keys)


def _write_csv(table: SpeedAccuracy, path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SA_COLUMNS)
        for r in table.rows:
            w.writerow([json.dumps(r["changes"]) if c == "changes" else r.get(c, "") for c in SA_COLUMNS])


def _plot(table: SpeedAccuracy, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    cost = np.array([r.get(table.cost, math.nan) for r in table.rows], dtype=float)
    err = np.abs(np.array([r[table.error] for r in table.rows], dtype=float))
    on = np.array([r["pareto"] for r in table.rows], dtype=bool)
    ax.scatter(cost[~on], err[~on], color="0.5", label="dominated")
    order = np.argsort(cost[on])
    ax.plot(cost[on][order], err[on][order], "o-", color="C3", label="non-dominated (Pareto front)")
    for r, c, e in zip(table.rows, cost, err, strict=True):
        if np.isfinite(c) and np.isfinite(e):
            ax.annotate(r["label"] + (" (ref)" if r["label"] == table.reference else ""), (c, e),
                        fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel(COSTS[table.cost])
    ax.set_ylabel(ERRORS[table.error])
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """``python -m vansfem.speed_accuracy FOLDER``: run FOLDER/setting.toml (an isolated setting)."""
    from vansfem.runs.scene import load_scene

    argv = sys.argv[1:] if argv is None else argv
    folder = Path(argv[0])
    run_setting(load_scene(folder / "setting.toml"), folder)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
