"""A progress line for long runs: simulated time, steps per second and ETA.

On a terminal it rewrites one line; in a log (CI, a file) it prints a line every `interval` seconds.
Only rank 0 prints.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Report simulated time t/t_end, steps per second and the estimated time left.

    Args:
        t_end: the simulated end time (same unit as the values given to `update`).
        label: a prefix for the line.
        interval: seconds between two lines when the stream is not a terminal.
        stream: where to write (default stderr).
        enabled: False silences it (other MPI ranks, tests).
    """

    def __init__(self, t_end: float, label: str = "run", interval: float = 10.0,
                 stream: TextIO | None = None, enabled: bool = True) -> None:
        self.t_end = float(t_end)
        self.label = label
        self.interval = interval
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()
        self._last = -float("inf")
        self.steps = 0

    def line(self, t: float, steps: int) -> str:
        """The text of the progress line at simulated time ``t`` after ``steps`` steps."""
        elapsed = time.perf_counter() - self.start
        frac = min(max(t / self.t_end, 0.0), 1.0) if self.t_end > 0 else 1.0
        rate = steps / elapsed if elapsed > 0 else 0.0
        eta = elapsed * (1 - frac) / frac if frac > 0 else float("inf")
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        return (f"{self.label} [{bar}] t = {t:.3g}/{self.t_end:.3g}  {rate:,.0f} steps/s  "
                f"elapsed {elapsed:.0f} s  ETA {eta:.0f} s")

    def update(self, t: float, steps: int) -> None:
        """Report the state; cheap enough to call every step (prints at most every `interval` s)."""
        self.steps = steps
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < (0.5 if self.tty else self.interval):
            return
        self._last = now
        text = self.line(t, steps)
        self.stream.write(("\r" + text) if self.tty else (text + "\n"))
        self.stream.flush()

    def close(self, t: float) -> None:
        """Print the final line."""
        if self.enabled:
            self.stream.write(("\r" if self.tty else "") + self.line(t, self.steps) + "\n")
            self.stream.flush()
