"""The live view's feed: a ring in shared memory the loop writes once per tick, and a mailbox.

The control loop and the view's server are two processes (:mod:`bilateral.view.server`
runs in its own, so that neither its work nor the interpreter lock it would hold can delay
the loop). They share one block of float64::

    [0]            head: ticks written so far
    [1:5]          mailbox, server -> loop: seq, kind (1 tune, 2 stop), field index, value
    [5]            the mailbox seq the loop took last (the server writes the next only then)
    [6:6+R*C]      the ring: R rows of C channels (:data:`CHANNELS`, then the position and
                   force of each further peer of an n-peer run), row = tick count % R

The loop writes a row's channels and then the head: no lock, no wait, nothing allocated,
whatever the server does (a reader that falls behind by more than R rows loses rows, never
the loop its time). The server reads the head, copies the rows it wants, reads the head again
and drops the rows the loop may have overwritten meanwhile.
"""

from __future__ import annotations

import math

import numpy as np

from ..realtime.link import COUNTERS, C

# what the page shows of one side, per tick (axis 0 of a device with n axes)
CHANNELS = ("t", "x", "x_true", "v", "f_hat", "f_true", "x_peer", "f_peer", "i_cmd",
            "lateness_s", "age_s", "mode", "causes", "overruns", "rx_newest", "rx_refused",
            "rx_missing", "log_dropped", "tunings")
CH = {name: j for j, name in enumerate(CHANNELS)}
# the counters of packets refused (not merely late or superseded): the page's "refused"
REFUSED = tuple(C[n] for n in COUNTERS if n in (
    "rx_truncated", "rx_garbage", "rx_bad_version", "rx_bad_mac", "rx_bad_kind",
    "rx_wrong_session", "rx_bad_value", "rx_repeated", "rx_outside_window", "rx_reflected",
    "rx_bad_role", "rx_bad_axes", "rx_wrong_link"))
HEAD, MAIL, TAKEN, RING0 = 0, 1, 5, 6
TUNE, STOP = 1, 2
# 16 s at 1 kHz: the 10 s window and some slack for a reader that lags
RING_ROWS = 16384


def n_channels(extra_peers: int = 0) -> int:
    """Channels of a ring row: :data:`CHANNELS`, then (position, force) per further peer."""
    return len(CHANNELS) + 2 * int(extra_peers)


def block_floats(rows: int = RING_ROWS, extra_peers: int = 0) -> int:
    """Float64 values of the shared block."""
    return RING0 + rows * n_channels(extra_peers)


