"""Record arrays reused from earlier runs of the same shape, once nothing refers to them.

A batched run writes its record into fresh memory, and the first write of each page
costs the operating system a page fault and a page of zeros: for the benchmark's
152 MB record (B = 1000, 10 s, every 10th sample, ``bench/run.py``) about 45-70 ms of a
0.4-0.5 s run, measured on the 2-core machine (``bench/README.md``). A study that runs
the same shape again and again (a gain at a time, a Monte Carlo loop, a sweep's chunks
on a worker) pays that every time, since freed memory of that size goes back to the
operating system. So the last :data:`KEEP` records of the shape asked for last are
kept, and one that no Trajectory, signal, slice or error refers to any more is handed
out again instead of new memory. Every element of a record is written by its run (the
loops fill it; :func:`~bilateral.sim.segments.blank_unrun` the samples an unstable
element did not reach), so a reused record gives the same bits as a fresh one.

Whether a record is free is read from its reference count: every NumPy view of it
(each signal of a Trajectory is one, and so is a view of a view) holds a reference to
it, so a count of only this module's own references means nothing can read it. Why
two: ``traj = simulate(...)`` in a loop still holds the last result while the next
call asks for memory, so one record is in use and the other is free.

What it costs: up to :data:`KEEP` records of the last shape stay allocated after the
run that used them (only records of :data:`MIN_BYTES` to :data:`MAX_BYTES`); a run of
another shape first lets the free ones go, and :func:`kept_free_bytes` counts them as
available memory for the memory check (:mod:`bilateral.sim.recording`). :func:`release`
lets them go at once.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable

import numpy as np

KEEP = 2
MIN_BYTES = 16 * 2**20  # below this a fresh record's page faults take under ~5 ms
MAX_BYTES = 2**30  # never hold more than this per record after its run

_KEPT: list[np.ndarray] = []  # oldest first
_LOCK = threading.Lock()  # simulations may run from several threads at once (Dask)
# the references of a kept record that no one else holds: its slot in _KEPT and the
# argument of sys.getrefcount (read as ``sys.getrefcount(_KEPT[i])``: no loop variable)
_OWN_REFERENCES = 2


def _counts_work() -> bool:
    """Whether reference counts read as this module expects (CPython's do); else nothing is kept."""
    probe = [np.empty(1)]
    alone = sys.getrefcount(probe[0]) == _OWN_REFERENCES
    view = probe[0][:]
    return alone and sys.getrefcount(probe[0]) > _OWN_REFERENCES and view.base is probe[0]


_ENABLED = _counts_work()


def _free_indices() -> list[int]:
    return [i for i in range(len(_KEPT)) if sys.getrefcount(_KEPT[i]) == _OWN_REFERENCES]


def record_array(shape: tuple[int, int, int],
                 allocate: Callable[[int, int, int], np.ndarray]) -> np.ndarray:
    """A ``shape`` float64 record: a free kept one of that shape, else ``allocate(*shape)``.

    The contents are undefined either way (the loop writes every element).
    """
    nbytes = 8 * shape[0] * shape[1] * shape[2]
    if not _ENABLED or not MIN_BYTES <= nbytes <= MAX_BYTES:
        return allocate(*shape)
    with _LOCK:
        free = _free_indices()
        for i in free:
            if _KEPT[i].shape == shape:
                record = _KEPT.pop(i)
                _KEPT.append(record)  # the most recently used last
                return record
        # another shape, or every kept one in use: let the free ones go first, so that the
        # new record and the kept ones are never allocated at once
        for i in reversed(free):
            del _KEPT[i]
        record = allocate(*shape)
        if record[:0].base is not record:  # its views would not refer to it: not countable
            return record
        _KEPT.append(record)
        del _KEPT[:-KEEP]
        return record


def kept_free_bytes() -> int:
    """Bytes of the kept records that nothing refers to (memory a new run may take)."""
    with _LOCK:
        return sum(_KEPT[i].nbytes for i in _free_indices())


def release() -> None:
    """Let every kept record go (the memory of those no one refers to returns at once)."""
    with _LOCK:
        _KEPT.clear()
