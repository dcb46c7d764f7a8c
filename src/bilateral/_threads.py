"""The thread pools that run compiled ``nogil`` range entries side by side.

Every batched compiled pass (the sample loops of :mod:`bilateral.sim.loop`, the
delivery plans of :mod:`bilateral.network.channel`) is an entry ``f(*args,
first, end)`` over independent tasks ``first .. end - 1``; this module splits the
range into one contiguous block per thread. Why threads and not numba's
``prange``: ``parallel=True`` costs numba's parfor passes at every cold compile
(3.4 s of the network world's 11.7 s), for loops that only hand out tasks.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from numba import get_num_threads

_POOLS: dict[int, ThreadPoolExecutor] = {}  # by size, made on first use
_POOLS_LOCK = threading.Lock()


def pool(workers: int) -> ThreadPoolExecutor:
    """The pool of ``workers`` threads (made once, never shut down).

    Never shut down because simulations may run from several threads at once (a
    threaded Dask worker), and a pool in use must not go away under another.
    """
    with _POOLS_LOCK:
        if workers not in _POOLS:
            _POOLS[workers] = ThreadPoolExecutor(workers, thread_name_prefix="bilateral-loop")
        return _POOLS[workers]


def cuts(first: int, end: int) -> list[int]:
    """Bounds of one contiguous block of ``first .. end - 1`` per thread (``numba.get_num_threads()``)."""
    n = max(1, min(get_num_threads(), end - first))
    return [first + (end - first) * i // n for i in range(n + 1)]


def run_ranges(entry: Callable, args: tuple, first: int, end: int) -> None:
    """``entry(*args, lo, hi)`` for every block of :func:`cuts`; the first block in this thread."""
    if end - first <= 1:  # one task (a single run): no thread count to ask, nothing to hand out
        entry(*args, first, end)
        return
    bounds = cuts(first, end)
    n = len(bounds) - 1
    futures = [pool(n).submit(entry, *args, bounds[i], bounds[i + 1]) for i in range(1, n)]
    entry(*args, bounds[0], bounds[1])
    for done in futures:
        done.result()
