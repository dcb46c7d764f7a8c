"""Exact stability of the predictors' loops (smith, cdob, mmt) over true x assumed delay.

As :mod:`bilateral.analysis.teleop_loop`, the loop is the compiled sample of
:mod:`bilateral.worlds.teleop` itself, run for one sample on the linear part of the
plants, its Jacobians giving ``S[k+1] = A S[k] + B rx[k]``, ``tx[k] = C S[k] + D rx[k]``
(exact: the map is affine). The predictors add a third channel to the two of the
network: the master's delay line of its slave model (``x̂, v̂`` written at ``k``, read
``N̂`` samples later; the world's ring rows ``RL0 ..``). Its rows are inputs and outputs
of the sample like the packets (the step reads slot 0 and writes slot 1: ``N̂ = 1`` in
the sampled map, which then holds for every ``N̂``), so

    rx = Δ(z) tx,   Δ = diag(z^-N_b I_5, z^-N_f I_5, z^-N̂ I_2)

and the closed loop's characteristic polynomial is ``z^n_Δ det(zI - A) det(I - Δ G)``
(``G = C (zI - A)^-1 B + D``; the return-difference identity, the delay lines' registers
as ``z^n_Δ``). By the argument principle on the unit circle the number of closed-loop
roots outside it is

    Z = P - W,   W = winding number of det(I - Δ(e^jθ) G(e^jθ)) about 0, θ: 0 -> 2π

with ``P`` the open-loop eigenvalues of ``A`` outside the circle. ``Z = 0`` is the exact
test at one pair ``(N = N_f + N_b, N̂)``; ``G`` is computed once and each pair costs one
``det`` per frequency, so a map over true x assumed delay is cheap. The frequency grid
has 16 points per turn of the fastest phase ``e^-j(N + N̂)θ`` (the winding is counted from
wrapped increments, each below π). ``tests/test_predictors.py`` checks ``Z`` against the
eigenvalues of the closed-loop matrix with its shift registers, and against simulation
on both sides of the boundary.

The coupled structure (``coupled``: MMT's master, and the slave's ``pp`` tracking plus
``K̂ max(0, x_s - x_w)`` with the master's ``K̂`` as received) is linearised at that frozen
``K̂``: its slave's local loop in contact has the static stiffness ``K_p + K_e - K̂``, so a
real root crosses ``z = 1`` exactly at ``K̂ = K_p + K_e`` (at ``z = 1`` the discrete loop's
characteristic is its static gain); nothing of the slave reaches the master's force
through the channels, so that is its stability condition for every delay.

The MMT's wall model is frozen in the linear analysis (its RLS has zero prior: the
estimate stays at ``K̂(0) = K_e``, ``D̂(0) = D_e`` of the wall in contact), so its loop is
that of a converged model; the estimator's own dynamics are outside it.
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers.teleop import predictors as pr
from ..controllers.teleop.scheme import P_PRED_DELAY
from ..network.channel import PLAN_DTYPE
from ..worlds import teleop as eng
from .teleop_loop import N_PAY, STATE_ROWS, _drop_untouched, linear_scenario

PREDICTOR_SCHEMES = pr.NAMES
# the delay estimate's errors every verdict reports (issue 25: the true delay +-30 %)
ERROR_SCALES = (0.7, 1.0, 1.3)
N_LOC = pr.N_LINE
N_IO = 2 * N_PAY + N_LOC
# the predictors' rows that are state of the linear loop (the model, the CDOB's filter); the
# others are rewritten each sample before use (x_now .. seq_now) or frozen (the wall model)
_PRED_STATE = [eng.PRED_S.start + r for r in (pr.S_X_HAT, pr.S_V_HAT, pr.S_C_X, pr.S_C_V)]
ROWS = np.array(sorted({*STATE_ROWS.tolist(), *_PRED_STATE}))


def predictor_scenario(scenario, contact: bool):
    """:func:`.teleop_loop.linear_scenario`, with MMT's wall model frozen: at the wall's truth,
    or at the scenario's own ``K̂(0)``, ``D̂(0)`` where its priors are already zero."""
    lin = linear_scenario(scenario, contact)
    c = scenario.controller
    own = c.mmt_prior_std_stiffness_n_per_m == 0.0 and c.mmt_prior_std_damping_n_s_per_m == 0.0
    if c.scheme in ("mmt", "coupled") and not own:
        env = lin.environment
        lin = lin.with_changes({
            "controller.mmt_initial_stiffness_n_per_m": env.stiffness_n_per_m if contact else 0.0,
            "controller.mmt_initial_damping_n_s_per_m": env.damping_n_s_per_m if contact else 0.0,
            "controller.mmt_prior_std_stiffness_n_per_m": 0.0,
            "controller.mmt_prior_std_damping_n_s_per_m": 0.0})
    return lin


