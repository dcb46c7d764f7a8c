"""Assemble ``fobs``-world scenarios into arrays, run its loop, return a Trajectory."""

from __future__ import annotations

import numpy as np

from ..filters import lowpass_pole, pseudo_derivative_coefficients
from ..layout import span
from ..observers import functional as fo
from ..observers.comparison import offline_second_derivative
from ..profiles import sample_profile
from . import fobs_engine as fe
from .assembly import check_structural, shared_columns
from .loop import run_loop
from .params import STRUCTURAL
from .recording import RunEstimate, check_memory, record_counts, sample_times, select_signals
from .trajectory import Trajectory

_MODES = {"current": fe.MODE_CURRENT, "velocity": fe.MODE_VELOCITY}
_FEEDBACK = {"pseudo_derivative": fe.FEEDBACK_PD, "functional_observer": fe.FEEDBACK_FOBS,
             "exact": fe.FEEDBACK_EXACT}


def _observer_coeffs(sc, configuration: str) -> np.ndarray:
    est = sc.estimators
    return fo.pack_functional_observer(configuration, sc.observer.cutoff(configuration),
                                       est.nominal_force_constant_n_per_a, est.nominal_mass_kg,
                                       sc.sim.period_s)


def _param_column(sc) -> np.ndarray:
    """All kernel parameters of one scenario, in the ``fobs_engine`` row layout."""
    period = sc.sim.period_s
    m, est, drive = sc.motor, sc.estimators, sc.drive
    col = np.zeros(fe.N_P)
    col[span(fe.MOTOR_P)] = (1.0 / m.mass_kg, m.force_constant_n_per_a, m.viscous_n_s_per_m,
                             m.coulomb_n, m.static_n, m.stick_velocity_m_s, m.gravity_n)
    col[fe.P_KN] = est.nominal_force_constant_n_per_a
    col[fe.P_MN] = est.nominal_mass_kg
    col[fe.P_RESOLUTION] = sc.encoder.resolution_m
    col[fe.P_MAX_CURRENT] = m.max_force_n / est.nominal_force_constant_n_per_a
    col[fe.P_PD_POLE], col[fe.P_PD_GAIN] = pseudo_derivative_coefficients(
        est.velocity_cutoff_rad_s, period, est.velocity_discretisation)
    col[fe.P_DD_POLE], col[fe.P_DD_GAIN] = pseudo_derivative_coefficients(
        sc.comparison.double_derivative_cutoff_rad_s, period, est.velocity_discretisation)
    col[fe.P_DOB_POLE] = lowpass_pole(est.dob_cutoff_rad_s, period)
    col[fe.P_MODE] = _MODES[drive.mode]
    col[fe.P_VEL_GAIN] = drive.velocity_gain_rad_s
    col[fe.P_FEEDBACK] = _FEEDBACK[drive.feedback]
    col[fe.P_DOB_COMP] = 1.0 if drive.dob_compensation else 0.0
    for band, cfg in ((fe.FO_V_P, "velocity"), (fe.FO_A_P, "acceleration"), (fe.FO_D_P, "disturbance")):
        col[span(band)] = _observer_coeffs(sc, cfg)
    return col


def _initial_state(P: np.ndarray, scenarios: list) -> np.ndarray:
    """At rest at ``motor.initial_position_m``, every filter in its steady state there."""
    S = np.zeros((fe.N_S, len(scenarios)))
    x0 = np.array([sc.motor.initial_position_m for sc in scenarios])
    res = P[fe.P_RESOLUTION]
    x_enc0 = np.where(res > 0, res * np.floor(x0 / np.where(res > 0, res, 1.0) + 0.5), x0)
    S[fe.X] = x0
    S[fe.X_ENC_PREV] = x_enc0
    S[fe.X_ENC] = x_enc0
    for band, y1, y2 in ((fe.FO_V_P, fe.FO_V_Y1, fe.FO_V_Y2), (fe.FO_A_P, fe.FO_A_Y1, fe.FO_A_Y2),
                         (fe.FO_D_P, fe.FO_D_Y1, fe.FO_D_Y2)):
        for b in range(len(scenarios)):
            S[y1, b], S[y2, b] = fo.initial_filter_state(P[span(band), b], x_enc0[b])
    return S


def input_profiles(sc, t: np.ndarray) -> np.ndarray:
    """The ``IN_*`` input rows of one scenario at the sample times, shape ``(N_IN, T)``."""
    d, dist = sc.drive, sc.disturbance
    rows = np.zeros((fe.N_IN, t.shape[0]))
    rows[fe.IN_CURRENT] = sample_profile(d.current_times_s, d.current_values_a, d.current_interpolation,
                                         t)[0]
    rows[fe.IN_V_REF], rows[fe.IN_A_FF] = sample_profile(d.velocity_times_s, d.velocity_values_m_s,
                                                         d.velocity_interpolation, t)
    rows[fe.IN_F_EXT] = sample_profile(dist.times_s, dist.values_n, dist.interpolation, t)[0]
    return rows


def simulate_fobs(scenarios: list, progress: bool = False, signals=None) -> Trajectory:
    """Run a batch of ``fobs``-world scenarios; adds the offline differentiator ``a_offline``.

    ``a_offline`` is computed from ``x_enc`` after the run: asking for it records ``x_enc``.
    """
    check_structural(scenarios, (*STRUCTURAL, "comparison.offline_window_samples"))
    first = scenarios[0]
    offline = not signals or "a_offline" in signals
    wanted = list(signals) + ["x_enc"] if signals and offline else signals
    names, rec_rows = select_signals(fe.SIGNALS, fe.RECORD_ROWS, wanted, derived=("a_offline",))
    n_samples, n_rec = record_counts(first.sim)
    n_inputs = len({(sc.drive, sc.disturbance) for sc in scenarios})
    # before anything is allocated
    check_memory(RunEstimate(len(rec_rows) + offline, n_rec, len(scenarios), 8 * (
        (fe.N_P + fe.N_S + 8) * len(scenarios) + (fe.N_IN * n_inputs + 1) * n_samples)))
    period = first.sim.period_s
    every = first.sim.record_every
    t = sample_times(first.sim)
    P = shared_columns(scenarios, _param_column)
    S = _initial_state(P, scenarios)
    keys: dict[tuple, int] = {}
    rows, row_of = [], np.zeros(len(scenarios), dtype=np.int64)
    for b, sc in enumerate(scenarios):
        key = (sc.drive, sc.disturbance)
        if key not in keys:
            keys[key] = len(rows)
            rows.append(input_profiles(sc, t))
        row_of[b] = keys[key]
    inputs = np.ascontiguousarray(np.stack(rows))

    def add_offline(signals: dict[str, np.ndarray]) -> None:
        # offline: the whole encoder record is known after the run (record_every = 1 needed
        # for a 5-sample window in samples; with decimation it spans 5 recorded samples)
        signals["a_offline"] = offline_second_derivative(signals["x_enc"], period * every,
                                                         first.comparison.offline_window_samples)

    return run_loop(fe.LOOP, P, S, (inputs, row_of), t, scenarios, progress,
                    finish=add_offline if offline else None, record=(names, rec_rows))
