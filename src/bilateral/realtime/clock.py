"""Tracking the peer's clock: offset and drift, continuously, from the echoed timestamps.

Every DATA packet carries its send time ``t3`` (peer clock), the send time ``t1``
of the newest packet of ours that had arrived at the peer (our clock), and how
long the peer held it, ``h = t3 - t2`` (``t2``: its arrival, peer clock). With
``t4`` its arrival here, each packet is an NTP-style sample::

    theta = ((t3 - h - t1) + (t3 - t4)) / 2     peer clock minus ours
    delta = (t4 - t1) - h                       round trip on the wire

and the true offset lies within ``theta ± delta / 2`` whatever the asymmetry of
the two directions (arrivals stamped late only lengthen ``delta``). Of each block
of :data:`BLOCK_S` the sample with the shortest round trip is kept.

The offset is modelled as ``theta0 + rho (t - t0)``: ``theta0`` is the
handshake's measurement at ``t0`` (error below half its round trip, ``e0``),
``rho`` the relative drift, the least-squares slope of the block samples
against time. Samples share a constant bias (stamping arrivals at the next
tick is asymmetric by up to a period, but the same for every sample), and a
slope does not see a constant bias, so it needs no better stamps.

Error bound. With block samples ``theta_i = theta(t_i) + b_i``, ``|b_i| <= delta_i / 2``,
the slope's error is ``sum c_i b_i`` with ``c_i = (t_i - t_mean) / S``,
``S = sum (t_i - t_mean)^2``; by Cauchy-Schwarz ``|sum c_i b_i| <= sqrt(n / S) max|b_i|``.
So at time ``t``::

    |theta_hat(t) - theta(t)| <= e0 + sqrt(n / S) * max_i(delta_i / 2) * |t - t0|

for a linear drift. With blocks evenly spread over ``[t0, t]``, ``S ~ n (t - t0)^2 / 12``
and the bound tends to ``e0 + sqrt(12) max(delta_i) / 2`` — it does not grow with
the run. Before two blocks exist there is no slope (``rho = 0``); the bound then
adds ``MAX_DRIFT * |t - t0|``. A drift that itself changes (temperature) is not
modelled: the slope is that of the whole run.
"""

from __future__ import annotations

import math

BLOCK_S = 1.0
# quartz oscillators of ordinary computers: tens of ppm; assumed until a slope is measured
MAX_DRIFT = 200e-6


class ClockTracker:
    """Offset and drift of the peer's clock (see the module docstring).

    Parameters
    ----------
    offset0_s : float
        Peer clock minus local clock measured by the handshake, s.
    t0_s : float
        Local time of that measurement, s.
    error0_s : float
        Bound of its error (half the handshake's round trip), s.
    block_s : float
        One sample (the shortest round trip) is kept per block.
    """

    def __init__(self, offset0_s: float, t0_s: float, error0_s: float = 0.0,
                 block_s: float = BLOCK_S) -> None:
        self.offset0_s = float(offset0_s)
        self.t0_s = float(t0_s)
        self.error0_s = float(error0_s) if math.isfinite(error0_s) else 0.0
        self.block_s = float(block_s)
        self.slope = 0.0          # relative drift rho, s/s
        self.n = 0                # blocks used
        self._block = 0
        self._best_delta = math.inf
        self._best = (0.0, 0.0)   # (t, theta) of the block's best sample
        self._mean_t = 0.0
        self._mean_y = 0.0
        self._stt = 0.0
        self._sty = 0.0
        self.max_half_delta_s = 0.0
        self.last_delta_s = math.nan

    def offset(self, t_s: float) -> float:
        """Estimated peer clock minus local clock at local time ``t_s``, s."""
        return self.offset0_s + self.slope * (t_s - self.t0_s)

    def sample(self, t1: float, t3: float, hold_s: float, t4: float) -> None:
        """One echoed exchange: our send ``t1``, the peer's send ``t3`` and hold, our arrival ``t4``."""
        delta = (t4 - t1) - hold_s
        if not (delta >= 0.0 and math.isfinite(delta)):
            return  # not causal: a stale or garbled echo
        self.last_delta_s = delta
        block = int((t4 - self.t0_s) // self.block_s)
        if block != self._block:
            self._close_block()
            self._block = block
        if delta < self._best_delta:
            self._best_delta = delta
            self._best = (t4 - 0.5 * delta, 0.5 * ((t3 - hold_s - t1) + (t3 - t4)))

    def _close_block(self) -> None:
        if not math.isfinite(self._best_delta):
            return
        t, y = self._best
        t -= self.t0_s
        self.max_half_delta_s = max(self.max_half_delta_s, 0.5 * self._best_delta)
        self._best_delta = math.inf
        # running (Welford) sums: the slope of y against t without cancellation
        self.n += 1
        dt = t - self._mean_t
        self._mean_t += dt / self.n
        self._mean_y += (y - self._mean_y) / self.n
        self._stt += dt * (t - self._mean_t)
        self._sty += dt * (y - self._mean_y)
        if self.n >= 2 and self._stt > 0.0:
            self.slope = self._sty / self._stt

    def error_bound(self, t_s: float) -> float:
        """Bound of ``|offset(t_s) - true offset|`` for a linear drift (module docstring), s."""
        span = abs(t_s - self.t0_s)
        if self.n < 2 or self._stt <= 0.0:
            return self.error0_s + MAX_DRIFT * span
        return self.error0_s + math.sqrt(self.n / self._stt) * self.max_half_delta_s * span