def _one_sample(scenario):
    """``step(state, rx) -> (state', tx)`` of one element, rx/tx with the delay line's rows."""
    P = eng._param_column(scenario)[:, None].copy()
    P[eng.CTRL_P.start + P_PRED_DELAY, 0] = 1.0   # sample 1 reads slot 0: the line's input
    S0 = eng.initial_state(P, [scenario])
    S0[eng.AGE_B] = S0[eng.AGE_F] = 0.0
    sim = scenario.sim
    plan = np.array([[-1, 0]], dtype=PLAN_DTYPE)
    intent = np.zeros((1, 2))
    rows = eng.RECORD_ROWS
    cfg = (sim.period_s, sim.substeps, 1, 1e12, 1e12, 1, 2)

    def step(state, rx):
        S = S0.copy()
        S[ROWS, 0] = state
        ring = np.zeros((eng.N_RING, 2, 1))
        ring[eng.RB0:eng.RB0 + N_PAY, 0, 0] = rx[:N_PAY]
        ring[eng.RF0:eng.RF0 + N_PAY, 0, 0] = rx[N_PAY:2 * N_PAY]
        ring[eng.RL0:eng.RL0 + N_LOC, 0, 0] = rx[2 * N_PAY:]
        status = (np.empty((rows.size, 2, 1)), rows, np.zeros(1, dtype=np.int64),
                  np.full(1, -1, dtype=np.int64), np.zeros(1), np.full(1, -1, dtype=np.int64))
        eng._one_lane(P, S, (ring, plan, plan.copy(), intent, intent.copy(), np.zeros(1, dtype=np.int64)),
                      cfg, status, 0, 1)
        tx = np.concatenate([ring[eng.RB0:eng.RB0 + N_PAY, 1, 0], ring[eng.RF0:eng.RF0 + N_PAY, 1, 0],
                             ring[eng.RL0:eng.RL0 + N_LOC, 1, 0]])
        return S[ROWS, 0].copy(), tx

    return step


def predictor_model(scenario, contact: bool, h: float = 1e-4):
    """``A, B, C, D`` of one sample with the three channels (central differences; affine: exact)."""
    if scenario.controller.scheme not in PREDICTOR_SCHEMES:
        raise ValueError(f"{scenario.controller.scheme!r} is not a predictor scheme "
                         f"({', '.join(PREDICTOR_SCHEMES)})")
    lin = predictor_scenario(scenario, contact)
    step = _one_sample(lin)
    n, m = ROWS.size, N_IO
    A, C = np.zeros((n, n)), np.zeros((m, n))
    B, D = np.zeros((n, m)), np.zeros((m, m))
    # the operating point of the received rows: the coupled slave's K̂ (the forward wave row)
    # is the master's frozen estimate, not 0 (its term K̂ max(0, x_s - x_w) is bilinear)
    u0 = np.zeros(m)
    if lin.controller.scheme == "coupled":
        u0[N_PAY + 4] = lin.controller.mmt_initial_stiffness_n_per_m
    for j in range(n + m):
        e = np.zeros(n + m)
        e[j] = h
        fp, yp = step(e[:n], u0 + e[n:])
        fm, ym = step(-e[:n], u0 - e[n:])
        col_f, col_y = (fp - fm) / (2 * h), (yp - ym) / (2 * h)
        if j < n:
            A[:, j], C[:, j] = col_f, col_y
        else:
            B[:, j - n], D[:, j - n] = col_f, col_y
    return _drop_untouched(A, B, C, D)


