"""The output folder of a run: its own files, a ``status`` marker, atomic writes.

A run marks its folder ``running`` before anything else and replaces the marker when it ends:
``finished``, ``unstable: …`` or ``failed: …`` (``interrupted: …`` after a signal). It first clears its
own previous outputs (the names in `OUTPUT_NAMES`, nothing else), so that a half-finished folder is
never mistaken for a finished one: summary.json exists only once a run has ended, and the marker says
how. Only rank 0 writes.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from vansfem.runs.failure import RunError

__all__ = ["OUTPUT_NAMES", "STATUS_FILE", "RunFolder", "atomic_write_bytes", "atomic_write_text",
           "read_status"]

STATUS_FILE = "status"
"""The marker: one line, ``running`` until the run ends."""

OUTPUT_NAMES = (
    STATUS_FILE, "summary.json", "scene.toml", "si.json", "timeseries.csv", "timeseries_profiles.csv",
    "collapse.png", "pressure_snapshots.png", "final_positions.npy", "paraview", "fluid",
)
"""Everything a run writes (plus its checkpoints, ``checkpoint*``): what a new run clears first."""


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