class Feed:
    """The loop's end of the shared block (the side calls :meth:`commands` and :meth:`write`).

    Parameters
    ----------
    block : ndarray of float64
        The shared block (:func:`block_floats` long), e.g. over a ``SharedMemory`` buffer.
    peer_rows : (int, int)
        Where the peer's payload carries its position and force (-1: it does not).
    change_base : int
        Change ids of this side are ``seq * 256 + change_base`` (its device id): unique
        across the peers of a session.
    extra_peers : sequence of (str, int, int)
        An n-peer run: per peer (by device name) where its payload carries its position
        and force, written after :data:`CHANNELS` in that order (the side's link from
        that peer, found by name on the first tick).
    """

    def __init__(self, block: np.ndarray, peer_rows=(-1, -1), change_base: int = 1,
                 extra_peers=()) -> None:
        self.block = block
        self.extra = tuple((str(name), int(pos), int(force)) for name, pos, force in extra_peers)
        n_ch = n_channels(len(self.extra))
        self.rows = (block.shape[0] - RING0) // n_ch
        self.ring = block[RING0:RING0 + self.rows * n_ch].reshape(self.rows, n_ch)
        self.count = 0
        self.pos_j, self.force_j = peer_rows
        self.change_base = int(change_base)
        self._taken = 0.0
        self._extra_links = None

    def commands(self, side, k: int) -> None:
        """Take the mailbox's new command, if any (one float compare on most ticks)."""
        block = self.block
        seq = block[MAIL]
        if seq == self._taken:
            return
        kind, index, value = block[MAIL + 1], block[MAIL + 2], block[MAIL + 3]
        self._taken = seq
        block[TAKEN] = seq
        if kind == TUNE:
            side.request_tune(k, int(seq) * 256 + self.change_base, int(index), float(value))
        elif kind == STOP:
            side.request_operator_stop()

    def write(self, side, k: int, now: float, lateness_s: float, x_true, f_ext) -> None:
        """One row of this tick (after its log record), then the head."""
        row = self.ring[self.count % self.rows]
        s, link = side.s, side.link
        row[0] = now - side.start_s
        row[1] = s[side._x_row, 0]
        row[2] = x_true[0]
        row[3] = s[side._v_row, 0]
        row[4] = s[side.steps.dev_s.f_hat, 0]
        row[5] = f_ext[0]
        has = link.has_data
        row[6] = side.remote[self.pos_j] if has and self.pos_j >= 0 else math.nan
        row[7] = side.remote[self.force_j] if has and self.force_j >= 0 else math.nan
        row[8] = side.current_a[0]
        row[9] = lateness_s
        row[10] = link.age_s(now) if has else math.nan
        row[11] = side.mode
        row[12] = side.causes
        row[13] = side.overruns
        counters = link.counters
        row[14] = counters[C["rx_newest"]]
        refused = 0
        for j in REFUSED:  # (no fancy indexing: nothing allocated per tick)
            refused += counters[j]
        row[15] = refused
        row[16] = counters[C["rx_missing"]]
        row[17] = side.log.dropped if side.log is not None else 0.0
        row[18] = len(side.tunings)
        if self.extra:
            self._write_peers(side, row)
        self.count += 1
        self.block[HEAD] = self.count

    def _write_peers(self, side, row) -> None:
        """Each further peer's position and force as this side last received them."""
        if self._extra_links is None:  # (once: the links by their peer's name)
            by_name = {link.codec.peer: link for link in getattr(side, "links", [side.link])}
            self._extra_links = [(by_name.get(name), pos, force) for name, pos, force in self.extra]
        j = len(CHANNELS)
        for link, pos, force in self._extra_links:
            has = link is not None and link.has_data
            row[j] = link.current[pos] if has and pos >= 0 else math.nan
            row[j + 1] = link.current[force] if has and force >= 0 else math.nan
            j += 2


def peer_rows(world: str, peer: str, per_axis: int) -> tuple[int, int]:
    """Where ``peer``'s payload carries a position and a force (axis 0), -1 where it does not.

    ``peer`` is a device name: a side (``master``) or a roster's device (``master.2``, whose
    payload is its role's).
    """
    from ..realtime.worlds import PAYLOAD_KINDS

    kinds = PAYLOAD_KINDS.get((world, peer)) or PAYLOAD_KINDS.get((world, peer.split(".")[0]), ())
    pos = kinds.index("position") if "position" in kinds else -1
    force = kinds.index("force") if "force" in kinds else -1
    del per_axis  # axis 0 is at the start of the payload
    return pos, force


def read_rows(block: np.ndarray, since: int, rows: int = RING_ROWS,
              n_ch: int = len(CHANNELS)) -> tuple[np.ndarray, int]:
    """The rows written after tick count ``since`` that are still whole: ``(rows, head)``."""
    ring = block[RING0:RING0 + rows * n_ch].reshape(rows, n_ch)
    head = int(block[HEAD])
    first = max(since, head - rows + 1)
    if head <= first:
        return np.zeros((0, n_ch)), head
    idx = np.arange(first, head) % rows
    out = ring[idx].copy()
    # the loop may have written over the oldest rows while they were copied: drop them
    after = int(block[HEAD])
    lost = max(0, after - rows + 1 - first)
    return out[lost:], head
