"""The ``teleop`` world: the field's schemes (pp, pf, 4ch, wave, tdpa) over the network's channels.

This file is the whole world: its scenario sections (:data:`SECTIONS`: those of the
``network`` world's devices, operator, environment and channels, with the field's
schemes as ``[controller]``, :class:`~bilateral.controllers.teleop.params.TeleopParams`;
the master is always the handle held by the operator's hand) and their check
(:func:`check_teleop`), its row layouts, its sample as step functions, the compiled
entries and :data:`LOOP`, the packing of a batch (:func:`assemble_teleop`) and its
runner :func:`simulate_teleop`.

A sample is the update map ``x[k+1] = f(k, x[k], u[k])``: ``x`` the columns of
``S`` and the ring buffer, ``u`` the intent and the delivery plans. Sample ``k``
(time ``t_k = k T``), in the order operator -> master -> controller -> channel ->
slave -> environment::

     1. operator    the intended motion x_int[k], v_int[k] (generated beforehand)
     2. sensing     encoder, velocity, DOB, RFOB on both devices (SENSE, sim/phases.py);
                    the accelerations a = (v[k] - v[k-1]) / T and the measured forces
                    f_h (operator on master), f_e (slave on environment): the RFOBs, or
                    the true forces' means over the previous sample (ideal sensors)
     3. send back   slave packet k: x_s, v_s, a_s, f_e, its wave v_s and E_in,s
                    (the last two computed at k - 1: the slave's wave output needs its input)
     4. recv back   the master holds the newest slave packet arrived by t_k
     5. master      the scheme's master law, wave u_m, passivity observer/controller
                    (master_step)
     6. send fwd    master packet k: x_m, v_m, a_m, f_h, u_m, E_in,m
     7. recv fwd    the slave holds the newest master packet arrived by t_k
     8. slave       the scheme's slave law, wave v_s, passivity observer/controller
                    (slave_step)
     9. actuation   force -> current on both devices (actuate): f / K_n, plus with the DOB
                    on (d_hat - f_react) / K_n (the disturbance compensated with the
                    external force, as measured, re-injected), clipped at the drive limit
    10. record      the signals at t_k
    11. physics     n_sub sub-steps of hand + master and slave + wall (currents held)
    12. health      stop if a state or a command is non-finite or runs away

Why this order: each device reads only its own rows, so sensing both first
changes nothing and vectorises; the slave's packet is sent before the master
receives and the master's before the slave receives, so with both delays zero
the loop is the delay-free loop of the same scheme (the slave's wave and energy
rows then lag one sample: its wave output needs its input); the forces are
actuated after both laws, recorded before the physics moves the state, and the
true forces' sample means are kept after it for the ideal sensors of the next
sample. Every scheme's law is computed
and the element's ``controller.scheme`` selects one (selects vectorise; a
compare of all schemes is one batch). Layout as in :mod:`bilateral.worlds.network`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numba import njit

from ..controllers.teleop import params as tp
from ..controllers.teleop import predictors
from ..controllers.teleop.params import TeleopParams, check_scheme_fields, pack_teleop
from ..controllers.teleop.scheme import SCHEME_STATE_ROWS, select_law, select_passivity
from ..controllers.teleop.tdpa import passivity_step
from ..controllers.teleop.wave import wave_filter
from ..devices import device_force_actuate, device_known_friction
from ..errors import ConfigError
from ..layout import Layout, span
from ..network.channel import channel_receive, channel_send
from ..network.delay import DelayParams
from ..plugins import building, network_building
from ..plugins import kinds as plugin_kinds
from ..plugins import registry as plugin_registry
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
from ..sim.checks import check_bilateral_integrator
from ..sim.loop import LoopSpec, linear_walls_only, run_loop
from ..sim.params import TWO_DEVICE_SECTIONS
from ..sim.phases import Hand, Wall, physics_phase, sense_phase, uses_functional_observer
from ..sim.plant_halves import advance_half, plant_halves
from ..sim.recording import check_memory, record_counts, sample_times, select_signals
from ..sim.roster import NETWORK_PAIR, init_devices, pack_devices
from ..sim.sample import channel_prepare, chunk_runner, ring_back
from ..sim.single_lane import single_lane_physics
from ..sim.trajectory import UNITS, Trajectory
from .network import NetworkOperatorParams, SlaveWallParams

# units of the signals this world adds (csv headers, mat files)
UNITS.update({name: UNITS.get(name, unit) for name, unit in (
    ("f_h_meas", "N"), ("f_e_meas", "N"), ("a_m_hat", "m/s^2"), ("a_s_hat", "m/s^2"),
    ("f_m_cmd", "N"), ("f_s_cmd", "N"), ("x_s_rx", "m"),
    ("x_m_rx", "m"), ("x_sd", "m"), ("wave_u_m", "sqrt(W)"), ("wave_v_s", "sqrt(W)"),
    ("po_master_j", "J"), ("po_slave_j", "J"), ("pc_damping_m", "N s/m"), ("pc_damping_s", "N s/m"))})

SECTIONS: dict[str, type] = {
    **TWO_DEVICE_SECTIONS,
    "controller": TeleopParams,
    # the links' delay channels (sim/roster.py: NETWORK_PAIR): master -> slave, slave -> master
    **dict.fromkeys(NETWORK_PAIR.channels, DelayParams),
    # the hand's and the wall's force laws: the built-in ones or plug-ins (plugins/kinds.py)
    "operator": NetworkOperatorParams,
    "environment": SlaveWallParams,
}
# a loaded plug-in scheme's own section (plugins/registry.py), an environment law's or an
# operator model's (plugins/kinds.py)
plugin_registry.attach_sections(SECTIONS)
plugin_kinds.attach_sections(SECTIONS)


def check_teleop(sc) -> None:
    """The integrator limits of the two-device worlds, and no field of another scheme."""
    check_bilateral_integrator(sc)
    check_scheme_fields(sc.controller)


# parameter layout: the two-device prefix (blocks.py), the scheme's controller, hand, wall
P_LAYOUT = Layout("teleop parameters")
S_LAYOUT = Layout("teleop state")
# the devices (sim/roster.py): true motors and devices in P, true motion and devices in S
MASTER, SLAVE = NETWORK_PAIR.place(P_LAYOUT, S_LAYOUT)
MOTOR_M_P, MOTOR_S_P, DEV_M_P, DEV_S_P = MASTER.motor, SLAVE.motor, MASTER.dev_p, SLAVE.dev_p
CTRL_P = P_LAYOUT.add("ctrl", tp.PARAMS)
OPER_P = P_LAYOUT.add("oper", OPERATOR)
WALL_P = P_LAYOUT.add("wall", WALL)
# plug-in schemes (bilateral.plugins): a band each and their records, only in a variant of this
# module built for them (plugins/teleop_world.py); empty here, so this world is unchanged
PLUGINS, PLUGIN_P, PLUGIN_RECORDS = building.teleop_plugins(P_LAYOUT)
# environment laws and operator models (plugins/kinds.py): a selection band and a band each,
# again only in a variant (plugins/network_building.py, as the network world's)
KIND_P = network_building.parameter_bands(P_LAYOUT, building.kind_plugins(), "kind")
N_P = P_LAYOUT.size

# state layout: true motion, devices
TRUE, DEV_M_S, DEV_S_S = S_LAYOUT.bands["true"], MASTER.dev_s, SLAVE.dev_s
X_M, V_M, X_S, V_S = TRUE.x_m, TRUE.v_m, TRUE.x_s, TRUE.v_s
# receivers: held sequence number, payload (x, v, a, f, wave, E_in), age; B: at the master
# (the payload rows in this order: _receive fills them as one run)
SEQ_B, XB, VB, AB, FB, WB, EB, AGE_B = S_LAYOUT.scalars(
    "receiver_b", "seq_b", "xb", "vb", "ab", "fb", "wb", "eb", "age_b")
SEQ_F, XF, VF, AF, FF, WF, EF, AGE_F = S_LAYOUT.scalars(
    "receiver_f", "seq_f", "xf", "vf", "af", "ff", "wf", "ef", "age_f")
# wave filters and the slave's wave reference, the waves sent
WB_FILT, WF_FILT, X_SD, V_SD, WAVE_S_OUT, WAVE_M_OUT = S_LAYOUT.scalars(
    "wave", "wb_filt", "wf_filt", "x_sd", "v_sd", "wave_s_out", "wave_m_out")
# passivity observers/controllers of both sides
EI_M, EO_M, W_M, ALPHA_M, EI_S, EO_S, W_S, ALPHA_S = S_LAYOUT.scalars(
    "passivity", "ei_m", "eo_m", "w_m", "alpha_m", "ei_s", "eo_s", "w_s", "alpha_s")
# measured forces and accelerations, previous velocities, the commands
F_H, F_E, A_M, A_S, V_M_OLD, V_S_OLD, F_M_CMD, F_S_CMD = S_LAYOUT.scalars(
    "measured", "f_h", "f_e", "a_m", "a_s", "v_m_old", "v_s_old", "f_m_cmd", "f_s_cmd")
F_OP_PREV, F_ENV_PREV, X_INT, V_INT, F_OP_SUM, F_ENV_SUM = S_LAYOUT.scalars(
    "sample", "f_op_prev", "f_env_prev", "x_int", "v_int", "f_op_sum", "f_env_sum")
# real time only: the slave's wave and E_in as its packet k carries them (those of k - 1: the
# simulator's sample sends before the slave's law, the real-time side packs after its step);
# each side's acceleration reference (the schemes command forces: only the real-time safe
# state's hold sets one, m/s^2)
WAVE_S_TX, EI_S_TX, A_REF_M, A_REF_S = S_LAYOUT.scalars(
    "realtime", "wave_s_tx", "ei_s_tx", "a_ref_m", "a_ref_s")
# the master's slave model, its delay line's output and MMT's wall model (controllers/teleop/
# predictors.py): the first row is the master laws' ``st``
PRED_S = S_LAYOUT.add("pred", predictors.STATE)
N_S = S_LAYOUT.size

# the sensing phase of both devices, and whether a chunk runs the functional observer
SENSE = sense_phase((MASTER, SLAVE), looped=True)
USES_FOBS = uses_functional_observer((MASTER, SLAVE))
PHYSICS_ROWS = physics_rows(MOTOR_M_P, OPER_P, MOTOR_S_P, WALL_P, TRUE, DEV_M_S, DEV_S_S,
                            X_INT, V_INT, F_OP_SUM, F_ENV_SUM)
# the physics phase: the hand on the master, the wall on the slave, currents held; a plug-in
# hand's or wall's law selected per element (none here: the laws are empty)
KIND_HOOKS = network_building.hooks(KIND_P, WALL_P.model, {})
_LOADS = (Hand(OPER_P.start, X_INT, V_INT, F_OP_SUM, KIND_HOOKS.hand_laws),
          Wall(WALL_P.start, F_ENV_SUM, KIND_HOOKS.wall_laws))
PHYSICS = physics_phase((MASTER, SLAVE), _LOADS)
# without the non-linear contact models (the loop of batches of linear walls: LOOP_LINEAR)
PHYSICS_LINEAR = physics_phase((MASTER, SLAVE), _LOADS, contact_models=False)
# the same for a single run, the devices' rows in registers (None with a plug-in hand)
PHYSICS_LINEAR_ONE = single_lane_physics((MASTER, SLAVE), _LOADS) or PHYSICS_LINEAR

# ring rows: forward (master -> slave) then backward, each x, v, a, f, wave, E_in; then the
# master's local delay line of its slave model (x̂, v̂: the Smith predictor's x̂[k - N̂])
RF0, RB0, RL0 = 0, 6, 12
N_RING = 12 + predictors.N_LINE

SIGNALS = (
    "x_m", "x_s", "v_m", "v_s", "x_m_enc", "x_s_enc", "v_m_hat", "v_s_hat", "i_m", "i_s", "x_int",
    "f_h_meas", "f_e_meas", "a_m_hat", "a_s_hat", "f_m_cmd", "f_s_cmd", "x_s_rx", "x_m_rx",
    "age_meas", "age_ctrl",
    "x_sd", "wave_u_m", "wave_v_s", "po_master_j", "po_slave_j", "pc_damping_m", "pc_damping_s",
    "f_op", "f_env",
)
RECORD_ROWS = np.array([
    X_M, X_S, V_M, V_S, DEV_M_S.x_prev, DEV_S_S.x_prev,
    DEV_M_S.v_prev, DEV_S_S.v_prev,
    DEV_M_S.i_prev, DEV_S_S.i_prev, X_INT,
    F_H, F_E, A_M, A_S, F_M_CMD, F_S_CMD, XB, XF, AGE_B, AGE_F,
    X_SD, WAVE_M_OUT, WAVE_S_OUT, W_M, W_S, ALPHA_M, ALPHA_S,
    F_OP_SUM, F_ENV_SUM,
], dtype=np.int64)
HEALTH_SIGNALS = ("x_m", "x_s", "v_m", "v_s", "f_m_cmd", "f_s_cmd", "po_master_j", "po_slave_j")
_HEALTH_ROWS = (X_M, X_S, V_M, V_S, F_M_CMD, F_S_CMD, W_M, W_S)
_HEALTH_KINDS = (POSITION, POSITION, VELOCITY, VELOCITY, FINITE, FINITE, FINITE, FINITE)


@njit(inline="always", cache=True)
def measure_master(p, s, i):
    """Step 2b on the master: its acceleration and the measured hand force ``f_h``."""
    v_m = s[DEV_M_S.v_prev, i]
    s[A_M, i] = (v_m - s[V_M_OLD, i]) / p[CTRL_P.period, i]
    s[V_M_OLD, i] = v_m
    # the master's RFOB sees the hand's push as a reaction -f_h
    s[F_H, i] = s[F_OP_PREV, i] if p[CTRL_P.ideal_force, i] > 0.5 else -s[DEV_M_S.f_hat, i]


@njit(inline="always", cache=True)
def measure_slave(p, s, i):
    """Step 2b on the slave: its acceleration and the measured environment force ``f_e``."""
    v_s = s[DEV_S_S.v_prev, i]
    s[A_S, i] = (v_s - s[V_S_OLD, i]) / p[CTRL_P.period, i]
    s[V_S_OLD, i] = v_s
    s[F_E, i] = s[F_ENV_PREV, i] if p[CTRL_P.ideal_force, i] > 0.5 else s[DEV_S_S.f_hat, i]


@njit(inline="always", cache=True)
def measure(p, s, i):
    """Step 2b: accelerations and the measured forces ``f_h``, ``f_e`` of element ``i``.

    Each device's half reads only its own rows (the real-time sides call one each).
    """
    measure_master(p, s, i)
    measure_slave(p, s, i)


# the element's law on each side, selected from the schemes' records (controllers/teleop:
# every law runs and the element's is selected, so a batch of mixed schemes vectorises), and
# whether its passivity controllers act
RECORDS = tp.RECORDS + PLUGIN_RECORDS
MASTER_LAW = select_law(RECORDS, "master")
SLAVE_LAW = select_law(RECORDS, "slave")
PASSIVITY_ON = select_passivity(RECORDS)
# the slave law's own state rows (the wave reference), adjacent, as the records expect
assert V_SD == X_SD + 1 and SCHEME_STATE_ROWS == 2


@njit(inline="always", cache=True)
def master_step(p, s, i):
    """Step 5: the master law of the element's scheme, its wave and its passivity controller."""
    scheme = p[CTRL_P.scheme, i]
    v_m = s[DEV_M_S.v_prev, i]
    w_rx = wave_filter(p[CTRL_P.wave_pole, i], s[WB_FILT, i], s[WB, i])
    s[WB_FILT, i] = w_rx
    friction = (1.0 - p[CTRL_P.dob, i]) * device_known_friction(p, DEV_M_P.start, i, s[VB, i])
    f, u_m = MASTER_LAW(scheme, p, CTRL_P.start, s, i, PRED_S.start, s[DEV_M_S.x_prev, i], v_m, s[F_H, i],
                        s[XB, i], s[VB, i], s[AB, i], s[FB, i], w_rx, friction)
    on = p[CTRL_P.tdpa_on, i] if PASSIVITY_ON(scheme) else 0.0
    f, e_in, e_out, w, alpha = passivity_step(on, p[CTRL_P.period, i], s[EI_M, i], s[EO_M, i], s[EB, i],
                                              f, v_m)
    s[EI_M, i], s[EO_M, i], s[W_M, i], s[ALPHA_M, i] = e_in, e_out, w, alpha
    s[F_M_CMD, i] = f
    s[WAVE_M_OUT, i] = u_m


