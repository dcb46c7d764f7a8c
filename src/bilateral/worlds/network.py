"""The ``network`` world: master and slave joined by two delayed channels (thesis §3.1-3.2).

This file is the whole world: its scenario sections (:data:`SECTIONS`, with the
force-under-delay sections of §3.1.4-3.2), its row layouts, its sample as step
functions, the compiled entries and :data:`LOOP`, the real-time sides
:data:`RT_SIDES`, the packing of a batch (:func:`assemble_network`) and its runner
:func:`simulate_network`. It is longer than the house's ~400 lines because the
world is: five controller blocks (position, master drive, SMC, force loop,
stiffness estimate) and two channels, each with its sections, rows, step and
packing; what every world shares (chunks, recording, health, the two-device
packing, the channels' delivery plans) is already in :mod:`bilateral.sim`, and
splitting the world again over files is what issue 10 removed.

The chunk body :func:`_run_chunk` holds the fixed order in which sample ``k``
(time ``t_k = k T``) is processed, operator -> master -> controller -> channel ->
slave -> environment, as the world's step functions::

     1. operator    the intended motion x_int[k], v_int[k] (generated beforehand)
     2. sensing     both devices: encoder, velocity, DOB, RFOB (SENSE, sim/phases.py)
     3. channel     the slave sends (x_s, v_s, f_s) as packet k of the measurement
                    channel; the master receives the newest arrived by t_k -> x_d,
                    v_d, f_d, its age, MEAS_NEW (a new packet)
     4. master      master_step: 5b stiffness K̂ from the pair (x_d, f_d), once per new
                    packet (stiffness_update); 6 controller: network DOB, estimate, PD
                    of eq 65 -> i_c (network_master_step); 9c its actuation: reference
                    tracking, or, moved by the hand, no current or the local force loop
                    (eqs 77-79: master_force_acceleration, delayed or estimated force)
     5. channel     i_c as packet k of the control channel; the slave receives the
                    newest arrived by t_k -> i_rx, its age
     6. slave       slave_step: b (i_rx - K_P x_s - K_D v_s) plus the model-following
                    compensation u (model_following_update; 0 when disabled) through
                    its DOB, which sees the total current
     7. record      the signals at t_k
     8. environment physics: n_sub sub-steps of hand + master and of slave + wall,
                    currents held (PHYSICS, sim/phases.py)
     9. health      stop if a state or the estimate is non-finite or runs away

The update map is ``x[k+1] = f(k, x[k], u[k])`` with ``x`` the columns of ``S``
(and the ring buffer) and ``u`` the intent and the delivery plans. Why this order:
each device reads only its own rows, so sensing both first changes nothing and
vectorises (one lane loop per phase); the slave's measurement is sent before the
master receives and the master's current before the slave receives, so with both
delays zero this is the delay-free loop; a side's step reads only its own device
and the rows its receiver holds, which is what lets the real-time sides
(:mod:`bilateral.realtime`, ``RT_SIDES`` below) call ``master_step`` and
``slave_step`` themselves, the real network taking the ring buffer's place, and the
simulated devices the two halves of the physics phase.

A packet delayed by exactly ``N`` samples is used ``N`` samples
after it was sent. The delays are drawn before the run; the loop only looks up
the delivery plan (``plan[k, b]``: newest sequence number arrived by tick ``k``)
and copies payloads out of the ring buffer (:mod:`bilateral.network.channel`).

Layout as in :mod:`bilateral.worlds.bilateral`: one parameter array ``P (N_P, B)`` and
one state array ``S (N_S, B)`` with a band of rows per block, the batch split
into chunks with the batch innermost, and each element's arithmetic independent
of the batch size (a batch of B is bit-for-bit B single runs). To add a block
(contact force control, SMC compensation), declare its rows beside its kernel
(:func:`bilateral.layout.declare`), add it to ``P_LAYOUT`` / ``S_LAYOUT`` here, call its kernel
in the step of the side it runs on, pack it in :func:`_param_column`, add its section to
:data:`SECTIONS`, and renumber the order in this docstring.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numba import njit

from ..controllers import environment_estimation, force_delay, master_drive, network_position, smc
from ..controllers.environment_estimation import (
    KIND_THESIS,
    environment_estimate_update,
    estimated_force,
    uses_estimator,
)
from ..controllers.force_delay import deformation, master_force_acceleration_with, stiffness_update
from ..controllers.master_drive import master_reference_acceleration
from ..controllers.network_position import network_master_step, slave_acceleration
from ..controllers.smc import model_following_commit, model_following_update
from ..devices import device_actuate
from ..errors import ConfigError
from ..layout import Layout, span
from ..network.channel import channel_receive, channel_send
from ..network.delay import DelayParams
from ..parameters import param
from ..plants.environment import ENVIRONMENT_MODELS, WallParams
from ..plants.operator import OperatorParams
from ..plugins import kinds as plugin_kinds
from ..plugins import network_building
from ..plugins.registry import ReferenceChoices
from ..sim import assembly
from ..sim._shared import (
    FINITE,
    LANES,
    POSITION,
    VELOCITY,
    SideSteps,
    copy_intent,
    plant_sides,
)
from ..sim.blocks import OPERATOR, WALL, physics_rows
from ..sim.loop import LoopSpec, linear_walls_only, run_loop
from ..sim.params import TWO_DEVICE_SECTIONS
from ..sim.phases import Hand, Wall, physics_phase, sense_phase, uses_functional_observer
from ..sim.plant_halves import advance_half, plant_halves
from ..sim.recording import check_memory, record_counts, sample_times, select_signals
from ..sim.roster import NETWORK_PAIR, init_devices, pack_devices
from ..sim.sample import channel_prepare, chunk_runner, ring_back
from ..sim.single_lane import single_lane_physics
from ..sim.trajectory import Trajectory

# -- the scenario's sections ([name] tables); force under delay (§3.1.4-3.2) is off unless turned on

@dataclass(frozen=True)
class SlaveWallParams(WallParams):
    """A wall ahead of the slave; absent unless enabled (§3.1.1-3.1.3 are free motion)."""

    enabled: bool = param(False, doc="whether the wall exists",
                          source="thesis §3.1.3: free-motion experiments; §3.1.4 adds contact")
    model: str = param("linear", choices=ReferenceChoices(ENVIRONMENT_MODELS, "environment.model"),
                       doc="'linear' k p + d ṗ; 'hunt-crossley' pⁿ (k_n + λ ṗ); 'layered' "
                           "k p + d ṗ + (k_2 - k) max(0, p - h); or a plug-in law "
                           "'package.module:attribute' (bilateral.plugins); all push only",
                       source="thesis §2.2.4 (linear); Hunt & Crossley 1975; issue 25; issue 26")


@dataclass(frozen=True)
class NetworkOperatorParams(OperatorParams):
    """The operator's hand; its force law the built-in spring-damper or a plug-in's."""

    model: str = param("impedance", choices=ReferenceChoices(("impedance",), "operator.model"),
                       doc="'impedance': k_h (x_int - x_m) + d_h (v_int - v_m); or a plug-in "
                           "operator model 'package.module:attribute' (bilateral.plugins)",
                       source="plants/operator.py; issue 26")


@dataclass(frozen=True)
class NetworkCompensationParams(smc.ModelFollowingParams):
    """Model-following SMC on the slave (§3.1.4); off unless enabled."""

    enabled: bool = param(False, doc="apply the compensation u (the virtual plant and σ run either way)",
                          source="thesis §3.1.4: added for environment contact")


@dataclass(frozen=True)
class NetworkForceParams(force_delay.ForceFeedbackParams):
    """The handle's local force loop (§3.2); 'none' keeps the unpowered handle of §3.1."""

    feedback: str = param("none", choices=force_delay.FORCE_FEEDBACK_KINDS,
                          doc="'none': unpowered handle (§3.1); 'delayed': F_s(t - D_m), eq 78; "
                              "'estimated': K̂ max(0, x̂_s - x_w), eq 79 (master_drive.mode = 'hand')",
                          source="thesis §3.2.1 (delayed), §3.2.2 (estimated)")


