"""The sample loop of the delay-free bilateral system.

One function, :func:`run_bilateral`, holds the fixed order in which a sample is
processed. For sample ``k`` (time ``t_k = k T``)::

    1. operator   the intended motion x_int[k], v_int[k] (generated beforehand)
    2. master     encoder, velocity, DOB, RFOB              (device_sense)
    3. slave      encoder, velocity, DOB, RFOB              (device_sense)
    4. controller Table 2.1 -> a_m_ref, a_s_ref             (bilateral_accelerations)
    5. actuation  DOB compensation, saturation -> i_m, i_s  (device_actuate)
    6. record     the signals at t_k
    7. physics    n_sub sub-steps of hand + master and of slave + wall, currents held
    8. health     stop if a state is non-finite or runs away

All parameters of a batch live in one array ``P`` of shape ``(N_P, B)`` and all
state in one array ``S`` of shape ``(N_S, B)``; each block owns a band of rows
(``*_P0`` / ``*_S0`` below). The batch is split into chunks; each chunk runs the
whole horizon with the batch as the innermost loop of every phase, a loop shape
meant for SIMD across batch elements. The compiler does not vectorise it yet
(``bench/simd_report.py`` counts 0 vector instructions: the row spacing of ``P``
and ``S`` is known only at run time), so batched throughput is about 1.7e7
system-steps/s against 5.8e7 for a hand-fused SIMD loop; see ``bench/``. Single runs take the same path
with a chunk of one, and each element's arithmetic does not depend on the batch
size, so a batch of B is bit-for-bit B single runs.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .. import devices
from ..controllers import bilateral
from ..controllers.bilateral import bilateral_accelerations
from ..devices import device_actuate, device_sense
from ..plants.environment import wall_force
from ..plants.motor import motor_substep
from ..plants.operator import hand_force

# rows of one motor's true parameters (M_INV_MASS: 1 / moving mass, hand included)
M_INV_MASS, M_K, M_VISCOUS, M_COULOMB, M_STATIC, M_STICK_V, M_GRAVITY = range(7)
N_MOTOR = 7
# rows of the operator and the wall
O_MASS, O_STIFFNESS, O_DAMPING = range(3)
W_POSITION, W_STIFFNESS, W_DAMPING = range(3)

# parameter layout
MOTOR_M_P0 = 0
MOTOR_S_P0 = MOTOR_M_P0 + N_MOTOR
DEV_M_P0 = MOTOR_S_P0 + N_MOTOR
DEV_S_P0 = DEV_M_P0 + devices.N_PARAMS
CTRL_P0 = DEV_S_P0 + devices.N_PARAMS
OPER_P0 = CTRL_P0 + bilateral.N_PARAMS
WALL_P0 = OPER_P0 + 3
N_P = WALL_P0 + 3

# state layout: true plant, the two devices, and per-sample scratch values
X_M, V_M, X_S, V_S = range(4)
DEV_M_S0 = 4
DEV_S_S0 = DEV_M_S0 + devices.N_STATE
A_M_REF = DEV_S_S0 + devices.N_STATE
A_S_REF, F_OP_SUM, F_ENV_SUM, X_INT, V_INT = range(A_M_REF + 1, A_M_REF + 6)
N_S = V_INT + 1

SIGNALS = (
    "x_m", "x_s", "v_m", "v_s",
    "x_m_enc", "x_s_enc", "v_m_hat", "v_s_hat",
    "f_m_hat", "f_s_hat", "d_m_hat", "d_s_hat",
    "i_m", "i_s", "a_m_ref", "a_s_ref", "x_int",
    "f_op", "f_env",
)
# the state row each recorded signal is copied from (f_op, f_env: sums over sub-steps)
RECORD_ROWS = np.array([
    X_M, X_S, V_M, V_S,
    DEV_M_S0 + devices.S_X_PREV, DEV_S_S0 + devices.S_X_PREV,
    DEV_M_S0 + devices.S_V_PREV, DEV_S_S0 + devices.S_V_PREV,
    DEV_M_S0 + devices.S_F_HAT, DEV_S_S0 + devices.S_F_HAT,
    DEV_M_S0 + devices.S_TAU_HAT, DEV_S_S0 + devices.S_TAU_HAT,
    DEV_M_S0 + devices.S_I_PREV, DEV_S_S0 + devices.S_I_PREV,
    A_M_REF, A_S_REF, X_INT, F_OP_SUM, F_ENV_SUM,
], dtype=np.int64)
N_AT_SAMPLE_START = len(SIGNALS) - 2  # f_op and f_env (the last two) are recorded after the physics
R_FOP, R_FENV = SIGNALS.index("f_op"), SIGNALS.index("f_env")

HEALTH_SIGNALS = ("x_m", "x_s", "v_m", "v_s", "d_m_hat", "d_s_hat", "f_m_hat", "f_s_hat")
_HEALTH_ROWS = (X_M, X_S, V_M, V_S, DEV_M_S0 + devices.S_TAU_HAT, DEV_S_S0 + devices.S_TAU_HAT,
                DEV_M_S0 + devices.S_F_HAT, DEV_S_S0 + devices.S_F_HAT)

CHUNK = 128


@njit(inline="always", cache=True)
def _first_violation(S, b, x_limit, v_limit):
    """Code (1-based index into HEALTH_SIGNALS) and value of the first bad state, (0, 0.0) if none."""
    # `not (|x| <= limit)` is also true for NaN; estimates must only stay finite
    for code in range(len(_HEALTH_ROWS)):
        value = S[_HEALTH_ROWS[code], b]
        limit = x_limit if code < 2 else (v_limit if code < 4 else np.inf)
        if not abs(value) <= limit:
            return code + 1, value
    return 0, 0.0


@njit(parallel=True, cache=True)
def run_bilateral(P, S, intent_x, intent_v, intent_row, period_s, n_sub, record_every,
                  x_limit, v_limit, out, fail_code, fail_step, fail_value, k_start, k_end):
    """Run samples ``k_start <= k < k_end`` of the delay-free bilateral loop.

    Parameters
    ----------
    P : ndarray, shape (N_P, B)
        All parameters (layout: the ``*_P0`` constants of this module).
    S : ndarray, shape (N_S, B)
        All state, updated in place. Because every changing value is here, the
        horizon can be run in segments that continue exactly.
    intent_x, intent_v : ndarray, shape (R, T)
        Distinct intended motions; element ``b`` uses row ``intent_row[b]``.
    intent_row : ndarray of int64, shape (B,)
    period_s : float
        Control period, s.
    n_sub : int
        Physics sub-steps per sample.
    record_every : int
        Record every this many samples.
    x_limit, v_limit : float
        Runaway limits on true positions (m) and velocities (m/s).
    out : ndarray, shape (len(SIGNALS), T_rec, B)
        Recorded signals, written in place; time before batch so that a
        sample's stores are contiguous across the batch.
    fail_code, fail_step : ndarray of int64, shape (B,)
        Health code and sample of the first violation per element (0 / -1 if none).
    fail_value : ndarray, shape (B,)
        The offending value.
    k_start, k_end : int
        Sample range to run.
    """
    batch = S.shape[1]
    dt = period_s / n_sub
    n_chunks = (batch + CHUNK - 1) // CHUNK
    for c in prange(n_chunks):
        lo = c * CHUNK
        hi = min(batch, lo + CHUNK)
        for k in range(k_start, k_end):
            # 1: operator intent at t_k
            for b in range(lo, hi):
                S[X_INT, b] = intent_x[intent_row[b], k]
                S[V_INT, b] = intent_v[intent_row[b], k]
            # 2-5: sensing, control, actuation
            for b in range(lo, hi):
                x_m_enc, v_m_hat, d_m, f_m = device_sense(P, DEV_M_P0, S, DEV_M_S0, b,
                                                          S[X_M, b], S[V_M, b])
                x_s_enc, v_s_hat, d_s, f_s = device_sense(P, DEV_S_P0, S, DEV_S_S0, b,
                                                          S[X_S, b], S[V_S, b])
                a_m, a_s = bilateral_accelerations(P, CTRL_P0, b, x_m_enc, v_m_hat, f_m,
                                                   x_s_enc, v_s_hat, f_s)
                device_actuate(P, DEV_M_P0, S, DEV_M_S0, b, a_m)
                device_actuate(P, DEV_S_P0, S, DEV_S_S0, b, a_s)
                S[A_M_REF, b] = a_m
                S[A_S_REF, b] = a_s
                S[F_OP_SUM, b] = 0.0
                S[F_ENV_SUM, b] = 0.0
            # 6: record the signals at t_k
            rec = k % record_every == 0
            k_rec = k // record_every
            if rec:
                for r in range(N_AT_SAMPLE_START):
                    row = RECORD_ROWS[r]
                    for b in range(lo, hi):
                        out[r, k_rec, b] = S[row, b]
            # 7: physics, currents held over the sample
            for j in range(n_sub):
                for b in range(lo, hi):
                    v_int = S[V_INT, b]
                    x_int = S[X_INT, b] + v_int * (j * dt)
                    x_m = S[X_M, b]
                    v_m = S[V_M, b]
                    hand_mass = P[OPER_P0 + O_MASS, b]
                    f_spring = hand_force(P[OPER_P0 + O_STIFFNESS, b], P[OPER_P0 + O_DAMPING, b],
                                          x_int, v_int, x_m, v_m)
                    x_m, v_m, acc_m = motor_substep(
                        P[MOTOR_M_P0 + M_INV_MASS, b], P[MOTOR_M_P0 + M_K, b],
                        P[MOTOR_M_P0 + M_VISCOUS, b], P[MOTOR_M_P0 + M_COULOMB, b],
                        P[MOTOR_M_P0 + M_STATIC, b], P[MOTOR_M_P0 + M_STICK_V, b],
                        P[MOTOR_M_P0 + M_GRAVITY, b], S[DEV_M_S0 + devices.S_I_PREV, b],
                        f_spring, x_m, v_m, dt)
                    S[F_OP_SUM, b] += f_spring - hand_mass * acc_m
                    S[X_M, b] = x_m
                    S[V_M, b] = v_m
                    x_s = S[X_S, b]
                    v_s = S[V_S, b]
                    f_env = wall_force(P[WALL_P0 + W_POSITION, b], P[WALL_P0 + W_STIFFNESS, b],
                                       P[WALL_P0 + W_DAMPING, b], x_s, v_s)
                    x_s, v_s, acc_s = motor_substep(
                        P[MOTOR_S_P0 + M_INV_MASS, b], P[MOTOR_S_P0 + M_K, b],
                        P[MOTOR_S_P0 + M_VISCOUS, b], P[MOTOR_S_P0 + M_COULOMB, b],
                        P[MOTOR_S_P0 + M_STATIC, b], P[MOTOR_S_P0 + M_STICK_V, b],
                        P[MOTOR_S_P0 + M_GRAVITY, b], S[DEV_S_S0 + devices.S_I_PREV, b],
                        -f_env, x_s, v_s, dt)
                    S[F_ENV_SUM, b] += f_env
                    S[X_S, b] = x_s
                    S[V_S, b] = v_s
            # 8: sample means of the true forces, and health
            if rec:
                for b in range(lo, hi):
                    out[R_FOP, k_rec, b] = S[F_OP_SUM, b] / n_sub
                    out[R_FENV, k_rec, b] = S[F_ENV_SUM, b] / n_sub
            failed = False
            for b in range(lo, hi):
                code, value = _first_violation(S, b, x_limit, v_limit)
                if code != 0 and fail_code[b] == 0:
                    fail_code[b] = code
                    fail_step[b] = k
                    fail_value[b] = value
                    failed = True
            if failed:
                break
