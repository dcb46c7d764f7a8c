"""Metrics of a network-world run: tracking under delay, prediction, settling, static ratio.

The slave can at best follow the master ``D_c`` late, so tracking is measured
against the *delayed* master position, with ``D_c`` the mean age of the control data
the slave used, rounded to samples. The network DOB's estimate predicts the
slave ``D_c`` ahead (errata E14), so the prediction error is
``x_s(t) - x_hat(t - D_c)``.
"""

from __future__ import annotations

import numpy as np

from ..network.channel import CONTROL_STREAM, MEASUREMENT_STREAM
from ..network.delay import packet_schedule, stale_arrivals
from ..sim.trajectory import Trajectory
from . import force_delay_metrics

SETTLING_BAND = 0.05   # settled: within 5 % of the step size of the final value
FINAL_FRACTION = 0.1   # the final value is the mean over the last 10 % of the run

UNITS = {
    "tracking_error_rms_m": "m", "tracking_error_max_m": "m",
    "prediction_error_rms_m": "m", "prediction_error_max_m": "m",
    "settling_time_s": "s", "first_settling_time_s": "s",
    "static_position_ratio": "1", "static_position_ratio_design": "1",
    "mean_age_measurement_s": "s", "max_age_measurement_s": "s",
    "mean_age_control_s": "s", "max_age_control_s": "s",
    "saturation_fraction_slave": "1",
    "lost_packets_control": "1", "lost_packets_measurement": "1",
    "stale_arrivals_control": "1", "stale_arrivals_measurement": "1",
}

DESCRIPTIONS = {
    "tracking_error_rms_m": "RMS of x_s(t) - x_m(t - D_c), D_c = mean age of the control data",
    "tracking_error_max_m": "max |x_s(t) - x_m(t - D_c)|",
    "prediction_error_rms_m": "RMS of x_s(t) - x_hat(t - D_c) (the estimate leads by D_c, E14)",
    "prediction_error_max_m": "max |x_s(t) - x_hat(t - D_c)|",
    "settling_time_s": "time from the delayed reference step until x_s stays within 5 % of the "
                       "step of its final value (to the end of the run); NaN without a step",
    "first_settling_time_s": "same, but only until one round trip later (before the first echo "
                             "of the slave/model mismatch returns); NaN if not settled by then",
    "static_position_ratio": "final slave displacement / final master displacement (step runs)",
    "static_position_ratio_design": "K_Pc / (K_Pc + K_P): the ratio the structure settles to",
    "mean_age_measurement_s": "mean age of the slave data held by the master",
    "max_age_measurement_s": "max age of the slave data held by the master",
    "mean_age_control_s": "mean age of the control current held by the slave",
    "max_age_control_s": "max age of the control current held by the slave",
    "saturation_fraction_slave": "fraction of samples at the slave current limit",
    "lost_packets_control": "control packets lost (never delivered)",
    "lost_packets_measurement": "measurement packets lost (never delivered)",
    "stale_arrivals_control": "control copies that arrived but were not used (duplicates, overtaken)",
    "stale_arrivals_measurement": "measurement copies that arrived but were not used",
}

# contact and force under delay (thesis §3.1.4-3.2)
UNITS.update(force_delay_metrics.UNITS)
DESCRIPTIONS.update(force_delay_metrics.DESCRIPTIONS)


def _shifted(x: np.ndarray, n: int) -> np.ndarray:
    """``x(t - n T)`` with NaN before the start, shape (T,)."""
    out = np.full_like(x, np.nan)
    if n < x.shape[0]:
        out[n:] = x[: x.shape[0] - n]
    return out


def _rms_max(e: np.ndarray) -> tuple[float, float]:
    e = e[np.isfinite(e)]
    if e.size == 0:
        return np.nan, np.nan
    return float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e)))