SECTIONS: dict[str, type] = {
    **TWO_DEVICE_SECTIONS,
    "controller": network_position.NetworkPositionParams,
    "master_drive": master_drive.MasterDriveParams,
    # the links' delay channels (sim/roster.py: NETWORK_PAIR): master -> slave, slave -> master
    **dict.fromkeys(NETWORK_PAIR.channels, DelayParams),
    "operator": NetworkOperatorParams,
    "environment": SlaveWallParams,
    "compensation": NetworkCompensationParams,
    "force": NetworkForceParams,
    "adaptation": force_delay.StiffnessAdaptationParams,
    "estimation": environment_estimation.EnvironmentEstimationParams,
}
# a loaded plug-in's own section (plugins/kinds.py)
plugin_kinds.attach_sections(SECTIONS)

# -- layouts -----------------------------------------------------------------------------------

# parameter layout: the two-device prefix (blocks.py), the position controller, the master's
# drive, the hand, the wall, and force under delay (thesis §3.1.4-3.2): slave compensation,
# master force loop, stiffness estimate
P_LAYOUT = Layout("network parameters")
S_LAYOUT = Layout("network state")
# the devices (sim/roster.py): true motors and devices in P, true motion and devices in S
MASTER, SLAVE = NETWORK_PAIR.place(P_LAYOUT, S_LAYOUT)
MOTOR_M_P, MOTOR_S_P, DEV_M_P, DEV_S_P = MASTER.motor, SLAVE.motor, MASTER.dev_p, SLAVE.dev_p
CTRL_P = P_LAYOUT.add("ctrl", network_position.PARAMS)
DRIVE_P = P_LAYOUT.add("drive", master_drive.PARAMS)
OPER_P = P_LAYOUT.add("oper", OPERATOR)
WALL_P = P_LAYOUT.add("wall", WALL)
SMC_P = P_LAYOUT.add("smc", smc.PARAMS)
FORCE_P = P_LAYOUT.add("force", force_delay.FORCE_PARAMS)
ADAPT_P = P_LAYOUT.add("adapt", force_delay.ADAPT_PARAMS)
ENV_P = P_LAYOUT.add("env_est", environment_estimation.PARAMS)
# plug-ins (bilateral.plugins): a selection band and a band each, only in a variant of this
# module built for them (plugins/network_world.py); none here, so this world is unchanged
PLUGIN_P = network_building.parameter_bands(P_LAYOUT)
N_P = P_LAYOUT.size

