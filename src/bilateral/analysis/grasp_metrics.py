"""Metrics of a grasping run: how well the centre position and the grasp force tracked."""

from __future__ import annotations

import numpy as np

from ..sim.trajectory import Trajectory

CONTACT_FORCE_N = 1e-3   # a true object force above this counts as contact
SETTLE_TIME_CONSTANTS = 5.0  # "settled": after 5 time constants of the slowest designed pole

UNITS = {
    "position_error_rms_m": "m", "position_error_max_m": "m",
    "position_error_settled_rms_m": "m", "position_error_settled_max_m": "m",
    "force_error_rms_n": "N", "force_error_max_n": "N",
    "force_error_settled_rms_n": "N", "force_error_settled_max_n": "N",
    "force_model_error_settled_rms_n": "N", "settle_time_s": "s",
    "contact_fraction": "1", "saturation_fraction_master": "1", "saturation_fraction_slave": "1",
}

DESCRIPTIONS = {
    "position_error_rms_m": "RMS of x_o_ref - x_o (true centre) over the run",
    "position_error_max_m": "max |x_o_ref - x_o|",
    "position_error_settled_rms_m": "RMS of x_o_ref - x_o after settle_time_s",
    "position_error_settled_max_m": "max |x_o_ref - x_o| after settle_time_s",
    "force_error_rms_n": "RMS of F_ref - F_obj (true object force) over the run",
    "force_error_max_n": "max |F_ref - F_obj|",
    "force_error_settled_rms_n": "RMS of F_ref - F_obj after settle_time_s",
    "force_error_settled_max_n": "max |F_ref - F_obj| after settle_time_s",
    "force_model_error_settled_rms_n": "RMS of F_ref - F_hat (the controller's model force) "
                                       "after settle_time_s",
    "settle_time_s": "5 / (slowest designed rate among K_x, C, K_f, K_o/D_o)",
    "contact_fraction": "fraction of samples with the object squeezed (F_obj > 1 mN)",
    "saturation_fraction_master": "fraction of samples at the master current limit",
    "saturation_fraction_slave": "fraction of samples at the slave current limit",
}


def _rms(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    count = mask.sum(axis=1)
    total = np.where(mask, x * x, 0.0).sum(axis=1)
    return np.where(count > 0, np.sqrt(total / np.maximum(count, 1)), np.nan)


def _max_abs(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return np.where(mask.any(axis=1), np.where(mask, np.abs(x), 0.0).max(axis=1), np.nan)


def grasp_metrics(traj: Trajectory, settle_time_s: np.ndarray | float = 0.0,
                  max_current_a: np.ndarray | float = np.inf) -> dict[str, np.ndarray]:
    """Tracking metrics per batch element.

    Parameters
    ----------
    traj : Trajectory
        A grasp run (signals of shape (B, T)).
    settle_time_s : float or ndarray, shape (B,)
        Start of the "settled" part of the run, s.
    max_current_a : float or ndarray, shape (B,)
        Current limits, for the saturation fractions.

    Returns
    -------
    dict of str to ndarray, shape (B,)
        See ``DESCRIPTIONS``; NaN where a metric has no samples.
    """
    settle = np.asarray(settle_time_s, dtype=float).reshape(-1, 1) * np.ones((traj.batch_size, 1))
    i_max = np.asarray(max_current_a, dtype=float).reshape(-1, 1)
    e_x = traj["x_o_ref"] - traj["x_o"]
    e_f = traj["f_g_ref"] - traj["f_obj"]
    e_model = traj["f_g_ref"] - traj["f_g_hat"]
    valid = np.isfinite(e_x) & np.isfinite(e_f)
    settled = valid & (traj.t[None, :] >= settle)
    return {
        "position_error_rms_m": _rms(e_x, valid),
        "position_error_max_m": _max_abs(e_x, valid),
        "position_error_settled_rms_m": _rms(e_x, settled),
        "position_error_settled_max_m": _max_abs(e_x, settled),
        "force_error_rms_n": _rms(e_f, valid),
        "force_error_max_n": _max_abs(e_f, valid),
        "force_error_settled_rms_n": _rms(e_f, settled),
        "force_error_settled_max_n": _max_abs(e_f, settled),
        "force_model_error_settled_rms_n": _rms(e_model, settled),
        "settle_time_s": settle[:, 0].copy(),
        "contact_fraction": (traj["f_obj"] > CONTACT_FORCE_N).mean(axis=1),
        "saturation_fraction_master": (np.abs(traj["i_m"]) >= 0.999 * i_max).mean(axis=1),
        "saturation_fraction_slave": (np.abs(traj["i_s"]) >= 0.999 * i_max).mean(axis=1),
    }


def settle_time(controller) -> float:
    """``5 / min(K_x, C, K_f, K_o/D_o)``: five time constants of the slowest designed pole, s."""
    rates = (controller.position_decay_rate_rad_s, controller.position_weight_rad_s,
             controller.force_decay_rate_rad_s,
             controller.object_stiffness_n_per_m / controller.object_damping_n_s_per_m)
    slowest = min(r for r in rates if r > 0) if any(r > 0 for r in rates) else np.inf
    return SETTLE_TIME_CONSTANTS / slowest


def grasp_scenario_metrics(traj: Trajectory, scenarios: list) -> dict[str, np.ndarray]:
    """The ``grasp`` world's ``metrics`` entry: :func:`grasp_metrics` with settle time and limits."""
    settle = np.array([settle_time(sc.controller) for sc in scenarios])
    i_max = np.array([min(sc.master.max_force_n, sc.slave.max_force_n)
                      / sc.estimators.nominal_force_constant_n_per_a for sc in scenarios])
    return grasp_metrics(traj, settle, i_max)