@njit(inline="always", cache=True)
def slave_step(p, s, i):
    """Step 8: the slave law of the element's scheme, its wave and its passivity controller."""
    scheme = p[CTRL_P.scheme, i]
    v_s = s[DEV_S_S.v_prev, i]
    u_rx = wave_filter(p[CTRL_P.wave_pole, i], s[WF_FILT, i], s[WF, i])
    s[WF_FILT, i] = u_rx
    friction = (1.0 - p[CTRL_P.dob, i]) * device_known_friction(p, DEV_S_P.start, i, s[VF, i])
    f, v_wave = SLAVE_LAW(scheme, p, CTRL_P.start, s, i, X_SD, s[DEV_S_S.x_prev, i], v_s, s[F_E, i],
                          s[XF, i], s[VF, i], s[AF, i], s[FF, i], u_rx, friction)
    on = p[CTRL_P.tdpa_on, i] if PASSIVITY_ON(scheme) else 0.0
    period = p[CTRL_P.period, i]
    f, e_in, e_out, w, alpha = passivity_step(on, period, s[EI_S, i], s[EO_S, i], s[EF, i], f, v_s)
    s[EI_S, i], s[EO_S, i], s[W_S, i], s[ALPHA_S, i] = e_in, e_out, w, alpha
    s[F_S_CMD, i] = f
    s[WAVE_S_OUT, i] = v_wave