# state layout
TRUE, DEV_M_S, DEV_S_S = S_LAYOUT.bands["true"], MASTER.dev_s, SLAVE.dev_s
X_M, V_M, X_S, V_S = TRUE.x_m, TRUE.v_m, TRUE.x_s, TRUE.v_s
CTRL_S = S_LAYOUT.add("ctrl", network_position.STATE)
# receivers: held sequence numbers (-1: nothing yet), held payloads, ages (NaN: nothing yet)
MEAS_SEQ, X_D, V_D, CTRL_SEQ, I_RX, AGE_MEAS, AGE_CTRL = S_LAYOUT.scalars(
    "receivers", "meas_seq", "x_d", "v_d", "ctrl_seq", "i_rx", "age_meas", "age_ctrl")
A_M_REF, A_S_REF, F_OP_SUM, F_ENV_SUM, X_INT, V_INT = S_LAYOUT.scalars(
    "sample", "a_m_ref", "a_s_ref", "f_op_sum", "f_env_sum", "x_int", "v_int")
# force under delay: SMC band, stiffness estimate, held delayed slave force, per-sample values
SMC_S = S_LAYOUT.add("smc", smc.STATE)
ADAPT_S = S_LAYOUT.add("adapt", force_delay.ADAPT_STATE)
FORCE_S = S_LAYOUT.add("force", force_delay.FORCE_STATE)
# MEAS_NEW: 1 when the measurement held arrived this sample (the stiffness estimate uses each
# packet once)
F_D, F_USED, U_SMC, MEAS_NEW = S_LAYOUT.scalars("force_sample", "f_d", "f_used", "u_smc", "meas_new")
# the environment estimators and the force of the estimated model at (x̂_s, v̂_s)
ENV_S = S_LAYOUT.add("env_est", environment_estimation.STATE)
(F_MODEL,) = S_LAYOUT.scalars("env_sample", "f_model")
PLUGIN_P = network_building.state_bands(S_LAYOUT, PLUGIN_P)
N_S = S_LAYOUT.size

# the sensing phase of both devices, and whether a chunk runs the functional observer
SENSE = sense_phase((MASTER, SLAVE))
USES_FOBS = uses_functional_observer((MASTER, SLAVE))
# the rows of the real-time sides' plant halves (_shared.hand_master_physics, ...)
PHYSICS_ROWS = physics_rows(MOTOR_M_P, OPER_P, MOTOR_S_P, WALL_P, TRUE, DEV_M_S, DEV_S_S,
                            X_INT, V_INT, F_OP_SUM, F_ENV_SUM)
# the physics phase: the hand on the master, the wall on the slave, currents held
# the plug-ins' laws and hooks (the identity here: plugins/network_building.py)
PLUGIN_HOOKS = network_building.hooks(PLUGIN_P, WALL_P.model, {
    "x_m": DEV_M_S.x_prev, "v_m": DEV_M_S.v_prev, "x_d": X_D, "v_d": V_D, "period": CTRL_P.period,
    "mass": CTRL_P.mn, "kn": CTRL_P.kn, "i_c": CTRL_S.i_c, "x_hat": CTRL_S.x_hat, "v_hat": CTRL_S.v_hat})
_PLUGIN_MASTER, _PLUGIN_SLAVE = PLUGIN_HOOKS.master, PLUGIN_HOOKS.slave
_LOADS = (Hand(OPER_P.start, X_INT, V_INT, F_OP_SUM, PLUGIN_HOOKS.hand_laws),
          Wall(WALL_P.start, F_ENV_SUM, PLUGIN_HOOKS.wall_laws))
