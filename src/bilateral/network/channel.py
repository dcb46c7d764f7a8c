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

import math

import numpy as np
from numba import njit

from .. import _threads
from ..errors import ConfigError
from . import pcg64
from .delay import (
    TICK_TOLERANCE,
    DelayParams,
    PacketSchedule,
    arrival_ticks,
    newest_by_tick,
    packet_schedule,
    raw_delays,
)

#: the delivery plans' integer type (sequence numbers, -1 before the first arrival)
PLAN_DTYPE = np.int32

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
                  seeds: list, allocate=None, compiled: bool | None = None) -> tuple[np.ndarray, int]:
    """Newest sequence number held at each tick, per batch element, and the ring length.

    Parameters
    ----------
    params_list : list of DelayParams, length B
    n_ticks : int
        Number of samples of the run (one packet is sent per sample).
    period_s : float
    seeds : list, length B
        Seed of each element's schedule (int or sequence of int).
    allocate : callable, optional
        ``allocate(B, T)`` returns the uninitialised int32 plan (the simulator passes
        an anonymous map, for the reason of :func:`bilateral.sim.loop.allocate_record`);
        default ``np.empty``.
    compiled : bool, optional
        Build the plans in compiled code (``True``) or with NumPy's array functions
        (``False``); default: compiled from :data:`COMPILED_PLANS_FROM` distinct
        schedules on. The plans are the same either way (tested).

    Returns
    -------
    plan : ndarray of int32, shape (B, n_ticks)
        ``-1`` until the first packet arrives. (int32: half the memory of int64, and a
        sequence number is below ``n_ticks``; a run of 2**31 samples is refused.)
    length : int
        Ring length needed by these schedules.

    Notes
    -----
    Equal to :func:`~bilateral.network.delay.newest_by_tick` and
    :func:`ring_length` of each element's :func:`packet_schedule` (tested), in one
    compiled pass per schedule instead of a dozen array passes. Elements with the
    same channel and seed (a sweep over gains) share one schedule. The schedules of
    the models drawn only from uniform variates (variable part ``none`` or
    ``uniform``, loss ``none`` or ``independent``, any duplication) are drawn in
    that compiled pass too, from the same streams as
    :func:`~bilateral.network.delay.raw_delays` (:mod:`bilateral.network.pcg64`);
    the others are drawn by NumPy first. Distinct schedules are spread over
    threads (:mod:`bilateral._threads`).
    """
    if n_ticks >= np.iinfo(PLAN_DTYPE).max:
        raise ConfigError("sim.duration_s", f"{n_ticks} samples do not fit a delivery plan",
                          f"fewer than {np.iinfo(PLAN_DTYPE).max} samples")
    batch = len(params_list)
    rows: dict[tuple, int] = {}
    row_of = np.empty(batch, dtype=np.int64)
    keys: list[tuple] = []
    key_channel: list[int] = []  # each schedule's channel among the distinct ones
    # channels by value, looked up by identity first: a batch usually shares a few parameter
    # objects, and hashing a frozen dataclass per element was a third of this function's Python
    canonical: dict[DelayParams, int] = {}
    by_id: dict[int, int] = {}
    for b, (params, seed) in enumerate(zip(params_list, seeds, strict=True)):
        which = by_id.get(id(params))
        if which is None:
            which = by_id[id(params)] = canonical.setdefault(params, len(canonical))
        key = (which, seed if type(seed) is tuple else tuple(np.atleast_1d(seed).tolist()))
        row = rows.get(key)
        if row is None:
            row = rows[key] = len(keys)
            keys.append((params, seed))
            key_channel.append(which)
        row_of[b] = row
    n_rows = len(keys)
    if not (n_rows >= COMPILED_PLANS_FROM if compiled is None else compiled):
        return _numpy_plans(keys, row_of, n_ticks, period_s, allocate)
    # the parameter rows and the entropy of all schedules at once (per schedule, this
    # Python was about a sixth of the plans' time for a batch of 1000: 6.6-10 of 47-57 ms)
    channels = list(canonical)
    which_of = np.array(key_channel, dtype=np.int64)
    par = np.array([_parameter_row(c) for c in channels]).reshape(-1, N_ROW_PAR)[which_of]
    entropy, n_words, handled = pcg64.entropy_rows([seed for _, seed in keys], (0,))
    handled &= np.array([drawn_in_plan(c) for c in channels], dtype=bool)[which_of]
    given_of = np.full(n_rows, -1, dtype=np.int64)  # a schedule's row among those NumPy drew
    given_rows = np.flatnonzero(~handled)
    given_of[given_rows] = np.arange(given_rows.size)
    given = [raw_delays(keys[r][0], n_ticks, period_s, keys[r][1]) for r in given_rows]
    # the seeded generator of each stream (the delay, loss and duplication children, as
    # raw_delays: the spawn key's one word, the last, is the child's index)
    drawn = np.flatnonzero(given_of < 0)
    states = np.zeros((n_rows, 3, 4), dtype=np.uint64)
    for child in (_DELAY_CHILD, _LOSS_CHILD, _DUP_CHILD):
        entropy[drawn, n_words[drawn] - 1] = child
        states[drawn, child] = pcg64.seeded_states(entropy[drawn], n_words[drawn])
    given_delay = np.empty((max(len(given), 1), n_ticks))
    given_dup = np.empty((max(len(given), 1), n_ticks))
    for g, (delay, dup) in enumerate(given):
        given_delay[g], given_dup[g] = delay, dup
    del given
    first = np.unique(row_of, return_index=True)[1]  # the first element of each schedule
    plan = _new_plan(allocate, batch, n_ticks)
    longest = np.zeros(n_rows, dtype=np.int64)
    _threads.run_ranges(_plan_rows, (par, states, given_of, given_delay, given_dup, first,
                                     float(period_s),
                                     TICK_TOLERANCE, plan, longest), 0, n_rows)
    # elements that share a schedule with an earlier one: a copy of its plan
    shared = np.flatnonzero(first[row_of] != np.arange(batch))
    if shared.size:
        plan[shared] = plan[first[row_of[shared]]]
    return plan, int(longest.max(initial=0)) + 1


