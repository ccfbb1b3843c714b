"""Checkpoints of a collapse run: the whole state in one file inside the run folder, written atomically.

``vansfem run SCENE --checkpoint-every T`` writes ``checkpoint.npz`` every T √(H_i/g) of simulated time
(at a record of the time series) and when the run receives SIGINT or SIGTERM; ``vansfem run --resume
DIR`` continues from the folder alone (its ``scene.toml`` and ``checkpoint.npz``) and ends equal to the
run that was never stopped.

The file is an ``.npz`` without pickles, written to a temporary name in the same folder and renamed over
the previous one (``os.replace``: a reader never sees half a checkpoint). Its keys:

* ``format``: `FORMAT`;
* ``driver``: JSON of the loop (release time, steps, next frame and snapshot times, the recorded rows,
  the warnings, the ParaView frames, the run's options);
* ``text.timeseries`` and ``text.profiles``: the two CSV files as they were at the checkpoint (a run
  killed after it may have appended rows, which the resumed run writes again);
* ``dem.*``: `dem.simulation.Simulation.state_dict` (positions, velocities, spins, tangential springs,
  neighbour lists, walls and gate, time, counters), or on the distributed DEM
  `dem.parallel.DistributedSimulation.state_dict` (the same by global id, gathered on rank 0, with the
  layout of its last rebuild: ``dem.grain.*``, ``dem.spring_*``);
* ``fluid.*``: the fluid model's state (``state_dict`` of the model; none for a dry run): ``fluid.model``
  (JSON of the model's counters), and per rank k ``fluid.r<k>.*`` the arrays of that rank's part of the
  mesh (`gather_rank_states`) with ``fluid.r<k>.fingerprint``, a hash of its dof coordinates
  (`dof_fingerprint`): a resume runs on as many ranks, on the same mesh, or is refused in one line. On
  the distributed DEM the coupling's per-grain arrays are rank 0's, by global id (``fluid.r0.coupling.*``,
  the replicated run's layout; `vansfem.coupling.exchange.gather_by_id`);
* ``snap.<k>.<field>``: the figure-8 snapshots taken so far.
"""

from __future__ import annotations

import hashlib
import json
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from vansfem.runs.failure import Interrupted, RunError

__all__ = ["CHECKPOINT_NAME", "FORMAT", "Interrupted", "check_fingerprint", "dof_fingerprint",
           "gather_rank_states", "rank_state", "read_checkpoint", "reinstall_stop_handlers", "stop_requests",
           "write_checkpoint"]

FORMAT = "vansfem.runs.checkpoint/1"
CHECKPOINT_NAME = "checkpoint.npz"
"""The checkpoint's file name inside the run folder."""


def write_checkpoint(folder: Path, driver: dict[str, Any], texts: dict[str, str], dem: dict[str, Any],
                     fluid: dict[str, Any], snapshots: list) -> Path:
    """Write the checkpoint into ``folder`` atomically; return its path."""
    data: dict[str, Any] = {"format": np.array(FORMAT), "driver": np.array(json.dumps(driver, default=float))}
    data.update({f"text.{k}": np.array(v) for k, v in texts.items()})
    data.update({f"dem.{k}": v for k, v in dem.items()})
    data.update({f"fluid.{k}": v for k, v in fluid.items()})
    for k, (t_star, xy, pt, uv) in enumerate(snapshots):
        data.update({f"snap.{k}.t_star": np.array(t_star), f"snap.{k}.xy": xy, f"snap.{k}.p": pt,
                     f"snap.{k}.u": uv})
    from dem.restart import write_state

    # temporary file, flush, rename: the DEM's own atomic writer
    return write_state(folder / CHECKPOINT_NAME, data)


def _value(v: np.ndarray) -> Any:
    # npz stores scalars and strings as 0-d arrays: give back Python values for those
    if v.ndim == 0:
        return v.item() if v.dtype.kind != "U" else str(v)
    return v


def _needed(key: str, rank: int | None) -> bool:
    """Whether ``rank`` reads ``key``: its own fluid part, and the distributed DEM's grains on rank 0 only."""
    if rank is None:
        return True
    head, _, rest = key.partition(".")
    if head == "fluid" and rest.startswith("r"):
        part = rest.partition(".")[0]
        if part[1:].isdigit() and int(part[1:]) != rank:
            return False
    # the distributed DEM's per-grain arrays (the serial Simulation has no such keys): rank 0 scatters them
    return not (head == "dem" and rank != 0 and rest.startswith(("grain.", "spring_")))