@njit(inline="always", cache=True)
def actuate_master(p, s, i):
    """Step 9 on the master: its force command -> current (its external force as a
    reaction is -f_h)."""
    device_force_actuate(p, DEV_M_P.start, s, DEV_M_S.start, i, p[CTRL_P.dob, i], s[F_M_CMD, i],
                         -s[F_H, i])


@njit(inline="always", cache=True)
def actuate_slave(p, s, i):
    """Step 9 on the slave: its force command -> current (its external force is f_e)."""
    device_force_actuate(p, DEV_S_P.start, s, DEV_S_S.start, i, p[CTRL_P.dob, i], s[F_S_CMD, i],
                         s[F_E, i])


@njit(inline="always", cache=True)
def actuate(p, s, i):
    """Step 9: force commands -> currents on both devices."""
    actuate_master(p, s, i)
    actuate_slave(p, s, i)


@njit(inline="always", cache=True)
def _send(r, row0, i, k, s, rows):
    """Send packet ``k``: the state rows ``rows`` (x, v, a, f, wave, E_in) into the ring's rows
    ``row0 ..``; a run-time loop around one inlined ``channel_send`` (numba types one copy, not
    six; LLVM unrolls the six constant rows again)."""
    for j in range(6):
        channel_send(r, row0 + j, i, k, s[rows[j], i])


