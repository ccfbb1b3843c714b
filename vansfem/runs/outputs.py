"""The output folder of a run: its own files, a ``status`` marker, atomic writes.

A run marks its folder ``running`` before anything else and replaces the marker when it ends:
``finished``, ``unstable: …`` or ``failed: …`` (``interrupted: …`` after a signal). It first clears its
own previous outputs (the names in `OUTPUT_NAMES`, nothing else), so that a half-finished folder is
never mistaken for a finished one: summary.json exists only once a run has ended, and the marker says
how. Only rank 0 writes.

Fluid runs also write the hydrodynamic force on each grain at every record (`HydroForceWriter`):
``hydro_forces/record_<k>.npz``, one file per row k of timeseries.csv, read back by `read_hydro_forces`.
"""

from __future__ import annotations

import io
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vansfem.runs.failure import RunError

__all__ = ["HYDRO_FORCES", "OUTPUT_NAMES", "STATUS_FILE", "HydroForceWriter", "HydroForces", "RunFolder",
           "atomic_write_bytes", "atomic_write_text", "read_hydro_forces", "read_status"]

STATUS_FILE = "status"
"""The marker: one line, ``running`` until the run ends."""

OUTPUT_NAMES = (
    STATUS_FILE, "summary.json", "scene.toml", "si.json", "timeseries.csv", "timeseries_profiles.csv",
    "collapse.png", "pressure_snapshots.png", "final_positions.npy", "paraview", "fluid", "hydro_forces",
)
"""Everything a run writes (plus its checkpoints, ``checkpoint*``): what a new run clears first."""

HYDRO_FORCES = "hydro_forces"
"""The folder of the per-grain hydrodynamic forces, one ``record_<k>.npz`` per record."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it over ``path`` (POSIX: atomic)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def atomic_write_text(path: Path, text: str) -> None:
    """`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode())


def read_status(folder: str | Path) -> str | None:
    """The status marker of a run folder (None if there is none)."""
    path = Path(folder) / STATUS_FILE
    return path.read_text().strip() if path.exists() else None


class RunFolder:
    """The output folder of one run (rank 0 writes; the other ranks only know its path).

    Args:
        path: the folder.
        rank: this MPI rank.
    """

    def __init__(self, path: str | Path, rank: int = 0) -> None:
        self.path = Path(path)
        self.rank = rank

    def start(self, resume: bool = False) -> None:
        """Create the folder, clear this program's previous outputs (unless resuming), mark it running.

        Raises:
            RunError: the folder cannot be created or written (one line naming it and the reason).
        """
        if self.rank != 0:
            return
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            if not resume:
                self.clear()
            self.status("running")
        except OSError as err:
            raise RunError(f"output folder {str(self.path)!r} is not writable: "
                           f"{err.strerror or err} (choose another with --out)") from err

    def clear(self) -> None:
        """Remove the outputs of a previous run (`OUTPUT_NAMES` and ``checkpoint*``), nothing else."""
        names = [self.path / n for n in OUTPUT_NAMES] + sorted(self.path.glob("checkpoint*"))
        for p in names:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()

    def status(self, text: str) -> None:
        """Replace the status marker (one line; rank 0)."""
        if self.rank == 0:
            line = text.splitlines()[0] if text else ""
            atomic_write_text(self.path / STATUS_FILE, line + "\n")

    def write_text(self, name: str, text: str) -> None:
        """Write a file of the folder atomically (rank 0)."""
        if self.rank == 0:
            atomic_write_text(self.path / name, text)

    def write_json(self, name: str, data: Any) -> None:
        """Write a JSON file of the folder atomically (rank 0); numpy scalars become floats."""
        self.write_text(name, json.dumps(data, indent=2, default=float))


class HydroForceWriter:
    """``hydro_forces/record_<k>.npz`` of a run folder: the force on each grain at record k (rank 0 writes).

    Each file holds ``t`` (run time since the release [s]), ``t_star`` (t√(g/H_i)), ``ids`` (the grains'
    ids, sorted, (N,)), ``x`` (their positions [m], (N, 3)), ``radius`` (their radii [m], (N,)) and
    ``F`` (the hydrodynamic force on each [N], (N, 3); what it is, is the fluid model's `record`
    docstring). k is the row of timeseries.csv.
    The first file a writer writes removes those of higher k (left by a killed run that was resumed from
    an earlier checkpoint), so that the folder never holds records of two runs.

    Args:
        folder: the run folder (None: write nothing).
        rank: this MPI rank (only rank 0 writes).
    """

    def __init__(self, folder: str | Path | None, rank: int = 0) -> None:
        self.path = None if folder is None else Path(folder) / HYDRO_FORCES
        self.rank = rank
        self._first = True

    def write(self, k: int, t: float, t_star: float, ids: np.ndarray, x: np.ndarray, radius: np.ndarray,
              F: np.ndarray) -> None:
        """Write record k (rank 0; the arrays of every grain, rows in the order of ``ids``)."""
        if self.path is None or self.rank != 0:
            return
        self.path.mkdir(parents=True, exist_ok=True)
        if self._first:
            self._first = False
            for old in self.path.glob("record_*.npz"):
                if _record_index(old) >= k:
                    old.unlink()
        buf = io.BytesIO()
        np.savez(buf, t=np.float64(t), t_star=np.float64(t_star), ids=np.asarray(ids, dtype=np.int64),
                 x=np.asarray(x, dtype=np.float64), radius=np.asarray(radius, dtype=np.float64),
                 F=np.asarray(F, dtype=np.float64))
        atomic_write_bytes(self.path / f"record_{k:06d}.npz", buf.getvalue())


def _record_index(path: Path) -> int:
    return int(path.stem.split("_", 1)[1])


@dataclass
class HydroForces:
    """The per-grain hydrodynamic forces of a run (`read_hydro_forces`).

    Attributes:
        t_star: record times t√(g/H_i), increasing, (R,).
        ids: the grains' ids, (N,).
        x0: the grains' positions at the first record [m], (N, 3).
        radius: the grains' radii [m], (N,).
        F: the force on each grain at each record [N], (R, N, 3).
    """

    t_star: np.ndarray
    ids: np.ndarray
    x0: np.ndarray
    radius: np.ndarray
    F: np.ndarray


def read_hydro_forces(folder: str | Path) -> HydroForces | None:
    """The ``hydro_forces/`` of a run folder (None if it has none: a dry run, or an older one).

    Raises:
        ValueError: the records do not all hold the same grains (naming the first that differs).
    """
    path = Path(folder) / HYDRO_FORCES
    files = sorted(path.glob("record_*.npz"), key=_record_index) if path.is_dir() else []
    if not files:
        return None
    t, F = [], []
    ids = x0 = radius = None
    for f in files:
        with np.load(f) as z:
            if ids is None:
                ids, x0, radius = z["ids"], z["x"], z["radius"]
            elif not np.array_equal(z["ids"], ids):
                raise ValueError(f"{f}: its grain ids differ from those of {files[0].name}")
            t.append(float(z["t_star"]))
            F.append(z["F"])
    order = np.argsort(t, kind="stable")
    return HydroForces(np.asarray(t)[order], ids, x0, radius, np.asarray(F)[order])
