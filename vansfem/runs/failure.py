"""How a run fails: one clear message, on every MPI rank, and never a hang.

Two mechanisms (docs/coupling.md, "Reliability of runs"):

* **Collective checks at phase boundaries** (`collective`): the work that one rank does alone (rank 0
  creates the output folder, prepares or loads the column, writes the figures and the summary) runs
  inside ``with collective(comm, "phase"):``; at its end every rank learns whether any rank failed, and
  all raise `RunError` with the failing rank's message. The other ranks wait at the check, not in a
  broadcast that never comes.
* **Abort** (`abort_on_error`): an exception that escapes elsewhere on one rank of a multi-rank run
  (the others may be waiting in a collective of the fluid solver) is printed with its rank, and
  ``MPI.COMM_WORLD.Abort`` ends every rank at once.

A fault can be injected for the tests of these paths: ``VANSFEM_INJECT_FAULT="<phase>@<rank>"`` raises
`InjectedFault` on that rank when the driver reaches that phase (`inject_fault`); unset, nothing happens.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["FAULT_ENV", "InjectedFault", "Interrupted", "RunError", "abort_on_error", "collective",
           "inject_fault", "unwrap_interrupt"]

FAULT_ENV = "VANSFEM_INJECT_FAULT"
"""Environment variable of the fault injection used by the tests: ``"<phase>@<rank>"``."""


class RunError(RuntimeError):
    """A run that cannot go on, with a one-line message meant for the user (raised on every rank)."""


class Interrupted(RuntimeError):
    """The run received SIGINT or SIGTERM; ``signum`` says which (a checkpoint may have been written).

    Raised on every rank alike (the ranks agree on the request at each record, `vansfem.runs.checkpoint`).
    """

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.signum = signum


class InjectedFault(RuntimeError):
    """The fault asked for by ``VANSFEM_INJECT_FAULT`` (tests only)."""


def inject_fault(phase: str, rank: int) -> None:
    """Raise `InjectedFault` if ``VANSFEM_INJECT_FAULT`` names this phase and rank."""
    spec = os.environ.get(FAULT_ENV)
    if spec and spec == f"{phase}@{rank}":
        raise InjectedFault(f"fault injected on rank {rank} at {phase} ({FAULT_ENV}={spec})")


def unwrap_interrupt(exc: BaseException) -> BaseException:
    """The `Interrupted` a signal handler raised inside a numba kernel (which surfaces as a SystemError)."""
    if isinstance(exc, SystemError) and isinstance(exc.__context__, Interrupted):
        return exc.__context__
    return exc


def _message(err: BaseException) -> str:
    return str(err) if isinstance(err, (RunError, Interrupted)) else f"{type(err).__name__}: {err}"


@contextmanager
def collective(comm: Any, phase: str) -> Iterator[None]:
    """Run a phase; then every rank raises `RunError` if any rank failed in it.

    The failing rank's own exception is chained (``raise RunError(...) from err``); a `RunError` (of a
    nested phase) keeps its message. With ``comm`` None or one rank it only turns the exception into a
    `RunError`, unless it is one already.

    Args:
        comm: an mpi4py communicator or None.
        phase: what the phase does, for the message ("column preparation", ...).
    """
    err: Exception | None = None
    try:
        yield
    except Exception as exc:  # noqa: BLE001 — reported to every rank below
        err = unwrap_interrupt(exc)
    if comm is None or comm.size == 1:
        if err is None:
            return
        if isinstance(err, (RunError, Interrupted)):
            raise err
        raise RunError(f"{phase} failed: {_message(err)}") from err
    signum = err.signum if isinstance(err, Interrupted) else 0
    failures = comm.allgather(None if err is None else (_message(err), isinstance(err, RunError), signum))
    failed = [(rank, f) for rank, f in enumerate(failures) if f is not None]
    if not failed:
        return
    rank, (msg, said, signum) = failed[0]
    if signum:       # a signal (mpiexec forwards it to every rank): a stop, not a failure
        raise Interrupted(str(err) if isinstance(err, Interrupted) else msg, signum) from err
    raise RunError(msg if said else f"{phase} failed on rank {rank}: {msg}") from err


@contextmanager
def abort_on_error(comm: Any) -> Iterator[None]:
    """On a multi-rank run, an exception that escapes prints its rank and traceback and aborts all ranks.

    `RunError` and `Interrupted` are raised on every rank alike (collective checks, the agreed stop
    request) and pass through, as an instability does (the loop ends on it, the DEM runs redundantly on
    all ranks); anything else may have hit one rank only, so the
    others would wait for it forever.
    """
    try:
        yield
    except (RunError, Interrupted):
        raise
    except BaseException as exc:
        if isinstance(unwrap_interrupt(exc), Interrupted):
            raise unwrap_interrupt(exc) from None
        if comm is None or comm.size == 1 or isinstance(exc, SystemExit):
            raise
        sys.stderr.write(f"vansfem: rank {comm.rank}: {type(exc).__name__}: {exc}\n"
                         f"{''.join(traceback.format_exception(exc))}"
                         "vansfem: aborting every rank (MPI_Abort)\n")
        sys.stderr.flush()
        # mpiexec forwards the ranks' output asynchronously and MPI_Abort kills at once: a moment for
        # the message to reach the terminal
        time.sleep(0.5)
        comm.Abort(1)
        raise