@njit(inline="always", cache=True)
def _receive(r, row0, i, k, seq, s, seq_row, first_row, age_row, period):
    """Hold the newest packet: rows ``first_row ..`` (x, v, a, f, wave, E_in), its age."""
    held = s[seq_row, i]
    new = held
    for j in range(6):
        new, value = channel_receive(r, row0 + j, i, seq, held, s[first_row + j, i])
        s[first_row + j, i] = value
    s[seq_row, i] = new
    s[age_row, i] = (k - new) * period if new >= 0.0 else np.nan


# what each packet of the simulator's sample carries (x, v, a, f, wave, E_in): the slave's wave
# and E_in as they stand before its law (step 3), the master's after its law (step 6)
_SLAVE_SENDS = (DEV_S_S.x_prev, DEV_S_S.v_prev, A_S, F_E, WAVE_S_OUT, EI_S)
_MASTER_SENDS = (DEV_M_S.x_prev, DEV_M_S.v_prev, A_M, F_H, WAVE_M_OUT, EI_M)


@njit(inline="always", cache=True)
def _head(p, s, work, k, lanes, period_s):
    """Phases 1-9 of sample ``k`` (the rest: :mod:`bilateral.sim.sample`)."""
    r, plan_meas, plan_ctrl, intent_x, intent_v, src, col, with_fobs = work
    copy_intent(s, lanes, intent_x, intent_v, src, k, X_INT, V_INT)
    SENSE(p, s, lanes, with_fobs)
    for i in range(lanes):
        measure(p, s, i)
        _send(r, RB0, i, k, s, _SLAVE_SENDS)
    for i in range(lanes):
        _receive(r, RB0, i, k, plan_meas[col[i], k], s, SEQ_B, XB, AGE_B, period_s)
    for i in range(lanes):
        predictors.predictor_step(r, RL0, k, p, CTRL_P.start, s, PRED_S.start, i, s[DEV_M_S.x_prev, i],
                                  s[DEV_M_S.v_prev, i], s[SEQ_B, i], s[XB, i], s[VB, i], s[FB, i])
        master_step(p, s, i)
        _send(r, RF0, i, k, s, _MASTER_SENDS)
    for i in range(lanes):
        _receive(r, RF0, i, k, plan_ctrl[col[i], k], s, SEQ_F, XF, AGE_F, period_s)
    for i in range(lanes):
        slave_step(p, s, i)
        actuate(p, s, i)
        s[F_OP_SUM, i] = 0.0
        s[F_ENV_SUM, i] = 0.0