PHYSICS = physics_phase((MASTER, SLAVE), _LOADS)
# without the non-linear contact models (the loop of linear walls and no estimators)
PHYSICS_LINEAR = physics_phase((MASTER, SLAVE), _LOADS, contact_models=False)
# the same for a single run, the devices' rows in registers (None with a plug-in hand)
PHYSICS_LINEAR_ONE = single_lane_physics((MASTER, SLAVE), _LOADS) or PHYSICS_LINEAR

# rows of the ring buffer shared by both channels
RING_I_C, RING_X_S, RING_V_S, RING_F_S = 0, 1, 2, 3
N_RING = 4
# what each direction carries, per axis: the state rows sent and where the receiver holds them
MEAS_SEND_ROWS = (DEV_S_S.x_prev, DEV_S_S.v_prev, DEV_S_S.f_hat)
MEAS_RECV_ROWS = (X_D, V_D, F_D)
CTRL_SEND_ROWS = (CTRL_S.i_c,)
CTRL_RECV_ROWS = (I_RX,)

SIGNALS = (
    "x_m", "x_s", "v_m", "v_s",
    "x_m_enc", "x_s_enc", "v_m_hat", "v_s_hat", "d_m_hat", "d_s_hat",
    "i_m", "i_s", "a_m_ref", "a_s_ref", "x_int",
    "x_hat", "v_hat", "tau_nw_hat", "x_d", "v_d", "i_c", "i_rx", "age_meas", "age_ctrl",
    "f_m_hat", "f_s_hat", "f_s_delayed", "f_s_used", "k_hat", "x_virtual", "sigma", "u_smc",
    "k_env_hat", "d_env_hat", "n_env_hat",
    "f_op", "f_env",
)
# recorded only when some element runs an environment estimator (estimation.kind != 'thesis')
ESTIMATOR_SIGNALS = ("k_env_hat", "d_env_hat", "n_env_hat")
RECORD_ROWS = np.array([
    X_M, X_S, V_M, V_S,
    DEV_M_S.x_prev, DEV_S_S.x_prev, DEV_M_S.v_prev, DEV_S_S.v_prev,
    DEV_M_S.d_hat, DEV_S_S.d_hat, DEV_M_S.i_prev, DEV_S_S.i_prev,
    A_M_REF, A_S_REF, X_INT,
    CTRL_S.x_hat, CTRL_S.v_hat, CTRL_S.tau_nw, X_D, V_D, CTRL_S.i_c, I_RX, AGE_MEAS, AGE_CTRL,
    DEV_M_S.f_hat, DEV_S_S.f_hat, F_D, F_USED,
    ADAPT_S.stiffness, SMC_S.x_v, SMC_S.sigma, U_SMC,
    ENV_S.k_env, ENV_S.d_env, ENV_S.n_env,
    F_OP_SUM, F_ENV_SUM,
], dtype=np.int64)

HEALTH_SIGNALS = ("x_m", "x_s", "v_m", "v_s", "x_hat", "v_hat", "d_m_hat", "d_s_hat", "tau_nw_hat")
_HEALTH_ROWS = (X_M, X_S, V_M, V_S, CTRL_S.x_hat, CTRL_S.v_hat, DEV_M_S.d_hat, DEV_S_S.d_hat,
                CTRL_S.tau_nw)
_HEALTH_KINDS = (POSITION, POSITION, VELOCITY, VELOCITY, POSITION, VELOCITY, FINITE, FINITE, FINITE)


