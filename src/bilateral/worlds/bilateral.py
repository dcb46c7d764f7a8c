"""The ``bilateral`` world: master and slave linear motors under Table 2.1, no delay (thesis §2.2).

This file is the whole world: its scenario sections (:data:`SECTIONS`), its row
layouts, its sample as step functions, the compiled entries and :data:`LOOP`, the
real-time sides :data:`RT_SIDES`, the packing of a batch (:func:`assemble`) and its
runner :func:`simulate_bilateral`. The machinery every world shares (chunks,
recording, health, segments, the driver) is in :mod:`bilateral.sim`.

A sample is the update map ``x[k+1] = f(k, x[k], u[k])``: ``x`` the columns of
``S`` (true motion, both devices' filters, the currents held), ``u[k]`` the
intended motion at ``t_k``. For sample ``k`` (time ``t_k = k T``), in the order
operator -> master -> controller -> channel -> slave -> environment::

    1. operator   the intended motion x_int[k], v_int[k] (generated beforehand)
    2. master     encoder, velocity, DOB, RFOB              (SENSE: the functional
    3. slave      encoder, velocity, DOB, RFOB               observer, if used, then the rest)
    4. controller Table 2.1 -> a_m_ref, a_s_ref             (controller_step)
                  (no channel: the law reads both devices' rows of the same sample)
    5. actuation  DOB compensation, saturation -> i_m, i_s  (master_actuation, slave_actuation)
    6. record     the signals at t_k
    7. physics    n_sub sub-steps of hand + master and of slave + wall, currents held
    8. health     stop if a state is non-finite or runs away

Why this order: each device reads only its own rows, so sensing both first
changes nothing and is one vectorised phase; the centralised law of Table 2.1
needs both sides' estimates of the same instant ``t_k``, so it follows both
sensings; actuation follows the law, so the recorded currents are those held over
``[t_k, t_k+1)``; the signals are recorded before the physics moves the state
(the sub-step means ``f_op``, ``f_env`` after it: they are the means over that
sample), and health is checked on ``x[k+1]`` before the next sample uses it.

In real time (:mod:`bilateral.realtime`, ``RT_SIDES`` below) each side holds the
peer's newest encoder position, velocity and force in the peer's device rows and
runs ``master_step`` or ``slave_step`` (4 and its own half of 5) on them: the
same functions, so without delay the two sides are this loop with the peer's
data one packet late, and the simulated devices run the two halves of 7.

An environment law or operator model of the user's module (``environment.model``,
``operator.model``: :mod:`bilateral.plugins.kinds`) runs in a *variant* of this module built
for it (:mod:`bilateral.plugins.bilateral_world`): ``PLUGIN_P`` appends a band each, and the
physics phase's hand and wall select their law per element; here both are empty. In real
time each side's device then steps its half of the variant's phase (``_PLANT_M``/``_PLANT_S``).

All parameters of a batch live in one array ``P`` of shape ``(N_P, B)`` and all
state in one array ``S`` of shape ``(N_S, B)``; each block owns a band of rows
(the layouts ``P_LAYOUT`` / ``S_LAYOUT`` below, assembled from the blocks'
declarations: :mod:`bilateral.layout`). The batch is cut into chunks of ``LANES`` elements;
each chunk copies its columns into private ``(rows, LANES)`` arrays, runs the
segment with the lanes as the innermost loop of every phase, and writes its state
back. Because ``LANES`` is a compile-time constant the compiler vectorises those
loops across the lanes (``bench/simd_report.py`` counts the packed instructions;
``bench/run.py`` measures the throughput). Single runs and small remainders take
the same code with one lane; each element's arithmetic does not depend on the
batch, so a batch of B is bit-for-bit B single runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numba import njit

from ..controllers import bilateral
from ..controllers.bilateral import BilateralParams, bilateral_accelerations, pack_bilateral
from ..devices import device_actuate
from ..layout import Layout, span
from ..parameters import param
from ..plants.environment import ENVIRONMENT_MODELS, WallParams
from ..plants.operator import OperatorParams
from ..plugins import kinds as plugin_kinds
from ..plugins import network_building
from ..plugins.registry import ReferenceChoices
from ..sim._shared import (
    FINITE,
    LANES,
    POSITION,
    VELOCITY,
    SideSteps,
    copy_intent,
    plant_sides,
)
from ..sim.assembly import (
    check_structural,
    count_intents,
    distinct_intents,
    recent_single,
    shared_columns,
    wall_rows,
)
from ..sim.blocks import OPERATOR, WALL, physics_rows
from ..sim.loop import LoopSpec, linear_walls_only, run_loop, run_tasks
from ..sim.params import TWO_DEVICE_SECTIONS
from ..sim.phases import Hand, Wall, physics_phase, sense_phase, uses_functional_observer
from ..sim.plant_halves import advance_half, plant_halves
from ..sim.recording import RunEstimate, check_memory, record_counts, sample_times, select_signals
from ..sim.roster import PAIR, init_devices, pack_devices
from ..sim.sample import chunk_runner, intent_prepare
from ..sim.single_lane import single_lane_physics
from ..sim.trajectory import Trajectory


@dataclass(frozen=True)
class BilateralWallParams(WallParams):
    """The wall ahead of the slave; its force law a built-in contact model or a plug-in's."""

    model: str = param("linear", choices=ReferenceChoices(ENVIRONMENT_MODELS, "environment.model"),
                       doc="'linear' k p + d ṗ; 'hunt-crossley' pⁿ (k_n + λ ṗ); 'layered' "
                           "k p + d ṗ + (k_2 - k) max(0, p - h); 'table' a measured curve; or a "
                           "plug-in law 'package.module:attribute' (bilateral.plugins); all push only",
                       source="thesis §2.2.4 (linear); Hunt & Crossley 1975; issue 25; issue 26")