def step_response_metrics(t: np.ndarray, reference: np.ndarray, response: np.ndarray, delay_s: float,
                          round_trip_s: float) -> tuple[float, float, float]:
    """Settling time, first settling time and static ratio of a step-like run.

    The step is where the reference first departs from its initial value by more
    than 1 % of its total change; it reaches the slave ``delay_s`` later.

    Returns
    -------
    settling_time_s, first_settling_time_s, static_ratio : float
        NaN where the reference is not a step: where it does not change, or where
        its net change is less than half its range (a motion that returns, such
        as repeated presses: a "final over initial" ratio means nothing there).
    """
    n = t.shape[0]
    n_final = max(1, int(FINAL_FRACTION * n))
    ref_change = reference[-n_final:].mean() - reference[0]
    if not abs(ref_change) > 1e-9 or abs(ref_change) < 0.5 * np.ptp(reference):
        return np.nan, np.nan, np.nan
    final = response[-n_final:].mean()
    step = final - response[0]
    ratio = step / ref_change
    moved = np.flatnonzero(np.abs(reference - reference[0]) > 0.01 * abs(ref_change))
    t0 = t[moved[0]] + delay_s
    band = SETTLING_BAND * abs(ref_change)
    outside = np.abs(response - final) > band
    after = t >= t0

    def settle(window: np.ndarray) -> float:
        idx = np.flatnonzero(outside & window)
        if idx.size == 0:
            return 0.0
        last = idx[-1]
        if last + 1 >= n or not window[last + 1]:
            return np.nan  # still outside at the end of the window
        return float(t[last + 1] - t0)

    return settle(after), settle(after & (t < t0 + round_trip_s)), float(ratio)


def effective_control_delay_s(traj: Trajectory, b: int, scenario) -> float:
    """``D_c``: the mean age of the control data the slave used, or the model's mean delay.

    With order-preserving delivery packets queue behind late ones, so the delay
    the slave experiences is longer than the drawn mean; the recorded age is it.
    """
    age = traj["age_ctrl"][b] if "age_ctrl" in traj else np.array([np.nan])
    age = age[np.isfinite(age)]
    return float(age.mean()) if age.size else scenario.control_channel.mean_delay_s


def network_metrics(traj: Trajectory, scenarios: list) -> dict[str, np.ndarray]:
    """Metrics per batch element (see ``DESCRIPTIONS``)."""
    t = traj.t
    period = t[1] - t[0] if t.shape[0] > 1 else scenarios[0].sim.period_s
    names = [n for n in UNITS if n not in force_delay_metrics.UNITS]
    out = {name: np.full(len(scenarios), np.nan) for name in names}
    for b, sc in enumerate(scenarios):
        d_c = effective_control_delay_s(traj, b, sc)
        n_c = int(round(d_c / period))
        x_s, x_m, x_hat = traj["x_s"][b], traj["x_m"][b], traj["x_hat"][b]
        out["tracking_error_rms_m"][b], out["tracking_error_max_m"][b] = _rms_max(x_s - _shifted(x_m, n_c))
        out["prediction_error_rms_m"][b], out["prediction_error_max_m"][b] = _rms_max(
            x_s - _shifted(x_hat, n_c))
        if sc.operator.intent == "waypoints":
            age_m = traj["age_meas"][b]
            age_m = age_m[np.isfinite(age_m)]
            round_trip = d_c + (age_m.mean() if age_m.size else sc.measurement_channel.mean_delay_s)
            (out["settling_time_s"][b], out["first_settling_time_s"][b],
             out["static_position_ratio"][b]) = step_response_metrics(t, x_m, x_s, n_c * period,
                                                                       round_trip)
        out["static_position_ratio_design"][b] = sc.controller.static_position_ratio()
        for key, sig in (("measurement", "age_meas"), ("control", "age_ctrl")):
            age = traj[sig][b]
            age = age[np.isfinite(age)]
            out[f"mean_age_{key}_s"][b] = age.mean() if age.size else np.nan
            out[f"max_age_{key}_s"][b] = age.max() if age.size else np.nan
        # the channels' schedules are deterministic given the seed: count what they did
        n_ticks = int(round(sc.sim.duration_s / sc.sim.period_s)) + 1
        for key, params, stream in (("control", sc.control_channel, CONTROL_STREAM),
                                    ("measurement", sc.measurement_channel, MEASUREMENT_STREAM)):
            sched = packet_schedule(params, n_ticks, sc.sim.period_s, (sc.sim.seed, stream))
            out[f"lost_packets_{key}"][b] = float(sched.lost.sum())
            out[f"stale_arrivals_{key}"][b] = float(stale_arrivals(sched, n_ticks).sum())
        i_max = sc.slave.max_force_n / sc.estimators.nominal_force_constant_n_per_a
        out["saturation_fraction_slave"][b] = np.mean(np.abs(traj["i_s"][b]) >= i_max * (1 - 1e-9))
    out.update(force_delay_metrics.force_delay_metrics(traj, scenarios))
    return out
