"""``bilateral rt identify``: nominal inertia, friction and torque constant of one axis from a safe run.

Excitation (:func:`excite`): bang-bang, ``i = s A_j``. The first push measures
the acceleration it gives; from then on ``s`` is reversed when the stopping
distance at that acceleration would carry the axis past ``range/2`` from where
it started, so that it swings within ``±range/2``, and the amplitude ``A_j``
steps through ``LEVELS x current`` every swing (speeds, hence viscous and
Coulomb friction, are told apart). The current never
exceeds ``current`` (itself at most the device's limit); beyond ``range`` from
the start, or at the device's first fault, the run stops and the torque goes
off. The other axes get zero current.

Fit (:func:`fit`): between two reversals the axis moves one way, and the
momentum balance over a window ``[a, b]`` of those ticks is linear in the
parameters per unit torque constant::

    T sum_k i_k = (J/K) (v_b - v_a) + (B/K) (x_b - x_a) + (F_c/K) T sum_k sgn v_k + (G/K) (b - a) T

(the plant's semi-implicit Euler sums exactly this over its sub-steps, up to
``dt (v_b - v_a)`` in the viscous term). ``v`` at the window ends is the central
difference of the encoder over ``±H`` ticks. Ordinary least squares over
non-overlapping windows; 95 % intervals ``t(0.975, n - p) sigma sqrt(diag (A^T A)^-1)``.
With a known load ``L`` added for a second run, ``K = L / (J2/K - J1/K)``
(intervals by first-order propagation); otherwise ``K`` is the nominal one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

LEVELS = (0.4, 0.7, 1.0)
H = 5          # half-width of the velocity difference, ticks
WINDOW = 20    # ticks per regression window
MIN_WINDOWS = 20


class IdentifyAborted(RuntimeError):
    """The excitation stopped early; ``str()`` names why (a device cause or the position limit)."""


@dataclass
class Record:
    """One excitation run of one axis: position (scenario units) at tick ``k`` and the current (A)
    the drive reported holding over ``[k, k + 1]``."""

    period_s: float
    x: np.ndarray
    i: np.ndarray


def excite(device, axis: int, current_a: float, range_: float, seconds: float, period_s: float,
           realtime: bool = True) -> Record:
    """Run the relay excitation on ``axis`` of an n-axis ``device`` (enabled here, disabled after).

    ``realtime``: one tick per period on the monotonic clock (a real or wall-clock emulated
    device); False: as fast as the device answers (a tick-clock emulator).
    """
    if not 0 <= axis < device.axes:
        raise ConfigError("--axis", f"{axis} is not an axis of the device", f"0..{device.axes - 1}")
    limit = float(device.max_current_a[axis])
    if not 0.0 < current_a <= limit:
        raise ConfigError("--current", f"{current_a:g} A", f"(0, {limit:g}] A (the device's limit)")
    n = int(round(seconds / period_s))
    xs, cur = np.full(n, np.nan), np.zeros(n)
    cmd = np.zeros(device.axes)
    waiter = clock = None
    if realtime:
        from ..realtime.timing import MonotonicClock, Waiter

        clock, waiter = MonotonicClock(), Waiter(3e-4)
    x0, _ = device.read(0)
    x0 = float(x0[axis])
    device.enable()
    q = 0.5 * range_
    sign, level, done = 1.0, 0, 0
    a_est, new_level = math.nan, False
    start = clock.now() if clock else 0.0
    try:
        for k in range(n):
            if waiter is not None:
                waiter.wait(start + k * period_s)
            x, measured = device.read(k)
            if k > 0:
                # the current the drive reports now is the one it held since the last tick
                cur[k - 1] = measured[axis]
            if device.faulted:
                raise IdentifyAborted(f"device fault at tick {k}: {', '.join(device.cause_names())}"
                                      f" ({device.fault_text})")
            d = float(x[axis]) - x0
            xs[k] = d
            if abs(d) > range_:
                raise IdentifyAborted(f"position limit: {d:+.4g} from the start, beyond the "
                                      f"range {range_:g} (lower --current)")
            if math.isnan(a_est):
                # the first push measures the acceleration it gives: d = a t^2 / 2
                if abs(d) >= q / 8:
                    a_est = 2.0 * abs(d) / ((k + 1) * period_s) ** 2
                elif k * period_s > 2.0:
                    raise IdentifyAborted("the axis did not move within 2 s: more --current "
                                          "(stiction) or a free axis")
            elif k >= H:
                v = (d - xs[k - H]) / (H * period_s)
                # reverse when the stopping distance at the measured acceleration (friction
                # helps braking: an overestimate) would carry the axis past q
                brake = a_est * LEVELS[level] / LEVELS[0]
                if sign * v > 0 and sign * d + v * v / (2.0 * brake) >= q:
                    sign = -sign
                    new_level = sign > 0
                elif sign * v > 0 and new_level:
                    # the next amplitude once the axis has turned (it brakes at the old one)
                    level = (level + 1) % len(LEVELS)
                    new_level = False
            cmd[axis] = sign * LEVELS[level] * current_a
            device.write_current(cmd)
            done = k + 1
        # zero current until friction has stopped the axis (at most 2 s): the next run, or
        # whoever comes next, starts from rest
        cmd[:] = 0.0
        last = xs[done - 1] if done else 0.0
        for j in range(int(2.0 / period_s)):
            if waiter is not None:
                waiter.wait(start + (n + j) * period_s)
            x, _ = device.read(n + j)
            device.write_current(cmd)
            if j % H == H - 1:
                now_x = float(x[axis]) - x0
                if now_x == last or device.faulted:
                    break
                last = now_x
    finally:
        cmd[:] = 0.0
        device.write_current(cmd)
        device.disable()
    return Record(period_s, xs[:done - 1], cur[:done - 1])


def _windows(rec: Record):
    """Rows ``(v_b - v_a, x_b - x_a, T sum sgn v, (b - a) T)`` and ``T sum i`` of the windows."""
    x, i, T = rec.x, rec.i, rec.period_s
    v = np.full(x.size, np.nan)
    v[H:-H] = (x[2 * H:] - x[:-2 * H]) / (2 * H * T)
    # ticks whose velocity difference spans a change of the current (a kink of v: the
    # central difference is exact only where the acceleration is smooth); windows hold one
    # current throughout, so that what a sampled plant's velocity lags (half a step of its
    # integrator times the acceleration) is the same at both ends and cancels
    change = np.zeros(x.size, dtype=bool)
    change[1:] = i[1:] != i[:-1]
    kink = np.convolve(change, np.ones(2 * H + 1), mode="same") > 0
    # |dv| per tick (smoothed over +-H ticks, sampling jitter aside): the velocity must stay
    # far enough from zero that it cannot have crossed it (and flipped the friction) within
    # the +-H ticks of a central difference
    dv = np.full(x.size, np.nan)
    dv[H:-H] = np.abs(v[2 * H:] - v[:-2 * H]) / (2 * H)
    rows, rhs = [], []
    k = H
    while k + WINDOW < x.size - H:
        seg = v[k:k + WINDOW + 1]
        s = np.sign(seg[0])
        margin = 2.0 * H * np.nanmax(dv[max(0, k - H):k + WINDOW + H + 1], initial=0.0)
        # one direction of motion throughout, away from the velocity's quantisation
        if np.all(np.isfinite(seg)) and s != 0 and np.all(np.sign(seg) == s) \
                and not np.any(kink[k:k + WINDOW + 1]) \
                and np.min(np.abs(seg)) > max(margin, 20 * _step(x) / (2 * H * T)):
            a, b = k, k + WINDOW
            rows.append((v[b] - v[a], x[b] - x[a], s * WINDOW * T, WINDOW * T))
            rhs.append(T * i[a:b].sum())
            k += WINDOW
        else:
            k += 1
    return np.array(rows), np.array(rhs)


def _step(x: np.ndarray) -> float:
    d = np.abs(np.diff(x))
    d = d[d > 0]
    return float(d.min()) if d.size else 0.0


@dataclass
class PerK:
    """Least-squares estimates per unit torque constant: J/K, B/K, F_c/K, G/K and their 95 % halves."""

    theta: np.ndarray
    half: np.ndarray
    cov: np.ndarray
    n: int
    rms: float


def fit_per_k(rec: Record) -> PerK:
    from scipy import stats

    A, y = _windows(rec)
    if A.shape[0] < MIN_WINDOWS:
        raise IdentifyAborted(f"only {A.shape[0]} usable windows (need {MIN_WINDOWS}): run longer "
                              "or with more current")
    theta, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ theta
    dof = A.shape[0] - A.shape[1]
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    half = stats.t.ppf(0.975, dof) * np.sqrt(np.diag(cov))
    return PerK(theta, half, cov, A.shape[0], math.sqrt(s2))


@dataclass
class Identified:
    """Physical estimates with 95 % half-widths (``*_ci``), in the scenario's units."""

    inertia: float
    inertia_ci: float
    viscous: float
    viscous_ci: float
    coulomb: float
    coulomb_ci: float
    torque_constant: float
    torque_constant_ci: float  # 0: not identified (the nominal one was used)
    gravity: float
    gravity_ci: float
    windows: int

    def toml(self) -> str:
        """A snippet for a scenario file (or, key by key, for ``--set estimators.KEY=VALUE``)."""
        lines = ["[estimators]",
                 f"nominal_mass_kg = {self.inertia:.6g}  # ± {self.inertia_ci:.2g} (95 %)",
                 f"known_viscous_n_s_per_m = {self.viscous:.6g}  # ± {self.viscous_ci:.2g}",
                 f"known_coulomb_n = {max(self.coulomb, 0.0):.6g}  # ± {self.coulomb_ci:.2g}",
                 f"known_gravity_n = {self.gravity:.6g}  # ± {self.gravity_ci:.2g}"]
        if self.torque_constant_ci > 0:
            lines.append(f"nominal_force_constant_n_per_a = {self.torque_constant:.6g}"
                         f"  # ± {self.torque_constant_ci:.2g}")
        return "\n".join(lines) + "\n"