@dataclass(frozen=True)
class BilateralOperatorParams(OperatorParams):
    """The operator's hand; its force law the built-in spring-damper or a plug-in's."""

    model: str = param("impedance", choices=ReferenceChoices(("impedance",), "operator.model"),
                       doc="'impedance': k_h (x_int - x_m) + d_h (v_int - v_m); or a plug-in "
                           "operator model 'package.module:attribute' (bilateral.plugins)",
                       source="plants/operator.py; issue 26")


# the scenario's sections ([name] tables), in TOML order
SECTIONS: dict[str, type] = {
    **TWO_DEVICE_SECTIONS,
    "controller": BilateralParams,
    "operator": BilateralOperatorParams,
    "environment": BilateralWallParams,
}
# a loaded environment law's or operator model's own section (plugins/kinds.py)
plugin_kinds.attach_sections(SECTIONS)

# parameter layout: the two-device prefix (blocks.py), the controller, the hand, the wall
P_LAYOUT = Layout("bilateral parameters")
S_LAYOUT = Layout("bilateral state")
# the devices (sim/roster.py): true motors and devices in P, true motion and devices in S
MASTER, SLAVE = PAIR.place(P_LAYOUT, S_LAYOUT)
MOTOR_M_P, MOTOR_S_P, DEV_M_P, DEV_S_P = MASTER.motor, SLAVE.motor, MASTER.dev_p, SLAVE.dev_p
CTRL_P = P_LAYOUT.add("ctrl", bilateral.PARAMS)
OPER_P = P_LAYOUT.add("oper", OPERATOR)
WALL_P = P_LAYOUT.add("wall", WALL)
# environment laws and operator models (plugins/kinds.py): a selection band and a band each,
# only in a variant of this module built for them (plugins/bilateral_world.py); none here, so
# this world is unchanged (its layout, code and golden digests)
PLUGIN_P = network_building.parameter_bands(P_LAYOUT)
N_P = P_LAYOUT.size

# state layout: true plant, the two devices, and per-sample scratch values
TRUE, DEV_M_S, DEV_S_S = S_LAYOUT.bands["true"], MASTER.dev_s, SLAVE.dev_s
X_M, V_M, X_S, V_S = TRUE.x_m, TRUE.v_m, TRUE.x_s, TRUE.v_s
A_M_REF, A_S_REF, F_OP_SUM, F_ENV_SUM, X_INT, V_INT = S_LAYOUT.scalars(
    "sample", "a_m_ref", "a_s_ref", "f_op_sum", "f_env_sum", "x_int", "v_int")
N_S = S_LAYOUT.size