def _make_physics(physics):
    """Step 11 over ``physics`` (:data:`PHYSICS` or :data:`PHYSICS_LINEAR`)."""

    @njit(inline="always")
    def step(p, s, lanes, n_sub, dt, rows):
        """11: hand + master and slave + wall (``rows``: ``PHYSICS_ROWS``), then the true forces'
        sample means, kept for the ideal sensors of the next sample."""
        physics(p, s, lanes, n_sub, dt, rows)
        for i in range(lanes):
            s[F_OP_PREV, i] = s[F_OP_SUM, i] / n_sub
            s[F_ENV_PREV, i] = s[F_ENV_SUM, i] / n_sub

    return step


_physics = _make_physics(PHYSICS)


# samples k_start <= k < k_end of elements lo .. lo + width - 1: _head, then 10-12 and the
# write-back as every world (sim/sample.py); inputs as in bilateral.worlds.network
# (plan_meas: slave -> master, plan_ctrl: master -> slave)
_run_chunk = chunk_runner(channel_prepare(USES_FOBS), _head, _physics, (), (F_OP_SUM, F_ENV_SUM),
                          _HEALTH_ROWS, _HEALTH_KINDS, ring_back)
_run_chunk_linear = chunk_runner(channel_prepare(USES_FOBS), _head, _make_physics(PHYSICS_LINEAR), (),
                                 (F_OP_SUM, F_ENV_SUM), _HEALTH_ROWS, _HEALTH_KINDS, ring_back)
