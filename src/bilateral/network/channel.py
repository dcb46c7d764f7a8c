"""The in-loop network channel: a ring buffer of sent payloads and a newest-packet receiver.

The delays are drawn before the run (:func:`bilateral.network.delay.packet_schedule`)
and turned into a *delivery plan*: for every receiver tick, the sequence number
of the newest packet that has arrived (:func:`bilateral.network.delay.newest_by_tick`).
Inside the numba sample loop the sender writes its payload into slot
``k % L`` of a ring buffer at tick ``k``, and the receiver at tick ``j`` looks up
the planned sequence number ``n = plan[j]``: if it is newer than what it holds,
it copies slot ``n % L``. The ring is long enough (``L > `` the longest finite
delay in samples) that slot ``n % L`` still holds packet ``n`` when it arrives.
Lost packets never appear in the plan, so they are never invented; a packet
overtaken by a newer one is never used; the receiver knows the age of its data,
``j - n`` samples.

All state is explicit: the ring ``(n_rows, L, B)`` and the receiver's held
sequence number and payload in the caller's state array.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .delay import TICK_TOLERANCE, DelayParams, PacketSchedule, arrival_ticks, raw_delays

# the two directions' schedules are drawn from the children (sim.seed, stream) of a run's seed:
# distinct streams, so the control and measurement delays are independent; the simulator and
# the real-time emulated channel use the same streams
CONTROL_STREAM, MEASUREMENT_STREAM = 1, 2


def ring_length(*schedules: PacketSchedule) -> int:
    """Slots a ring buffer needs so that every delivered copy is still in it on arrival."""
    longest = 0
    for sched in schedules:
        k = np.arange(sched.n_packets, dtype=np.int64)
        for ticks in arrival_ticks(sched):
            ok = ticks < np.iinfo(np.int64).max
            if ok.any():
                longest = max(longest, int((ticks[ok] - k[ok]).max()))
    return longest + 1


def delivery_plan(params_list: list[DelayParams], n_ticks: int, period_s: float,
                  seeds: list) -> tuple[np.ndarray, int]:
    """Newest sequence number held at each tick, per batch element, and the ring length.

    Parameters
    ----------
    params_list : list of DelayParams, length B
    n_ticks : int
        Number of samples of the run (one packet is sent per sample).
    period_s : float
    seeds : list, length B
        Seed of each element's schedule (int or sequence of int).

    Returns
    -------
    plan : ndarray of int64, shape (B, n_ticks)
        ``-1`` until the first packet arrives.
    length : int
        Ring length needed by these schedules.

    Notes
    -----
    Equal to :func:`~bilateral.network.delay.newest_by_tick` and
    :func:`ring_length` of each element's :func:`packet_schedule` (tested), in one
    compiled pass over the schedule instead of a dozen array passes: the delivery
    plans dominated a batched network run otherwise. Elements with the same
    channel and seed (a sweep over gains) share one schedule.
    """
    batch = len(params_list)
    # one row of draws per distinct (channel, seed): a sweep over gains shares one schedule
    rows: dict[tuple, int] = {}
    row_of = np.empty(batch, dtype=np.int64)
    draws: list[tuple[np.ndarray, np.ndarray | None, bool]] = []
    for b, (params, seed) in enumerate(zip(params_list, seeds, strict=True)):
        key = (params, tuple(np.atleast_1d(seed).tolist()))
        if key not in rows:
            rows[key] = len(draws)
            delay, dup = raw_delays(params, n_ticks, period_s, seed)
            # a run without duplicates has no second copy to walk through
            draws.append((delay, dup if params.duplicate_probability > 0.0 else None,
                          params.delivery == "order_preserving"))
        row_of[b] = rows[key]
    n_rows = len(draws)
    delays = np.empty((n_rows, n_ticks))
    dups = np.empty((n_rows, n_ticks))
    copies = np.empty(n_rows, dtype=np.int64)
    fifo = np.empty(n_rows, dtype=np.bool_)
    for r, (delay, dup, order) in enumerate(draws):
        delays[r] = delay
        copies[r] = 1 if dup is None else 2
        if dup is not None:
            dups[r] = dup
        fifo[r] = order
    del draws
    longest = np.zeros(n_rows, dtype=np.int64)
    # the parallel version costs 3 s more to compile, once: only a large batch repays that
    plans = _plans if batch >= PARALLEL_PLANS_FROM else _plans_serial
    plan = plans(delays, dups, copies, fifo, row_of, float(period_s), TICK_TOLERANCE, longest)
    return plan, int(longest.max(initial=0)) + 1


#: batches of at least this many elements build their plans in parallel (:func:`_plans`);
#: smaller ones (a single run, a batch of a few) serially (:func:`_plans_serial`), which
#: compiles in a fraction of the time (3.4 s of a single network run's 11 s cold start)
PARALLEL_PLANS_FROM = 64


@njit(cache=True)
def _plans_serial(delays, dups, copies, fifo, row_of, period_s, tolerance, longest):
    """:func:`_plans` in one thread (same plans: integers, each row on its own)."""
    # (loops, not np.full and row assignment: those two took 1.7 s of its 2.2 s compile)
    plan = np.empty((row_of.shape[0], delays.shape[1]), dtype=np.int64)
    first = np.empty(delays.shape[0], dtype=np.int64)
    for r in range(first.shape[0]):
        first[r] = -1
    for b in range(row_of.shape[0]):
        r = row_of[b]
        if first[r] < 0:
            first[r] = b
            longest[r] = _newest_and_longest(delays[r], dups[r], copies[r], fifo[r], period_s,
                                             tolerance, plan[b])
        else:
            src = first[r]
            for j in range(plan.shape[1]):
                plan[b, j] = plan[src, j]
    return plan


@njit(parallel=True, cache=True)
def _plans(delays, dups, copies, fifo, row_of, period_s, tolerance, longest):
    """:func:`_newest_and_longest` of every distinct schedule, in parallel: the ``(B, T)`` plan.

    Distinct schedules are computed once (into the first element that uses them)
    and copied to the other elements that share them. The plan is allocated
    here, by numba, for the reason given in :func:`bilateral.sim.loop.allocate_record`
    (no transparent-huge-page compaction stall on first touch).
    """
    plan = np.empty((row_of.shape[0], delays.shape[1]), dtype=np.int64)
    n_rows = delays.shape[0]
    first = np.empty(n_rows, dtype=np.int64)  # (loops for the reason of _plans_serial)
    for r in range(n_rows):
        first[r] = -1
    for b in range(row_of.shape[0]):
        if first[row_of[b]] < 0:
            first[row_of[b]] = b
    for r in prange(n_rows):
        longest[r] = _newest_and_longest(delays[r], dups[r], copies[r], fifo[r], period_s,
                                         tolerance, plan[first[r]])
    for b in prange(row_of.shape[0]):
        src = first[row_of[b]]
        if src != b:
            for j in range(plan.shape[1]):
                plan[b, j] = plan[src, j]
    return plan


@njit(cache=True)
def _newest_and_longest(delay_s, duplicate_delay_s, n_copies, fifo, period_s, tolerance, newest):
    """Newest sequence number held per tick (into ``newest``) and the longest delay in ticks.

    With ``fifo`` the copies first wait behind every earlier-sent copy (the
    order-preserving rule of :func:`~bilateral.network.delay.packet_schedule`,
    same arithmetic). The arrival tick of a copy sent at tick ``k`` with delay
    ``d`` is ``k + max(ceil(d / T - tolerance), 0)`` (as :func:`arrival_ticks`);
    lost copies (``inf``) never arrive. ``n_copies = 1``: no duplicates were
    drawn (``duplicate_delay_s`` is not read).
    """
    n_ticks = newest.shape[0]
    for j in range(n_ticks):
        newest[j] = -1
    longest = 0
    latest = -np.inf
    for k in range(delay_s.shape[0]):
        send = k * period_s
        for copy in range(n_copies):
            d = delay_s[k] if copy == 0 else duplicate_delay_s[k]
            if np.isfinite(d):
                if fifo:
                    arrival = send + d
                    latest = arrival if arrival > latest else latest
                    d = latest - send
                lag = np.ceil(d / period_s - tolerance)
                ticks = int(lag) if lag > 0.0 else 0
                longest = max(longest, ticks)
                tick = k + ticks
                if tick < n_ticks and k > newest[tick]:
                    newest[tick] = k
    for j in range(1, n_ticks):
        if newest[j - 1] > newest[j]:
            newest[j] = newest[j - 1]
    return longest


@njit(inline="always", cache=True)
def channel_send(ring, row, b, k, value):
    """Write the payload ``value`` of packet ``k`` into row ``row`` of the ring, column ``b``."""
    ring[row, k % ring.shape[1], b] = value


@njit(inline="always", cache=True)
def channel_receive(ring, row, b, planned_seq, held_seq, held_value):
    """Receiver update at one tick.

    Parameters
    ----------
    ring : ndarray, shape (n_rows, L, B)
    row, b : int
        Payload row and batch element.
    planned_seq : int
        Newest sequence number arrived by this tick (from the delivery plan; -1 if none).
    held_seq : float
        Sequence number currently held (-1 before the first packet).
    held_value : float
        Payload currently held.

    Returns
    -------
    seq, value : float
        What the receiver holds after this tick. Only a strictly newer packet
        replaces the held one.
    """
    if planned_seq > held_seq:
        return float(planned_seq), ring[row, planned_seq % ring.shape[1], b]
    return held_seq, held_value
