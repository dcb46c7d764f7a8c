"""Delay models of one network channel direction: seeded, vectorised packet schedules.

A channel carries one timestamped packet per sample: packet ``k`` is sent at
``k * period_s``. :func:`packet_schedule` draws, for every packet, its one-way
delay (``np.inf`` if it is lost) and the delay of a duplicate copy (``np.inf`` if
there is none), so that packet ``k`` arrives at ``k * period_s + delay_s[k]``.
Everything is drawn up front from a seed, so the same parameters and seed give
the same schedule in the simulator, in the real-time emulator and in tests.

The delay is ``constant_s + w[k]``, with the variable part ``w`` in
``[0, variable_s]`` (the thesis adds the variation *on top of* the constant
delay, §3.1.3):

``none``         ``w = 0``
``uniform``      ``w ~ U(0, variable_s)``, independent per packet
``random_walk``  a Gaussian random walk with step std ``walk_step_s`` per packet,
                 reflected at 0 and ``variable_s``; it starts from its stationary
                 distribution, which is uniform on ``[0, variable_s]``
``sine``         ``w = variable_s (1 + sin(2 pi f t_k + phase)) / 2``

Delivery: ``reorder`` keeps each packet's own delay, so a later packet may
overtake an earlier one; ``order_preserving`` is a FIFO link: a copy waits behind
every earlier copy, so the arrival times of all delivered copies, taken in the
order they were sent (original of ``k``, duplicate of ``k``, original of
``k + 1``, ...), never decrease.

Loss: ``independent`` (Bernoulli per packet) or ``gilbert_elliott`` (a two-state
Markov chain, good/bad, with a loss probability in each state: bursts). A lost
packet has no copy at all. Duplication: a delivered packet is sent twice with
probability ``duplicate_probability``; the copy arrives ``U(0, duplicate_lag_s)``
after the original (before the FIFO rule is applied).

The receiver keeps the newest packet by sequence number; :func:`newest_by_tick`
gives, for every receiver tick, which packet that is, and so the age of the data.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..parameters import Params, param

VARIABLE_MODELS = ("none", "uniform", "random_walk", "sine")
DELIVERY_MODES = ("order_preserving", "reorder")
LOSS_MODELS = ("none", "independent", "gilbert_elliott")

NEVER = np.iinfo(np.int64).max  # arrival tick of a copy that never arrives
# a delay within this fraction of a sample of a whole number of samples counts as that
# number (0.5 s / 1 ms is 500.00000000000006 in floating point)
TICK_TOLERANCE = 1e-6


@dataclass(frozen=True)
class DelayParams(Params):
    """One direction of a network channel (a scenario section such as ``[control_channel]``)."""

    constant_s: float = param(0.5, lo=0.0, hi=60.0, unit="s", doc="constant part of the one-way delay",
                              source="thesis §3.1.3: 500 ms in both channels")
    variable: str = param("uniform", choices=VARIABLE_MODELS,
                          doc="model of the variable part w in [0, variable_s]",
                          source="assumption: thesis says only 'variation within a certain range'")
    variable_s: float = param(0.02, lo=0.0, hi=60.0, unit="s",
                              doc="bound of the variable part (added on top of constant_s)",
                              source="thesis §3.1.3: 20 ms (step/sine), 50 ms (human)")
    walk_step_s: float = param(0.001, lo=0.0, hi=60.0, unit="s",
                               doc="std of the per-packet step of the random walk",
                               source="assumption: crosses a 20 ms band in ~400 packets")
    sine_frequency_hz: float = param(0.5, lo=0.0, hi=1e3, unit="Hz",
                                     doc="frequency of the sinusoidal variable part",
                                     source="assumption: slow drift, below the loop bandwidth")
    sine_phase_rad: float = param(0.0, lo=-1e3, hi=1e3, unit="rad",
                                  doc="phase of the sinusoidal variable part")
    delivery: str = param("order_preserving", choices=DELIVERY_MODES,
                          doc="'order_preserving' (FIFO, never overtakes) or 'reorder'",
                          source="assumption: a single TCP-like path; the thesis leaves it open")
    loss: str = param("none", choices=LOSS_MODELS, doc="packet loss model",
                      source="thesis §3.1.3: no loss reported")
    loss_probability: float = param(0.0, lo=0.0, hi=1.0, hi_open=True, unit="1",
                                    doc="loss probability per packet ('independent')")
    ge_good_to_bad: float = param(0.01, lo=0.0, hi=1.0, unit="1",
                                  doc="Gilbert-Elliott: P(good -> bad) per packet",
                                  source="assumption: a burst every ~100 packets")
    ge_bad_to_good: float = param(0.2, lo=0.0, lo_open=True, hi=1.0, unit="1",
                                  doc="Gilbert-Elliott: P(bad -> good) per packet (mean burst 1/p)",
                                  source="assumption: mean burst of 5 packets")
    ge_loss_good: float = param(0.0, lo=0.0, hi=1.0, hi_open=True, unit="1",
                                doc="Gilbert-Elliott: loss probability in the good state")
    ge_loss_bad: float = param(0.5, lo=0.0, hi=1.0, unit="1",
                               doc="Gilbert-Elliott: loss probability in the bad state",
                               source="assumption: half the packets of a burst are lost")
    duplicate_probability: float = param(0.0, lo=0.0, hi=1.0, unit="1",
                                         doc="probability that a delivered packet arrives twice")
    duplicate_lag_s: float = param(0.005, lo=0.0, hi=60.0, unit="s",
                                   doc="a duplicate arrives U(0, lag) after its original",
                                   source="assumption: a retransmission a few ms later")

    @property
    def max_delay_s(self) -> float:
        """Upper bound on the delay of every delivered original (s).

        ``constant_s + variable_s``; with FIFO delivery and duplicates a packet may
        also queue behind the duplicate of an earlier one, up to ``duplicate_lag_s`` more.
        """
        bound = self.constant_s + (0.0 if self.variable == "none" else self.variable_s)
        if self.delivery == "order_preserving" and self.duplicate_probability > 0:
            bound += self.duplicate_lag_s
        return bound

    @property
    def mean_delay_s(self) -> float:
        """Mean one-way delay of an original packet before the FIFO rule (s)."""
        return self.constant_s + (0.0 if self.variable == "none" else 0.5 * self.variable_s)


@dataclass(frozen=True)
class PacketSchedule:
    """Delays of ``n`` packets sent at ``k * period_s``.

    Attributes
    ----------
    delay_s : ndarray, shape (n,)
        One-way delay of packet ``k``; ``np.inf`` if it is lost.
    duplicate_delay_s : ndarray, shape (n,)
        Delay of a duplicate copy of packet ``k``; ``np.inf`` if there is none.
    period_s : float
        Send period.
    """

    delay_s: np.ndarray
    duplicate_delay_s: np.ndarray
    period_s: float

    @property
    def n_packets(self) -> int:
        return int(self.delay_s.shape[0])

    @property
    def lost(self) -> np.ndarray:
        """Boolean mask of lost packets, shape (n,)."""
        return ~np.isfinite(self.delay_s)

    def arrival_s(self) -> np.ndarray:
        """Arrival time of each original, s (``inf`` if lost)."""
        return np.arange(self.n_packets) * self.period_s + self.delay_s


def _variable_part(p: DelayParams, n: int, period_s: float, rng: np.random.Generator) -> np.ndarray:
    v = p.variable_s
    if p.variable == "none" or v == 0.0:
        return np.zeros(n)
    if p.variable == "uniform":
        return rng.uniform(0.0, v, n)
    if p.variable == "sine":
        t = np.arange(n) * period_s
        return 0.5 * v * (1.0 + np.sin(2.0 * np.pi * p.sine_frequency_hz * t + p.sine_phase_rad))
    # random walk reflected at 0 and v: folding the free walk onto [0, v] with a
    # triangle wave is exactly the reflected walk, and needs no sequential loop
    start = rng.uniform(0.0, v)
    free = start + np.cumsum(rng.normal(0.0, p.walk_step_s, n))
    folded = np.mod(free, 2.0 * v)
    return np.where(folded > v, 2.0 * v - folded, folded)


def _geometric_runs(p_leave: float, count: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """Sojourn lengths (>= 1) of a Markov state left with probability ``p_leave`` per step."""
    if p_leave <= 0.0:
        return np.full(count, n + 1, dtype=np.int64)
    return rng.geometric(p_leave, count).astype(np.int64)


def gilbert_elliott_states(p: DelayParams, n: int, rng: np.random.Generator) -> np.ndarray:
    """Bad-state indicator of a Gilbert-Elliott chain, shape (n,), started in its stationary law.

    Drawn as alternating geometric sojourns (vectorised); the run containing packet
    0 is drawn like any other, which is the stationary law for a geometric sojourn.
    """
    g2b, b2g = p.ge_good_to_bad, p.ge_bad_to_good
    pi_bad = g2b / (g2b + b2g)
    bad = bool(rng.uniform() < pi_bad)
    states = np.empty(0, dtype=bool)
    while states.shape[0] < n:
        # enough runs for n packets in one go, most of the time
        m = 2 + int(2 * n * max(g2b, b2g, 1.0 / (n + 1)))
        good_runs = _geometric_runs(g2b, m, n, rng)
        bad_runs = _geometric_runs(b2g, m, n, rng)
        first, second = (bad_runs, good_runs) if bad else (good_runs, bad_runs)
        runs = np.empty(2 * m, dtype=np.int64)
        runs[0::2], runs[1::2] = first, second
        flags = np.zeros(2 * m, dtype=bool)
        flags[0::2], flags[1::2] = bad, not bad
        states = np.concatenate([states, np.repeat(flags, np.minimum(runs, n + 1))])
        # the next batch of runs starts in the state after the last one drawn
        bad = not flags[-1]
    return states[:n]


def _loss_mask(p: DelayParams, n: int, rng: np.random.Generator) -> np.ndarray:
    if p.loss == "none":
        return np.zeros(n, dtype=bool)
    if p.loss == "independent":
        return rng.uniform(size=n) < p.loss_probability
    bad = gilbert_elliott_states(p, n, rng)
    prob = np.where(bad, p.ge_loss_bad, p.ge_loss_good)
    return rng.uniform(size=n) < prob


def _fifo(send_s: np.ndarray, delay_s: np.ndarray, dup_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Make a copy wait behind every earlier-sent copy (order: orig k, dup k, orig k+1, ...)."""
    n = delay_s.shape[0]
    arrival = np.empty(2 * n)
    arrival[0::2] = send_s + delay_s
    arrival[1::2] = send_s + dup_s
    finite = np.isfinite(arrival)
    waited = np.maximum.accumulate(np.where(finite, arrival, -np.inf))
    arrival = np.where(finite, waited, np.inf)
    return arrival[0::2] - send_s, arrival[1::2] - send_s


