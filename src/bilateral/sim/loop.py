"""The loop driver every world runs through: tasks, record, segments, Trajectory, errors.

A world's compiled part is one inlined chunk function with the uniform signature
``_run_chunk(P, S, inputs, cfg, status, lo, width, lanes)`` (its sample in the
numbered order, on private ``(rows, lanes)`` copies of its columns) and two
small compiled entries that this module calls (written out in each world's
module in :mod:`bilateral.worlds`, see :data:`LoopSpec`): ``_vector_chunk`` /
``_one_lane``, plain ``@njit(error_model="numpy", nogil=True)`` functions that run
a range of tasks, each an inlined ``_run_chunk`` with ``lanes = LANES`` or ``1`` (a
literal, so the lane loops have a compile-time trip count and vectorise).
:func:`run_tasks` gives each of ``numba.get_num_threads()`` threads one contiguous
range (no ``parallel=True``: see :func:`_spread`).

Why this shape (measured on the 2-core machine with numba 0.68, bilateral world):

* inlining the chunk body twice *into* a ``parallel=True`` function, as the
  loops once did, made numba's parfor passes work on the whole inlined body:
  47 s cold compile; as separate functions called from a small parallel entry,
  15 s, with the same machine code (459 packed instructions) and speed; the
  small parallel entry itself still cost 3.4 s of a network batch's cold
  compile, so the tasks are now handed to threads from Python;
* the chunk functions need ``error_model="numpy"``: under the default
  ``"python"`` model every division carries a zero check that raises, and the
  loop vectoriser gives up (143 packed instructions instead of 459). The
  arithmetic is the same; a zero divisor gives inf/NaN, which the health check
  reports, instead of ``ZeroDivisionError``;
* separate entries compile lazily: a single run compiles only the one-lane
  path, a batch of 16 only the vector path;
* numba does not inline a kernel passed as an argument, so the world's chunk
  body cannot be a parameter of one shared compiled driver; it does inline a
  closure's free variable, so :mod:`.sample` builds each world's chunk from its
  phases (copy, the world's sample, record, physics, health, write-back written
  once), and the world's two compiled entries call it: a ``cache=True`` function
  must be a module's top-level function for numba to find its cache again.

``cfg`` is ``(period_s, n_sub, record_every, x_limit, v_limit, k_start, k_end)``
and ``status`` is ``(out, record_rows, fail_code, fail_step, fail_value,
done_step)`` (``record_rows``: the state rows recorded, a subset of the world's
``RECORD_ROWS`` in its order, see :mod:`bilateral.sim.recording`);
``inputs`` is the world's own tuple of read-only arrays (intents, references,
delivery plans, ...) and of arrays it updates in place (a ring buffer).
"""

from __future__ import annotations

import mmap
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _compile_cache, _threads
from ._shared import LANES, MIN_REAL_LANES
from .records import record_array
from .segments import blank_unrun, run_in_segments, unstable_error
from .trajectory import Trajectory


@dataclass(frozen=True)
class LoopSpec:
    """What the driver needs of a world's compiled loop.

    Attributes
    ----------
    signals : tuple of str
        The world's signals, in the order of the rows of a full record.
    record_rows : ndarray of int64
        The state row each signal is recorded from (the world's ``RECORD_ROWS``;
        sub-step means last).
    health_signals : tuple of str
        Names of the checked states (health code ``c`` is ``health_signals[c - 1]``).
    health_kinds : tuple of int
        Their kinds (``_shared.POSITION``, ``VELOCITY``, ``FINITE``).
    vector_tasks, one_lane_tasks : numba dispatchers (``nogil=True``)
        The world's ``_vector_chunk(P, S, inputs, cfg, status, first, end)``, which
        runs chunks ``first .. end - 1`` of ``LANES`` elements, and ``_one_lane(P, S,
        inputs, cfg, status, first, end)``, which runs elements ``first .. end - 1``
        one at a time (a single run: ``first, first + 1``). Each call runs in one
        thread.
    world : str
        The world's name, for the compile notice.
    variant : str
        ``""`` for the world's whole loop, else what this specialised loop leaves out,
        for the compile notice (e.g. ``"linear walls"``: a loop compiled without the
        non-linear contact models, run for batches that use none; see
        :func:`linear_walls_only`). Each variant compiles and caches on its own.
    compile_s : float
        Typical cold compile of one of the two paths on the 2-core reference
        machine, s (measured: ``bench/compile_times.py``), for the compile notice.
    """

    signals: tuple[str, ...]
    record_rows: np.ndarray
    health_signals: tuple[str, ...]
    health_kinds: tuple[int, ...]
    vector_tasks: Callable
    one_lane_tasks: Callable
    world: str = ""
    compile_s: float = 10.0
    variant: str = ""


def loop_of(world_module, scenarios: Sequence) -> LoopSpec:
    """The loop a world runs for a batch: its ``loop_for(scenarios)`` (a world with
    specialised variants, e.g. ``LOOP_LINEAR``), else its one ``LOOP``."""
    choose = getattr(world_module, "loop_for", None)
    return choose(scenarios) if choose is not None else world_module.LOOP


