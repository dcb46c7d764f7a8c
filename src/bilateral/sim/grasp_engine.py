"""The sample loop of the grasping pair (thesis §2.3): two actuators squeezing one object.

:func:`run_grasp` holds the fixed order in which sample ``k`` (time ``t_k = k T``)
is processed::

    1. references x_o_ref, its derivatives, F_ref and F_ref' at t_k (analytic)
    2. master     encoder, velocity, DOB, RFOB              (device_sense)
    3. slave      encoder, velocity, DOB, RFOB              (device_sense)
    4. controller Table 2.2 -> a_m_ref, a_s_ref             (grasp_accelerations)
    5. actuation  DOB compensation, saturation -> i_m, i_s  (device_actuate; the
                  saturated current is what the DOB sees next sample)
    6. record     the signals at t_k
    7. physics    n_sub sub-steps: the object force from the squeeze at the start
                  of the sub-step (push only), then master (-F) and slave (+F),
                  currents held
    8. health     record the sample mean of the object force; stop if a state is
                  non-finite or runs away

Both actuators share one axis and one positive direction (errata E6), so the
squeeze is ``x_m - x_s`` and the centre is ``(x_m + x_s)/2``. The layout follows
:mod:`bilateral.sim.engine`: one parameter array ``P`` (rows, B), one state array
``S`` (rows, B), bands addressed by the ``*_P0`` / ``*_S0`` constants, chunks of
the batch with the batch innermost in every phase, no reduction across the batch
and no ``fastmath``: a batch of B is bit-for-bit B single runs.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .. import devices
from ..controllers import grasping
from ..controllers.grasping import grasp_accelerations, grasp_references, modelled_grasp_force
from ..devices import device_actuate, device_sense
from ..plants.grasped_object import object_force
from ..plants.motor import motor_substep

# rows of one motor's true parameters (the same order as motor_substep's arguments)
M_INV_MASS, M_K, M_VISCOUS, M_COULOMB, M_STATIC, M_STICK_V, M_GRAVITY = range(7)
N_MOTOR = 7
OBJ_STIFFNESS, OBJ_DAMPING = range(2)

# parameter layout
MOTOR_M_P0 = 0
MOTOR_S_P0 = MOTOR_M_P0 + N_MOTOR
DEV_M_P0 = MOTOR_S_P0 + N_MOTOR
DEV_S_P0 = DEV_M_P0 + devices.N_PARAMS
CTRL_P0 = DEV_S_P0 + devices.N_PARAMS
REF_P0 = CTRL_P0 + grasping.N_PARAMS
OBJ_P0 = REF_P0 + grasping.N_REFERENCE
N_P = OBJ_P0 + 2

# state layout: true plant, the two devices, and per-sample scratch values
X_M, V_M, X_S, V_S = range(4)
DEV_M_S0 = 4
DEV_S_S0 = DEV_M_S0 + devices.N_STATE
A_M_REF = DEV_S_S0 + devices.N_STATE
A_S_REF, X_O, X_O_REF, V_O_REF, F_G_REF, F_G_HAT, F_OBJ_SUM = range(A_M_REF + 1, A_M_REF + 8)
N_S = F_OBJ_SUM + 1

SIGNALS = (
    "x_m", "x_s", "v_m", "v_s",
    "x_m_enc", "x_s_enc", "v_m_hat", "v_s_hat",
    "f_m_hat", "f_s_hat", "d_m_hat", "d_s_hat",
    "i_m", "i_s", "a_m_ref", "a_s_ref",
    "x_o", "x_o_ref", "v_o_ref", "f_g_ref", "f_g_hat",
    "f_obj",
)
RECORD_ROWS = np.array([
    X_M, X_S, V_M, V_S,
    DEV_M_S0 + devices.S_X_PREV, DEV_S_S0 + devices.S_X_PREV,
    DEV_M_S0 + devices.S_V_PREV, DEV_S_S0 + devices.S_V_PREV,
    DEV_M_S0 + devices.S_F_HAT, DEV_S_S0 + devices.S_F_HAT,
    DEV_M_S0 + devices.S_TAU_HAT, DEV_S_S0 + devices.S_TAU_HAT,
    DEV_M_S0 + devices.S_I_PREV, DEV_S_S0 + devices.S_I_PREV,
    A_M_REF, A_S_REF, X_O, X_O_REF, V_O_REF, F_G_REF, F_G_HAT, F_OBJ_SUM,
], dtype=np.int64)
N_AT_SAMPLE_START = len(SIGNALS) - 1  # f_obj (the last) is a sub-step mean, recorded after the physics
R_FOBJ = SIGNALS.index("f_obj")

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


@njit(inline="always", cache=True)
def _motor_substep(P, p0, current, applied_force, x, v, b, dt):
    return motor_substep(P[p0 + M_INV_MASS, b], P[p0 + M_K, b], P[p0 + M_VISCOUS, b],
                         P[p0 + M_COULOMB, b], P[p0 + M_STATIC, b], P[p0 + M_STICK_V, b],
                         P[p0 + M_GRAVITY, b], current, applied_force, x, v, dt)


@njit(parallel=True, cache=True)
def run_grasp(P, S, period_s, n_sub, record_every, x_limit, v_limit,
              out, fail_code, fail_step, fail_value, k_start, k_end):
    """Run samples ``k_start <= k < k_end`` of the grasping loop.

    Parameters
    ----------
    P : ndarray, shape (N_P, B)
        All parameters (layout: the ``*_P0`` constants of this module).
    S : ndarray, shape (N_S, B)
        All state, updated in place; the horizon can be run in segments that
        continue exactly.
    period_s : float
        Control period, s.
    n_sub : int
        Physics sub-steps per sample.
    record_every : int
        Record every this many samples.
    x_limit, v_limit : float
        Runaway limits on true positions (m) and velocities (m/s).
    out : ndarray, shape (len(SIGNALS), T_rec, B)
        Recorded signals, written in place (time before batch).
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
            t = k * period_s
            for b in range(lo, hi):
                # 1: references at t_k
                x_ref, v_ref, a_ref, f_ref, df_ref = grasp_references(P, REF_P0, b, t)
                # 2-3: sensing and estimation on both devices
                x_m_enc, v_m_hat, d_m, f_m = device_sense(P, DEV_M_P0, S, DEV_M_S0, b,
                                                          S[X_M, b], S[V_M, b])
                x_s_enc, v_s_hat, d_s, f_s = device_sense(P, DEV_S_P0, S, DEV_S_S0, b,
                                                          S[X_S, b], S[V_S, b])
                # 4: Table 2.2
                a_m, a_s = grasp_accelerations(P, CTRL_P0, b, x_m_enc, v_m_hat, x_s_enc, v_s_hat,
                                               x_ref, v_ref, a_ref, f_ref, df_ref)
                # 5: through the DOBs; the saturated current is stored for the next sample
                device_actuate(P, DEV_M_P0, S, DEV_M_S0, b, a_m)
                device_actuate(P, DEV_S_P0, S, DEV_S_S0, b, a_s)
                S[A_M_REF, b] = a_m
                S[A_S_REF, b] = a_s
                S[X_O, b] = 0.5 * (S[X_M, b] + S[X_S, b])
                S[X_O_REF, b] = x_ref
                S[V_O_REF, b] = v_ref
                S[F_G_REF, b] = f_ref
                S[F_G_HAT, b] = modelled_grasp_force(P, CTRL_P0, b, x_m_enc, v_m_hat, x_s_enc, v_s_hat)
                S[F_OBJ_SUM, b] = 0.0
            # 6: record the signals at t_k
            rec = k % record_every == 0
            k_rec = k // record_every
            if rec:
                for r in range(N_AT_SAMPLE_START):
                    row = RECORD_ROWS[r]
                    for b in range(lo, hi):
                        out[r, k_rec, b] = S[row, b]
            # 7: physics; both motors see the same object force, computed before either moves
            for _j in range(n_sub):
                for b in range(lo, hi):
                    x_m = S[X_M, b]
                    v_m = S[V_M, b]
                    x_s = S[X_S, b]
                    v_s = S[V_S, b]
                    f_obj = object_force(P[OBJ_P0 + OBJ_STIFFNESS, b], P[OBJ_P0 + OBJ_DAMPING, b],
                                         x_m - x_s, v_m - v_s)
                    x_m, v_m, _ = _motor_substep(P, MOTOR_M_P0, S[DEV_M_S0 + devices.S_I_PREV, b],
                                                 -f_obj, x_m, v_m, b, dt)
                    x_s, v_s, _ = _motor_substep(P, MOTOR_S_P0, S[DEV_S_S0 + devices.S_I_PREV, b],
                                                 f_obj, x_s, v_s, b, dt)
                    S[F_OBJ_SUM, b] += f_obj
                    S[X_M, b] = x_m
                    S[V_M, b] = v_m
                    S[X_S, b] = x_s
                    S[V_S, b] = v_s
            # 8: sample mean of the true object force, and health
            if rec:
                for b in range(lo, hi):
                    out[R_FOBJ, k_rec, b] = S[F_OBJ_SUM, b] / n_sub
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