class LoopResponse:
    """``G(e^jθ)`` of a model on a grid fine enough for round trips and lines up to ``n_max``."""

    def __init__(self, model, n_max: int):
        A, B, C, D = model
        self.model = model
        self.open_unstable = int(np.sum(np.abs(np.linalg.eigvals(A)) > 1.0 + 1e-9))
        half = max(2048, 8 * (int(n_max) + 2))
        self.theta = (np.arange(half) + 0.5) * (math.pi / half)   # (0, π); the rest by symmetry
        z = np.exp(1j * self.theta)
        n = A.shape[0]
        G = np.empty((half, C.shape[0], B.shape[1]), dtype=complex)
        for lo in range(0, half, 512):
            zz = z[lo:lo + 512, None, None]
            G[lo:lo + 512] = C @ np.linalg.solve(zz * np.eye(n) - A, np.broadcast_to(
                B.astype(complex), (zz.shape[0], *B.shape))) + D
        self.G = G

    def unstable_roots(self, n_f: int, n_b: int, n_line: int) -> int:
        """Closed-loop roots outside the unit circle at these delays (samples), ``Z = P - W``."""
        th = self.theta
        lag = np.concatenate([np.full(N_PAY, n_b), np.full(N_PAY, n_f), np.full(N_LOC, n_line)])
        delta = np.exp(-1j * th[:, None] * lag[None, :])
        f = np.linalg.det(np.eye(N_IO) - delta[:, :, None] * self.G)
        # the whole circle: θ in (0, π), then its mirror (conjugates), in order
        full = np.concatenate([f, np.conj(f[::-1])])
        steps = np.angle(np.roll(full, -1) / full)
        winding = int(round(float(steps.sum()) / (2 * math.pi)))
        return self.open_unstable - winding


def delay_samples(seconds: float, period_s: float) -> int:
    return int(round(seconds / period_s))


def delay_map(scenario, contact: bool, true_s, assumed_s) -> dict:
    """Stability over true round trip x assumed round trip (``true_s``, ``assumed_s``: seconds).

    Returns ``{"true_s", "assumed_s", "unstable_roots" (len(assumed), len(true)), "stable"}``;
    the round trip is split as the scenario's channels split their constant delays.
    """
    period = scenario.sim.period_s
    n_true = [delay_samples(t, period) for t in true_s]
    n_line = [delay_samples(a, period) for a in assumed_s]
    resp = LoopResponse(predictor_model(scenario, contact), max(n_true) + max(n_line))
    share = _forward_share(scenario)
    roots = np.array([[resp.unstable_roots(round(share * n), n - round(share * n), d) for n in n_true]
                      for d in n_line])
    return {"true_s": np.asarray(true_s, float), "assumed_s": np.asarray(assumed_s, float),
            "unstable_roots": roots, "stable": roots == 0}


def _forward_share(scenario) -> float:
    c, m = scenario.control_channel.constant_s, scenario.measurement_channel.constant_s
    return c / (c + m) if c + m > 0 else 0.5


def assumed_delay_interval(scenario, contact: bool, resp: LoopResponse | None = None) -> dict:
    """At the scenario's true round trip, the assumed round trips that keep the loop stable.

    From the scenario's own ``N̂`` outwards (down to 0, up to ``max(3 N, N̂ + 8)``) in steps
    of 4 samples to the first unstable one, then bisected to the sample: the edges of the
    stable interval around ``N̂`` (exact to one sample unless the stability changes twice
    within 4 samples).
    """
    period = scenario.sim.period_s
    n_f = delay_samples(scenario.control_channel.constant_s, period)
    n_b = delay_samples(scenario.measurement_channel.constant_s, period)
    n = n_f + n_b
    n_hat = delay_samples(scenario.controller.predictor_delay_scale * n * period, period)
    top = max(3 * n, n_hat + 8)
    if resp is None:
        resp = LoopResponse(predictor_model(scenario, contact), n + top)

    def stable(d):
        return resp.unstable_roots(n_f, n_b, d) == 0

    def edge(inside, direction, limit):
        """The last stable sample from ``inside`` towards ``limit`` (``limit`` if all are)."""
        d = inside
        while d != limit:
            nxt = min(d + 4, limit) if direction > 0 else max(d - 4, limit)
            if not stable(nxt):
                lo, hi = d, nxt          # stable(lo), not stable(hi)
                while abs(hi - lo) > 1:
                    mid = (lo + hi) // 2
                    lo, hi = (mid, hi) if stable(mid) else (lo, mid)
                return lo, True
            d = nxt
        return limit, False

    here = stable(n_hat)
    lo, hi, bounded_above = (math.nan, math.nan, True)
    if here:
        lo, _ = edge(n_hat, -1, 0)
        hi, bounded_above = edge(n_hat, +1, top)
    return {"round_trip_samples": n, "assumed_samples": n_hat, "stable": here,
            "assumed_lo_s": lo * period, "assumed_hi_s": hi * period if bounded_above else math.inf,
            "scanned_to_s": top * period, "open_loop_unstable": resp.open_unstable}