# the sensing phase of both devices, and whether a chunk runs the functional observer
SENSE = sense_phase((MASTER, SLAVE))
USES_FOBS = uses_functional_observer((MASTER, SLAVE))
# the rows of the real-time sides' plant halves (_PLANT_M, _PLANT_S below)
PHYSICS_ROWS = physics_rows(MOTOR_M_P, OPER_P, MOTOR_S_P, WALL_P, TRUE, DEV_M_S, DEV_S_S,
                            X_INT, V_INT, F_OP_SUM, F_ENV_SUM)
# the physics phase: the hand on the master, the wall on the slave, currents held; a plug-in
# hand's or wall's law selected per element (none here: the laws are empty)
PLUGIN_HOOKS = network_building.hooks(PLUGIN_P, WALL_P.model, {})
_LOADS = (Hand(OPER_P.start, X_INT, V_INT, F_OP_SUM, PLUGIN_HOOKS.hand_laws),
          Wall(WALL_P.start, F_ENV_SUM, PLUGIN_HOOKS.wall_laws))
PHYSICS = physics_phase((MASTER, SLAVE), _LOADS)
# the same without the non-linear contact models (batches of linear walls: LOOP_LINEAR)
PHYSICS_LINEAR = physics_phase((MASTER, SLAVE), _LOADS, contact_models=False)
# the same for a single run, the devices' rows in registers (sim/single_lane.py)
PHYSICS_LINEAR_ONE = single_lane_physics((MASTER, SLAVE), _LOADS) or PHYSICS_LINEAR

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
    DEV_M_S.x_prev, DEV_S_S.x_prev, DEV_M_S.v_prev, DEV_S_S.v_prev,
    DEV_M_S.f_hat, DEV_S_S.f_hat, DEV_M_S.d_hat, DEV_S_S.d_hat, DEV_M_S.i_prev, DEV_S_S.i_prev,
    A_M_REF, A_S_REF, X_INT, F_OP_SUM, F_ENV_SUM,
], dtype=np.int64)

HEALTH_SIGNALS = ("x_m", "x_s", "v_m", "v_s", "d_m_hat", "d_s_hat", "f_m_hat", "f_s_hat")
_HEALTH_ROWS = (X_M, X_S, V_M, V_S, DEV_M_S.d_hat, DEV_S_S.d_hat, DEV_M_S.f_hat, DEV_S_S.f_hat)
# what each side sends its peer per axis (its encoder position, velocity, reaction force):
# the peer holds them in the same rows of its own arrays
MASTER_SEND_ROWS = (DEV_M_S.x_prev, DEV_M_S.v_prev, DEV_M_S.f_hat)
SLAVE_SEND_ROWS = (DEV_S_S.x_prev, DEV_S_S.v_prev, DEV_S_S.f_hat)
_HEALTH_KINDS = (POSITION, POSITION, VELOCITY, VELOCITY, FINITE, FINITE, FINITE, FINITE)


@njit(inline="always", cache=True)
def controller_step(p, s, i):
    """4: Table 2.1 (eqs 16-22) on column ``i``'s estimates -> rows ``A_M_REF``, ``A_S_REF``.

    Reads the master's and the slave's encoder position, velocity and reaction force
    (the device rows, :data:`MASTER_SEND_ROWS` / :data:`SLAVE_SEND_ROWS`). In real
    time each side holds the peer's newest values in the peer's rows and evaluates
    this same law, applying its own half.
    """
    a_m, a_s = bilateral_accelerations(
        p, CTRL_P.start, i, s[DEV_M_S.x_prev, i], s[DEV_M_S.v_prev, i], s[DEV_M_S.f_hat, i],
        s[DEV_S_S.x_prev, i], s[DEV_S_S.v_prev, i], s[DEV_S_S.f_hat, i])
    s[A_M_REF, i] = a_m
    s[A_S_REF, i] = a_s


@njit(inline="always", cache=True)
def master_actuation(p, s, i, gain):
    """5: the master's DOB compensation and saturation; ``gain`` scales the current applied."""
    s[DEV_M_S.i_prev, i] = device_actuate(p, DEV_M_P.start, s, DEV_M_S.start, i, s[A_M_REF, i]) * gain


@njit(inline="always", cache=True)
def slave_actuation(p, s, i, gain):
    """5: the slave's DOB compensation and saturation; ``gain`` as :func:`master_actuation`."""
    s[DEV_S_S.i_prev, i] = device_actuate(p, DEV_S_P.start, s, DEV_S_S.start, i, s[A_S_REF, i]) * gain


