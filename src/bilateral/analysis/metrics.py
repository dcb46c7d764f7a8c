"""Metrics of a bilateral run: how well position and force were transmitted."""

from __future__ import annotations

import numpy as np

from ..sim.trajectory import Trajectory

CONTACT_FORCE_N = 0.01          # the wall force above which the slave is in contact
STEADY_SPEED_M_S = 1e-3         # "steady contact": in contact and slower than this

UNITS = {
    "position_error_rms_m": "m", "position_error_max_m": "m",
    "position_error_free_rms_m": "m", "position_error_contact_rms_m": "m",
    "force_sum_contact_rms_n": "N", "force_sum_steady_rms_n": "N",
    "force_mismatch_steady_rms_n": "N", "peak_environment_force_n": "N",
    "peak_operator_force_n": "N", "contact_fraction": "1",
    "saturation_fraction_master": "1", "saturation_fraction_slave": "1",
}

DESCRIPTIONS = {
    "position_error_rms_m": "RMS of x_m - alpha x_s over the run",
    "position_error_max_m": "max |x_m - alpha x_s|",
    "position_error_free_rms_m": "RMS position error while the slave is free",
    "position_error_contact_rms_m": "RMS position error while in contact",
    "force_sum_contact_rms_n": "RMS of f_m_hat + beta f_s_hat in contact (eq 2)",
    "force_sum_steady_rms_n": "same, in steady contact (|v_s| < 1 mm/s)",
    "force_mismatch_steady_rms_n": "RMS of f_op - beta f_env in steady contact (true forces)",
    "peak_environment_force_n": "largest true wall force",
    "peak_operator_force_n": "largest |true hand force|",
    "contact_fraction": "fraction of samples in contact",
    "saturation_fraction_master": "fraction of samples at the master current limit",
    "saturation_fraction_slave": "fraction of samples at the slave current limit",
}


def _rms(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    count = mask.sum(axis=1)
    total = np.where(mask, x * x, 0.0).sum(axis=1)
    return np.where(count > 0, np.sqrt(total / np.maximum(count, 1)), np.nan)


def bilateral_metrics(traj: Trajectory, position_scale: np.ndarray | float = 1.0,
                      force_scale: np.ndarray | float = 1.0,
                      max_current_a: np.ndarray | float = np.inf) -> dict[str, np.ndarray]:
    """Transparency metrics per batch element.

    Parameters
    ----------
    traj : Trajectory
        A bilateral run (signals of shape (B, T)).
    position_scale, force_scale : float or ndarray, shape (B,)
        ``alpha`` and ``beta`` of eq 7.
    max_current_a : float or ndarray, shape (B,)
        Current limits, for the saturation fractions.

    Returns
    -------
    dict of str to ndarray, shape (B,)
        See ``DESCRIPTIONS``; NaN where a metric has no samples (e.g. no contact).
    """
    alpha = np.asarray(position_scale, dtype=float).reshape(-1, 1)
    beta = np.asarray(force_scale, dtype=float).reshape(-1, 1)
    i_max = np.asarray(max_current_a, dtype=float).reshape(-1, 1)
    e_x = traj["x_m"] - alpha * traj["x_s"]
    f_sum = traj["f_m_hat"] + beta * traj["f_s_hat"]
    contact = traj["f_env"] > CONTACT_FORCE_N
    steady = contact & (np.abs(traj["v_s"]) < STEADY_SPEED_M_S)
    everywhere = np.ones_like(contact)
    return {
        "position_error_rms_m": _rms(e_x, everywhere),
        "position_error_max_m": np.abs(e_x).max(axis=1),
        "position_error_free_rms_m": _rms(e_x, ~contact),
        "position_error_contact_rms_m": _rms(e_x, contact),
        "force_sum_contact_rms_n": _rms(f_sum, contact),
        "force_sum_steady_rms_n": _rms(f_sum, steady),
        "force_mismatch_steady_rms_n": _rms(traj["f_op"] - beta * traj["f_env"], steady),
        "peak_environment_force_n": traj["f_env"].max(axis=1),
        "peak_operator_force_n": np.abs(traj["f_op"]).max(axis=1),
        "contact_fraction": contact.mean(axis=1),
        "saturation_fraction_master": (np.abs(traj["i_m"]) >= 0.999 * i_max).mean(axis=1),
        "saturation_fraction_slave": (np.abs(traj["i_s"]) >= 0.999 * i_max).mean(axis=1),
    }


def scenario_metrics(traj: Trajectory, scenarios: list) -> dict[str, np.ndarray]:
    """:func:`bilateral_metrics` with the scaling and limits taken from the scenarios."""
    alpha = np.array([sc.controller.position_scale for sc in scenarios])
    beta = np.array([sc.controller.force_scale for sc in scenarios])
    i_max = np.array([min(sc.master.max_force_n, sc.slave.max_force_n)
                      / sc.estimators.nominal_force_constant_n_per_a for sc in scenarios])
    return bilateral_metrics(traj, alpha, beta, i_max)


def decay_rate(t: np.ndarray, error: np.ndarray, lo: float, hi: float,
               window_s: float = 0.0) -> float:
    """Exponential decay rate (1/s) of ``|error|``, fitted by least squares on ``lo <= |error| <= hi``.

    Parameters
    ----------
    t, error : ndarray, shape (T,)
    lo, hi : float
        Fitting band on ``|error|`` (above the noise floor, below the start-up).
    window_s : float
        If positive, fit the envelope instead: the maximum of ``|error|`` over
        consecutive windows of this length (for an oscillating decay).

    Only the first contiguous stretch inside the band is used, so that a later
    noise floor does not bias the fit.
    """
    mag = np.abs(error)
    if window_s > 0:
        n = max(1, int(round(window_s / (t[1] - t[0]))))
        m = (len(mag) // n) * n
        mag = mag[:m].reshape(-1, n).max(axis=1)
        t = t[:m].reshape(-1, n)[:, 0] + 0.5 * window_s
    inside = (mag >= lo) & (mag <= hi)
    idx = np.flatnonzero(inside)
    if idx.size < 3:
        raise ValueError("too few samples inside the fitting band")
    breaks = np.flatnonzero(np.diff(idx) > 1)
    stretch = idx[: breaks[0] + 1] if breaks.size else idx
    slope = np.polyfit(t[stretch], np.log(mag[stretch]), 1)[0]
    return -slope
