"""What a run records, and what that costs in memory, decided before anything is allocated.

Every world's ``simulate`` entry calls :func:`select_signals` (which rows of its
state the compiled loop copies into the record) and then :func:`check_memory`
with a :class:`RunEstimate` of the record and the state it is about to build.
Above the limit the run is refused with one line (a :class:`MemoryLimitExceeded`,
a :class:`~bilateral.errors.ConfigError`: exit code 2 on the command line) before
a single array is allocated.

The limit is ``BILATERAL_MEMORY_LIMIT`` if set (bytes, or with a unit: ``500MB``,
``8GB``, ``1.5GiB``; ``off`` for none), otherwise :data:`DEFAULT_FRACTION` of the
memory the operating system reports as available (Linux ``MemAvailable``).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .records import kept_free_bytes

LIMIT_ENV = "BILATERAL_MEMORY_LIMIT"
# Why three quarters of what is available: the estimate counts the record and the
# state, not the metrics' temporaries (each a few (B, T) arrays of one signal, see
# METRIC_WORK_SIGNALS) nor the writers' buffers, nor what the rest of the machine
# needs meanwhile; a quarter is left for those.
DEFAULT_FRACTION = 0.75
# Working arrays of the metrics, counted in (B, T) float64 signals' worth: the peak
# the metric functions allocate (errors, squares, masks), measured with tracemalloc
# on batches of the presets: 5.4 (bilateral), 5.3 (grasp), 3.2 (fobs), 1.8 (network);
# rounded up.
METRIC_WORK_SIGNALS = 6
BYTES_PER_VALUE = 8  # float64

# the ways out, named in the refusal (commands and API arguments that exist)
WAYS_OUT = ("record fewer samples (`--set sim.record_every=10`)",
            "fewer signals (`--signals x_m,x_s,f_op`, or `signals=` in the API)",
            "fewer elements per run (`--batch`)",
            f"or raise the limit ({LIMIT_ENV}=SIZE, `off` for none)")

_UNITS = {"": 1, "b": 1, "k": 1e3, "kb": 1e3, "m": 1e6, "mb": 1e6, "g": 1e9, "gb": 1e9,
          "t": 1e12, "tb": 1e12, "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40}
_SIZE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:e[+-]?[0-9]+)?)\s*([a-z]*)\s*$", re.IGNORECASE)


class MemoryLimitExceeded(ConfigError):
    """A run would hold more than the memory limit; nothing was allocated."""

    def __init__(self, message: str) -> None:
        super().__init__("memory", message)


def format_bytes(n: float) -> str:
    """``30.4 GB``, ``415 MB``, ``12 kB`` (decimal units, three significant digits)."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} B"


def parse_size(text: str) -> int | None:
    """Bytes of ``text`` (``"2GB"``, ``"500 MiB"``, ``"123456"``); None for ``off``/``none``.

    Raises
    ------
    ConfigError
        Naming :data:`LIMIT_ENV` and the accepted forms.
    """
    if text.strip().lower() in ("off", "none", "inf"):
        return None
    found = _SIZE.match(text)
    unit = found.group(2).lower() if found else ""
    if not found or unit not in _UNITS or float(found.group(1)) <= 0:
        raise ConfigError(LIMIT_ENV, f"{text!r} is not a size",
                          "a positive number of bytes, optionally with kB, MB, GB, TB, KiB, MiB, "
                          "GiB, TiB; or 'off'")
    return int(float(found.group(1)) * _UNITS[unit])


