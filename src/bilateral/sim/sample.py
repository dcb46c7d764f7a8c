"""The chunk of samples every world runs, written once: its copies, its loop, its tail.

A world's sample is its own (the numbered order in its module docstring); what
follows the actuation is the same in every world and is written here once::

    record     the signals at t_k (every ``record_every``-th sample)
    physics    the world's plant over the sample, currents held (n_sub sub-steps)
    means      the sub-step means of the true forces (f_op, f_env, f_obj), recorded
    health     stop if a state is non-finite or runs away
    (after the last sample) write the chunk's state back, and the world's private inputs

:func:`chunk_runner` builds a world's ``_run_chunk`` from its phases:

``prepare(p, inputs, lo, width, lanes) -> work``
    The chunk's private view of the world's inputs (intent rows per lane, a copy of
    the ring buffer, whether the functional observer runs), once per chunk.
``head(p, s, work, k, lanes, period_s)``
    The world's sample ``k`` up to and including the actuation (operator, sensing,
    channels, controllers, actuation), zeroing the sub-step sums it records.
``physics(p, s, lanes, n_sub, dt, physics_rows)``
    The world's plant: the roster's (:func:`bilateral.sim.phases.physics_phase`) or the
    world's own (the grasped object, the single motor).
``finish(inputs, work, lo, width)``
    Writes the chunk's private inputs back (the network worlds' ring), else nothing.

Why a factory and not a function taking the phases as arguments: numba does not
inline a kernel passed as an argument, but it does inline one that the compiled
function reads as a constant (a global, or here a closure's free variable), so the
chunk built here is, after inlining, the same code as the one written out in each
world before (the golden test: the same bits; ``bench/simd_report.py``: the same
packed instructions). Only the two compiled entries (``_vector_chunk``,
``_one_lane``) stay in each world's file: a ``cache=True`` function must be a
module's top-level function for numba to find it again.
"""

from __future__ import annotations

from collections.abc import Callable

from numba import njit

from ._shared import (
    chunk_columns,
    chunk_copy,
    chunk_copy_3d,
    chunk_health,
    chunk_index,
    chunk_record,
    chunk_record_means,
    chunk_write_back,
    chunk_write_back_3d,
    rows_at_sample_start,
    rows_before_band,
)


@njit(inline="always", cache=True)
def no_inputs_back(inputs, work, lo, width):
    """``finish`` of a world whose chunk keeps no private copy of its inputs."""
    return None


def intent_prepare(uses_fobs: Callable) -> Callable:
    """``prepare`` of a world whose inputs are the intents, ``(intent_x, intent_v, intent_row)``.

    The chunk's work is ``(intent_x, intent_v, src, with_fobs)``: the distinct intended
    motions, each lane's row of them, and whether the functional observer runs in the
    chunk (``uses_fobs(p, lanes)``, :func:`bilateral.sim.phases.uses_functional_observer`).
    """

    @njit(inline="always")
    def prepare(p, inputs, lo, width, lanes):
        intent_x, intent_v, intent_row = inputs
        return intent_x, intent_v, chunk_index(intent_row, lo, width, lanes), uses_fobs(p, lanes)

    return prepare


def channel_prepare(uses_fobs: Callable) -> Callable:
    """``prepare`` of a world with two delayed channels (``network``, ``teleop``).

    Its inputs are ``(ring, plan_meas, plan_ctrl, intent_x, intent_v, intent_row)``; the
    chunk's work is ``(r, plan_meas, plan_ctrl, intent_x, intent_v, src, col, with_fobs)``:
    the chunk's own copy of the ring (written back by :func:`ring_back`), the plans, the
    intents and each lane's row of them, the batch column each lane mirrors, and whether
    the functional observer runs in the chunk.
    """

    @njit(inline="always")
    def prepare(p, inputs, lo, width, lanes):
        ring, plan_meas, plan_ctrl, intent_x, intent_v, intent_row = inputs
        return (chunk_copy_3d(ring, lo, width, lanes), plan_meas, plan_ctrl, intent_x, intent_v,
                chunk_index(intent_row, lo, width, lanes), chunk_columns(lo, width, lanes),
                uses_fobs(p, lanes))

    return prepare


@njit(inline="always", cache=True)
def ring_back(inputs, work, lo, width):
    """``finish`` of the channel worlds: the chunk's ring back into the batch's."""
    chunk_write_back_3d(inputs[0], work[0], lo, width)


