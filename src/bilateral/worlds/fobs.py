"""The sample loop of the functional-observer world: one motor, every estimator, the truth.

:func:`run_fobs` holds the fixed order in which a sample is processed. For
sample ``k`` (time ``t_k = k T``)::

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

Every estimator reads the same encoder samples and the same applied currents, so
they are compared on one logged experiment, as in the thesis. The offline
5-sample differentiator needs future samples and is computed after the run
(:mod:`bilateral.sim.fobs_simulate`).

Layout as in :mod:`bilateral.sim.engine`: parameters ``P`` of shape ``(N_P, B)``,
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
from numba import njit, prange

from .._kernels import clip
from ..controllers.velocity import velocity_loop_current
from ..filters import pseudo_derivative_step
from ..layout import Layout
from ..observers import functional as fo
from ..observers.dob import dob_update
from ..plants.motor import motor_substep, quantise
from ._shared import (
    FINITE,
    LANES,
    POSITION,
    VELOCITY,
    chunk_copy,
    chunk_health,
    chunk_index,
    chunk_record,
    chunk_write_back,
)
from .blocks import MOTOR
from .loop import LoopSpec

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
def _run_chunk(P, S, inputs, cfg, status, lo, width, lanes):
    """Samples ``k_start <= k < k_end`` of elements ``lo .. lo + width - 1``.

    ``inputs = (profiles, profile_row)``: the distinct input profiles ``(R, N_IN, T)``
    (``IN_*`` rows) and each element's row; ``cfg``, ``status`` and the lanes as in
    :mod:`bilateral.sim.loop`.
    """
    profiles, profile_row = inputs
    period_s, n_sub, record_every, x_limit, v_limit, k_start, k_end = cfg
    out, record_rows, fail_code, fail_step, fail_value, done_step = status
    dt = period_s / n_sub
    p = chunk_copy(P, lo, width, lanes)
    s = chunk_copy(S, lo, width, lanes)
    src = chunk_index(profile_row, lo, width, lanes)
    k_done = k_end - 1
    for k in range(k_start, k_end):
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
        # 5: record
        if k % record_every == 0:
            chunk_record(out, s, record_rows, len(record_rows), k // record_every, lo, width)
        # 6: physics, current and external force held over the sample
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
        # 7: health
        if chunk_health(s, _HEALTH_ROWS, _HEALTH_KINDS, x_limit, v_limit, lanes, width, lo, k,
                        fail_code, fail_step, fail_value):
            k_done = k
            break
    chunk_write_back(S, s, lo, width, done_step, k_done)


# cold compile of one path (single-run or batched), s, measured by bench/compile_times.py
COMPILE_S = 3


@njit(cache=True, error_model="numpy")
def _vector_chunk(P, S, inputs, cfg, status, lo, width):
    _run_chunk(P, S, inputs, cfg, status, lo, width, LANES)


@njit(cache=True, error_model="numpy")
def _one_lane(P, S, inputs, cfg, status, b):
    _run_chunk(P, S, inputs, cfg, status, b, 1, 1)


@njit(parallel=True, cache=True)
def _vector_tasks(P, S, inputs, cfg, status, n_vector):
    for task in prange(n_vector):
        lo = task * LANES
        _vector_chunk(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo))


@njit(parallel=True, cache=True)
def _one_lane_tasks(P, S, inputs, cfg, status, first):
    for b in prange(first, S.shape[1]):
        _one_lane(P, S, inputs, cfg, status, b)


# the functional-observer world's loop (tasks and record as in bilateral.sim.loop)
LOOP = LoopSpec(SIGNALS, RECORD_ROWS, HEALTH_SIGNALS, _HEALTH_KINDS, _vector_tasks, _one_lane_tasks,
                world="fobs", compile_s=COMPILE_S, one_lane=_one_lane)