def linear_walls_only(scenarios: Sequence) -> bool:
    """Whether every scenario's environment is the linear wall (``environment.model``).

    A batch of such scenarios runs a world's loop compiled without the non-linear
    contact models (:func:`bilateral.sim.phases.physics_phase` ``contact_models=False``):
    the same arithmetic on the same rows, so the same bits, and a cold compile that
    does not pay for code the batch never runs (the models and their power functions
    were about a quarter of the network world's). Every ``[environment]`` and
    ``[environment.j]`` section counts; a world without one is linear.
    """
    seen: set[int] = set()  # a batch shares a few section objects: each is read once
    for sc in scenarios:
        for name, section in getattr(sc, "sections", {}).items():
            if id(section) in seen or not (name == "environment" or name.startswith("environment.")):
                continue
            seen.add(id(section))
            if getattr(section, "model", "linear") != "linear":
                return False
    return True


def chunk_plan(batch: int) -> tuple[int, int]:
    """``(n_vector, first_one_lane)``: vector chunks, and the first element run one lane at a time.

    Vector chunks of ``LANES`` elements, then the remainder: one vector chunk padded
    with copies of its last element if it has at least ``MIN_REAL_LANES`` elements,
    else one one-lane task per element (a single run is one such task). Both kinds
    run the same inlined code on the same per-element expressions, so each
    element's result does not depend on which kind ran it: a batch of B is
    bit-for-bit B single runs.
    """
    n_full, rest = divmod(batch, LANES)
    n_vector = n_full + (1 if rest >= MIN_REAL_LANES else 0)
    return n_vector, min(batch, n_vector * LANES)


def run_tasks(spec: LoopSpec, P: np.ndarray, S: np.ndarray, inputs: tuple, cfg: tuple,
              status: tuple) -> None:
    """Run samples ``cfg[5] <= k < cfg[6]`` of every element (one segment)."""
    batch = S.shape[1]
    n_vector, first_one_lane = chunk_plan(batch)
    args = (P, S, inputs, cfg, status)
    if n_vector:
        _spread(spec, "batched", spec.vector_tasks, args, 0, n_vector)
    if first_one_lane < batch:  # (a single run: one task, in this thread)
        _spread(spec, "single-run", spec.one_lane_tasks, args, first_one_lane, batch)


def _spread(spec: LoopSpec, path: str, entry: Callable, args: tuple, first: int, end: int) -> None:
    """Run tasks ``first .. end - 1`` of a compiled range entry on ``numba.get_num_threads()``
    threads, one contiguous block each (the entries release the GIL).

    Why threads and not ``prange``: a ``parallel=True`` entry costs numba's parfor passes,
    3.4 s of the network world's 11.7 s batched cold compile, for a loop that only hands
    out tasks; the tasks are independent columns, so the results are the same bit for bit,
    and the time is the same (measured: 0.254 s against 0.255 s for a bilateral batch of
    1000). The first block runs in this thread, and alone while the entry compiles (its
    compile notice comes first).
    """
    if entry.signatures:
        _threads.run_ranges(entry, args, first, end)
        return
    bounds = _threads.cuts(first, end)
    _call(spec, path, entry, *args, bounds[0], bounds[1])
    if len(bounds) > 2:
        _threads.run_ranges(entry, args, bounds[1], end)


def _call(spec: LoopSpec, path: str, entry: Callable, *args) -> None:
    """Call a compiled entry; before its first compile in this cache, say so in one line.

    A marker file in the keyed cache directory (:mod:`bilateral._compile_cache`)
    records that the path was compiled there, so the notice appears once per
    install or upgrade, not on every run that loads the cached code.
    """
    if entry.signatures:  # compiled or loaded in this process already
        entry(*args)
        return
    variant = f"-{spec.variant.replace(' ', '-')}" if spec.variant else ""
    marker = Path(_compile_cache.CACHE_DIR) / f"compiled-{spec.world}{variant}-{path}"
    if marker.exists():
        entry(*args)
        return
    which = f" ({spec.variant})" if spec.variant else ""
    print(f"bilateral: compiling the {spec.world} world's {path} loop{which}, once per install or upgrade "
          f"(about {spec.compile_s:.0f} s on 2 cores) ...", file=sys.stderr, flush=True)
    start = time.perf_counter()
    entry(*args)
    try:
        marker.write_text(f"{time.perf_counter() - start:.1f} s\n")
    except OSError:
        pass  # an unwritable cache: the notice simply shows again next time


# NumPy asks for transparent huge pages from this size of allocation on (numpy/_core/src/
# multiarray/alloc.c: 4 MiB)
_HUGE_PAGES_FROM = 4 * 2**20
# a private map, as malloc's: Python's anonymous map is shared by default on POSIX (shared
# memory, whose first touch measured 1.5x slower); Windows' is private and has no flags
_PRIVATE = {"flags": mmap.MAP_PRIVATE} if hasattr(mmap, "MAP_PRIVATE") else {}