def predictor_verdicts(scenario) -> list:
    """``bilateral stability`` of a predictor scheme: free motion and contact, at the scenario's
    delays, with the interval of assumed round trips that keeps each stable."""
    from .delay_verdict import Verdict

    scheme = scenario.controller.scheme
    period = scenario.sim.period_s
    out = []
    n_f = delay_samples(scenario.control_channel.constant_s, period)
    n_b = delay_samples(scenario.measurement_channel.constant_s, period)
    n_hat = delay_samples(scenario.controller.predictor_delay_scale * (n_f + n_b) * period, period)
    n = n_f + n_b
    for contact in (False, True):
        resp = LoopResponse(predictor_model(scenario, contact), n + max(3 * n, n_hat + 8))
        if scheme == "smith":
            r = assumed_delay_interval(scenario, contact, resp)
        else:   # the line is not read: one count says it for every assumed delay
            r = {"round_trip_samples": n, "assumed_samples": n_hat,
                 "stable": resp.unstable_roots(n_f, n_b, n_hat) == 0,
                 "open_loop_unstable": resp.open_unstable}
        # the wrong estimates: the assumed round trip at 0.7, 1 and 1.3 times the true one
        r["stable_at_assumed_scale"] = {
            scale: resp.unstable_roots(n_f, n_b, delay_samples(scale * n * period, period)) == 0
            for scale in ERROR_SCALES}
        at = ", ".join(f"{s:g}: {'stable' if ok else 'UNSTABLE'}"
                       for s, ok in r["stable_at_assumed_scale"].items())
        if scheme == "smith":
            hi = r["assumed_hi_s"]
            rng = (f"stable for an assumed round trip in [{r['assumed_lo_s'] * 1e3:.4g}, "
                   + (f"{hi * 1e3:.4g}] ms" if math.isfinite(hi) else
                      f">= {r['scanned_to_s'] * 1e3:.4g}] ms (scanned)")
                   + f" against the true {n * period * 1e3:.4g} ms") if r["stable"] else \
                "unstable at this assumed round trip"
        else:
            rng = f"{scheme} uses no delay estimate (the assumed round trip changes nothing)"
        where = "in contact with the wall" if contact else "in free motion"
        out.append(Verdict(
            f"{scheme}_{'contact' if contact else 'free'}",
            f"the {scheme} loop as built, linearised {where}, its delay line a third channel "
            "(compiled kernels, exact discrete)",
            n * period, bool(r["stable"]), None, None, r,
            head=f"true round trip {n} samples, assumed {n_hat}; {rng}; assumed/true {at}"))
    return out


def closed_loop_matrix(model, n_f: int, n_b: int, n_line: int) -> np.ndarray:
    """The whole loop at fixed delays (each >= 1 sample), the delay lines as shift registers
    (a direct check of :meth:`LoopResponse.unstable_roots`: its eigenvalues)."""
    A, B, C, D = model
    n = A.shape[0]
    channels = [(slice(0, N_PAY), n_b), (slice(N_PAY, 2 * N_PAY), n_f), (slice(2 * N_PAY, N_IO), n_line)]
    if min(d for _, d in channels) < 1:
        raise ValueError("every delay must be at least one sample here")
    size = n + sum((sl.stop - sl.start) * d for sl, d in channels)
    # rx (N_IO x size): each channel's oldest register
    rx = np.zeros((N_IO, size))
    starts, at = [], n
    for sl, d in channels:
        p = sl.stop - sl.start
        starts.append(at)
        rx[sl, at + p * (d - 1):at + p * d] = np.eye(p)
        at += p * d
    tx = np.zeros((N_IO, size))
    tx[:, :n] = C
    tx += D @ rx
    M = np.zeros((size, size))
    M[:n, :n] = A
    M[:n] += B @ rx
    for (sl, d), s0 in zip(channels, starts, strict=True):
        p = sl.stop - sl.start
        M[s0:s0 + p] = tx[sl]
        for j in range(1, d):
            M[s0 + p * j:s0 + p * (j + 1), s0 + p * (j - 1):s0 + p * j] = np.eye(p)
    return M


def print_stability(scenario, as_json: bool) -> int:
    """``bilateral stability`` of a teleop scenario: the predictors' verdicts for theirs, the
    other schemes' as :func:`.teleop_loop.print_teleop_stability` gives them."""
    from .teleop_loop import print_teleop_stability

    mine = scenario.controller.scheme in PREDICTOR_SCHEMES
    return print_teleop_stability(scenario, as_json, predictor_verdicts(scenario) if mine else None)
