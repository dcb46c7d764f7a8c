"""The ``fobs`` world: one motor, the functional observer of thesis §2.4 against every estimator.

This file is the whole world: its scenario sections (:data:`SECTIONS`) and their
cross-section check (:func:`check_fobs`), its row layouts, its sample, the compiled
entries and :data:`LOOP`, the packing of a batch and its runner
:func:`simulate_fobs`. There is no master/slave split, so no channel and no
real-time form.

A sample is the update map ``x[k+1] = f(k, x[k], u[k])``: ``x`` the columns of
``S`` (true motion, every estimator's state, the current held), ``u[k]`` the
input profiles at ``t_k``. Of the order operator -> master -> controller ->
channel -> slave -> environment this world has the operator (the input
profiles), one device and its drive, and the environment (the external force).
For sample ``k`` (time ``t_k = k T``)::

    1. inputs     current profile i_cmd[k], velocity reference v_ref[k] and its slope,
                  external force f_ext[k] (held over [t_k, t_k+1))
    2. sense      encoder x[k] = Q(x(t_k)); truth: v(t_k), the mean acceleration of the last
                  sample a[k] = (v(t_k) - v(t_k-1)) / T and the lumped disturbance
                  tau[k] = K_n i[k-1] - M_n a[k] (eq 11)
    3. estimate   filtered derivative v_pd; double-filtered derivative a_dd; DOB d_dob
                  (from v_pd and i[k-1]); functional observer in its three configurations
                  (from x[k] and i[k-1]): v_fobs, a_fobs, d_fobs
    4. drive      current mode: i[k] = sat(i_cmd[k]); velocity mode: DOB acceleration
                  control of the velocity loop (controllers/velocity.py)
    5. record     the signals at t_k
    6. physics    n_sub sub-steps of the motor with i[k] and f_ext[k] held
    7. health     stop if the true motion runs away or an estimate is non-finite

Why this order: every estimator reads the same encoder samples and the same
applied currents, so they are compared on one logged experiment, as in the
thesis; the drive follows the estimators because velocity mode feeds one of them
back; the signals are recorded before the physics moves the state, and health is
checked on ``x[k+1]``. The offline 5-sample differentiator needs future samples
and is computed after the run (:func:`simulate_fobs`).

Layout as in :mod:`bilateral.worlds.bilateral`: parameters ``P`` of shape ``(N_P, B)``,
state ``S`` of shape ``(N_S, B)``, rows assembled in ``P_LAYOUT`` / ``S_LAYOUT`` below; the batch is
split into chunks of ``CHUNK`` and is the innermost loop of every phase; no
operation crosses batch elements, so a batch of B is bit-for-bit B single runs.

The position is advanced by the trapezoid of the sub-step's velocities (exact for
the piecewise-constant acceleration of a frictionless motor), not by the
semi-implicit Euler position of :func:`~bilateral.plants.motor.motor_substep`,
whose half-sub-step lead would show up as a current-dependent velocity error of
order ``a dt / 2`` and blur the observers' exact properties.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._kernels import clip
from ..controllers.velocity import DriveParams, velocity_loop_current
from ..devices import EstimatorParams
from ..errors import ConfigError
from ..filters import lowpass_pole, pseudo_derivative_coefficients, pseudo_derivative_step
from ..layout import Layout, span
from ..observers import functional as fo
from ..observers.comparison import ComparisonParams, offline_second_derivative
from ..observers.dob import dob_update
from ..observers.functional import FunctionalObserverParams
from ..plants.disturbance import DisturbanceParams
from ..plants.motor import EncoderParams, MotorParams, motor_substep, quantise
from ..profiles import sample_profile
from ..sim._shared import (
    FINITE,
    LANES,
    POSITION,
    VELOCITY,
    chunk_index,
)
from ..sim.assembly import check_structural, shared_columns
from ..sim.blocks import MOTOR
from ..sim.loop import LoopSpec, run_loop
from ..sim.params import STRUCTURAL, SimParams
from ..sim.recording import RunEstimate, check_memory, record_counts, sample_times, select_signals
from ..sim.sample import chunk_runner
from ..sim.trajectory import Trajectory

# the scenario's sections ([name] tables), in TOML order
SECTIONS: dict[str, type] = {
    "sim": SimParams,
    "motor": MotorParams,
    "encoder": EncoderParams,
    "estimators": EstimatorParams,
    "observer": FunctionalObserverParams,
    "comparison": ComparisonParams,
    "drive": DriveParams,
    "disturbance": DisturbanceParams,
}

def check_fobs(sc) -> None:
    """Refuse what the fixed physics sub-step cannot integrate, and a run shorter than a sample.

    The viscous term must satisfy ``dt B / M <= 0.5`` (as in the bilateral world,
    :func:`~bilateral.sim.checks.check_bilateral_integrator`), and the
    offline window must fit in the record.
    """
    dt = sc.sim.period_s / sc.sim.substeps
    limit = 0.5 * sc.motor.mass_kg / dt
    if sc.motor.viscous_n_s_per_m > limit:
        raise ConfigError("motor.viscous_n_s_per_m",
                          f"{sc.motor.viscous_n_s_per_m:g} is too damped for the physics sub-step "
                          f"{dt:g} s (raise sim.substeps)",
                          f"<= {limit:.4g} N s/m at sim.substeps = {sc.sim.substeps}")
    n_rec = int(round(sc.sim.duration_s / sc.sim.period_s)) // sc.sim.record_every + 1
    window = sc.comparison.offline_window_samples
    if n_rec < window:
        raise ConfigError("sim.duration_s", "too short for the offline differentiator's window",
                          f">= {window * sc.sim.period_s * sc.sim.record_every:g} s")


# parameter layout: the true motor (blocks.MOTOR), the estimators' and the drive's
# coefficients, the functional observer in its three configurations
P_LAYOUT = Layout("fobs parameters")
MOTOR_P = P_LAYOUT.add("motor", MOTOR)
P_KN, P_MN, P_RESOLUTION, P_MAX_CURRENT = P_LAYOUT.scalars(
    "device", "kn", "mn", "resolution", "max_current")
P_PD_POLE, P_PD_GAIN, P_DD_POLE, P_DD_GAIN, P_DOB_POLE = P_LAYOUT.scalars(
    "estimators", "pd_pole", "pd_gain", "dd_pole", "dd_gain", "dob_pole")
P_MODE, P_VEL_GAIN, P_FEEDBACK, P_DOB_COMP = P_LAYOUT.scalars(
    "drive", "mode", "vel_gain", "feedback", "dob_comp")
FO_V_P = P_LAYOUT.add("fo_v", fo.COEFFS)
FO_A_P = P_LAYOUT.add("fo_a", fo.COEFFS)
FO_D_P = P_LAYOUT.add("fo_d", fo.COEFFS)
N_P = P_LAYOUT.size

MODE_CURRENT, MODE_VELOCITY = 0.0, 1.0
FEEDBACK_PD, FEEDBACK_FOBS, FEEDBACK_EXACT = 0.0, 1.0, 2.0

# state layout
S_LAYOUT = Layout("fobs state")
X, V, V_TRUE_PREV, X_ENC_PREV, V_PD, DD1, A_DD, D_DOB = S_LAYOUT.scalars(
    "motion", "x", "v", "v_true_prev", "x_enc_prev", "v_pd", "dd1", "a_dd", "d_dob")
FO_V_Y1, FO_V_Y2, FO_A_Y1, FO_A_Y2, FO_D_Y1, FO_D_Y2 = S_LAYOUT.scalars(
    "functional_observers", "fo_v_y1", "fo_v_y2", "fo_a_y1", "fo_a_y2", "fo_d_y1", "fo_d_y2")
I_PREV, X_ENC, A_TRUE, D_TRUE, V_FOBS, A_FOBS, D_FOBS, V_REF, F_EXT = S_LAYOUT.scalars(
    "sample", "i_prev", "x_enc", "a_true", "d_true", "v_fobs", "a_fobs", "d_fobs", "v_ref", "f_ext")
N_S = S_LAYOUT.size

# inputs: rows of one profile set (R, N_IN, T)
IN_CURRENT, IN_V_REF, IN_A_FF, IN_F_EXT = range(4)
N_IN = 4

SIGNALS = (
    "x_true", "v_true", "x_enc", "i", "v_ref", "f_ext", "a_true", "d_true",
    "v_fobs", "v_pd", "a_fobs", "a_dd", "d_fobs", "d_dob",
)
RECORD_ROWS = np.array([X, V, X_ENC, I_PREV, V_REF, F_EXT, A_TRUE, D_TRUE,
                        V_FOBS, V_PD, A_FOBS, A_DD, D_FOBS, D_DOB], dtype=np.int64)

HEALTH_SIGNALS = ("x_true", "v_true", "v_fobs", "v_pd", "a_fobs", "a_dd", "d_fobs", "d_dob")
_HEALTH_ROWS = (X, V, V_FOBS, V_PD, A_FOBS, A_DD, D_FOBS, D_DOB)
_HEALTH_KINDS = (POSITION, VELOCITY, FINITE, FINITE, FINITE, FINITE, FINITE, FINITE)

@njit(inline="always", cache=True)
def _fobs(P, p0, S, y1_row, y2_row, b, x, x_prev, i_prev):
    z, y1, y2 = fo.functional_observer_update(
        P[p0 + fo.C_POLE, b], P[p0 + fo.C_GAIN, b], P[p0 + fo.C_F1_I, b], P[p0 + fo.C_F1_X, b],
        P[p0 + fo.C_F2_I, b], P[p0 + fo.C_F2_X, b], P[p0 + fo.C_OUT_I, b], P[p0 + fo.C_OUT_X, b],
        S[y1_row, b], S[y2_row, b], x, x_prev, i_prev)
    S[y1_row, b] = y1
    S[y2_row, b] = y2
    return z


@njit(inline="always", cache=True)
def _prepare(p, inputs, lo, width, lanes):
    """The chunk's input-profile rows per lane."""
    profiles, profile_row = inputs
    return profiles, chunk_index(profile_row, lo, width, lanes)


