"""Timing the cheap single-run rows side by side: interleaved single calls, the best of many.

A 10 s single run takes 1.3-2 ms. :func:`run.best_time` times a row as the mean of
back-to-back calls over 0.1 s windows, one row after the other: on this 2-core machine,
shared with other work, such a window is a measure of the CPU share the process got in it
as much as of the code. Measured with the hand-fused single loop alone, five fresh processes
while other processes ran (load average 3-5): every single call's best was 1.344-1.349 ms in
every process, whatever the addresses of its arrays (their offsets in a 4 KiB page differed
from process to process) and whether the process's first call had been 6 s (a compile) or
10 ms; the 0.1 s windows' best was 6.7-7.3 ms. The rows of one run were timed minutes apart,
so their ratio moved with whatever else ran in those minutes (the hand-fused row 27 % between
two runs an hour apart, the engine's 4 %).

So these rows are timed together: each round calls every row a few times back to back (a
block), the rows' blocks in an order that rotates from round to round, each call timed on its
own (``time.perf_counter``; a millisecond call is ~10^5 ticks of its resolution), the garbage
collector off and run between rounds only every few rounds; a row's figure is its best call,
its spread the 10th percentile and the median. Another process can only make a call slower,
never faster, so the best of many calls is the code's own time, and rows that take turns every
few milliseconds see the same machine. Blocks, not single calls in turn: the first call after
another row's runs on caches and branch predictors that row left (measured: the engine's best
single run 1.65 ms in a block, 1.75 ms right after a hand-fused call, whose best is 1.35 ms
either way); the calls after it are the warmed-up steady state that every other row of
``bench/run.py`` times.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import numpy as np

# blocks per row: 600 calls per row, ~3 s in all for the three single-run rows. More rounds,
# more chances of the quiet milliseconds: at 60 (240 calls, ~1 s) a run in which another job
# slowed every call for that second read the engine 7 % slower and the hand-fused loop 3 %
SINGLE_ROUNDS = 150
BLOCK_CALLS = 4  # calls per block
COLLECT_EVERY = 20  # rounds between two garbage collections (outside any timed call)


def interleaved_best(rows: dict[str, Callable[[], object]], rounds: int = SINGLE_ROUNDS,
                     block: int = BLOCK_CALLS) -> dict[str, dict]:
    """Time every row's call in ``rounds`` blocks of ``block`` calls, the rows taking turns.

    Parameters
    ----------
    rows : dict of str to callable
        Each row's call (warmed up by the caller: compiled, caches filled).
    rounds : int
        Blocks per row.
    block : int
        Calls per block, each timed on its own.

    Returns
    -------
    dict of str to dict
        Per row: ``best_s`` (the fastest call), ``p10_s`` and ``median_s`` (the spread),
        ``calls`` and ``result`` (the last call's return value).
    """
    names = list(rows)
    times: dict[str, list[float]] = {name: [] for name in names}
    results: dict[str, object] = {}
    was_enabled = gc.isenabled()
    try:
        for r in range(rounds):
            if r % COLLECT_EVERY == 0:
                gc.collect()  # between timed calls: a collection is never inside one
            gc.disable()
            shift = r % len(names)  # who goes first rotates: no row always follows the same one
            for name in names[shift:] + names[:shift]:
                fn = rows[name]
                for _ in range(block):
                    t0 = time.perf_counter()
                    result = fn()
                    times[name].append(time.perf_counter() - t0)
                results[name] = result
    finally:
        if was_enabled:
            gc.enable()
    out = {}
    for name in names:
        t = np.asarray(times[name])
        out[name] = {"best_s": float(t.min()), "p10_s": float(np.percentile(t, 10)),
                     "median_s": float(np.median(t)), "calls": int(t.size),
                     "result": results.get(name)}
    return out