@njit(inline="always", cache=True)
def master_step(p, s, lanes, gain):
    """The master's sample after sensing (and, in real time, receiving the slave's rows): 4-5.

    ``gain`` scales the current applied: 1 in simulation; the real-time soft start
    and waiting ramp it (the DOB sees the current applied).
    """
    for i in range(lanes):
        controller_step(p, s, i)
        master_actuation(p, s, i, gain)


@njit(inline="always", cache=True)
def slave_step(p, s, lanes, gain):
    """The slave's sample after sensing (and receiving the master's rows): 4-5."""
    for i in range(lanes):
        controller_step(p, s, i)
        slave_actuation(p, s, i, gain)


@njit(inline="always", cache=True)
def _head(p, s, work, k, lanes, period_s):
    """Phases 1-5 of sample ``k`` (the rest: :mod:`bilateral.sim.sample`)."""
    intent_x, intent_v, src, with_fobs = work
    # 1: operator intent at t_k
    copy_intent(s, lanes, intent_x, intent_v, src, k, X_INT, V_INT)
    # 2-3: sensing on both devices; 4-5: the controller on the estimates they stored
    SENSE(p, s, lanes, with_fobs)
    for i in range(lanes):
        controller_step(p, s, i)
        master_actuation(p, s, i, 1.0)
        slave_actuation(p, s, i, 1.0)
        s[F_OP_SUM, i] = 0.0
        s[F_ENV_SUM, i] = 0.0


# samples k_start <= k < k_end of elements lo .. lo + width - 1: _head, then 6-8 and the
# write-back as every world (sim/sample.py); inputs = (intent_x, intent_v, intent_row)
_run_chunk = chunk_runner(intent_prepare(USES_FOBS), _head, PHYSICS, (),
                          (F_OP_SUM, F_ENV_SUM), _HEALTH_ROWS, _HEALTH_KINDS)
_run_chunk_linear = chunk_runner(intent_prepare(USES_FOBS), _head, PHYSICS_LINEAR, (),
                                 (F_OP_SUM, F_ENV_SUM), _HEALTH_ROWS, _HEALTH_KINDS)
_run_chunk_linear_one = chunk_runner(intent_prepare(USES_FOBS), _head, PHYSICS_LINEAR_ONE, (),
                                     (F_OP_SUM, F_ENV_SUM), _HEALTH_ROWS, _HEALTH_KINDS)


# cold compile of one path (single-run or batched), s, measured by bench/compile_times.py
COMPILE_S = 5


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
                world="bilateral", compile_s=COMPILE_S)
LOOP_LINEAR = replace(LOOP, vector_tasks=_vector_chunk_linear, one_lane_tasks=_one_lane_linear,
                      variant="linear walls")


def loop_for(scenarios) -> LoopSpec:
    """The loop a batch runs: :data:`LOOP_LINEAR` if every wall is linear, else :data:`LOOP`."""
    return LOOP_LINEAR if linear_walls_only(scenarios) else LOOP

# the two sides in real time (bilateral.realtime): each holds the peer's newest encoder
# position, velocity and force in the peer's device rows and runs its step on them (without
# delay this is the centralised law; with delay each sees the peer one channel delay ago)
_TRUE_M, _TRUE_S = plant_sides(PHYSICS_ROWS)
# each side's simulated device steps its half of the physics phase: the shared halves here, a
# variant's with a plug-in hand's or wall's law the phase built for that device (plant_halves.py)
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


# each side is named by its device in the roster (the key, the role on the wire, its log)
_NAME_M, _NAME_S = MASTER.device.name, SLAVE.device.name
RT_SIDES = {
    _NAME_M: SideSteps(_NAME_M, DEV_M_P, DEV_M_S, master_step, MASTER_SEND_ROWS, SLAVE_SEND_ROWS,
                       -1, A_M_REF, (), _PLANT_M, PHYSICS_ROWS, _TRUE_M, operator=True,
                       advance=_rt_advance_m),
    _NAME_S: SideSteps(_NAME_S, DEV_S_P, DEV_S_S, slave_step, SLAVE_SEND_ROWS, MASTER_SEND_ROWS,
                       -1, A_S_REF, (), _PLANT_S, PHYSICS_ROWS, _TRUE_S, operator=False,
                       advance=_rt_advance_s),
}


