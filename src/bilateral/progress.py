"""A one-line progress bar for long work, on a terminal only.

The bar appears once the work is expected to take more than
:data:`DEFAULT_AFTER_S` seconds in all (the elapsed time divided by the fraction
done, after the first update), and only if its stream is a terminal: on a pipe,
in a log file or with ``--quiet`` nothing is written. ``BILATERAL_PROGRESS_AFTER_S``
changes the threshold (``0``: always, on a terminal). The line is cleared when
the work ends, so the output that follows reads as without it.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import TextIO

AFTER_ENV = "BILATERAL_PROGRESS_AFTER_S"
DEFAULT_AFTER_S = 2.0   # the "more than about 2 s": shorter work finishes before one reads a bar
REFRESH_S = 0.1         # redraw at most ten times a second
WIDTH = 24              # characters of the bar itself


def _threshold_s() -> float:
    try:
        return max(0.0, float(os.environ.get(AFTER_ENV, DEFAULT_AFTER_S)))
    except ValueError:
        return DEFAULT_AFTER_S


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class Progress:
    """Progress of ``total`` units of work, described by ``describe(done, elapsed_s)``.

    Parameters
    ----------
    total : float
        Units of work (samples, scenarios).
    describe : callable
        ``describe(done, elapsed_s) -> str``: what follows the bar (simulated
        seconds, elements, rate).
    name : str
        Shown first.
    enabled : bool
        False: never shown (``--quiet``).
    stream : text file, optional
        Default ``sys.stderr`` (at the time of the call).
    """

    def __init__(self, total: float, describe: Callable[[float, float], str], name: str = "",
                 enabled: bool = True, stream: TextIO | None = None) -> None:
        self.total = max(float(total), 1e-300)
        self.describe = describe
        self.name = name
        self.stream = stream if stream is not None else sys.stderr
        self.active = enabled and _is_terminal(self.stream)
        self.after_s = _threshold_s()
        self.started = time.perf_counter()
        self.shown = False
        self._last_draw = 0.0
        self._width = 0

    def update(self, done: float) -> None:
        """Record that ``done`` units are finished (cumulative) and redraw if due."""
        if not self.active:
            return
        now = time.perf_counter()
        elapsed = now - self.started
        fraction = min(1.0, done / self.total)
        if not self.shown:
            expected = elapsed / fraction if fraction > 0 else float("inf")
            if expected <= self.after_s or fraction >= 1.0:
                return
            self.shown = True
        elif now - self._last_draw < REFRESH_S and fraction < 1.0:
            return
        self._last_draw = now
        filled = int(round(WIDTH * fraction))
        eta = elapsed * (1.0 - fraction) / fraction if fraction > 0 else float("nan")
        line = (f"{self.name + '  ' if self.name else ''}[{'#' * filled}{'.' * (WIDTH - filled)}] "
                f"{fraction:4.0%}  {self.describe(done, elapsed)}  eta {eta:.0f} s")
        pad = max(0, self._width - len(line))
        self._width = len(line)
        self.stream.write("\r" + line + " " * pad)
        self.stream.flush()

    def close(self) -> None:
        """Clear the line (if one was drawn)."""
        if self.shown:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self.shown = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
