"""Which recorded signals each metric needs, and metrics of a run that recorded only some.

A run with ``--signals`` (``simulate(..., signals=...)``) records a subset. Its
metrics are computed by the world's own metric function on the recorded signals,
the others standing in as NaN (read-only views: no memory); every metric whose
:data:`NEEDS` are not all recorded is then set to NaN and reported with the
signals it lacks, so no metric is ever computed from a stand-in.

:data:`NEEDS` was derived by :func:`derive_needs` (poison one signal at a time,
see which metrics move) on the shipped presets, and ``tests/test_large_runs.py``
derives it again and checks that the table covers it. A metric not in the table
(a world added later) needs every signal.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np

from ..sim.trajectory import Trajectory

NEEDS: dict[str, dict[str, tuple[str, ...]]] = {
    "bilateral": {
        "position_error_rms_m": ("x_m", "x_s"),
        "position_error_max_m": ("x_m", "x_s"),
        "position_error_free_rms_m": ("f_env", "x_m", "x_s"),
        "position_error_contact_rms_m": ("f_env", "x_m", "x_s"),
        "force_sum_contact_rms_n": ("f_env", "f_m_hat", "f_s_hat"),
        "force_sum_steady_rms_n": ("f_env", "f_m_hat", "f_s_hat", "v_s"),
        "force_mismatch_steady_rms_n": ("f_env", "f_op", "v_s"),
        "peak_environment_force_n": ("f_env",),
        "peak_operator_force_n": ("f_op",),
        "contact_fraction": ("f_env",),
        "saturation_fraction_master": ("i_m",),
        "saturation_fraction_slave": ("i_s",),
    },
    "grasp": {
        "position_error_rms_m": ("f_g_ref", "f_obj", "x_o", "x_o_ref"),
        "position_error_max_m": ("f_g_ref", "f_obj", "x_o", "x_o_ref"),
        "position_error_settled_rms_m": ("f_g_ref", "f_obj", "x_o", "x_o_ref"),
        "position_error_settled_max_m": ("f_g_ref", "f_obj", "x_o", "x_o_ref"),
        "force_error_rms_n": ("f_g_ref", "f_obj", "x_o", "x_o_ref"),
        "force_error_max_n": ("f_g_ref", "f_obj", "x_o", "x_o_ref"),
        "force_error_settled_rms_n": ("f_g_ref", "f_obj", "x_o", "x_o_ref"),
        "force_error_settled_max_n": ("f_g_ref", "f_obj", "x_o", "x_o_ref"),
        "force_model_error_settled_rms_n": ("f_g_hat", "f_g_ref", "f_obj", "x_o", "x_o_ref"),
        "settle_time_s": (),
        "contact_fraction": ("f_obj",),
        "saturation_fraction_master": ("i_m",),
        "saturation_fraction_slave": ("i_s",),
    },
    "fobs": {
        "v_true_rise_s": ("v_true",),
        "v_fobs_error_rms": ("v_fobs", "v_true"),
        "v_fobs_delay_s": ("v_fobs", "v_true"),
        "v_fobs_rise_s": ("v_fobs", "v_true"),
        "v_pd_error_rms": ("v_pd", "v_true"),
        "v_pd_delay_s": ("v_pd", "v_true"),
        "v_pd_rise_s": ("v_pd", "v_true"),
        "a_true_rise_s": ("a_true",),
        "a_fobs_error_rms": ("a_fobs", "a_true"),
        "a_fobs_delay_s": ("a_fobs", "a_true"),
        "a_fobs_rise_s": ("a_fobs", "a_true"),
        "a_dd_error_rms": ("a_dd", "a_true"),
        "a_dd_delay_s": ("a_dd", "a_true"),
        "a_dd_rise_s": ("a_dd", "a_true"),
        "a_offline_error_rms": ("a_offline", "a_true"),
        "a_offline_delay_s": ("a_offline", "a_true"),
        "a_offline_rise_s": ("a_offline", "a_true"),
        "d_true_rise_s": ("d_true",),
        "d_fobs_error_rms": ("d_fobs", "d_true"),
        "d_fobs_delay_s": ("d_fobs", "d_true"),
        "d_fobs_rise_s": ("d_fobs", "d_true"),
        "d_dob_error_rms": ("d_dob", "d_true"),
        "d_dob_delay_s": ("d_dob", "d_true"),
        "d_dob_rise_s": ("d_dob", "d_true"),
    },
    "network": {
        "tracking_error_rms_m": ("age_ctrl", "x_m", "x_s"),
        "tracking_error_max_m": ("age_ctrl", "x_m", "x_s"),
        "prediction_error_rms_m": ("age_ctrl", "x_hat", "x_s"),
        "prediction_error_max_m": ("age_ctrl", "x_hat", "x_s"),
        "settling_time_s": ("age_ctrl", "x_m", "x_s"),
        "first_settling_time_s": ("age_ctrl", "age_meas", "x_m", "x_s"),
        "static_position_ratio": ("x_m", "x_s"),
        "static_position_ratio_design": (),
        "mean_age_measurement_s": ("age_meas",),
        "max_age_measurement_s": ("age_meas",),
        "mean_age_control_s": ("age_ctrl",),
        "max_age_control_s": ("age_ctrl",),
        "saturation_fraction_slave": ("i_s",),
        "lost_packets_control": (),
        "lost_packets_measurement": (),
        "stale_arrivals_control": (),
        "stale_arrivals_measurement": (),
        "contact_deviation_rms_m": ("f_env", "x_s", "x_virtual"),
        "contact_deviation_max_m": ("f_env", "x_s", "x_virtual"),
        "free_deviation_rms_m": ("f_env", "x_s", "x_virtual"),
        "contact_deviation_rms_1_m": ("f_env", "x_s", "x_virtual"),
        "contact_deviation_rms_2_m": ("f_env", "x_s", "x_virtual"),
        "contact_deviation_rms_3_m": ("f_env", "x_s", "x_virtual"),
        "contact_peak_speed_1_m_s": ("f_env", "v_s"),
        "contact_peak_speed_2_m_s": ("f_env", "v_s"),
        "contact_peak_speed_3_m_s": ("f_env", "v_s"),
        "dob_residual_rms_n": ("f_env",),
        "compensation_rms_a": ("u_smc",),
        "peak_contact_force_n": ("f_env",),
        "contact_count": ("f_env",),
        "force_lead_over_delayed_s": ("f_env", "f_s_delayed", "f_s_used"),
        "force_lead_over_actual_s": ("f_env", "f_s_used"),
        "felt_force_error_rms_n": ("f_env", "f_s_used"),
        "stiffness_after_contact_1_n_per_m": ("f_env", "k_hat"),
        "stiffness_after_contact_2_n_per_m": ("f_env", "k_hat"),
        "stiffness_after_contact_3_n_per_m": ("f_env", "k_hat"),
        "stiffness_final_n_per_m": ("f_env", "k_hat"),
        "stiffness_final_relative_error": ("f_env", "k_hat"),
    },
}


def _stand_in(traj: Trajectory, names: tuple[str, ...]) -> Trajectory:
    """``traj`` with every name of ``names`` it lacks as a read-only NaN view."""
    shape = (traj.batch_size, traj.t.shape[0])
    nan = np.broadcast_to(np.float64(np.nan), shape)
    signals = {n: (traj.signals[n] if n in traj.signals else nan) for n in names}
    signals.update(traj.signals)
    return Trajectory(traj.t, signals, traj._scenario_toml)


def world_signals(world: str) -> tuple[str, ...]:
    """Every signal a world's ``simulate`` can give (its loop's, and what it derives)."""
    from ..worlds import bilateral, fobs, grasp, network

    return {"bilateral": bilateral.SIGNALS, "grasp": grasp.SIGNALS,
            "fobs": fobs.SIGNALS + ("a_offline",),
            "network": network.SIGNALS}.get(world, ())


def partial_metrics(metrics_fn: Callable, world: str, traj: Trajectory, scenarios: list
                    ) -> tuple[dict[str, np.ndarray], dict[str, tuple[str, ...]]]:
    """The world's metrics of ``traj``, and the signals each uncomputable one lacks.

    Returns
    -------
    metrics : dict of str to ndarray, shape (B,)
        As ``metrics_fn(traj, scenarios)``; NaN where a needed signal was not recorded.
    lacking : dict of str to tuple of str
        Metric -> the needed signals not recorded (empty for a full run).
    """
    every = world_signals(world)
    missing = tuple(n for n in every if n not in traj)
    if not missing:
        return metrics_fn(traj, scenarios), {}
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # empty or all-NaN slices of stand-ins
        metrics = metrics_fn(_stand_in(traj, every), scenarios)
    table = NEEDS.get(world, {})
    lacking = {}
    for name, values in metrics.items():
        need = table.get(name, every)
        absent = tuple(n for n in need if n in missing)
        if absent:
            lacking[name] = absent
            metrics[name] = np.full_like(np.asarray(values, dtype=float), np.nan)
    return metrics, lacking


def _same(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def derive_needs(metrics_fn: Callable, traj: Trajectory, scenarios: list) -> dict[str, set[str]]:
    """Metric -> the signals whose values it reads, found by poisoning one signal at a time.

    Each signal the metric function looks up is replaced by NaN, then by large
    values of alternating sign (so a metric that treats NaN as absent, e.g.
    through ``nan_to_num``, still moves); a metric that changes under either
    depends on it.
    """
    read: set[str] = set()

    class _Reading(dict):  # notes the signals the metric function looks up
        def __getitem__(self, key):
            read.add(key)
            return dict.__getitem__(self, key)

    tracked = Trajectory(traj.t, traj.signals, traj._scenario_toml)
    tracked.signals = _Reading(tracked.signals)
    reference = metrics_fn(tracked, scenarios)
    needs: dict[str, set[str]] = {k: set() for k in reference}
    shape = (traj.batch_size, traj.t.shape[0])
    garbage = np.where(np.arange(shape[1]) % 2 == 0, 1e6, -1e6) * np.ones(shape)
    for name in sorted(read & set(traj.names)):  # a signal never read moves no metric
        for fill in (np.full(shape, np.nan), garbage):
            signals = dict(traj.signals)
            signals[name] = fill
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                try:
                    poisoned = metrics_fn(Trajectory(traj.t, signals, traj._scenario_toml),
                                          scenarios)
                except Exception:  # a metric that fails on poison depends on it: all do
                    poisoned = {k: np.full(np.shape(v), -np.inf) for k, v in reference.items()}
            for key, value in reference.items():
                if not _same(value, poisoned.get(key, np.nan)):
                    needs[key].add(name)
    return needs