#: from this many distinct schedules on, :func:`delivery_plan` builds them in compiled code;
#: fewer (a single run, a small batch) take NumPy's array functions, about 0.2 ms a schedule,
#: and spare a cold start the compile of the plan pass (about 1 s of CPU, :func:`_plan_rows`)
COMPILED_PLANS_FROM = 64


def _numpy_plans(keys: list, row_of: np.ndarray, n_ticks: int, period_s: float,
                 allocate) -> tuple[np.ndarray, int]:
    """:func:`delivery_plan` by :func:`packet_schedule` and :func:`newest_by_tick` per schedule."""
    plan = _new_plan(allocate, row_of.shape[0], n_ticks)
    length = 1
    rows = np.empty((len(keys), n_ticks), dtype=PLAN_DTYPE)
    for r, (params, seed) in enumerate(keys):
        schedule = packet_schedule(params, n_ticks, period_s, seed)
        rows[r] = newest_by_tick(schedule, n_ticks)
        length = max(length, ring_length(schedule))
    np.take(rows, row_of, axis=0, out=plan)
    return plan, length


def _new_plan(allocate, batch: int, n_ticks: int) -> np.ndarray:
    """The uninitialised ``(B, T)`` plan: ``allocate``'s, or NumPy's."""
    return allocate(batch, n_ticks) if allocate is not None else np.empty((batch, n_ticks), dtype=PLAN_DTYPE)


def drawn_in_plan(params: DelayParams) -> bool:
    """Whether :func:`delivery_plan` draws this channel's schedule in compiled code."""
    uniform_only = params.variable in ("none", "uniform") or params.variable_s == 0.0
    return uniform_only and params.loss in ("none", "independent")


def _parameter_row(params: DelayParams) -> list[float]:
    """A channel's row of :func:`_plan_rows` parameters (columns ``R_*``)."""
    row = [0.0] * N_ROW_PAR
    row[R_CONSTANT] = params.constant_s
    row[R_UNIFORM] = params.variable_s if params.variable == "uniform" else 0.0
    row[R_LOSS] = params.loss_probability if params.loss == "independent" else -1.0
    row[R_DUP] = params.duplicate_probability
    row[R_DUP_LAG] = params.duplicate_lag_s
    row[R_FIFO] = 1.0 if params.delivery == "order_preserving" else 0.0
    return row


# the columns of a schedule's row of parameters in _plan_rows
R_CONSTANT, R_UNIFORM, R_LOSS, R_DUP, R_DUP_LAG, R_FIFO = range(6)
N_ROW_PAR = 6
# the children of a schedule's seed: delay, loss, duplication (as raw_delays)
_DELAY_CHILD, _LOSS_CHILD, _DUP_CHILD = 0, 1, 2


