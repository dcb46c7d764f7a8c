"""The emulated network's pending store and the receiver's replay window: compiled kernels.

Preallocated arrays updated in place (:class:`~bilateral.realtime.link.Link` owns them), so
nothing grows while the loop runs. :func:`release_due` is the simulator's newest-packet
receiver (``network.delay.newest_by_tick``), released on the tick grid.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# rows of the newest-packet state (float64 array)
R_SEQ, R_T_SEND, R_FLAGS, R_RELEASED_AT, R_T_ECHO = range(5)


@njit(cache=True)
def emulator_push(release_at, seq, t_send, t_echo, flags, values, count, r, s, ts, te, fl, v):
    """Append one packet to the pending store; False if the store is full."""
    n = count[0]
    if n >= release_at.shape[0]:
        return False
    release_at[n] = r
    seq[n] = s
    t_send[n] = ts
    t_echo[n] = te
    flags[n] = fl
    for j in range(values.shape[1]):
        values[n, j] = v[j]
    count[0] = n + 1
    return True


@njit(cache=True)
def release_due(tick, now, peer_offset, max_age, tolerance, window, release_at, seq, t_send,
                t_echo, flags, values, count, seen, newest, current, counters, c_outside, c_repeated,
                c_late, c_superseded, c_newest):
    """Release the pending packets due at tick ``tick`` through the replay window.

    Parameters
    ----------
    tick : float
        The tick being run: entries with ``release_at <= tick`` are released.
    now : float
        Local clock, s (the age window).
    peer_offset : float
        Peer clock minus local clock, s (from the handshake).
    max_age, tolerance : float
        Age window ``-tolerance <= now - t_send_local <= max_age``, s.
    window : int
        Sequence window ``W``: a packet more than ``W`` behind the newest is dropped.
    release_at, seq, t_send, t_echo, flags, values, count
        The pending store (``count[0]`` entries); released entries are removed.
    seen : ndarray of int64, shape (W,)
        ``seen[s % W] == s`` iff sequence ``s`` was received.
    newest : ndarray, shape (5,)
        ``R_SEQ, R_T_SEND, R_FLAGS, R_RELEASED_AT, R_T_ECHO`` of the newest packet
        (seq -1: none yet).
    current : ndarray, shape (6,)
        Values of the newest packet, updated in place.
    counters : ndarray of int64
        Counters, incremented at the given indices.

    Returns
    -------
    int
        1 if a packet became the newest, else 0.

    Notes
    -----
    Of the packets released by one call only the one with the largest sequence
    number can become the newest; the others are late (older than what was
    held before: reordered), superseded (newer than that, but not the newest of
    this tick) or repeated. This is the
    simulator's receiver (``network.delay.newest_by_tick``), and it does not
    depend on the order in which the packets sit in the store. Kept entries are
    compacted in order.
    """
    top = np.int64(newest[R_SEQ])
    held = top
    fresh = 0
    w = 0
    for i in range(count[0]):
        if release_at[i] > tick:
            if w != i:
                release_at[w] = release_at[i]
                seq[w] = seq[i]
                t_send[w] = t_send[i]
                t_echo[w] = t_echo[i]
                flags[w] = flags[i]
                for j in range(values.shape[1]):
                    values[w, j] = values[i, j]
            w += 1
            continue
        s = seq[i]
        age = now - (t_send[i] - peer_offset)
        if age > max_age or age < -tolerance:
            counters[c_outside] += 1
        elif top >= 0 and s <= top - window:
            counters[c_outside] += 1
        elif seen[s % window] == s:
            counters[c_repeated] += 1
        else:
            seen[s % window] = s
            if s > top:
                if fresh:
                    counters[c_superseded] += 1  # the previous best of this tick
                top = s
                fresh = 1
                newest[R_SEQ] = s
                newest[R_T_SEND] = t_send[i]
                newest[R_FLAGS] = flags[i]
                newest[R_RELEASED_AT] = now
                newest[R_T_ECHO] = t_echo[i]
                for j in range(current.shape[0]):
                    current[j] = values[i, j]
            elif s <= held:
                counters[c_late] += 1
            else:
                counters[c_superseded] += 1
    count[0] = w
    counters[c_newest] += fresh
    return fresh