def available_bytes() -> int | None:
    """Memory available for new allocations: Linux ``MemAvailable``, else free pages, else None."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def memory_limit() -> tuple[int | None, str]:
    """``(limit in bytes or None, where it comes from)``."""
    text = os.environ.get(LIMIT_ENV)
    if text is not None and text.strip():
        return parse_size(text), f"{LIMIT_ENV}={text.strip()}"
    available = available_bytes()
    if available is None:
        return None, "available memory unknown"
    # the records kept for reuse that no one refers to are let go before a new one is made
    kept = kept_free_bytes()
    held = f", {format_bytes(kept)} of them records kept for reuse" if kept else ""
    available += kept
    return (int(DEFAULT_FRACTION * available),
            f"{DEFAULT_FRACTION:.0%} of the {format_bytes(available)} available{held}")


@dataclass(frozen=True)
class RunEstimate:
    """What a run will hold: the record, the state and the metrics' working arrays.

    Attributes
    ----------
    signals, records, elements : int
        Recorded signals (``t`` aside), recorded samples per element, batch size.
    state_bytes : int
        Parameters, state, inputs (intended motions, references, delivery plans).
    """

    signals: int
    records: int
    elements: int
    state_bytes: int = 0

    @property
    def record_bytes(self) -> int:
        return self.signals * self.records * self.elements * BYTES_PER_VALUE

    @property
    def work_bytes(self) -> int:
        return METRIC_WORK_SIGNALS * self.records * self.elements * BYTES_PER_VALUE

    @property
    def total_bytes(self) -> int:
        return self.record_bytes + self.state_bytes + self.work_bytes

    def describe(self) -> str:
        return (f"{format_bytes(self.record_bytes)} ({self.signals} signals × {self.records} "
                f"samples × {self.elements} elements × 8 B) plus "
                f"{format_bytes(self.state_bytes + self.work_bytes)} of state and working arrays")


# below this, a run is not checked against the *available* memory (an explicit
# BILATERAL_MEMORY_LIMIT always applies): reading /proc/meminfo costs about 0.1 ms, 4 % of a
# 10 s single run, for a run that any machine able to import numba can hold
SMALL_RUN_BYTES = 64 * 2**20


def check_memory(estimate: RunEstimate) -> None:
    """Refuse (:class:`MemoryLimitExceeded`) a run whose estimate exceeds :func:`memory_limit`."""
    if estimate.total_bytes <= SMALL_RUN_BYTES and not os.environ.get(LIMIT_ENV, "").strip():
        return
    limit, source = memory_limit()
    if limit is None or estimate.total_bytes <= limit:
        return
    raise MemoryLimitExceeded(
        f"this run would record {estimate.describe()}, above the limit of "
        f"{format_bytes(limit)} ({source}); " + ", ".join(WAYS_OUT))


def record_counts(sim) -> tuple[int, int]:
    """``(samples, recorded samples)`` of a run with these ``SimParams``."""
    n_samples = int(round(sim.duration_s / sim.period_s)) + 1
    return n_samples, (n_samples + sim.record_every - 1) // sim.record_every


def sample_times(sim) -> np.ndarray:
    """The control samples' times ``k T``, s, both ends included: shape ``(record_counts[0],)``."""
    return np.arange(record_counts(sim)[0]) * sim.period_s


def select_signals(all_signals: Sequence[str], record_rows: np.ndarray,
                   wanted: Sequence[str] | None, derived: Sequence[str] = ()
                   ) -> tuple[tuple[str, ...], np.ndarray]:
    """The signals to record and their state rows, in the world's own order.

    Parameters
    ----------
    all_signals : sequence of str
        The world's recorded signals (its world module's ``SIGNALS``).
    record_rows : ndarray of int64
        Their state rows (its ``RECORD_ROWS``).
    wanted : sequence of str, optional
        Names asked for; None or empty records everything. ``t`` is always there
        and may be named.
    derived : sequence of str
        Further names the world computes after the run (allowed, not recorded here).

    Returns
    -------
    names : tuple of str
    rows : ndarray of int64
        A contiguous copy: the compiled loops take it as an argument. The world's
        order is kept, so signals recorded after the physics (sub-step sums) stay last.

    Raises
    ------
    ConfigError
        An unknown name, naming the allowed ones.
    """
    if not wanted:
        return tuple(all_signals), np.ascontiguousarray(record_rows, dtype=np.int64)
    allowed = list(all_signals) + list(derived)
    unknown = [n for n in wanted if n != "t" and n not in allowed]
    if unknown:
        raise ConfigError("signals", f"unknown signal{'s' if len(unknown) > 1 else ''} "
                          f"{', '.join(unknown)}", "t, " + ", ".join(allowed))
    keep = [i for i, n in enumerate(all_signals) if n in set(wanted)]
    if not keep:
        raise ConfigError("signals", "names no recorded signal (t is always there)",
                          ", ".join(allowed))
    return (tuple(all_signals[i] for i in keep),
            np.ascontiguousarray(np.asarray(record_rows, dtype=np.int64)[keep]))


def parse_signal_list(text: str | Sequence[str] | None) -> list[str] | None:
    """``"x_m, x_s"`` or ``["x_m", "x_s"]`` as a list of names; None for None."""
    if text is None:
        return None
    items = text.split(",") if isinstance(text, str) else list(text)
    names = [str(n).strip() for n in items if str(n).strip()]
    if not names:
        raise ConfigError("signals", "no signal named", "comma-separated signal names")
    return names


def ring_length_bound(channels, period_s: float, n_samples: int) -> int:
    """Slots a delay channel's ring may need: the longest delay in ticks, plus two."""
    longest = max(c.constant_s + c.variable_s for c in channels)
    return min(n_samples, int(math.ceil(longest / period_s)) + 2)
