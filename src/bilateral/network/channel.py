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
from numba import njit

from .delay import DelayParams, PacketSchedule, arrival_ticks, newest_by_tick, packet_schedule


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
    """
    plans, length = [], 1
    for params, seed in zip(params_list, seeds, strict=True):
        sched = packet_schedule(params, n_ticks, period_s, seed)
        plans.append(newest_by_tick(sched, n_ticks))
        length = max(length, ring_length(sched))
    return np.ascontiguousarray(np.stack(plans)), length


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