def _leading_rows(sum_rows: tuple[int, ...]) -> Callable:
    """``n_at_start(record_rows)``: how many leading record rows are not sub-step sums.

    Up to four sums are told apart by their rows (-1 stands in for a missing one): a first
    pass strips the trailing ``a``/``b`` rows, a second the ``c``/``d`` rows before them.
    More than two that form one contiguous band of rows (a world with a hand or a wall on
    each of several devices) are told apart by the band's bounds, in any order.
    """
    first, last = (min(sum_rows), max(sum_rows)) if sum_rows else (0, -1)
    band = len(sum_rows) > 2 and sorted(sum_rows) == list(range(first, last + 1))
    if band:
        @njit(inline="always")
        def n_at_start_band(record_rows):
            return rows_before_band(record_rows, first, last)

        return n_at_start_band
    if len(sum_rows) > 4:
        raise ValueError(f"more than four sub-step sum rows must be one contiguous band, got {sum_rows}")
    # a row no record row equals (-1) stands in for a missing sum
    sum_a, sum_b, sum_c, sum_d = (*sum_rows, -1, -1, -1, -1)[:4]
    if len(sum_rows) <= 2:
        # one pass (a second, for c and d, would strip nothing: about 110 numba statements
        # less in every such world's loop, to type, lower and optimise)
        @njit(inline="always")
        def n_at_start_pair(record_rows):
            return rows_at_sample_start(record_rows, sum_a, sum_b)

        return n_at_start_pair

    @njit(inline="always")
    def n_at_start(record_rows):
        n_start = rows_at_sample_start(record_rows, sum_a, sum_b)
        return rows_at_sample_start(record_rows[:n_start], sum_c, sum_d)

    return n_at_start


def chunk_runner(prepare: Callable, head: Callable, physics: Callable, physics_rows: tuple,
                 sum_rows: tuple[int, ...], health_rows: tuple[int, ...],
                 health_kinds: tuple[int, ...], finish: Callable = no_inputs_back) -> Callable:
    """A world's ``_run_chunk(P, S, inputs, cfg, status, lo, width, lanes)`` from its phases.

    Parameters
    ----------
    prepare, head, physics, finish : numba functions (``inline="always"``)
        The world's phases, as in the module docstring.
    physics_rows : tuple of int
        The constant rows the physics phase works on.
    sum_rows : tuple of int
        State rows of the sub-step sums, recorded (as means) after the physics; they
        come last in the world's ``RECORD_ROWS``; ``()`` if none. More than two are either
        one contiguous band of state rows (the multilateral world's hands and walls, any
        order) or at most four, ``(c, d, a, b)`` last in that order (the arm world's hand and
        wall forces in the plane).
    health_rows, health_kinds : tuple of int
        The rows the health check reads and their kinds (``_shared.POSITION``, ...).

    Returns
    -------
    numba function
        ``_run_chunk``: samples ``k_start <= k < k_end`` of elements ``lo .. lo + width
        - 1`` on private ``(rows, lanes)`` copies of their columns (lanes beyond ``width``
        repeat the last element, computed and discarded), written back at the end with
        the last completed sample in ``done_step``. ``lanes`` must be a literal at the
        call site (``LANES`` or 1), so that it is a compile-time constant.
    """
    n_at_start = _leading_rows(tuple(sum_rows))

    @njit(inline="always")
    def run_chunk(P, S, inputs, cfg, status, lo, width, lanes):
        period_s, n_sub, record_every, x_limit, v_limit, k_start, k_end = cfg
        out, record_rows, fail_code, fail_step, fail_value, done_step = status
        dt = period_s / n_sub
        # the sub-step means come last in the record, stored after the physics
        n_start = n_at_start(record_rows)
        p = chunk_copy(P, lo, width, lanes)
        s = chunk_copy(S, lo, width, lanes)
        work = prepare(p, inputs, lo, width, lanes)
        k_done = k_end - 1
        for k in range(k_start, k_end):
            head(p, s, work, k, lanes, period_s)
            # the signals at t_k, before the physics moves the state
            rec = k % record_every == 0
            k_rec = k // record_every
            if rec:
                chunk_record(out, s, record_rows, n_start, k_rec, lo, width)
            physics(p, s, lanes, n_sub, dt, physics_rows)
            # the sub-step means over this sample, and health of x[k+1]
            if rec:
                chunk_record_means(out, s, record_rows, n_start, n_sub, k_rec, lo, width)
            if chunk_health(s, health_rows, health_kinds, x_limit, v_limit, lanes, width, lo, k,
                            fail_code, fail_step, fail_value):
                k_done = k
                break
        chunk_write_back(S, s, lo, width, done_step, k_done)
        finish(inputs, work, lo, width)

    return run_chunk
