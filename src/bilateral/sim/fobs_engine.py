"""The sample loop of the functional-observer world: one motor, every estimator, the truth.

:func:`run_fobs` holds the fixed order in which a sample is processed. For
sample ``k`` (time ``t_k = k T``)::

    1. inputs     current profile i_cmd[k], velocity reference v_ref[k] and its slope,
                  external force f_ext[k] (held over [t_k, t_k+1))
    2. sense      encoder x[k] = Q(x(t_k)); truth: v(t_k), the mean acceleration of the last
                  sample a[k] = (v(t_k) - v(t_k-1)) / T and the lumped disturbance
                  tau[k] = K_n i[k-1] - M_n a[k] (eq 11)
    3. estimate   filtered derivative v_pd; double-filtered derivative a_dd; DOB tau_dob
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
state ``S`` of shape ``(N_S, B)``, rows named by the constants below; the batch is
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

from ..controllers.velocity import velocity_loop_current
from ..filters import pseudo_derivative_step
from ..observers import functional as fo
from ..observers.dob import dob_update
from ..plants.motor import motor_substep, quantise
from ._shared import FINITE, POSITION, VELOCITY, first_violation

# parameter rows: true motor (M_INV_MASS: 1 / moving mass)
M_INV_MASS, M_K, M_VISCOUS, M_COULOMB, M_STATIC, M_STICK_V, M_GRAVITY = range(7)
P_KN, P_MN, P_RESOLUTION, P_MAX_CURRENT = range(7, 11)
P_PD_POLE, P_PD_GAIN, P_DD_POLE, P_DD_GAIN, P_DOB_POLE = range(11, 16)
P_MODE, P_VEL_GAIN, P_FEEDBACK, P_DOB_COMP = range(16, 20)
FO_V_P0 = 20
FO_A_P0 = FO_V_P0 + fo.N_COEFFS
FO_D_P0 = FO_A_P0 + fo.N_COEFFS
N_P = FO_D_P0 + fo.N_COEFFS

MODE_CURRENT, MODE_VELOCITY = 0.0, 1.0
FEEDBACK_PD, FEEDBACK_FOBS, FEEDBACK_EXACT = 0.0, 1.0, 2.0

# state rows
X, V, V_TRUE_PREV, X_ENC_PREV, V_PD, DD1, A_DD, TAU_DOB = range(8)
FO_V_Y1, FO_V_Y2, FO_A_Y1, FO_A_Y2, FO_D_Y1, FO_D_Y2 = range(8, 14)
I_PREV, X_ENC, A_TRUE, D_TRUE, V_FOBS, A_FOBS, D_FOBS, V_REF, F_EXT = range(14, 23)
N_S = 23

# inputs: rows of one profile set (R, N_IN, T)
IN_CURRENT, IN_V_REF, IN_A_FF, IN_F_EXT = range(4)
N_IN = 4

SIGNALS = (
    "x_true", "v_true", "x_enc", "i", "v_ref", "f_ext", "a_true", "d_true",
    "v_fobs", "v_pd", "a_fobs", "a_dd", "d_fobs", "d_dob",
)
RECORD_ROWS = np.array([X, V, X_ENC, I_PREV, V_REF, F_EXT, A_TRUE, D_TRUE,
                        V_FOBS, V_PD, A_FOBS, A_DD, D_FOBS, TAU_DOB], dtype=np.int64)

HEALTH_SIGNALS = ("x_true", "v_true", "v_fobs", "v_pd", "a_fobs", "a_dd", "d_fobs", "d_dob")
_HEALTH_ROWS = (X, V, V_FOBS, V_PD, A_FOBS, A_DD, D_FOBS, TAU_DOB)
_HEALTH_KINDS = (POSITION, VELOCITY, FINITE, FINITE, FINITE, FINITE, FINITE, FINITE)

CHUNK = 128


@njit(inline="always", cache=True)
def _fobs(P, p0, S, y1_row, y2_row, b, x, x_prev, i_prev):
    z, y1, y2 = fo.functional_observer_update(
        P[p0 + fo.C_POLE, b], P[p0 + fo.C_GAIN, b], P[p0 + fo.C_F1_I, b], P[p0 + fo.C_F1_X, b],
        P[p0 + fo.C_F2_I, b], P[p0 + fo.C_F2_X, b], P[p0 + fo.C_OUT_I, b], P[p0 + fo.C_OUT_X, b],
        S[y1_row, b], S[y2_row, b], x, x_prev, i_prev)
    S[y1_row, b] = y1
    S[y2_row, b] = y2
    return z


@njit(parallel=True, cache=True)
def run_fobs(P, S, inputs, input_row, period_s, n_sub, record_every, x_limit, v_limit,
             record_rows, out, fail_code, fail_step, fail_value, k_start, k_end):
    """Run samples ``k_start <= k < k_end`` of the functional-observer world.

    Parameters
    ----------
    P : ndarray, shape (N_P, B)
        Parameters (rows: the constants of this module).
    S : ndarray, shape (N_S, B)
        State, updated in place (segments continue exactly).
    inputs : ndarray, shape (R, N_IN, T)
        Distinct input profiles (``IN_*`` rows); element ``b`` uses ``input_row[b]``.
    input_row : ndarray of int64, shape (B,)
    period_s : float
        Control period, s.
    n_sub : int
        Physics sub-steps per sample.
    record_every : int
        Record every this many samples.
    x_limit, v_limit : float
        Runaway limits on the true position (m) and velocity (m/s).
    record_rows : ndarray of int64, shape (R,)
        State rows to record: ``RECORD_ROWS`` or a subset of it.
    out : ndarray, shape (R, T_rec, B)
        Recorded signals, written in place.
    fail_code, fail_step : ndarray of int64, shape (B,)
        Health code and sample of the first violation (0 / -1 if none).
    fail_value : ndarray, shape (B,)
    k_start, k_end : int
    """
    batch = S.shape[1]
    dt = period_s / n_sub
    n_chunks = (batch + CHUNK - 1) // CHUNK
    for c in prange(n_chunks):
        lo = c * CHUNK
        hi = min(batch, lo + CHUNK)
        for k in range(k_start, k_end):
            for b in range(lo, hi):
                # 1: inputs
                row = input_row[b]
                i_cmd = inputs[row, IN_CURRENT, k]
                v_ref = inputs[row, IN_V_REF, k]
                a_ff = inputs[row, IN_A_FF, k]
                S[V_REF, b] = v_ref
                S[F_EXT, b] = inputs[row, IN_F_EXT, k]
                # 2: sense and truth
                kn = P[P_KN, b]
                mn = P[P_MN, b]
                i_prev = S[I_PREV, b]
                x_enc = quantise(S[X, b], P[P_RESOLUTION, b])
                x_prev = S[X_ENC_PREV, b]
                v_true = S[V, b]
                a_true = (v_true - S[V_TRUE_PREV, b]) / period_s
                S[A_TRUE, b] = a_true
                S[D_TRUE, b] = kn * i_prev - mn * a_true
                S[V_TRUE_PREV, b] = v_true
                S[X_ENC, b] = x_enc
                # 3: estimators (each reads the old state before it is overwritten)
                v_pd = pseudo_derivative_step(P[P_PD_POLE, b], P[P_PD_GAIN, b], S[V_PD, b],
                                              x_enc, x_prev)
                dd1 = pseudo_derivative_step(P[P_DD_POLE, b], P[P_DD_GAIN, b], S[DD1, b],
                                             x_enc, x_prev)
                S[A_DD, b] = pseudo_derivative_step(P[P_DD_POLE, b], P[P_DD_GAIN, b], S[A_DD, b],
                                                    dd1, S[DD1, b])
                S[DD1, b] = dd1
                tau_dob = dob_update(P[P_DOB_POLE, b], kn, mn, period_s, S[TAU_DOB, b], i_prev,
                                     v_pd, S[V_PD, b])
                S[TAU_DOB, b] = tau_dob
                S[V_PD, b] = v_pd
                v_fobs = _fobs(P, FO_V_P0, S, FO_V_Y1, FO_V_Y2, b, x_enc, x_prev, i_prev)
                S[V_FOBS, b] = v_fobs
                S[A_FOBS, b] = _fobs(P, FO_A_P0, S, FO_A_Y1, FO_A_Y2, b, x_enc, x_prev, i_prev)
                S[D_FOBS, b] = _fobs(P, FO_D_P0, S, FO_D_Y1, FO_D_Y2, b, x_enc, x_prev, i_prev)
                S[X_ENC_PREV, b] = x_enc
                # 4: drive
                max_current = P[P_MAX_CURRENT, b]
                feedback = P[P_FEEDBACK, b]
                v_fb = v_pd if feedback < 0.5 else (v_fobs if feedback < 1.5 else v_true)
                i_loop = velocity_loop_current(v_ref, a_ff, v_fb, P[P_VEL_GAIN, b],
                                               P[P_DOB_COMP, b] * tau_dob, mn, kn, max_current)
                i_open = min(max(i_cmd, -max_current), max_current)
                S[I_PREV, b] = i_loop if P[P_MODE, b] > 0.5 else i_open
            # 5: record
            if k % record_every == 0:
                k_rec = k // record_every
                for r in range(len(record_rows)):
                    src = record_rows[r]
                    for b in range(lo, hi):
                        out[r, k_rec, b] = S[src, b]
            # 6: physics, current and external force held over the sample
            for _ in range(n_sub):
                for b in range(lo, hi):
                    x = S[X, b]
                    v = S[V, b]
                    _, v_new, _ = motor_substep(
                        P[M_INV_MASS, b], P[M_K, b], P[M_VISCOUS, b], P[M_COULOMB, b],
                        P[M_STATIC, b], P[M_STICK_V, b], P[M_GRAVITY, b], S[I_PREV, b],
                        S[F_EXT, b], x, v, dt)
                    S[X, b] = x + 0.5 * (v + v_new) * dt
                    S[V, b] = v_new
            # 7: health
            failed = False
            for b in range(lo, hi):
                code, value = first_violation(S, b, _HEALTH_ROWS, _HEALTH_KINDS, x_limit, v_limit)
                if code != 0 and fail_code[b] == 0:
                    fail_code[b] = code
                    fail_step[b] = k
                    fail_value[b] = value
                    failed = True
            if failed:
                break
