"""Clocks, waiting for an absolute deadline, real-time scheduling, timing statistics.

Two ways to wait for a deadline:

* **normal scheduling** — sleep until ``spin_margin_s`` before the deadline, then
  spin on the clock: the wake-up lateness of a sleeping Python loop here is
  170 µs–1 ms at p99, spinning the last fraction removes most of it;
* **SCHED_FIFO** — sleep to the absolute deadline with ``clock_nanosleep(TIMER_ABSTIME)``
  and never spin: a spinning FIFO thread is throttled by the kernel's RT
  bandwidth limit (``sched_rt_runtime_us``, about 50 ms stolen every second),
  which is far worse than a sleep's wake-up jitter.

:func:`enter_realtime` asks for SCHED_FIFO and locked memory and reports what
it got; the caller prints the report, so a run that did not get them says so.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_MCL_CURRENT, _MCL_FUTURE = 1, 2
_EINTR = 4


class MonotonicClock:
    """``CLOCK_MONOTONIC`` in seconds (shared by all processes of one machine)."""

    now = staticmethod(time.monotonic)


class FakeClock:
    """A clock that only moves when told to (tests)."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.t = float(start_s)

    def now(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc():
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name, use_errno=True) if name else None
    except OSError:
        return None


class Waiter:
    """Wait until an absolute deadline of :class:`MonotonicClock`.

    Parameters
    ----------
    spin_margin_s : float
        Sleep until this long before the deadline, then spin. 0 (and always
        under SCHED_FIFO) means sleep to the deadline without spinning.
    """

    def __init__(self, spin_margin_s: float) -> None:
        self.spin_margin_s = float(spin_margin_s)
        libc = _libc()
        self._nanosleep = getattr(libc, "clock_nanosleep", None) if libc is not None else None
        self._ts = _Timespec()
        self._ts_ref = ctypes.byref(self._ts)

    def _sleep_until(self, deadline_s: float) -> None:
        if self._nanosleep is not None:
            sec = math.floor(deadline_s)
            self._ts.tv_sec = sec
            self._ts.tv_nsec = int((deadline_s - sec) * 1e9)
            # a signal interrupts the sleep (EINTR): sleep again, the tick must not run early;
            # the handlers only set flags, which the next tick reads
            while self._nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, self._ts_ref, None) == _EINTR:
                pass
        else:
            remaining = deadline_s - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)

    def wait(self, deadline_s: float) -> None:
        margin = self.spin_margin_s
        if margin <= 0.0:
            self._sleep_until(deadline_s)
            return
        if deadline_s - time.monotonic() > margin:
            self._sleep_until(deadline_s - margin)
        while time.monotonic() < deadline_s:
            pass


@dataclass
class RealtimeStatus:
    """What :func:`enter_realtime` obtained."""

    fifo: bool
    locked_memory: bool
    message: str


def rt_throttling() -> str:
    """The kernel's RT bandwidth limit, in words."""
    try:
        runtime = int(open("/proc/sys/kernel/sched_rt_runtime_us").read())
        period = int(open("/proc/sys/kernel/sched_rt_period_us").read())
    except (OSError, ValueError):
        return "RT throttling: unknown"
    if runtime < 0:
        return "RT throttling: off"
    return f"RT throttling: {runtime} of every {period} µs"


def enter_realtime(mode: str, priority: int, lock_memory: bool = True) -> RealtimeStatus:
    """Ask for SCHED_FIFO at ``priority`` and locked memory, as ``mode`` says.

    ``mode``: ``'normal'`` asks for nothing; ``'auto'`` asks and falls back with a
    message; ``'fifo'`` raises :class:`ConfigError` (key ``realtime.scheduling``)
    if SCHED_FIFO is refused.
    """
    if mode == "normal":
        return RealtimeStatus(False, False, "normal scheduling (as configured); memory not locked")
    fifo = False
    why = ""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        fifo = True
    except (PermissionError, OSError, AttributeError) as err:
        why = getattr(err, "strerror", None) or str(err)
    if not fifo and mode == "fifo":
        raise ConfigError("realtime.scheduling", f"SCHED_FIFO refused here ({why})",
                          "'auto' or 'normal', or run with CAP_SYS_NICE / an rtprio limit")
    locked = False
    lock_why = "not asked"
    if lock_memory:
        libc = _libc()
        if libc is not None and hasattr(libc, "mlockall"):
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
                locked = True
            else:
                lock_why = os.strerror(ctypes.get_errno())
        else:
            lock_why = "no mlockall"
    parts = [f"SCHED_FIFO priority {priority}" if fifo else f"SCHED_FIFO NOT permitted ({why}): "
             "normal scheduling, sleep then spin",
             "memory locked" if locked else f"memory NOT locked ({lock_why})"]
    if fifo:
        parts.append(rt_throttling())
    return RealtimeStatus(fifo, locked, "; ".join(parts))


def leave_realtime() -> None:
    """Back to normal scheduling (the benchmark measures both modes in one process)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError, AttributeError):
        pass
    libc = _libc()
    if libc is not None and hasattr(libc, "munlockall"):
        libc.munlockall()


def percentiles_us(values: np.ndarray) -> dict[str, float]:
    """p50, p99, p99.9 and max of a sample of durations (s), in µs (NaN if empty)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"p50_us": math.nan, "p99_us": math.nan, "p99.9_us": math.nan, "max_us": math.nan}
    p = np.percentile(v, [50, 99, 99.9]) * 1e6
    return {"p50_us": float(p[0]), "p99_us": float(p[1]), "p99.9_us": float(p[2]),
            "max_us": float(v.max() * 1e6)}
