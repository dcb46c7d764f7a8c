"""Metrics of a ``fobs``-world run: each estimator against the truth the simulation knows.

For every estimator: the RMS error over the run, the best-fit delay (the shift of
the truth that the estimate matches best) and the 90 % time after the first step
of the experiment's driving input (the truth's own 90 % time is given beside it).

===========  ==========  =====================================================
quantity     truth       estimators
===========  ==========  =====================================================
velocity     ``v_true``  ``v_fobs`` (functional observer), ``v_pd`` (filtered derivative)
acceleration ``a_true``  ``a_fobs``, ``a_dd`` (double-filtered), ``a_offline`` (5-sample window)
disturbance  ``d_true``  ``d_fobs``, ``d_dob`` (classical DOB)
===========  ==========  =====================================================

``a_true`` and ``d_true`` are the mean acceleration over the last sample and the
lumped disturbance ``K_n i[k-1] - M_n a_true`` (eq 11), what an ideal estimator
could know at ``t_k``.
"""

from __future__ import annotations

import numpy as np

from ..profiles import first_change_time
from ..sim.trajectory import Trajectory

ESTIMATORS = {
    "v_true": ("v_fobs", "v_pd"),
    "a_true": ("a_fobs", "a_dd", "a_offline"),
    "d_true": ("d_fobs", "d_dob"),
}
_UNIT = {"v_true": "m/s", "a_true": "m/s^2", "d_true": "N"}
_WHAT = {"v_fobs": "functional observer velocity", "v_pd": "first-order filtered derivative",
         "a_fobs": "functional observer acceleration", "a_dd": "double-filtered second derivative",
         "a_offline": "offline 5-sample-window second derivative",
         "d_fobs": "functional observer disturbance", "d_dob": "classical DOB"}
MAX_DELAY_S = 0.05      # search range of the best-fit delay
SETTLE_FRACTION = 0.9   # the "rise" is the time to cover this fraction of the step

UNITS: dict[str, str] = {}
DESCRIPTIONS: dict[str, str] = {}
for _truth, _names in ESTIMATORS.items():
    UNITS[f"{_truth}_rise_s"] = "s"
    DESCRIPTIONS[f"{_truth}_rise_s"] = (f"time for the truth {_truth} to cover 90 % of its change "
                                        "after the first step of the driving input")
    for _name in _names:
        UNITS[f"{_name}_error_rms"] = _UNIT[_truth]
        DESCRIPTIONS[f"{_name}_error_rms"] = f"RMS of {_name} - {_truth} ({_WHAT[_name]})"
        UNITS[f"{_name}_delay_s"] = "s"
        DESCRIPTIONS[f"{_name}_delay_s"] = (f"shift d in [0, {MAX_DELAY_S * 1e3:g} ms] minimising the "
                                            f"RMS of {_name}(t) - {_truth}(t - d)")
        UNITS[f"{_name}_rise_s"] = "s"
        DESCRIPTIONS[f"{_name}_rise_s"] = (f"time for {_name} to cover 90 % of the truth's change "
                                           "after the first step of the driving input")


def rms_error(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """RMS of ``estimate - truth`` per batch element, over the samples where both are finite."""
    err = estimate - truth
    ok = np.isfinite(err)
    return np.sqrt(np.where(ok, err * err, 0.0).sum(axis=1) / np.maximum(ok.sum(axis=1), 1))


def best_delay(estimate: np.ndarray, truth: np.ndarray, period_s: float,
               max_delay_s: float = MAX_DELAY_S) -> np.ndarray:
    """Shift ``d = n T`` (``0 <= d <= max_delay_s``) minimising the RMS of ``estimate[k] - truth[k-n]``."""
    n_max = int(round(max_delay_s / period_s))
    n_t = truth.shape[1]
    best = np.full(truth.shape[0], np.nan)
    best_rms = np.full(truth.shape[0], np.inf)
    for n in range(0, min(n_max, n_t - 2) + 1):
        r = rms_error(estimate[:, n:], truth[:, : n_t - n])
        better = r < best_rms
        best = np.where(better, n * period_s, best)
        best_rms = np.where(better, r, best_rms)
    return best


def rise_time(t: np.ndarray, signal: np.ndarray, truth: np.ndarray, t_step: float, t_end: float,
              fraction: float = SETTLE_FRACTION) -> np.ndarray:
    """Time after ``t_step`` for ``signal`` to cover ``fraction`` of the truth's change.

    The change is from the truth's mean over the 20 ms before ``t_step`` to its mean
    over the last quarter of ``[t_step, t_end]``. The crossing is tested on the
    centred 5-sample moving average of ``signal``, so that one noise spike does
    not count as having arrived. NaN if it is never covered, or if the truth
    barely changes.
    """
    before = (t >= t_step - 0.02) & (t < t_step)
    window = (t >= t_step) & (t < t_end)
    tail = (t >= t_step + 0.75 * (t_end - t_step)) & (t < t_end)
    out = np.full(signal.shape[0], np.nan)
    if not before.any() or not tail.any():
        return out
    for b in range(signal.shape[0]):
        v0 = np.nanmean(truth[b, before])
        v1 = np.nanmean(truth[b, tail])
        change = v1 - v0
        noise = np.nanstd(truth[b, tail])
        if not abs(change) > 3 * noise or change == 0.0:
            continue
        smooth = np.convolve(signal[b], np.ones(5) / 5.0, mode="same")
        covered = (smooth[window] - v0) / change >= fraction
        idx = np.flatnonzero(covered)
        if idx.size:
            out[b] = t[window][idx[0]] - t_step
    return out


def step_window(sc) -> tuple[float, float] | None:
    """``(t_step, t_end)``: the first change of the driving input and the next change (or +0.3 s)."""
    d = sc.drive
    if d.mode == "current":
        profile = (d.current_times_s, d.current_values_a, d.current_interpolation)
    else:
        profile = (d.velocity_times_s, d.velocity_values_m_s, d.velocity_interpolation)
    t_step = first_change_time(*profile)
    if t_step is None:
        dist = sc.disturbance
        profile = (dist.times_s, dist.values_n, dist.interpolation)
        t_step = first_change_time(*profile)
    if t_step is None:
        return None
    later = [t for t in profile[0] if t > t_step + 1e-12]
    t_end = min([t_step + 0.3, *later[:1]] if profile[2] == "step" else [t_step + 0.3, *later[1:2]])
    return t_step, min(t_end, sc.sim.duration_s)


def fobs_metrics(traj: Trajectory, scenarios: list) -> dict[str, np.ndarray]:
    """The ``fobs`` world's metrics per batch element (see ``DESCRIPTIONS``)."""
    t = traj.t
    period = t[1] - t[0]
    out: dict[str, np.ndarray] = {}
    windows = [step_window(sc) for sc in scenarios]
    for truth_name, names in ESTIMATORS.items():
        truth = traj[truth_name]
        rises = {name: np.full(traj.batch_size, np.nan) for name in (truth_name, *names)}
        for b, win in enumerate(windows):
            if win is None:
                continue
            for name in rises:
                rises[name][b] = rise_time(t, traj[name][b:b + 1], truth[b:b + 1], *win)[0]
        out[f"{truth_name}_rise_s"] = rises[truth_name]
        for name in names:
            out[f"{name}_error_rms"] = rms_error(traj[name], truth)
            out[f"{name}_delay_s"] = best_delay(traj[name], truth, period)
            out[f"{name}_rise_s"] = rises[name]
    return out
