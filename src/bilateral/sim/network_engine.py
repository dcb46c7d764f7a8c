"""The sample loop of the network world: master and slave joined by two delayed channels.

One function, :func:`run_network`, holds the fixed order in which sample ``k``
(time ``t_k = k T``) is processed::

     1. operator    the intended motion x_int[k], v_int[k] (generated beforehand)
     2. slave       encoder, velocity, DOB, RFOB                   (device_sense)
     3. send meas   (x_s, v_s, f_s) as packet k of the measurement channel (channel_send)
     4. master      encoder, velocity, DOB, RFOB                   (device_sense)
     5. recv meas   newest measurement packet arrived by t_k -> x_d, v_d, f_d, its age
    5b. stiffness   K̂ from the pair (x_d, f_d), once per new packet (stiffness_update)
     6. controller  network DOB, estimate, PD of eq 65 -> i_c      (network_master_step)
     7. send ctrl   i_c as packet k of the control channel
     8. recv ctrl   newest control packet arrived by t_k -> i_rx, its age
     9. actuation   slave: b (i_rx - K_P x_s - K_D v_s) plus the model-following
                    compensation u (model_following_update; 0 when disabled) through its
                    DOB, which sees the total current; master: its reference tracking, or,
                    moved by the hand, no current or its local force loop (eqs 77-79:
                    master_force_acceleration with the delayed or the estimated force)
    10. record      the signals at t_k
    11. physics     n_sub sub-steps of hand + master and of slave + wall, currents held
    12. health      stop if a state or the estimate is non-finite or runs away

The slave sends before the master computes, and the master sends before the
slave actuates, so with both delays zero the loop is the delay-free loop of the
same controller. A packet delayed by exactly ``N`` samples is used ``N`` samples
after it was sent. The delays are drawn before the run; the loop only looks up
the delivery plan (``plan[k, b]``: newest sequence number arrived by tick ``k``)
and copies payloads out of the ring buffer (:mod:`bilateral.network.channel`).

Layout as in :mod:`bilateral.sim.engine`: one parameter array ``P (N_P, B)`` and
one state array ``S (N_S, B)`` with a band of rows per block, the batch split
into chunks with the batch innermost, and each element's arithmetic independent
of the batch size (a batch of B is bit-for-bit B single runs). To add a block
(contact force control, SMC compensation), give it a band here, call its kernel
at its place in the order above, and renumber the order in this docstring.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .. import devices
from ..controllers import force_delay, master_drive, network_position, smc
from ..controllers.force_delay import master_force_acceleration, stiffness_update
from ..controllers.master_drive import master_reference_acceleration
from ..controllers.network_position import network_master_step, slave_acceleration
from ..controllers.smc import model_following_commit, model_following_update
from ..devices import device_actuate, device_sense
from ..network.channel import channel_receive, channel_send
from ._shared import (  # noqa: F401  (M_* re-exported: the discrete-loop analysis reads them)
    FINITE,
    M_COULOMB,
    M_GRAVITY,
    M_INV_MASS,
    M_K,
    M_STATIC,
    M_STICK_V,
    M_VISCOUS,
    N_MOTOR,
    POSITION,
    VELOCITY,
    first_violation,
    hand_master_substep,
    rows_at_sample_start,
    wall_slave_substep,
)

# the motor band's row names (M_*) are those of ._shared, imported above

# parameter layout
MOTOR_M_P0 = 0
MOTOR_S_P0 = MOTOR_M_P0 + N_MOTOR
DEV_M_P0 = MOTOR_S_P0 + N_MOTOR
DEV_S_P0 = DEV_M_P0 + devices.N_PARAMS
CTRL_P0 = DEV_S_P0 + devices.N_PARAMS
DRIVE_P0 = CTRL_P0 + network_position.N_PARAMS
OPER_P0 = DRIVE_P0 + master_drive.N_PARAMS
WALL_P0 = OPER_P0 + 3
# force under delay (thesis §3.1.4-3.2): slave compensation, master force loop, stiffness estimate
SMC_P0 = WALL_P0 + 3
FORCE_P0 = SMC_P0 + smc.N_PARAMS
ADAPT_P0 = FORCE_P0 + force_delay.N_FORCE_PARAMS
N_P = ADAPT_P0 + force_delay.N_ADAPT_PARAMS

# state layout
X_M, V_M, X_S, V_S = range(4)
DEV_M_S0 = 4
DEV_S_S0 = DEV_M_S0 + devices.N_STATE
CTRL_S0 = DEV_S_S0 + devices.N_STATE
# receivers: held sequence numbers (-1: nothing yet), held payloads, ages (NaN: nothing yet)
MEAS_SEQ = CTRL_S0 + network_position.N_STATE
X_D, V_D, CTRL_SEQ, I_RX, AGE_MEAS, AGE_CTRL = range(MEAS_SEQ + 1, MEAS_SEQ + 7)
A_M_REF, A_S_REF, F_OP_SUM, F_ENV_SUM, X_INT, V_INT = range(AGE_CTRL + 1, AGE_CTRL + 7)
# force under delay: SMC band, stiffness estimate, held delayed slave force, per-sample values
SMC_S0 = V_INT + 1
ADAPT_S0 = SMC_S0 + smc.N_STATE
FORCE_S0 = ADAPT_S0 + force_delay.N_ADAPT_STATE
F_D, F_USED, U_SMC = range(FORCE_S0 + force_delay.N_FORCE_STATE, FORCE_S0 + force_delay.N_FORCE_STATE + 3)
N_S = U_SMC + 1

# rows of the ring buffer shared by both channels
RING_I_C, RING_X_S, RING_V_S, RING_F_S = 0, 1, 2, 3
N_RING = 4

SIGNALS = (
    "x_m", "x_s", "v_m", "v_s",
    "x_m_enc", "x_s_enc", "v_m_hat", "v_s_hat", "d_m_hat", "d_s_hat",
    "i_m", "i_s", "a_m_ref", "a_s_ref", "x_int",
    "x_hat", "v_hat", "tau_nw_hat", "x_d", "v_d", "i_c", "i_rx", "age_meas", "age_ctrl",
    "f_m_hat", "f_s_hat", "f_s_delayed", "f_s_used", "k_hat", "x_virtual", "sigma", "u_smc",
    "f_op", "f_env",
)
RECORD_ROWS = np.array([
    X_M, X_S, V_M, V_S,
    DEV_M_S0 + devices.S_X_PREV, DEV_S_S0 + devices.S_X_PREV,
    DEV_M_S0 + devices.S_V_PREV, DEV_S_S0 + devices.S_V_PREV,
    DEV_M_S0 + devices.S_TAU_HAT, DEV_S_S0 + devices.S_TAU_HAT,
    DEV_M_S0 + devices.S_I_PREV, DEV_S_S0 + devices.S_I_PREV,
    A_M_REF, A_S_REF, X_INT,
    CTRL_S0 + network_position.S_X_HAT, CTRL_S0 + network_position.S_V_HAT,
    CTRL_S0 + network_position.S_TAU_NW, X_D, V_D, CTRL_S0 + network_position.S_I_C, I_RX,
    AGE_MEAS, AGE_CTRL,
    DEV_M_S0 + devices.S_F_HAT, DEV_S_S0 + devices.S_F_HAT, F_D, F_USED,
    ADAPT_S0 + force_delay.S_STIFFNESS, SMC_S0 + smc.S_X_V, SMC_S0 + smc.S_SIGMA, U_SMC,
    F_OP_SUM, F_ENV_SUM,
], dtype=np.int64)
# f_op, f_env (the last two) are sub-step means, recorded after the physics
# (rows_at_sample_start); run_network takes these rows, or a subset in this order, as record_rows

HEALTH_SIGNALS = ("x_m", "x_s", "v_m", "v_s", "x_hat", "v_hat", "d_m_hat", "d_s_hat", "tau_nw_hat")
_HEALTH_ROWS = (X_M, X_S, V_M, V_S, CTRL_S0 + network_position.S_X_HAT,
                CTRL_S0 + network_position.S_V_HAT, DEV_M_S0 + devices.S_TAU_HAT,
                DEV_S_S0 + devices.S_TAU_HAT, CTRL_S0 + network_position.S_TAU_NW)
_HEALTH_KINDS = (POSITION, POSITION, VELOCITY, VELOCITY, POSITION, VELOCITY, FINITE, FINITE, FINITE)

CHUNK = 128


@njit(parallel=True, cache=True)
def run_network(P, S, ring, plan_meas, plan_ctrl, intent_x, intent_v, intent_row, period_s, n_sub,
                record_every, x_limit, v_limit, record_rows, out, fail_code, fail_step, fail_value,
                k_start, k_end):
    """Run samples ``k_start <= k < k_end`` of the network loop.

    Parameters
    ----------
    P : ndarray, shape (N_P, B)
        All parameters (layout: the ``*_P0`` constants of this module).
    S : ndarray, shape (N_S, B)
        All state, updated in place (segments continue exactly).
    ring : ndarray, shape (N_RING, L, B)
        Payloads in flight, slot ``k % L`` for packet ``k``; updated in place.
    plan_meas, plan_ctrl : ndarray of int64, shape (T, B)
        Newest sequence number arrived by each tick at the master (measurement)
        and at the slave (control); -1 before the first arrival.
    intent_x, intent_v : ndarray, shape (R, T)
        Distinct intended motions (the master reference or the hand's intent).
    intent_row : ndarray of int64, shape (B,)
    period_s : float
    n_sub : int
    record_every : int
    x_limit, v_limit : float
        Runaway limits on positions (m) and velocities (m/s), true and estimated.
    record_rows : ndarray of int64, shape (R,)
        State rows to record: ``RECORD_ROWS`` or a subset of it in its order (sums last).
    out : ndarray, shape (R, T_rec, B)
    fail_code, fail_step : ndarray of int64, shape (B,)
    fail_value : ndarray, shape (B,)
    k_start, k_end : int
    """
    batch = S.shape[1]
    dt = period_s / n_sub
    n_chunks = (batch + CHUNK - 1) // CHUNK
    n_start = rows_at_sample_start(record_rows, F_OP_SUM, F_ENV_SUM)
    for c in prange(n_chunks):
        lo = c * CHUNK
        hi = min(batch, lo + CHUNK)
        for k in range(k_start, k_end):
            # 1: operator intent / master reference at t_k
            for b in range(lo, hi):
                S[X_INT, b] = intent_x[intent_row[b], k]
                S[V_INT, b] = intent_v[intent_row[b], k]
            for b in range(lo, hi):
                # 2-3: slave senses and sends its measurement
                x_s_enc, v_s_hat, _d_s, f_s_hat = device_sense(P, DEV_S_P0, S, DEV_S_S0, b,
                                                               S[X_S, b], S[V_S, b])
                channel_send(ring, RING_X_S, b, k, x_s_enc)
                channel_send(ring, RING_V_S, b, k, v_s_hat)
                channel_send(ring, RING_F_S, b, k, f_s_hat)   # with x_s_enc: one slave instant
                # 4-5: master senses and receives the newest measurement
                x_m_enc, v_m_hat, _d_m, f_m_hat = device_sense(P, DEV_M_P0, S, DEV_M_S0, b,
                                                               S[X_M, b], S[V_M, b])
                seq = plan_meas[k, b]
                held = S[MEAS_SEQ, b]
                _, x_d = channel_receive(ring, RING_X_S, b, seq, held, S[X_D, b])
                seq_m, v_d = channel_receive(ring, RING_V_S, b, seq, held, S[V_D, b])
                _, f_d = channel_receive(ring, RING_F_S, b, seq, held, S[F_D, b])
                S[F_D, b] = f_d
                # 5b: stiffness estimate from the pair (x_d, f_d) of one slave instant, once per packet
                k_hat = stiffness_update(P, ADAPT_P0, S, ADAPT_S0, b, x_d, f_d, seq_m > held)
                S[MEAS_SEQ, b] = seq_m
                S[X_D, b] = x_d
                S[V_D, b] = v_d
                S[AGE_MEAS, b] = (k - seq_m) * period_s if seq_m >= 0.0 else np.nan
                # 6-7: network DOB and PD; send the control current
                i_c, x_hat, _v_hat = network_master_step(P, CTRL_P0, S, CTRL_S0, b, x_m_enc, v_m_hat,
                                                         x_d, v_d)
                channel_send(ring, RING_I_C, b, k, i_c)
                # 8: slave receives the newest control packet (no current before the first)
                seq_c, i_rx = channel_receive(ring, RING_I_C, b, plan_ctrl[k, b], S[CTRL_SEQ, b],
                                              S[I_RX, b])
                S[CTRL_SEQ, b] = seq_c
                S[I_RX, b] = i_rx
                S[AGE_CTRL, b] = (k - seq_c) * period_s if seq_c >= 0.0 else np.nan
                # 9: actuation
                a_s = slave_acceleration(P, CTRL_P0, b, i_rx, x_s_enc, v_s_hat)
                # 9b: model-following compensation u (0 when disabled); the DOB sees the total
                u_s, _sigma, _dx = model_following_update(P, SMC_P0, S, SMC_S0, b, x_s_enc, v_s_hat)
                i_s = device_actuate(P, DEV_S_P0, S, DEV_S_S0, b, a_s + P[SMC_P0 + smc.P_B, b] * u_s)
                u_applied = i_s - (P[DEV_S_P0 + devices.P_MN, b] * a_s
                                   + S[DEV_S_S0 + devices.S_TAU_HAT, b]) / P[DEV_S_P0 + devices.P_KN, b]
                u_applied = u_applied if P[SMC_P0 + smc.P_ENABLED, b] > 0.5 else 0.0
                # the virtual slave runs the slave's own law on its own state, same input i_rx
                a_v = slave_acceleration(P, CTRL_P0, b, i_rx, S[SMC_S0 + smc.S_X_V, b],
                                         S[SMC_S0 + smc.S_V_V, b])
                model_following_commit(S, SMC_S0, b, a_v, u_applied)
                S[U_SMC, b] = u_applied
                hand_mode = P[DRIVE_P0 + master_drive.P_MODE_HAND, b] > 0.5
                a_m = master_reference_acceleration(P, DRIVE_P0, b, S[X_INT, b], S[V_INT, b],
                                                    x_m_enc, v_m_hat)
                # 9c: the handle's local force loop (eqs 77-79), when a force is fed back
                a_f, f_used = master_force_acceleration(P, FORCE_P0, S, FORCE_S0, b, f_m_hat, f_d,
                                                   x_hat, k_hat)
                force_on = P[FORCE_P0 + force_delay.P_MODE, b] > 0.5
                S[F_USED, b] = f_used
                a_m = (a_f if force_on else 0.0) if hand_mode else a_m
                device_actuate(P, DEV_M_P0, S, DEV_M_S0, b, a_m)
                if hand_mode and not force_on:
                    # an unpowered handle: no current, and its DOB sees none
                    S[DEV_M_S0 + devices.S_I_PREV, b] = 0.0
                S[A_M_REF, b] = a_m
                S[A_S_REF, b] = a_s
                S[F_OP_SUM, b] = 0.0
                S[F_ENV_SUM, b] = 0.0
            # 10: record the signals at t_k
            rec = k % record_every == 0
            k_rec = k // record_every
            if rec:
                for r in range(n_start):
                    row = record_rows[r]
                    for b in range(lo, hi):
                        out[r, k_rec, b] = S[row, b]
            # 11: physics, currents held over the sample
            for j in range(n_sub):
                for b in range(lo, hi):
                    v_int = S[V_INT, b]
                    x_m, v_m, f_op = hand_master_substep(
                        P, MOTOR_M_P0, OPER_P0, b, S[DEV_M_S0 + devices.S_I_PREV, b],
                        S[X_INT, b] + v_int * (j * dt), v_int, S[X_M, b], S[V_M, b], dt)
                    S[F_OP_SUM, b] += f_op
                    S[X_M, b] = x_m
                    S[V_M, b] = v_m
                    x_s, v_s, f_env = wall_slave_substep(
                        P, MOTOR_S_P0, WALL_P0, b, S[DEV_S_S0 + devices.S_I_PREV, b],
                        S[X_S, b], S[V_S, b], dt)
                    S[F_ENV_SUM, b] += f_env
                    S[X_S, b] = x_s
                    S[V_S, b] = v_s
            # 12: sample means of the true forces, and health
            if rec:
                for r in range(n_start, len(record_rows)):
                    row = record_rows[r]
                    for b in range(lo, hi):
                        out[r, k_rec, b] = S[row, b] / n_sub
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