_run_chunk_linear_one = chunk_runner(channel_prepare(USES_FOBS), _head, _make_physics(PHYSICS_LINEAR_ONE), (),
                                 (F_OP_SUM, F_ENV_SUM), _HEALTH_ROWS, _HEALTH_KINDS, ring_back)


# cold compile of one path (single-run or batched), s (measured on the 2-core machine:
# bench/README.md "Side compiles gone": best of three rounds 6.7 s single and 7.6 s batched
# of CPU, 8.7 s at B = 1000)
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


# the loop of batches whose walls are all linear (no contact models compiled; same bits)
@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk_linear(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _run_chunk_linear(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_linear(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _run_chunk_linear_one(P, S, inputs, cfg, status, b, 1, 1)


LOOP = LoopSpec(SIGNALS, RECORD_ROWS, HEALTH_SIGNALS, _HEALTH_KINDS, _vector_chunk, _one_lane,
                world="teleop", compile_s=COMPILE_S)
LOOP_LINEAR = replace(LOOP, vector_tasks=_vector_chunk_linear, one_lane_tasks=_one_lane_linear,
                      variant="linear walls")


def loop_for(scenarios) -> LoopSpec:
    """The loop a batch runs: :data:`LOOP_LINEAR` if every wall is linear, else :data:`LOOP`."""
    return LOOP_LINEAR if linear_walls_only(scenarios) else LOOP


# -- the two sides in real time (bilateral.realtime): each side's part of the sample, built of
# the functions _head calls; the real network takes the ring buffer's place, the real-time side
# fills the receiver's payload rows (its sequence and age rows are the simulator's), and the
# simulated devices run the two halves of the physics (11)

# what each direction carries, per axis (the ring's rows RF0.. / RB0..), and where the
# receiver holds it: x, v, a, f, wave, E_in
MASTER_SEND_ROWS = (DEV_M_S.x_prev, DEV_M_S.v_prev, A_M, F_H, WAVE_M_OUT, EI_M)
SLAVE_SEND_ROWS = (DEV_S_S.x_prev, DEV_S_S.v_prev, A_S, F_E, WAVE_S_TX, EI_S_TX)
MASTER_RECV_ROWS = (XB, VB, AB, FB, WB, EB)
SLAVE_RECV_ROWS = (XF, VF, AF, FF, WF, EF)


@njit(inline="always", cache=True)
def master_side_step(p, s, lanes, gain):
    """The master's sample after sensing and receiving the slave's packet into ``XB ..``: 2b, 5, 9.

    ``gain`` scales the current applied (the real-time soft start and waiting ramp
    it; the side then stores the current applied, which the DOB sees next tick).
    """
    for i in range(lanes):
        measure_master(p, s, i)
    for i in range(lanes):
        master_step(p, s, i)
        actuate_master(p, s, i)
        s[DEV_M_S.i_prev, i] *= gain


@njit(inline="always", cache=True)
def slave_side_step(p, s, lanes, gain):
    """The slave's sample after sensing and receiving the master's packet into ``XF ..``: 2b, 8, 9.

    Its packet (sent after this step) carries the wave and ``E_in`` of the
    previous sample, as in the simulator's step 3: they are kept in the ``*_TX``
    rows before the law moves them. ``gain`` as in :func:`master_side_step`.
    """
    for i in range(lanes):
        measure_slave(p, s, i)
        s[WAVE_S_TX, i] = s[WAVE_S_OUT, i]
        s[EI_S_TX, i] = s[EI_S, i]
    for i in range(lanes):
        slave_step(p, s, i)
        actuate_slave(p, s, i)
        s[DEV_S_S.i_prev, i] *= gain


# the master runs from the first tick, holding the slave at its start until the first packet
# (as the simulator's receiver: S[XB] = S[X_S]); the slave once the master's data arrived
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


_NAME_M, _NAME_S = MASTER.device.name, SLAVE.device.name
RT_SIDES = {
    _NAME_M: SideSteps(_NAME_M, DEV_M_P, DEV_M_S, master_side_step, MASTER_SEND_ROWS,
                       MASTER_RECV_ROWS, -1, A_REF_M, (), _PLANT_M, PHYSICS_ROWS, _TRUE_M,
                       needs_peer=False, operator=True, advance=_rt_advance_m,
                       signals=("f_h_meas", "a_m_hat", "f_m_cmd", "x_s_rx", "wave_u_m", "po_master_j",
                                "pc_damping_m"),
                       age_signal="age_meas"),
    _NAME_S: SideSteps(_NAME_S, DEV_S_P, DEV_S_S, slave_side_step, SLAVE_SEND_ROWS,
                       SLAVE_RECV_ROWS, -1, A_REF_S, (), _PLANT_S, PHYSICS_ROWS, _TRUE_S,
                       operator=False, advance=_rt_advance_s,
                       signals=("f_e_meas", "a_s_hat", "f_s_cmd", "x_m_rx", "x_sd", "wave_v_s",
                                "po_slave_j", "pc_damping_s"),
                       age_signal="age_ctrl"),
}


def check_realtime(sc) -> None:
    """What a real-time side cannot do: read the true forces (``force_source = 'ideal'``).

    The ideal sensors read the simulator's true forces of the previous sample; a real
    side has no true forces, so it would run its law on zeros. Refused, not run.
    """
    if sc.controller.scheme in predictors.NAMES:
        raise ConfigError("controller.scheme",
                          f"{sc.controller.scheme!r}: the master's slave model is stepped in the "
                          "simulator's sample (with its delay line in the ring), not yet in a "
                          "real-time side", "a scheme other than " + ", ".join(predictors.NAMES))
    if sc.controller.force_source == "ideal":
        raise ConfigError("controller.force_source",
                          "'ideal' reads the simulator's true forces, which a real-time side does not have",
                          "'rfob' in real time")


# -- packing a batch of scenarios into P, S, the channels and the intents; the world's runner --

def _param_column(sc) -> np.ndarray:
    """All kernel parameters of one scenario, in the row layout ``P_LAYOUT``."""
    op = sc.operator
    col = np.zeros(N_P)
    pack_devices(col, sc, (MASTER, SLAVE), op.hand_mass_kg)
    env = sc.environment
    col[span(CTRL_P)] = pack_teleop(
        sc.controller, sc.estimators.nominal_mass_kg, sc.sim.period_s,
        round_trip_s=sc.control_channel.constant_s + sc.measurement_channel.constant_s,
        substeps=sc.sim.substeps, known_viscous_n_s_per_m=sc.estimators.known_viscous_n_s_per_m,
        wall_position_m=env.position_m if env.enabled else np.inf,
        rfob_cutoff_rad_s=sc.estimators.rfob_cutoff_rad_s)
    building.pack_plugins(col, sc, CTRL_P.scheme, len(tp.RECORDS), PLUGINS, PLUGIN_P)
    col[span(OPER_P)] = (op.hand_mass_kg, op.hand_stiffness_n_per_m, op.hand_damping_n_s_per_m)
    col[span(WALL_P)] = assembly.wall_rows(network_building.builtin_wall(sc.environment))
    # a plug-in wall's or hand's code and band (none in this world; the hand always holds the master)
    network_building.pack(col, sc, KIND_P, WALL_P.model, hand_attached=True)
    return col


def initial_state(P: np.ndarray, scenarios: Sequence) -> np.ndarray:
    """``S (N_S, B)`` at rest: devices at their initial positions, receivers empty."""
    S = np.zeros((N_S, len(scenarios)))
    init_devices(S, P, scenarios, (MASTER, SLAVE))
    # until the first packet arrives each side holds the other at its own start, at rest
    S[XB] = S[X_S]
    S[XF] = S[X_M]
    S[X_SD] = S[X_S]
    S[SEQ_B] = -1.0
    S[SEQ_F] = -1.0
    S[AGE_B] = np.nan
    S[AGE_F] = np.nan
    predictors.initial_state(S, PRED_S.start, S[X_S], [sc.controller for sc in scenarios])
    return S


def assemble_teleop(scenarios: list) -> dict:
    """Parameters, initial state, delivery plans, ring buffer and intents of a batch."""
    assembly.check_structural(scenarios)
    first = scenarios[0]
    t = sample_times(first.sim)
    n_samples = t.shape[0]
    P = assembly.shared_columns(scenarios, _param_column)
    S = initial_state(P, scenarios)
    channels = assembly.channel_inputs(scenarios, n_samples, N_RING)
    # the Smith predictor's delay line shares the ring: longer than its assumed round trip
    longest_line = int(P[CTRL_P.start + tp.P_PRED_DELAY].max()) + 1
    if channels["ring"].shape[1] < longest_line:
        channels["ring"] = np.zeros((N_RING, longest_line, len(scenarios)))
    return {"P": P, "S": S, **channels,
            **assembly.distinct_intents(scenarios, t), "t": t}


def simulate_teleop(scenarios: list, progress: bool = False, signals=None) -> Trajectory:
    """Run a batch of ``teleop``-world scenarios; see :func:`bilateral.sim.simulate.simulate`."""
    first = scenarios[0]
    names, rows = select_signals(SIGNALS, RECORD_ROWS, signals)
    n_samples, n_rec = record_counts(first.sim)
    check_memory(assembly.channel_world_estimate(scenarios, len(rows), n_rec, n_samples, N_P, N_S,
                                                 N_RING))
    a = assemble_teleop(scenarios)
    inputs = (a["ring"], a["plan_meas"], a["plan_ctrl"], a["intent_x"], a["intent_v"], a["intent_row"])
    return run_loop(loop_for(scenarios), a["P"], a["S"], inputs, a["t"], scenarios, progress,
                    record=(names, rows))