def allocate_record(n_signals: int, n_records: int, batch: int) -> np.ndarray:
    """An uninitialised ``(n_signals, n_records, batch)`` float64 array for ``out``.

    From 4 MiB on, an anonymous memory map rather than NumPy's allocation. Why:
    NumPy asks the kernel for transparent huge pages on large arrays (``madvise``),
    and where THP defragmentation is ``madvise`` (a common Linux default) the first
    touch then waits for memory compaction. Measured on the 2-core benchmark
    machine for a 152 MB record (B = 1000, 10 s, every 10th sample): 0.33 s to
    touch with NumPy's allocation against 0.045 s with numba's (a C ``malloc``,
    which maps memory of this size without the advice), i.e. longer than the
    simulation itself. A map is what that ``malloc`` did, without the compiled
    function it took (about 0.2 s of every world's cold compile). The map is
    unmapped when the last array on it goes; a map the kernel refuses raises
    ``MemoryError``, as NumPy's allocation does.
    """
    shape = (n_signals, n_records, batch)
    nbytes = 8 * n_signals * n_records * batch
    if nbytes < _HUGE_PAGES_FROM:
        return np.empty(shape)
    try:
        memory = mmap.mmap(-1, nbytes, **_PRIVATE)
    except OSError as err:  # the kernel refused the map: the same error as NumPy's
        raise MemoryError(f"cannot map {nbytes / 2**20:.0f} MiB for a record of shape {shape}: "
                          f"{err.strerror}") from None
    # the array on the map itself, not a reshaped view of one: NumPy points a view's base past
    # any view to the array beneath, so the views of a reshaped view would not refer to it,
    # and records.py reads from the references to a record whether anything still views it
    return np.ndarray(shape, dtype=np.float64, buffer=memory)


def run_loop(spec: LoopSpec, P: np.ndarray, S: np.ndarray, inputs: tuple, t: np.ndarray,
             scenarios: Sequence, progress: bool = False,
             finish: Callable[[dict[str, np.ndarray]], None] | None = None,
             record: tuple[Sequence[str], np.ndarray] | None = None) -> Trajectory:
    """Run a world's loop over the whole horizon and return its :class:`Trajectory`.

    Parameters
    ----------
    spec : LoopSpec
    P, S : ndarray, shape (N_P, B), (N_S, B)
        Parameters and initial state (``S`` is updated in place).
    inputs : tuple of ndarray
        The world's own inputs of ``_run_chunk``.
    t : ndarray, shape (T,)
        Sample times, s.
    scenarios : sequence of Scenario, length B
    progress : bool
        Show a progress bar over the segments.
    finish : callable, optional
        Called with the signal dict before the trajectory is built, to add
        signals computed from the record (offline estimators).
    record : (names, rows), optional
        The signals to record and their state rows
        (:func:`bilateral.sim.recording.select_signals`); default all.

    Raises
    ------
    SimulationUnstable
        An element's state became non-finite or ran away; ``err.trajectory``
        holds the run up to that point (later samples NaN).
    """
    first = scenarios[0]
    sim = first.sim
    every = sim.record_every
    n_samples = t.shape[0]
    batch = len(scenarios)
    names, rows = record if record is not None else (spec.signals, spec.record_rows)
    # a free record of this shape from an earlier run, or fresh memory (records.py: page faults)
    out = record_array((len(rows), (n_samples + every - 1) // every, batch), allocate_record)
    done_step = np.full(batch, -1, dtype=np.int64)
    fail_code = np.zeros(batch, dtype=np.int64)
    fail_step = np.full(batch, -1, dtype=np.int64)
    fail_value = np.zeros(batch)
    status = (out, rows, fail_code, fail_step, fail_value, done_step)

    def run_segment(k0: int, k1: int) -> None:
        cfg = (sim.period_s, sim.substeps, every, sim.runaway_position_m, sim.runaway_velocity_m_s,
               k0, k1)
        run_tasks(spec, P, S, inputs, cfg, status)

    run_in_segments(run_segment, n_samples, every, sim.period_s, fail_code, progress, first.name)
    if np.count_nonzero(fail_code):  # (not .any(): a ufunc reduce, µs on a single run's one element)
        blank_unrun(out, done_step, every)
    tomls = lambda: [sc.to_toml(comments=False) for sc in scenarios]  # noqa: E731 (on first use)
    if finish is None:  # the record as it is: its shapes are right by construction
        traj = Trajectory.of_record(t[::every], names, out, tomls)
    else:
        signals = {name: out[i].T for i, name in enumerate(names)}
        finish(signals)
        traj = Trajectory(t[::every], signals, tomls)
    err = unstable_error(t, fail_code, fail_step, fail_value, spec.health_signals,
                         spec.health_kinds, sim)
    if err is not None:
        err.trajectory = traj
        raise err
    return traj