def _master_step(estimators: bool):
    """``master_step`` with the environment estimators (``estimators``) or without them.

    Without: the step of batches that run none (``estimation.kind = 'thesis'``
    everywhere), compiled without their code (``estimators`` is a constant of the
    closure, so numba drops the branch before compiling it); with them it skips
    them at run time in a chunk that runs none, so both give the same bits there.
    """

    @njit(inline="always")
    def master_step(p, s, lanes, gain):
        """4, the master's sample after sensing and receiving: stiffness, controller, actuation.

        On the rows of the measurement received this sample (``X_D``, ``V_D``,
        ``F_D``; ``MEAS_NEW`` = 1 when it is a new packet): the stiffness estimate
        ``K̂`` from the pair (x_d, f_d) of one slave instant, once per packet
        (``stiffness_update``); the network DOB and the PD of eq 65 giving the control
        current ``i_c`` to send (``network_master_step``, row ``CTRL_SEND_ROWS``); the
        master's own actuation: its reference tracking, or, moved by the hand, no
        current or the local force loop (eqs 77-79) with the delayed or the estimated
        force. ``gain`` scales the current applied (1 in simulation; the real-time soft
        start and waiting ramp it, and the DOB sees the current applied). One lane loop
        per phase: smaller loop bodies vectorise (the simulator and the real-time master
        call this same function, on ``lanes`` columns).
        """
        for i in range(lanes):
            stiffness_update(p, ADAPT_P.start, s, ADAPT_S.start, i, s[X_D, i], s[F_D, i],
                             s[MEAS_NEW, i] > 0.5)
        for i in range(lanes):
            network_master_step(p, CTRL_P.start, s, CTRL_S.start, i, s[DEV_M_S.x_prev, i],
                                s[DEV_M_S.v_prev, i], s[X_D, i], s[V_D, i])
        # a plug-in controller's master law (selected per element; nothing in this world)
        _PLUGIN_MASTER(p, s, lanes)
        if estimators:
            if uses_estimator(p, ENV_P.start, lanes):
                # the environment estimators (a chunk where no element runs one skips their logarithms)
                for i in range(lanes):
                    environment_estimate_update(p, ENV_P.start, s, ENV_S.start, i, s[X_D, i],
                                                s[V_D, i], s[F_D, i], s[MEAS_NEW, i] > 0.5)
                    s[F_MODEL, i] = estimated_force(p, ENV_P.start, s, ENV_S.start, i,
                                                    s[CTRL_S.x_hat, i], s[CTRL_S.v_hat, i])
        for i in range(lanes):
            x_m_enc = s[DEV_M_S.x_prev, i]
            v_m_hat = s[DEV_M_S.v_prev, i]
            hand_mode = p[DRIVE_P.mode_hand, i] > 0.5
            a_m = master_reference_acceleration(p, DRIVE_P.start, i, s[X_INT, i], s[V_INT, i],
                                                x_m_enc, v_m_hat)
            # eq 79: K̂ max(0, x̂_s - x_w) of the thesis's K̂, or the estimated model's force
            f_thesis = s[ADAPT_S.stiffness, i] * deformation(s[CTRL_S.x_hat, i], p[FORCE_P.wall, i])
            f_est = f_thesis if p[ENV_P.kind, i] == KIND_THESIS else s[F_MODEL, i]
            a_f, f_used = master_force_acceleration_with(
                p, FORCE_P.start, s, FORCE_S.start, i, s[DEV_M_S.f_hat, i], s[F_D, i], f_est)
            force_on = p[FORCE_P.mode, i] > 0.5
            s[F_USED, i] = f_used
            a_m = (a_f if force_on else 0.0) if hand_mode else a_m
            s[DEV_M_S.i_prev, i] = device_actuate(p, DEV_M_P.start, s, DEV_M_S.start, i, a_m) * gain
            if hand_mode and not force_on:
                # an unpowered handle: no current, and its DOB sees none
                s[DEV_M_S.i_prev, i] = 0.0
            s[A_M_REF, i] = a_m

    return master_step


# the master's step: the real-time master and the whole loop; and without the estimators
master_step = _master_step(True)
_master_step_without_estimators = _master_step(False)


@njit(inline="always", cache=True)
def slave_step(p, s, lanes, gain):
    """6, the slave's sample after sensing and receiving ``I_RX``: its law, compensation, actuation.

    ``b (i_rx - K_P x_s - K_D v_s)`` (eq 63) plus the model-following compensation
    ``u`` (§3.1.4; 0 when disabled) through its DOB, which sees the total current
    applied (``gain`` as in :func:`master_step`); the virtual slave runs the same
    law on its own state with the compensation actually applied.
    """
    for i in range(lanes):
        x_s_enc = s[DEV_S_S.x_prev, i]
        v_s_hat = s[DEV_S_S.v_prev, i]
        i_rx = s[I_RX, i]
        a_s = _PLUGIN_SLAVE(p, i, i_rx, x_s_enc, v_s_hat,
                            slave_acceleration(p, CTRL_P.start, i, i_rx, x_s_enc, v_s_hat))
        u_s, _sigma, _dx = model_following_update(p, SMC_P.start, s, SMC_S.start, i, x_s_enc, v_s_hat)
        i_s = device_actuate(p, DEV_S_P.start, s, DEV_S_S.start, i, a_s + p[SMC_P.b, i] * u_s) * gain
        s[DEV_S_S.i_prev, i] = i_s
        u_applied = i_s - (p[DEV_S_P.mn, i] * a_s
                           + s[DEV_S_S.d_hat, i]) / p[DEV_S_P.kn, i]
        u_applied = u_applied if p[SMC_P.enabled, i] > 0.5 else 0.0
        # the virtual slave runs the slave's own law on its own state, same input i_rx
        a_v = _PLUGIN_SLAVE(p, i, i_rx, s[SMC_S.x_v, i], s[SMC_S.v_v, i],
                            slave_acceleration(p, CTRL_P.start, i, i_rx, s[SMC_S.x_v, i],
                                               s[SMC_S.v_v, i]))
        model_following_commit(s, SMC_S.start, i, a_v, u_applied)
        s[U_SMC, i] = u_applied
        s[A_S_REF, i] = a_s