def run_bilateral(P, S, intent_x, intent_v, intent_row, cfg, status):
    """Run samples ``k_start <= k < k_end`` of the delay-free bilateral loop (one segment).

    Parameters
    ----------
    P : ndarray, shape (N_P, B)
        All parameters (layout: ``P_LAYOUT`` of this module).
    S : ndarray, shape (N_S, B)
        All state, updated in place. Because every changing value is here, the
        horizon can be run in segments that continue exactly.
    intent_x, intent_v : ndarray, shape (R, T)
        Distinct intended motions; element ``b`` uses row ``intent_row[b]``.
    intent_row : ndarray of int64, shape (B,)
    cfg : tuple
        ``(period_s, n_sub, record_every, x_limit, v_limit, k_start, k_end)``:
        control period (s), physics sub-steps per sample, recording decimation,
        runaway limits on true positions (m) and velocities (m/s), sample range.
    status : tuple
        ``(out, record_rows, fail_code, fail_step, fail_value, done_step)``: the
        record ``(len(record_rows), T_rec, B)`` (time before batch, so that a
        sample's stores are contiguous across the batch), the state rows it is
        recorded from (a subset of ``RECORD_ROWS``, in its order), the health code and sample of
        each element's first violation (0 / -1 if none), the offending value,
        and the last sample each element completed.

    Notes
    -----
    The batch is cut into tasks (:func:`bilateral.sim.loop.chunk_plan`) run in
    parallel: vector chunks of ``LANES`` elements, then the remainder either as
    one padded vector chunk or one element at a time. Both task kinds run the
    same inlined code on the same per-element expressions, so a batch of B is
    bit-for-bit B single runs.
    """
    run_tasks(LOOP, P, S, (intent_x, intent_v, intent_row), cfg, status)


# -- packing a batch of scenarios into P, S and the intents, and the world's runner ---------

def _param_column(sc) -> np.ndarray:
    """All kernel parameters of one scenario, in the row layout ``P_LAYOUT``."""
    col = np.zeros(N_P)
    pack_devices(col, sc, (MASTER, SLAVE), sc.operator.hand_mass_kg)
    col[span(CTRL_P)] = pack_bilateral(sc.controller, sc.estimators.nominal_mass_kg)
    op = sc.operator
    col[span(OPER_P)] = (op.hand_mass_kg, op.hand_stiffness_n_per_m, op.hand_damping_n_s_per_m)
    # a plug-in wall packs the linear model's rows, then its code in the model's row, and its
    # band (plugins/network_building.py; the hand always holds the master in this world)
    col[span(WALL_P)] = wall_rows(network_building.builtin_wall(sc.environment))
    network_building.pack(col, sc, PLUGIN_P, WALL_P.model, hand_attached=True)
    return col


def assemble(scenarios: list) -> dict[str, Any]:
    """Pack per-element parameters and initial states into the kernel's ``(rows, B)`` arrays."""
    check_structural(scenarios)
    t = sample_times(scenarios[0].sim)
    P = shared_columns(scenarios, _param_column)
    S = np.zeros((N_S, len(scenarios)))
    init_devices(S, P, scenarios, (MASTER, SLAVE))
    # distinct intended motions only (a sweep of gains shares one)
    return {"P": P, "S": S, **distinct_intents(scenarios, t), "t": t}


def simulate_bilateral(scenarios: list, progress: bool = False,
                       signals: Sequence[str] | None = None) -> Trajectory:
    """Run a batch of ``bilateral``-world scenarios through its loop (:func:`loop_for`)."""
    names, rows = select_signals(SIGNALS, RECORD_ROWS, signals)
    n_samples, n_rec = record_counts(scenarios[0].sim)
    batch = len(scenarios)
    check_memory(RunEstimate(len(rows), n_rec, batch, 8 * (
        (N_P + N_S + 8) * batch + (2 * count_intents(scenarios) + 1) * n_samples)))
    a = recent_single(scenarios, assemble)  # a rerun of one scenario packs it once
    inputs = (a["intent_x"], a["intent_v"], a["intent_row"])
    return run_loop(loop_for(scenarios), a["P"], a["S"], inputs, a["t"], scenarios, progress,
                    record=(names, rows))