@njit(cache=True, nogil=True)
def _plan_rows(par, states, given_of, given_delay, given_dup, first, period_s, tolerance, plan,
               longest, lo, hi):
    """Schedules ``lo .. hi - 1``: drawn (or given), then their plans into their first element's row.

    A drawn schedule is :func:`~bilateral.network.delay.raw_delays` of a model made of
    uniform variates only, the same operations on the same variates in the same order:
    the delay stream ``constant + (0 + v u)``; the loss stream ``u < p`` (lost: ``inf``);
    the duplication stream, ``n`` draws ``u < p_dup`` and then ``n`` lags ``0 + lag u``
    (``states``: the three streams' seeded generators, :mod:`~bilateral.network.pcg64`).

    Then the newest sequence number held per tick and the longest delay in ticks. With
    FIFO delivery a copy first waits behind every earlier-sent copy (the order-preserving
    rule of :func:`~bilateral.network.delay.packet_schedule`, same arithmetic). A copy sent
    at tick ``k`` with delay ``d`` arrives at tick ``k + max(ceil(d / T - tolerance), 0)``
    (as :func:`~bilateral.network.delay.arrival_ticks`); lost copies (``inf``) never arrive.

    Notes
    -----
    One function with one copy of the generator and no compiled helpers: its cold compile is
    what a batch of :data:`COMPILED_PLANS_FROM` schedules or more adds to a world's. (As three
    compiled functions, the draws inlined here and the generator and the plan called, it took
    1.3-2.0 s of CPU to compile after a world's loop, against 0.95-1.7 s as one with the
    ``i128`` step of :mod:`~bilateral.network.pcg64`; fresh cache, loaded 2-core machine.)
    """
    n_ticks = plan.shape[1]
    delay = np.empty(n_ticks)
    dup = np.empty(n_ticks)
    u = np.empty(2 * n_ticks)
    for r in range(lo, hi):
        g = given_of[r]
        p_dup = par[r, R_DUP]
        if g >= 0:
            delay_s, dup_s = given_delay[g], given_dup[g]
        else:
            delay_s, dup_s = delay, dup
            constant, v = par[r, R_CONSTANT], par[r, R_UNIFORM]
            p_loss, lag = par[r, R_LOSS], par[r, R_DUP_LAG]
            # the three streams in turn through one copy of the generator (each inlined copy
            # cost 0.15 s of cold compile); a stream that is not drawn is skipped as in raw_delays
            for child in range(3):
                if child == _DELAY_CHILD:
                    count = n_ticks if v != 0.0 else 0
                elif child == _LOSS_CHILD:
                    count = n_ticks if p_loss >= 0.0 else 0
                else:
                    count = 2 * n_ticks if p_dup > 0.0 else 0
                s_hi, s_lo = states[r, child, 0], states[r, child, 1]
                inc_hi, inc_lo = states[r, child, 2], states[r, child, 3]
                for k in range(count):
                    u[k], s_hi, s_lo = pcg64.next_double(s_hi, s_lo, inc_hi, inc_lo)
                if child == _DELAY_CHILD:
                    if count:
                        for k in range(n_ticks):
                            delay[k] = constant + (0.0 + v * u[k])
                    else:
                        for k in range(n_ticks):
                            delay[k] = constant + 0.0
                elif count and child == _LOSS_CHILD:
                    for k in range(n_ticks):
                        if u[k] < p_loss:
                            delay[k] = np.inf
                elif count:
                    for k in range(n_ticks):
                        duplicated = u[k] < p_dup and math.isfinite(delay[k])
                        dup[k] = delay[k] + (0.0 + lag * u[n_ticks + k]) if duplicated else np.inf
        newest = plan[first[r]]
        for j in range(n_ticks):
            newest[j] = -1
        fifo = par[r, R_FIFO] > 0.5
        most = 0
        latest = -np.inf
        # one loop over the copies in the order sent (original of k, duplicate of k, ...): copy c
        # is of packet c >> shift; without duplicates (shift 0) dup_s is not read. (Written as a
        # loop over the copies of each packet, or with the copy's arithmetic in an inlined
        # helper, LLVM made this 4-6x slower; measured.)
        shift = 1 if p_dup > 0.0 else 0
        for c in range(n_ticks << shift):
            k = c >> shift
            d = dup_s[k] if c & shift else delay_s[k]
            if math.isfinite(d):
                send = k * period_s
                if fifo:
                    arrival = send + d
                    latest = arrival if arrival > latest else latest
                    d = latest - send
                lag_ticks = math.ceil(d / period_s - tolerance)
                ticks = lag_ticks if lag_ticks > 0 else 0
                most = max(most, ticks)
                tick = k + ticks
                # copies come in the order sent, so k is the newest yet at any tick: a plain store
                if tick < n_ticks:
                    newest[tick] = k
        longest[r] = most
        # the running maximum: what the receiver holds is the newest arrived by each tick
        held = -1
        for j in range(n_ticks):
            held = max(held, newest[j])
            newest[j] = held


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
    # read, then select: the load is unconditional (slot -1 % L is a valid slot), so the lanes
    # take no branch; arrivals are irregular, and the branch they took cost the network world
    # 14 % of its batched loop (measured: 0.181 s against 0.156 s for a batch of 1000)
    value = ring[row, planned_seq % ring.shape[1], b]
    newer = planned_seq > held_seq
    return (float(planned_seq) if newer else held_seq), (value if newer else held_value)