def _make_head(master_step):
    """``_head`` of the loop whose master runs ``master_step`` (with or without the estimators)."""

    @njit(inline="always")
    def head(p, s, work, k, lanes, period_s):
        """Phases 1-6 of sample ``k`` (the rest: :mod:`bilateral.sim.sample`)."""
        r, plan_meas, plan_ctrl, intent_x, intent_v, src, col, with_fobs = work
        # 1: operator intent / master reference at t_k
        copy_intent(s, lanes, intent_x, intent_v, src, k, X_INT, V_INT)
        # 2: sensing on both devices (the functional observer only in chunks that use it)
        SENSE(p, s, lanes, with_fobs)
        for i in range(lanes):
            # 3: channel: the slave sends its measurement (x_s_enc and f_s_hat: one slave instant)
            channel_send(r, RING_X_S, i, k, s[MEAS_SEND_ROWS[0], i])
            channel_send(r, RING_V_S, i, k, s[MEAS_SEND_ROWS[1], i])
            channel_send(r, RING_F_S, i, k, s[MEAS_SEND_ROWS[2], i])
        for i in range(lanes):
            # 3: the master receives the newest measurement
            seq = plan_meas[col[i], k]
            held = s[MEAS_SEQ, i]
            _, x_d = channel_receive(r, RING_X_S, i, seq, held, s[X_D, i])
            seq_m, v_d = channel_receive(r, RING_V_S, i, seq, held, s[V_D, i])
            _, f_d = channel_receive(r, RING_F_S, i, seq, held, s[F_D, i])
            s[MEAS_NEW, i] = 1.0 if seq_m > held else 0.0
            s[MEAS_SEQ, i] = seq_m
            s[X_D, i] = x_d
            s[V_D, i] = v_d
            s[F_D, i] = f_d
            s[AGE_MEAS, i] = (k - seq_m) * period_s if seq_m >= 0.0 else np.nan
        # 4: the master's step (stiffness, controller, its actuation)
        master_step(p, s, lanes, 1.0)
        for i in range(lanes):
            # 5: channel: the control current sent; the slave receives the newest (none before the first)
            channel_send(r, RING_I_C, i, k, s[CTRL_SEND_ROWS[0], i])
            seq_c, i_rx = channel_receive(r, RING_I_C, i, plan_ctrl[col[i], k], s[CTRL_SEQ, i],
                                          s[I_RX, i])
            s[CTRL_SEQ, i] = seq_c
            s[I_RX, i] = i_rx
            s[AGE_CTRL, i] = (k - seq_c) * period_s if seq_c >= 0.0 else np.nan
            s[F_OP_SUM, i] = 0.0
            s[F_ENV_SUM, i] = 0.0
        # 6: the slave's step (its law, the model-following compensation, its actuation)
        slave_step(p, s, lanes, 1.0)

    return head


_head = _make_head(master_step)
_head_without_estimators = _make_head(_master_step_without_estimators)


# samples k_start <= k < k_end of elements lo .. lo + width - 1: _head, then the record,
# the physics, the sub-step means, health and the write-back as every world (sim/sample.py).
# inputs = (ring, plan_meas, plan_ctrl, intent_x, intent_v, intent_row):
#   ring (N_RING, L, B): payloads in flight, slot k % L for packet k; the chunk works on
#     its own copy and writes it back (sim/sample.py: channel_prepare, ring_back);
#   plan_meas, plan_ctrl (B, T), int32: the newest sequence number arrived by each tick at
#     the master (measurement) and at the slave (control); -1 before the first arrival;
#   intent_x, intent_v (R, T) and intent_row (B,): the distinct intended motions (the
#     master reference or the hand's intent).
_run_chunk = chunk_runner(channel_prepare(USES_FOBS), _head, PHYSICS, (), (F_OP_SUM, F_ENV_SUM),
                          _HEALTH_ROWS, _HEALTH_KINDS, ring_back)
# the loop of batches with linear walls and no environment estimator (the same bits for them)
_run_chunk_linear = chunk_runner(channel_prepare(USES_FOBS), _head_without_estimators, PHYSICS_LINEAR,
                                 (), (F_OP_SUM, F_ENV_SUM), _HEALTH_ROWS, _HEALTH_KINDS, ring_back)
