"""Studies: convergence on a sequence of meshes (or time steps), and a scene run with several closures.

``convergence_study(case, levels, ...)`` calls ``case(level)`` → dict with at least the step size
(``"h"`` or ``"dt"``), ``"dofs"`` and the error norms; it times each call, fits the observed order
``np.polyfit(log h, log e, 1)`` per error, and writes ``<name>.csv``, ``<name>.md`` and a log–log
``<name>.png`` (rank 0).

``compare_closures(scene, closures=[...], out=...)`` runs one collapse scene once per closure setting
(changes to the scene's fluid section, e.g. ``{"drag_exponent": 3}`` or ``"viscosity_order=3"``) through
the collapse runner and writes the table of the final state — (X_f − L_i)/L_i, X_f/L_i, (2X_g − L_i)/L_i,
(2Y_g − H_i)/H_i, T95 √(g/H_i), the RMS gap of X_f(t) to the first setting in d, wall time — as
``closures.csv`` and ``closures.md``, and the overlay ``closures.png`` of the runout (X_f(t) − L_i)/L_i
against t √(g/H_i), one curve per setting (docs/closures.md).

``speed_accuracy(scene, vary={...}, out=..., reference=...)`` (`vansfem.speed_accuracy`) runs one scene
at several numerical settings and tabulates cost against error, with the Pareto set
(docs/speed_accuracy.md). ``study_main`` is the command ``vansfem study`` for both.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vansfem.speed_accuracy import speed_accuracy  # the speed–accuracy study (docs/speed_accuracy.md)

__all__ = ["ClosureComparison", "ConvergenceTable", "closures_main", "compare_closures", "convergence_study",
           "observed_rate", "parse_closure", "quick_scene", "speed_accuracy", "study_main"]


def observed_rate(h: Sequence[float], e: Sequence[float]) -> float:
    """Least-squares slope of log e against log h (the observed order of convergence)."""
    h_a, e_a = np.asarray(h, dtype=float), np.asarray(e, dtype=float)
    if h_a.size < 2 or np.any(h_a <= 0) or np.any(e_a <= 0):
        raise ValueError(f"need >= 2 positive (h, e) pairs, got h={h_a.tolist()}, e={e_a.tolist()}")
    return float(np.polyfit(np.log(h_a), np.log(e_a), 1)[0])


@dataclass
class ConvergenceTable:
    """Results of a convergence study.

    Attributes:
        name: study name (file stem).
        x_key: name of the step-size column ("h" or "dt").
        rows: one dict per level (x, dofs, errors, wall_time, …).
        error_keys: the error columns.
        rates: fitted observed order per error.
        pairwise: successive orders log(e_{i+1}/e_i)/log(h_{i+1}/h_i) per error.
        files: paths written.
    """

    name: str
    x_key: str
    rows: list[dict[str, Any]]
    error_keys: list[str]
    rates: dict[str, float]
    pairwise: dict[str, list[float]]
    files: list[Path] = field(default_factory=list)

    def to_markdown(self) -> str:
        """The table as GitHub Markdown (errors, pairwise rates, dofs, wall time) + fitted rates."""
        head = [self.x_key, "dofs"] + [f"{k}" for k in self.error_keys] + [
            f"rate {k}" for k in self.error_keys] + ["wall [s]"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for i, r in enumerate(self.rows):
            rates = ["" if i == 0 else f"{self.pairwise[k][i - 1]:.2f}" for k in self.error_keys]
            cells = [f"{r[self.x_key]:.4g}", f"{r.get('dofs', '')}"] + [
                f"{r[k]:.3e}" for k in self.error_keys] + rates + [f"{r['wall_time']:.2f}"]
            lines.append("| " + " | ".join(cells) + " |")
        fit = ", ".join(f"{k}: {v:.2f}" for k, v in self.rates.items())
        lines.append("")
        lines.append(f"Fitted orders (least squares on log–log): {fit}")
        return "\n".join(lines) + "\n"


def convergence_study(
    case: Callable[[Any], dict[str, Any]],
    levels: Sequence[Any],
    name: str,
    outdir: str | Path | None = None,
    error_keys: Sequence[str] | None = None,
    x_key: str = "h",
    comm: Any = None,
    title: str | None = None,
) -> ConvergenceTable:
    """Run ``case`` on each level and build the convergence table (and files if ``outdir``).

    Args:
        case: callable level → dict with ``x_key``, ``"dofs"`` and error values.
        levels: the levels (e.g. mesh resolutions n, or time steps).
        name: study name (file stem).
        outdir: folder for CSV/Markdown/PNG (None: no files).
        error_keys: error columns (default: keys starting with "L2", "H1" or "err").
        x_key: step-size column, "h" or "dt".
        comm: MPI communicator; only rank 0 writes (default: COMM_WORLD if mpi4py is importable).
        title: plot title.

    Returns:
        The ConvergenceTable.
    """
    rows = []
    for lev in levels:
        t0 = time.perf_counter()
        r = dict(case(lev))
        r.setdefault("wall_time", time.perf_counter() - t0)
        if x_key not in r:
            raise ValueError(f"case({lev!r}) returned no {x_key!r}")
        rows.append(r)
    keys = list(error_keys) if error_keys is not None else [
        k for k in rows[0] if k.startswith(("L2", "H1", "err"))]
    xs = [r[x_key] for r in rows]
    rates = {k: observed_rate(xs, [r[k] for r in rows]) for k in keys}
    pairwise = {
        k: [float(np.log(rows[i + 1][k] / rows[i][k]) / np.log(xs[i + 1] / xs[i]))
            for i in range(len(rows) - 1)] for k in keys}
    table = ConvergenceTable(name, x_key, rows, keys, rates, pairwise)
    if outdir is not None:
        rank = 0
        if comm is None:
            try:
                from mpi4py import MPI

                comm = MPI.COMM_WORLD
            except ImportError:  # pragma: no cover
                comm = None
        if comm is not None:
            rank = comm.rank
        out = Path(outdir)
        table.files = [out / f"{name}.csv", out / f"{name}.md", out / f"{name}.png"]
        if rank == 0:
            out.mkdir(parents=True, exist_ok=True)
            _write_csv(table, table.files[0])
            table.files[1].write_text(f"# {title or name}\n\n" + table.to_markdown())
            _plot(table, table.files[2], title or name)
        if comm is not None:
            comm.barrier()
    return table


def _write_csv(table: ConvergenceTable, path: Path) -> None:
    cols = [table.x_key, "dofs"] + table.error_keys + ["wall_time"]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols + [f"rate_{k}" for k in table.error_keys])
        for i, r in enumerate(table.rows):
            rates = ["" if i == 0 else f"{table.pairwise[k][i - 1]:.4f}" for k in table.error_keys]
            w.writerow([r.get(c, "") for c in cols] + rates)


def _plot(table: ConvergenceTable, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = np.array([r[table.x_key] for r in table.rows], dtype=float)
    fig, ax = plt.subplots(figsize=(5, 4))
    for k in table.error_keys:
        e = np.array([r[k] for r in table.rows], dtype=float)
        ax.loglog(xs, e, "o-", label=f"{k} (order {table.rates[k]:.2f})")
    ax.set_xlabel(table.x_key)
    ax.set_ylabel("error")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# Closure comparison: one scene, several closures
# ---------------------------------------------------------------------------------------------

CLOSURE_COLUMNS = ("label", "changes", "status", "runout", "X_f/L_i", "xg_star", "yg_star", "T95",
                   "front_gap_d", "fluid_steps", "wall_time_s")
"""The columns of the closure table (CSV and Markdown), in order."""


def _parse_value(text: str) -> Any:
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text.strip().strip("'\"")


def parse_closure(spec: str | Mapping[str, Any]) -> dict[str, Any]:
    """One closure setting as a dict of scene changes (and an optional ``label``).

    A string is ``key=value[,key=value...]`` (``"drag_exponent=3"``, ``"viscosity_order=3,label=KD"``,
    ``"drag_law=beetstra,time.fluid_step=0.002"``); a key without a section is a key of the scene's
    fluid section, ``section.key`` names another section. Values are read as bool, int, float or text.

    Raises:
        ValueError: an empty setting or a malformed ``key=value`` pair, naming it.
    """
    if isinstance(spec, Mapping):
        out = dict(spec)
    elif isinstance(spec, str):
        out = {}
        for part in (p for p in spec.split(",") if p.strip()):
            if "=" not in part:
                raise ValueError(f"closure {spec!r}: {part!r} is not key=value")
            k, v = part.split("=", 1)
            out[k.strip()] = _parse_value(v)
    else:
        raise ValueError(f"closure {spec!r}: allowed a 'key=value,...' string or a mapping")
    if not {k for k in out if k != "label"}:
        raise ValueError(f"closure {spec!r}: no scene key to change")
    return out


def _label(changes: Mapping[str, Any]) -> str:
    if "label" in changes:
        return str(changes["label"])
    return ", ".join(f"{k}={v}" for k, v in changes.items())


def _section_keys(scene: Any, section: str) -> list[str]:
    sec = getattr(scene, section, None)
    if sec is None:
        raise ValueError(f"scene section {section!r} does not exist")
    if dataclasses.is_dataclass(sec):
        return [f.name for f in dataclasses.fields(sec)]
    return list(type(sec).model_fields)                 # a pydantic model


def _apply(scene: Any, changes: Mapping[str, Any]) -> Any:
    """The scene with ``changes`` (``key`` of the fluid section or ``section.key``), validated once."""
    by_section: dict[str, dict[str, Any]] = {}
    for key, value in changes.items():
        if key == "label":
            continue
        section, _, name = key.rpartition(".")
        by_section.setdefault(section or "fluid", {})[name] = value
    for section, values in by_section.items():
        known = _section_keys(scene, section)
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(
                f"{', '.join(section + '.' + k for k in unknown)}: the scene has no such key (allowed "
                f"{sorted(known)}); a drag or viscosity law beyond (3.1)/(3.2) needs the scene keys of "
                "docs/closures.md §4")
    if dataclasses.is_dataclass(scene):               # one replace: the scene validates all changes at once
        return dataclasses.replace(scene, **{sec: dataclasses.replace(getattr(scene, sec), **values)
                                             for sec, values in by_section.items()})
    data = scene.model_dump()
    for sec, values in by_section.items():
        data[sec] = {**data[sec], **values}
    return type(scene).model_validate(data)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "closure"


@dataclass
class ClosureComparison:
    """The result of `compare_closures`.

    Attributes:
        rows: one dict per closure setting, with the keys of `CLOSURE_COLUMNS`.
        series: per label, (t √(g/H_i), (X_f − L_i)/L_i) over the run.
        files: the table and figure written (closures.csv, closures.md, closures.png).
    """

    rows: list[dict[str, Any]]
    series: dict[str, tuple[np.ndarray, np.ndarray]]
    files: list[Path] = field(default_factory=list)

    def to_markdown(self) -> str:
        """The table as GitHub Markdown."""
        head = ["closure", "status", "(X_f − L_i)/L_i", "X_f/L_i", "(2X_g − L_i)/L_i", "(2Y_g − H_i)/H_i",
                "T95 √(g/H_i)", "X_f gap [d]", "fluid steps", "wall [s]"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in self.rows:
            cells = [r["label"], r["status"], f"{r['runout']:.4f}", f"{r['X_f/L_i']:.4f}",
                     f"{r['xg_star']:.4f}", f"{r['yg_star']:.4f}", f"{r['T95']:.3f}",
                     f"{r['front_gap_d']:.3f}", f"{r['fluid_steps']}", f"{r['wall_time_s']:.1f}"]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"


def _rank() -> int:
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover
        return 0
    return MPI.COMM_WORLD.rank


def compare_closures(scene: Any, closures: Sequence[str | Mapping[str, Any]], out: str | Path, *,
                     fluid_step: float | None = None, run: Callable[..., dict[str, Any]] | None = None,
                     **run_options: Any) -> ClosureComparison:
    """Run ``scene`` once per closure setting and tabulate the collapse (module docstring).

    Every setting is validated (the scene's own validator) before the first run, so that a bad one is
    refused before anything runs.

    Args:
        scene: the collapse scene (with a VANS fluid).
        closures: the settings, each a ``"key=value,..."`` string or a mapping of scene changes
            (`parse_closure`), e.g. ``[{"drag_exponent": 1}, {"drag_exponent": 3}]``.
        out: folder; each run writes into ``out/<label>/``, the table and figure into ``out``.
        fluid_step: Δt_f √(g/H_i) for every run (None: each setting's own): one step for all compares
            the laws alone.
        run: the runner ``run(scene, folder, **run_options) -> summary`` (default
            `vansfem.runs.collapse.run_collapse`).
        **run_options: passed to the runner (default ``progress=False``).

    Returns:
        The `ClosureComparison` (on every rank; only rank 0 writes the files).

    Raises:
        ValueError: no settings, a duplicate label, an unknown scene key, or a setting the scene's
            validator refuses (its message names the parameter).
    """
    if not closures:
        raise ValueError("closures = []: give at least one closure setting")
    if not getattr(getattr(scene, "fluid", None), "enabled", True) or \
            getattr(scene.fluid, "model", "A") in ("none", "ibm"):
        raise ValueError(f"fluid.model = {scene.fluid.model!r}: compare_closures needs a VANS scene "
                         "('A' or 'B')")
    if fluid_step is not None and not (math.isfinite(fluid_step) and 0 < fluid_step <= 1):
        raise ValueError(f"fluid_step = {fluid_step!r} is out of range: allowed (0, 1] (in sqrt(H_i/g))")
    if run is None:
        from vansfem.runs.collapse import run_collapse as run
    run_options.setdefault("progress", False)
    settings = [parse_closure(c) for c in closures]
    labels = [_label(c) for c in settings]
    if fluid_step is not None:
        settings = [{**c, "time.fluid_step": fluid_step} for c in settings]
    if len(set(labels)) != len(labels):
        raise ValueError(f"closure labels {labels} are not distinct: give each setting a label")
    scenes = [_apply(scene, c) for c in settings]            # validated, all of them, before any run
    out = Path(out)
    rank = _rank()
    rows: list[dict[str, Any]] = []
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    x_f: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for label, setting, sc in zip(labels, settings, scenes, strict=True):
        folder = out / _slug(label)
        t0 = time.perf_counter()
        summary = run(sc, folder, **run_options)
        wall = float(summary.get("wall_time_s", time.perf_counter() - t0))
        row: dict[str, Any] = {"label": label,
                               "changes": {k: v for k, v in setting.items() if k != "label"},
                               "status": summary.get("status", ""),
                               "T95": float(summary.get("T95", math.nan)),
                               "fluid_steps": summary.get("fluid_steps", ""), "wall_time_s": wall}
        if rank == 0:
            from dem.diagnostics import load_timeseries

            ts = load_timeseries(folder / "timeseries.csv")
            si = sc.si()
            row.update(runout=float(ts["runout"][-1]), xg_star=float(ts["xg_star"][-1]),
                       yg_star=float(ts["yg_star"][-1]), **{"X_f/L_i": float(ts["X_f"][-1] / si.L_i)})
            series[label] = (ts["t_star"], ts["runout"])
            x_f[label] = (ts["t_star"], ts["X_f"] / si.d)
        rows.append(row)
    if rank == 0:
        t_ref, x_ref = x_f[labels[0]]
        for row in rows:
            t, x = x_f[row["label"]]
            t_end = min(t[-1], t_ref[-1])
            grid = t_ref[t_ref <= t_end]
            row["front_gap_d"] = float(np.sqrt(np.mean((np.interp(grid, t, x) - x_ref[: grid.size]) ** 2)))
    table = ClosureComparison(rows, series)
    table.files = [out / "closures.csv", out / "closures.md", out / "closures.png"]
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        _write_closure_csv(table, table.files[0])
        name = getattr(scene, "name", "scene")
        table.files[1].write_text(f"# Closure comparison: {name}\n\n" + table.to_markdown())
        _plot_closures(table, table.files[2], f"{name}: runout per closure")
    try:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
        if comm.size > 1:
            table.rows = comm.bcast(table.rows, root=0)
            table.series = comm.bcast(table.series, root=0)
    except ImportError:  # pragma: no cover
        pass
    return table


def _write_closure_csv(table: ClosureComparison, path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CLOSURE_COLUMNS)
        for r in table.rows:
            w.writerow([r["changes"] if c == "changes" else r.get(c, "") for c in CLOSURE_COLUMNS])


def _plot_closures(table: ClosureComparison, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, (t, runout) in table.series.items():
        ax.plot(t, runout, label=label)
    ax.set_xlabel("t sqrt(g/H_i)")
    ax.set_ylabel("(X_f - L_i)/L_i")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def quick_scene(end_time: float = 0.5) -> Any:
    """The quick collapse of the tests: a = 0.5, L_i = 12 d, L_z = 3 d, St = 0.5, r = 1.6, φ_i = 0.58."""
    from vansfem.runs.scene import Scene

    return Scene.from_dict({"name": "quick-collapse",
                            "geometry": {"aspect_ratio": 0.5, "column_length": 12.0, "depth": 3.0},
                            "fluid": {"model": "A", "stokes": 0.5, "density_ratio": 1.6},
                            "time": {"end_time": end_time, "rest_energy": 1e-5}, "output": {"frames": 1}})


def _parse_axis(spec: str) -> tuple[str, list[Any]]:
    """``--vary KEY=V1,V2,...`` as (key, values); values read as bool, int, float or text."""
    if "=" not in spec:
        raise ValueError(f"--vary {spec!r} is not key=value1,value2,...")
    key, values = spec.split("=", 1)
    vals = [_parse_value(v) for v in values.split(",") if v.strip()]
    if not key.strip() or not vals:
        raise ValueError(f"--vary {spec!r}: give a key and at least one value")
    return key.strip(), vals


def study_main(argv: list[str] | None = None) -> int:
    """``vansfem study SCENE.toml|--quick (--vary K=V1,V2 ... | --setting K=V[,K=V] ... | --closure ...)``.

    With ``--vary``/``--setting`` the speed–accuracy study (`speed_accuracy`, docs/speed_accuracy.md);
    with ``--closure`` the closure comparison (`compare_closures`, docs/closures.md). Prints the Markdown
    table (rank 0) and returns 0, or 2 for a refused scene or setting.
    """
    import argparse
    import sys

    parser = argparse.ArgumentParser(
        prog="vansfem study",
        description="run one scene at several settings: the speed-accuracy trade (--vary, --setting; "
                    "docs/speed_accuracy.md) or several closures (--closure; docs/closures.md)")
    parser.add_argument("scene", nargs="?", help="scene TOML file (or --quick)")
    parser.add_argument("--quick", action="store_true", help="the quick collapse of the tests")
    parser.add_argument("--end-time", type=float, default=None,
                        help="t_end sqrt(g/H_i) (default: the scene's)")
    parser.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2",
                        help="speed-accuracy: an axis, e.g. fluid.cell_size=0.5,1,2 (repeat; one axis at a "
                             "time around the scene, or every combination with --grid)")
    parser.add_argument("--setting", action="append", default=[], metavar="K=V[,K=V]",
                        help="speed-accuracy: one setting of several changes, e.g. "
                             "fluid.kernel=cell,fluid.cell_size=4 (repeat; with --vary: added)")
    parser.add_argument("--grid", action="store_true", help="speed-accuracy: every combination of --vary")
    parser.add_argument("--reference", default=None,
                        help="speed-accuracy: the reference, a setting's label or K=V[,K=V] changes "
                             "(default: every varied step at its finest)")
    parser.add_argument("--isolate", action="store_true",
                        help="speed-accuracy: run each setting in a fresh process (its own peak memory)")
    parser.add_argument("--ranks", type=int, default=1, help="speed-accuracy: ranks of an isolated run")
    parser.add_argument("--error", default="xf_rms_d",
                        help="speed-accuracy: the error of the Pareto set (xf_rms_d, yg_rms_d, runout_err, "
                             "T95_err, ek_peak_err, drag_err)")
    parser.add_argument("--cost", default="core_s",
                        help="speed-accuracy: the cost of the Pareto set (core_s = wall x ranks, cpu_s)")
    parser.add_argument("--closure", action="append", default=[],
                        help="closure comparison: a setting, e.g. drag_exponent=3 or "
                             "viscosity_order=3,label=order3 (repeat)")
    parser.add_argument("--fluid-step", type=float, default=None,
                        help="closure comparison: one fluid step for every run")
    parser.add_argument("--out", required=True, help="output folder (the study folder)")
    args = parser.parse_args(argv)
    if bool(args.closure) == bool(args.vary or args.setting):
        parser.error("give --closure ... (closure comparison) or --vary/--setting ... (speed-accuracy)")
    from vansfem.runs.scene import SceneError, load_scene

    try:
        if args.quick:
            scene = quick_scene(0.5 if args.end_time is None else args.end_time)
        elif args.scene:
            scene = load_scene(args.scene)
            if args.end_time is not None:
                scene = _apply(scene, {"time.end_time": args.end_time})
        else:
            parser.error("give a scene file or --quick")
        if args.closure:
            table = compare_closures(scene, args.closure, args.out, fluid_step=args.fluid_step)
        else:
            from vansfem.speed_accuracy import study_settings

            axes = dict(_parse_axis(v) for v in args.vary)
            settings = study_settings(axes, args.grid) if axes else []
            settings += study_settings(args.setting) if args.setting else []
            table = speed_accuracy(scene, settings, args.out, reference=args.reference,
                                   isolate=args.isolate, ranks=args.ranks, error=args.error,
                                   cost=args.cost)
    except (SceneError, ValueError) as err:
        print(f"vansfem study: {err}", file=sys.stderr)
        return 2
    if _rank() == 0:
        print(table.to_markdown())
    return 0


closures_main = study_main
"""The former name of `study_main` (``python -m vansfem.study ... --closure ...``)."""


if __name__ == "__main__":
    raise SystemExit(study_main())