def read_checkpoint(folder: str | Path, rank: int | None = None) -> dict[str, Any]:
    """Read the checkpoint of a run folder (with ``rank``: only what that MPI rank restores).

    A rank reads its own part of the fluid (``fluid.r<rank>.*``) and the shared keys; the per-grain arrays
    of the distributed DEM are read by rank 0 alone, so that no other rank ever holds every grain.

    Returns:
        ``driver`` (dict), ``texts`` (dict of str), ``dem`` and ``fluid`` (dicts of arrays and scalars),
        ``snapshots`` (list of figure-8 snapshots).

    Raises:
        RunError: no checkpoint in the folder, or one that cannot be read (one line naming the file).
    """
    path = Path(folder) / CHECKPOINT_NAME
    if not path.is_file():
        raise RunError(f"no checkpoint in {str(folder)!r} (expected {CHECKPOINT_NAME}; write one with "
                       "vansfem run SCENE --checkpoint-every T)")
    try:
        with np.load(path, allow_pickle=False) as f:
            raw = {k: f[k] for k in f.files if _needed(k, rank)}
        if str(raw.get("format")) != FORMAT:
            raise ValueError(f"format {str(raw.get('format'))!r}, expected {FORMAT!r}")
        out: dict[str, Any] = {"driver": json.loads(str(raw["driver"])), "texts": {}, "dem": {}, "fluid": {}}
        snaps: dict[int, dict[str, Any]] = {}
        for key, value in raw.items():
            head, _, rest = key.partition(".")
            if head == "text":
                out["texts"][rest] = str(value)
            elif head in ("dem", "fluid"):
                out[head][rest] = _value(value)
            elif head == "snap":
                k, _, name = rest.partition(".")
                snaps.setdefault(int(k), {})[name] = _value(value)
        out["snapshots"] = [(float(s["t_star"]), s["xy"], s["p"], s["u"]) for _, s in sorted(snaps.items())]
        return out
    except Exception as err:  # noqa: BLE001 — any unreadable checkpoint is one line
        raise RunError(f"checkpoint {str(path)!r} cannot be read: {type(err).__name__}: {err}") from err


def gather_rank_states(comm: Any, local: dict[str, Any]) -> dict[str, Any]:
    """Every rank's ``local`` state on rank 0 as one flat dict, key ``r<k>.<key>`` (collective).

    The fluid of a run lives on the rank's part of the mesh: each rank saves its own dof values (owned
    and ghost), exact by construction on the same mesh and partition. Other ranks get ``{}``.
    """
    parts = [local] if comm is None or comm.size == 1 else comm.gather(local, root=0)
    if parts is None:
        return {}
    return {f"r{k}.{key}": value for k, part in enumerate(parts) for key, value in part.items()}


def rank_state(d: dict[str, Any], rank: int) -> dict[str, Any]:
    """The part of a `gather_rank_states` dict that belongs to ``rank`` (its prefix removed)."""
    prefix = f"r{rank}."
    return {k[len(prefix):]: v for k, v in d.items() if k.startswith(prefix)}


def dof_fingerprint(*spaces: Any) -> str:
    """A hash of this rank's dofs of the dolfinx function spaces: global size, block size, coordinates.

    Equal on the same mesh and partition; a different mesh (another scene, another cell size, another
    mesher) or partition gives another hash.
    """
    h = hashlib.sha256()
    for V in spaces:
        im = V.dofmap.index_map
        h.update(np.array([im.size_global, im.size_local, im.num_ghosts, V.dofmap.index_map_bs]).tobytes())
        h.update(np.ascontiguousarray(V.tabulate_dof_coordinates()).tobytes())
    return h.hexdigest()[:32]


def check_fingerprint(comm: Any, saved: Any, here: str, what: str) -> None:
    """Raise one `RunError` on every rank unless each rank's saved fingerprint is its ``here`` (collective).

    Collective so that a mesh that differs on one rank only stops every rank before the restore's own
    collective operations.
    """
    mine = (str(saved) == here, str(saved), here)
    parts = [mine] if comm is None or comm.size == 1 else comm.allgather(mine)
    bad = [(rank, s, h) for rank, (good, s, h) in enumerate(parts) if not good]
    if bad:
        rank, s, h = bad[0]
        raise RunError(f"the checkpoint's {what} mesh differs from this run's on rank {rank} (dof "
                       f"fingerprint {s[:12]} saved, {h[:12]} now): resume with the code and scene that "
                       "wrote it")


@contextmanager
def stop_requests(phase: list[str]) -> Iterator[list[int]]:
    """SIGINT and SIGTERM ask the run to stop (the list it yields gets the signal number).

    A signal only records the request: raising from the handler inside a numba kernel (the DEM, the
    column preparation) would surface as a ``SystemError``. The driver honours it at its next check: a
    record of the time loop (``phase[0] == "loop"``: after a checkpoint), the end of the preparation
    (``"start"``); while the results are written (``"finish"``) the run completes. A second signal
    before the first is honoured raises `Interrupted` at once. The previous handlers are restored on
    exit. Outside the main thread nothing is installed.
    """
    requests: list[int] = []

    def handler(signum, frame):
        name = signal.Signals(signum).name
        if requests and phase[0] != "finish":
            raise Interrupted(f"interrupted by a second {name} (no checkpoint)", signum)
        requests.append(signum)
        if phase[0] == "start":
            sys.stderr.write(f"vansfem: {name} received: stopping once the preparation step ends "
                             f"({name} again to stop at once)\n")
            sys.stderr.flush()

    try:
        old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:          # not the main thread
        old = {}
    if old:
        _HANDLERS.append(handler)
    try:
        yield requests
    finally:
        if old:
            _HANDLERS.remove(handler)
        for s, h in old.items():
            signal.signal(s, h)


_HANDLERS: list = []
"""The handlers of the active `stop_requests` (innermost last)."""


def reinstall_stop_handlers() -> None:
    """Put the active `stop_requests` handler back on SIGINT and SIGTERM (nothing if none is active).

    PETSc installs its own signal handler when petsc4py is first imported (a fluid model's construction,
    after `stop_requests` began): without this call SIGTERM would kill a fluid run with no checkpoint.
    """
    if _HANDLERS:
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, _HANDLERS[-1])