def fit(rec: Record, torque_constant: float, loaded: Record | None = None,
        load_inertia: float = 0.0) -> Identified:
    """Physical parameters from one run (``torque_constant`` nominal) or two (a known load added)."""
    p1 = fit_per_k(rec)
    k, k_half = float(torque_constant), 0.0
    if loaded is not None:
        if load_inertia <= 0.0:
            raise ConfigError("--load", f"{load_inertia:g}", "the added inertia (> 0) of the loaded run")
        p2 = fit_per_k(loaded)
        dj = p2.theta[0] - p1.theta[0]
        if dj <= 0:
            raise IdentifyAborted("the loaded run did not come out heavier: check the load")
        k = load_inertia / dj
        # var(dj) = var(J1/K) + var(J2/K) (independent runs); dK = K dj / dj
        sd = math.sqrt(p1.cov[0, 0] + p2.cov[0, 0])
        k_half = k * (p1.half[0] / math.sqrt(p1.cov[0, 0])) * sd / dj
    vals, halves = [], []
    for j in range(4):
        v = k * p1.theta[j]
        # first-order: relative variances of K and of theta_j add
        rel = (p1.half[j] / abs(p1.theta[j])) if p1.theta[j] else math.inf
        rel_k = k_half / k
        vals.append(v)
        halves.append(abs(v) * math.hypot(rel, rel_k) if p1.theta[j] else k * p1.half[j])
    # the gravity column is force G acting towards -x: the momentum balance carries +G
    return Identified(vals[0], halves[0], vals[1], halves[1], vals[2], halves[2], k, k_half,
                      vals[3], halves[3], p1.n)


def format_result(r: Identified, kind: str) -> str:
    u = {"rotary": ("kg·m²", "N·m·s/rad", "N·m", "N·m/A"), "linear": ("kg", "N·s/m", "N", "N/A")}[kind]
    k_line = (f"torque constant K  {r.torque_constant:.5g} ± {r.torque_constant_ci:.2g} {u[3]}"
              if r.torque_constant_ci > 0 else
              f"torque constant K  {r.torque_constant:.5g} {u[3]} (nominal, not identified: --load)")
    return "\n".join([
        f"inertia J          {r.inertia:.5g} ± {r.inertia_ci:.2g} {u[0]}",
        f"viscous B          {r.viscous:.5g} ± {r.viscous_ci:.2g} {u[1]}",
        f"Coulomb F_c        {r.coulomb:.5g} ± {r.coulomb_ci:.2g} {u[2]}",
        f"gravity G          {r.gravity:.5g} ± {r.gravity_ci:.2g} {u[2]}", k_line,
        f"({r.windows} windows of {WINDOW} ticks; ± are 95 % intervals)"])