@njit(inline="always", cache=True)
def _head(p, s, work, k, lanes, period_s):
    """Phases 1-4 of sample ``k`` (the rest: :mod:`bilateral.sim.sample`)."""
    profiles, src = work
    for i in range(lanes):
        # 1: inputs
        row = src[i]
        i_cmd = profiles[row, IN_CURRENT, k]
        v_ref = profiles[row, IN_V_REF, k]
        a_ff = profiles[row, IN_A_FF, k]
        s[V_REF, i] = v_ref
        s[F_EXT, i] = profiles[row, IN_F_EXT, k]
        # 2: sense and truth
        kn = p[P_KN, i]
        mn = p[P_MN, i]
        i_prev = s[I_PREV, i]
        x_enc = quantise(s[X, i], p[P_RESOLUTION, i])
        x_prev = s[X_ENC_PREV, i]
        v_true = s[V, i]
        a_true = (v_true - s[V_TRUE_PREV, i]) / period_s
        s[A_TRUE, i] = a_true
        s[D_TRUE, i] = kn * i_prev - mn * a_true
        s[V_TRUE_PREV, i] = v_true
        s[X_ENC, i] = x_enc
        # 3: estimators (each reads the old state before it is overwritten)
        v_pd = pseudo_derivative_step(p[P_PD_POLE, i], p[P_PD_GAIN, i], s[V_PD, i],
                                      x_enc, x_prev)
        dd1 = pseudo_derivative_step(p[P_DD_POLE, i], p[P_DD_GAIN, i], s[DD1, i],
                                     x_enc, x_prev)
        s[A_DD, i] = pseudo_derivative_step(p[P_DD_POLE, i], p[P_DD_GAIN, i], s[A_DD, i],
                                            dd1, s[DD1, i])
        s[DD1, i] = dd1
        d_dob = dob_update(p[P_DOB_POLE, i], kn, mn, period_s, s[D_DOB, i], i_prev,
                             v_pd, s[V_PD, i])
        s[D_DOB, i] = d_dob
        s[V_PD, i] = v_pd
        v_fobs = _fobs(p, FO_V_P.start, s, FO_V_Y1, FO_V_Y2, i, x_enc, x_prev, i_prev)
        s[V_FOBS, i] = v_fobs
        s[A_FOBS, i] = _fobs(p, FO_A_P.start, s, FO_A_Y1, FO_A_Y2, i, x_enc, x_prev, i_prev)
        s[D_FOBS, i] = _fobs(p, FO_D_P.start, s, FO_D_Y1, FO_D_Y2, i, x_enc, x_prev, i_prev)
        s[X_ENC_PREV, i] = x_enc
        # 4: drive
        max_current = p[P_MAX_CURRENT, i]
        feedback = p[P_FEEDBACK, i]
        v_fb = v_pd if feedback < 0.5 else (v_fobs if feedback < 1.5 else v_true)
        i_loop = velocity_loop_current(v_ref, a_ff, v_fb, p[P_VEL_GAIN, i],
                                       p[P_DOB_COMP, i] * d_dob, mn, kn, max_current)
        i_open = clip(i_cmd, -max_current, max_current)
        s[I_PREV, i] = i_loop if p[P_MODE, i] > 0.5 else i_open