_run_chunk_linear_one = chunk_runner(channel_prepare(USES_FOBS), _head_without_estimators, PHYSICS_LINEAR_ONE,
                                 (), (F_OP_SUM, F_ENV_SUM), _HEALTH_ROWS, _HEALTH_KINDS, ring_back)


# cold compile of one path (single-run or batched), s, measured by bench/compile_times.py
# (about 6-7 s; B = 1000 about 7.6 s with the compiled delivery plans: bench/README.md)
COMPILE_S = 8


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _run_chunk(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _run_chunk(P, S, inputs, cfg, status, b, 1, 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk_linear(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _run_chunk_linear(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_linear(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _run_chunk_linear_one(P, S, inputs, cfg, status, b, 1, 1)


# the network loop (tasks and record as in bilateral.sim.loop), and its linear-walls variant
LOOP = LoopSpec(SIGNALS, RECORD_ROWS, HEALTH_SIGNALS, _HEALTH_KINDS, _vector_chunk, _one_lane,
                world="network", compile_s=COMPILE_S)
LOOP_LINEAR = replace(LOOP, vector_tasks=_vector_chunk_linear, one_lane_tasks=_one_lane_linear,
                      variant="linear walls, no environment estimator")


def loop_for(scenarios) -> LoopSpec:
    """:data:`LOOP_LINEAR` for a batch of linear walls and the thesis's K̂ only, else :data:`LOOP`."""
    plain = linear_walls_only(scenarios) and all(sc.estimation.kind == "thesis" for sc in scenarios)
    return LOOP_LINEAR if plain else LOOP

# the two sides in real time (bilateral.realtime): the master runs from the first tick (until
# the first measurement it uses the assumed slave position held in X_D), the slave once
# control data arrived; the real network takes the ring buffer's place
_TRUE_M, _TRUE_S = plant_sides(PHYSICS_ROWS)
# each side's simulated device steps its half of the physics phase: the shared halves, or
# with a plug-in's hand or wall law the phase built for that device (sim/plant_halves.py)
_PLANT_M, _PLANT_S = plant_halves((MASTER, SLAVE), _LOADS)


@njit(cache=True)
def _rt_advance_m(master, p, s, rows, n_sub, dt, intent_x, intent_v, k0, k1, current, f_ext):
    """Ticks ``k0 .. k1 - 1`` of the master's simulated device whose half has a plug-in's law
    (``SideSteps.advance``; cached with this file, a variant's with its own copy)."""
    advance_half(_PLANT_M, master, p, s, rows, n_sub, dt, intent_x, intent_v, k0, k1, current, f_ext)


@njit(cache=True)
def _rt_advance_s(master, p, s, rows, n_sub, dt, intent_x, intent_v, k0, k1, current, f_ext):
    """The slave's, as :func:`_rt_advance_m`."""
    advance_half(_PLANT_S, master, p, s, rows, n_sub, dt, intent_x, intent_v, k0, k1, current, f_ext)


@njit(cache=True)
def _rt_master_step(p, s, lanes, gain):
    """:func:`master_step` as the real-time master calls it, once a tick: an entry of its own so
    that it is cached with this file (``master_step`` is a closure, which numba cannot cache;
    compiled per process it cost each master about 5 s of start-up)."""
    master_step(p, s, lanes, gain)


# each side is named by its device in the roster (the key, the role on the wire, its log)
_NAME_M, _NAME_S = MASTER.device.name, SLAVE.device.name
RT_SIDES = {
    _NAME_M: SideSteps(_NAME_M, DEV_M_P, DEV_M_S, _rt_master_step, CTRL_SEND_ROWS, MEAS_RECV_ROWS,
                        MEAS_NEW, A_M_REF, (X_INT, V_INT), _PLANT_M, PHYSICS_ROWS,
                        _TRUE_M, needs_peer=False, operator=True, advance=_rt_advance_m,
                        signals=("x_hat", "v_hat", "tau_nw_hat", "i_c", "x_d", "v_d",
                                 "f_s_delayed", "f_s_used", "k_hat"),
                        age_signal="age_meas"),
    _NAME_S: SideSteps(_NAME_S, DEV_S_P, DEV_S_S, slave_step, MEAS_SEND_ROWS, CTRL_RECV_ROWS, -1,
                       A_S_REF, (), _PLANT_S, PHYSICS_ROWS, _TRUE_S, operator=False, advance=_rt_advance_s,
                       signals=("i_rx", "x_virtual", "sigma", "u_smc"), age_signal="age_ctrl"),
}


# -- packing a batch of scenarios into P, S, the channels and the intents; the world's runner --

def _param_column(sc) -> np.ndarray:
    """All kernel parameters of one scenario, in the row layout ``P_LAYOUT``."""
    period = sc.sim.period_s
    hand = sc.master_drive.mode == "hand"
    op = sc.operator
    col = np.zeros(N_P)
    pack_devices(col, sc, (MASTER, SLAVE),
                              op.hand_mass_kg if hand else 0.0)
    col[span(CTRL_P)] = network_position.pack_network_position(sc.controller, sc.estimators, period)
    col[span(DRIVE_P)] = master_drive.pack_master_drive(sc.master_drive)
    # the hand is attached only when it moves the master; a reference drives it otherwise
    col[span(OPER_P)] = ((op.hand_mass_kg, op.hand_stiffness_n_per_m,
                          op.hand_damping_n_s_per_m) if hand else (0.0, 0.0, 0.0))
    env = sc.environment
    col[span(WALL_P)] = assembly.wall_rows(network_building.builtin_wall(env))
    if op.intent == "force-file" and not hand:
        # a reference-driven master takes x_int as a position: a force has no meaning there
        raise ConfigError("operator.intent", "'force-file' needs a handle moved by the hand",
                          "another intent with master_drive.mode = 'reference'; or "
                          "master_drive.mode = 'hand'")
    # force under delay: the master knows where the environment is (§3.2.2)
    if sc.force.feedback != "none" and not hand:
        raise ConfigError("force.feedback", f"{sc.force.feedback!r} needs a handle moved by the hand",
                          "'none' with master_drive.mode = 'reference'; or master_drive.mode = 'hand'")
    col[span(SMC_P)] = smc.pack_model_following(sc.compensation, sc.estimators, period)
    col[span(FORCE_P)] = force_delay.pack_force_feedback(
        sc.force, sc.estimators.nominal_mass_kg, env.position_m, period)
    col[span(ADAPT_P)] = force_delay.pack_stiffness_adaptation(
        sc.adaptation, period, env.position_m + sc.force.wall_position_error_m)
    col[span(ENV_P)] = environment_estimation.pack_environment_estimation(
        sc.estimation, period, env.position_m + sc.force.wall_position_error_m,
        sc.estimators.rfob_cutoff_rad_s)
    # the plug-ins' codes and bands (plugins/network_building.py; none in this world)
    network_building.pack(col, sc, PLUGIN_P, WALL_P.model, hand)
    return col


def assemble_network(scenarios: list) -> dict[str, Any]:
    """Parameters, initial state, delivery plans, ring buffer and intents of a batch."""
    assembly.check_structural(scenarios)
    first = scenarios[0]
    t = sample_times(first.sim)
    n_samples = t.shape[0]
    batch = len(scenarios)
    P = assembly.shared_columns(scenarios, _param_column)
    S = np.zeros((N_S, batch))
    init_devices(S, P, scenarios, (MASTER, SLAVE))
    # until the first measurement arrives the master holds its assumption about the slave
    S[X_D] = [sc.controller.assumed_slave_initial_position_m for sc in scenarios]
    S[CTRL_S.x_hat] = S[X_D]
    S[MEAS_SEQ] = -1.0
    S[CTRL_SEQ] = -1.0
    S[AGE_MEAS] = np.nan
    S[AGE_CTRL] = np.nan
    S[span(SMC_S)] = smc.initial_model_following_state(S[X_S])
    S[span(ADAPT_S)] = assembly.section_columns(scenarios, "adaptation",
                                                force_delay.initial_stiffness_state)
    S[span(ENV_S)] = assembly.section_columns(scenarios, "estimation",
                                              environment_estimation.initial_environment_state)

    return {"P": P, "S": S, **assembly.channel_inputs(scenarios, n_samples, N_RING),
            **assembly.distinct_intents(scenarios, t), "t": t}


def simulate_network(scenarios: list, progress: bool = False, signals=None) -> Trajectory:
    """Run a batch of ``network``-world scenarios; see :func:`bilateral.sim.simulate.simulate`."""
    first = scenarios[0]
    if not signals and all(sc.estimation.kind == "thesis" for sc in scenarios):
        signals = [n for n in SIGNALS if n not in ESTIMATOR_SIGNALS]
    names, rows = select_signals(SIGNALS, RECORD_ROWS, signals)
    n_samples, n_rec = record_counts(first.sim)
    check_memory(assembly.channel_world_estimate(scenarios, len(rows), n_rec, n_samples, N_P, N_S,
                                                 N_RING))
    a = assemble_network(scenarios)
    inputs = (a["ring"], a["plan_meas"], a["plan_ctrl"], a["intent_x"], a["intent_v"], a["intent_row"])
    return run_loop(loop_for(scenarios), a["P"], a["S"], inputs, a["t"], scenarios, progress,
                    record=(names, rows))