def raw_delays(params: DelayParams, n: int, period_s: float,
               seed: int | Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The drawn delays of the originals and duplicates, before the FIFO rule (``inf``: none).

    The delay, loss and duplication streams are independent children of ``seed``;
    without duplication the duplication stream is not drawn (its draws could only
    have produced ``inf``), which saves two draws per packet.
    """
    # the three streams are the children 0, 1, 2 of the seed; a generator is built only for
    # a stream that is drawn from (building one costs about 15 µs, a batch builds thousands)
    children = np.random.SeedSequence(seed).spawn(3)
    delay = params.constant_s + _variable_part(params, n, period_s, np.random.default_rng(children[0]))
    if params.loss == "none":
        lost = np.zeros(n, dtype=bool)
    else:
        lost = _loss_mask(params, n, np.random.default_rng(children[1]))
        delay = np.where(lost, np.inf, delay)
    if params.duplicate_probability <= 0.0:
        return delay, np.full(n, np.inf)
    dup_rng = np.random.default_rng(children[2])
    dup_draw = dup_rng.uniform(size=n) < params.duplicate_probability
    lag = dup_rng.uniform(0.0, params.duplicate_lag_s, n)
    return delay, np.where(dup_draw & ~lost, delay + lag, np.inf)


def packet_schedule(params: DelayParams, n_packets: int, period_s: float,
                    seed: int | Sequence[int]) -> PacketSchedule:
    """Draw the delays of ``n_packets`` packets sent every ``period_s``.

    Parameters
    ----------
    params : DelayParams
        The channel model.
    n_packets : int
        Number of packets (one per sample).
    period_s : float
        Send period, s.
    seed : int or sequence of int
        Seed (``numpy.random.SeedSequence`` entropy). The delay, loss and
        duplication streams are independent children of it, so changing the
        loss model does not change the delays.

    Returns
    -------
    PacketSchedule
        ``delay_s[k]`` is ``inf`` for a lost packet; ``duplicate_delay_s[k]`` is
        ``inf`` where there is no duplicate (always for a lost packet).

    Notes
    -----
    ``delay = constant_s + w[k]``, ``w in [0, variable_s]`` (see the module
    docstring for each model). In ``order_preserving`` delivery the FIFO rule
    ``a_j <- max(a_j, a_i for every copy i sent before j)`` is applied to the
    arrival times, so it may only lengthen delays.

    References
    ----------
    Thesis §3.1.3 (500 ms constant + 20 ms / 50 ms variable delay in both channels).
    """
    if isinstance(n_packets, bool) or not isinstance(n_packets, int | np.integer) or n_packets < 0:
        raise ConfigError("n_packets", f"{n_packets!r} is not a non-negative integer", "0, 1, 2, ...")
    if not (np.isfinite(period_s) and period_s > 0):
        raise ConfigError("period_s", f"{period_s!r} is not a positive period", "(0, inf) s")
    delay, dup = raw_delays(params, int(n_packets), period_s, seed)
    if params.delivery == "order_preserving":
        delay, dup = _fifo(np.arange(int(n_packets)) * period_s, delay, dup)
    return PacketSchedule(delay_s=delay, duplicate_delay_s=dup, period_s=float(period_s))


def arrival_ticks(schedule: PacketSchedule) -> tuple[np.ndarray, np.ndarray]:
    """Receiver tick at which each original and each duplicate becomes usable.

    A copy that arrives at time ``t`` is used at the first tick ``j`` with
    ``j * period_s >= t`` (with a tolerance of 1e-6 samples for rounding), so a
    delay of exactly ``N`` periods is used ``N`` ticks after sending. Copies
    that never arrive get :data:`NEVER`.

    Returns
    -------
    original, duplicate : ndarray of int64, shape (n,)
    """
    k = np.arange(schedule.n_packets, dtype=np.int64)
    out = []
    for d in (schedule.delay_s, schedule.duplicate_delay_s):
        finite = np.isfinite(d)
        lag = np.ceil(np.where(finite, d, 0.0) / schedule.period_s - TICK_TOLERANCE)
        out.append(np.where(finite, k + np.maximum(lag, 0).astype(np.int64), NEVER))
    return out[0], out[1]


def newest_by_tick(schedule: PacketSchedule, n_ticks: int) -> np.ndarray:
    """Sequence number of the newest packet the receiver holds at each tick.

    The receiver keeps the packet with the largest sequence number among all
    copies that have arrived by tick ``j``; an older packet arriving later is
    not used. ``-1`` means nothing has arrived yet. The age of the data at tick
    ``j`` is ``j - newest[j]`` samples.

    Returns
    -------
    ndarray of int64, shape (n_ticks,)
    """
    newest = np.full(n_ticks, -1, dtype=np.int64)
    for ticks in arrival_ticks(schedule):
        seq = np.flatnonzero(ticks < n_ticks)
        # several packets may land on one tick: keep the largest sequence number
        np.maximum.at(newest, ticks[seq], seq)
    return np.maximum.accumulate(newest)


def stale_arrivals(schedule: PacketSchedule, n_ticks: int) -> np.ndarray:
    """Number of copies arriving at each tick that are not newer than what the receiver holds.

    These are counted, not used: duplicates, and packets overtaken by a newer one.

    Returns
    -------
    ndarray of int64, shape (n_ticks,)
    """
    held = newest_by_tick(schedule, n_ticks)
    before = np.concatenate([[-1], held[:-1]])
    count = np.zeros(n_ticks, dtype=np.int64)
    for ticks in arrival_ticks(schedule):
        seq = np.flatnonzero(ticks < n_ticks)
        j = ticks[seq]
        # a copy is used only if it is the newest at its tick and newer than before
        used = (seq == held[j]) & (seq > before[j])
        np.add.at(count, j[~used], 1)
    # the original and a duplicate of the same packet on the same tick: one is used
    orig, dup = arrival_ticks(schedule)
    same = np.flatnonzero((orig == dup) & (orig < n_ticks))
    both_used = same[(same == held[orig[same]]) & (same > before[orig[same]])]
    np.add.at(count, orig[both_used], 1)
    return count