@njit(inline="always", cache=True)
def _motor_physics(p, s, lanes, n_sub, dt, rows):
    """6: the motor, current and external force held over the sample (``rows`` unused)."""
    for _ in range(n_sub):
        for i in range(lanes):
            x = s[X, i]
            v = s[V, i]
            _, v_new, _ = motor_substep(
                p[MOTOR_P.inv_mass, i], p[MOTOR_P.k, i], p[MOTOR_P.viscous, i], p[MOTOR_P.coulomb, i],
                p[MOTOR_P.static, i], p[MOTOR_P.stick_v, i], p[MOTOR_P.gravity, i], s[I_PREV, i],
                s[F_EXT, i], x, v, dt)
            s[X, i] = x + 0.5 * (v + v_new) * dt
            s[V, i] = v_new


# samples k_start <= k < k_end of elements lo .. lo + width - 1: _head, then 5 (record), 6
# (_motor_physics), 7 (health) and the write-back as every world (sim/sample.py); inputs =
# (profiles, profile_row): the distinct input profiles (R, N_IN, T) (IN_* rows) and each
# element's row
_run_chunk = chunk_runner(_prepare, _head, _motor_physics, (), (), _HEALTH_ROWS, _HEALTH_KINDS)


# cold compile of one path (single-run or batched), s, measured by bench/compile_times.py
COMPILE_S = 3


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _run_chunk(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _run_chunk(P, S, inputs, cfg, status, b, 1, 1)


# the functional-observer world's loop (tasks and record as in bilateral.sim.loop)
LOOP = LoopSpec(SIGNALS, RECORD_ROWS, HEALTH_SIGNALS, _HEALTH_KINDS, _vector_chunk, _one_lane,
                world="fobs", compile_s=COMPILE_S)


# -- packing a batch of scenarios into P, S and the input profiles, and the world's runner ---

_MODES = {"current": MODE_CURRENT, "velocity": MODE_VELOCITY}
_FEEDBACK = {"pseudo_derivative": FEEDBACK_PD, "functional_observer": FEEDBACK_FOBS,
             "exact": FEEDBACK_EXACT}


def _observer_coeffs(sc, configuration: str) -> np.ndarray:
    est = sc.estimators
    return fo.pack_functional_observer(configuration, sc.observer.cutoff(configuration),
                                       est.nominal_force_constant_n_per_a, est.nominal_mass_kg,
                                       sc.sim.period_s)


def _param_column(sc) -> np.ndarray:
    """All kernel parameters of one scenario, in the row layout ``P_LAYOUT``."""
    period = sc.sim.period_s
    m, est, drive = sc.motor, sc.estimators, sc.drive
    col = np.zeros(N_P)
    col[span(MOTOR_P)] = (1.0 / m.mass_kg, m.force_constant_n_per_a, m.viscous_n_s_per_m,
                             m.coulomb_n, m.static_n, m.stick_velocity_m_s, m.gravity_n)
    col[P_KN] = est.nominal_force_constant_n_per_a
    col[P_MN] = est.nominal_mass_kg
    col[P_RESOLUTION] = sc.encoder.resolution_m
    col[P_MAX_CURRENT] = m.max_force_n / est.nominal_force_constant_n_per_a
    col[P_PD_POLE], col[P_PD_GAIN] = pseudo_derivative_coefficients(
        est.velocity_cutoff_rad_s, period, est.velocity_discretisation)
    col[P_DD_POLE], col[P_DD_GAIN] = pseudo_derivative_coefficients(
        sc.comparison.double_derivative_cutoff_rad_s, period, est.velocity_discretisation)
    col[P_DOB_POLE] = lowpass_pole(est.dob_cutoff_rad_s, period)
    col[P_MODE] = _MODES[drive.mode]
    col[P_VEL_GAIN] = drive.velocity_gain_rad_s
    col[P_FEEDBACK] = _FEEDBACK[drive.feedback]
    col[P_DOB_COMP] = 1.0 if drive.dob_compensation else 0.0
    for band, cfg in ((FO_V_P, "velocity"), (FO_A_P, "acceleration"), (FO_D_P, "disturbance")):
        col[span(band)] = _observer_coeffs(sc, cfg)
    return col


def _initial_state(P: np.ndarray, scenarios: list) -> np.ndarray:
    """At rest at ``motor.initial_position_m``, every filter in its steady state there."""
    S = np.zeros((N_S, len(scenarios)))
    x0 = np.array([sc.motor.initial_position_m for sc in scenarios])
    res = P[P_RESOLUTION]
    x_enc0 = np.where(res > 0, res * np.floor(x0 / np.where(res > 0, res, 1.0) + 0.5), x0)
    S[X] = x0
    S[X_ENC_PREV] = x_enc0
    S[X_ENC] = x_enc0
    for band, y1, y2 in ((FO_V_P, FO_V_Y1, FO_V_Y2), (FO_A_P, FO_A_Y1, FO_A_Y2),
                         (FO_D_P, FO_D_Y1, FO_D_Y2)):
        for b in range(len(scenarios)):
            S[y1, b], S[y2, b] = fo.initial_filter_state(P[span(band), b], x_enc0[b])
    return S


def input_profiles(sc, t: np.ndarray) -> np.ndarray:
    """The ``IN_*`` input rows of one scenario at the sample times, shape ``(N_IN, T)``."""
    d, dist = sc.drive, sc.disturbance
    rows = np.zeros((N_IN, t.shape[0]))
    rows[IN_CURRENT] = sample_profile(d.current_times_s, d.current_values_a, d.current_interpolation,
                                         t)[0]
    rows[IN_V_REF], rows[IN_A_FF] = sample_profile(d.velocity_times_s, d.velocity_values_m_s,
                                                         d.velocity_interpolation, t)
    rows[IN_F_EXT] = sample_profile(dist.times_s, dist.values_n, dist.interpolation, t)[0]
    return rows


def simulate_fobs(scenarios: list, progress: bool = False, signals=None) -> Trajectory:
    """Run a batch of ``fobs``-world scenarios; adds the offline differentiator ``a_offline``.

    ``a_offline`` is computed from ``x_enc`` after the run: asking for it records ``x_enc``.
    """
    check_structural(scenarios, (*STRUCTURAL, "comparison.offline_window_samples"))
    first = scenarios[0]
    offline = not signals or "a_offline" in signals
    wanted = list(signals) + ["x_enc"] if signals and offline else signals
    names, rec_rows = select_signals(SIGNALS, RECORD_ROWS, wanted, derived=("a_offline",))
    n_samples, n_rec = record_counts(first.sim)
    n_inputs = len({(sc.drive, sc.disturbance) for sc in scenarios})
    # before anything is allocated
    check_memory(RunEstimate(len(rec_rows) + offline, n_rec, len(scenarios), 8 * (
        (N_P + N_S + 8) * len(scenarios) + (N_IN * n_inputs + 1) * n_samples)))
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

    return run_loop(LOOP, P, S, (inputs, row_of), t, scenarios, progress,
                    finish=add_offline if offline else None, record=(names, rec_rows))
