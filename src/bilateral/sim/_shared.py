"""Kernels shared by the sample loops of the worlds: row-addressed plant sub-steps, health.

Each world's loop has its own row layout; these kernels take the first row of
each block (``*_p0``) as an argument, a literal at every call site, so after
inlining they compile to the same code as written out in place.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..plants.environment import MODEL_LINEAR, MODEL_TABLE, contact_force, table_spring, wall_force
from ..plants.motor import motor_substep
from ..plants.operator import hand_force
from .blocks import MOTOR, OPERATOR, WALL

# rows of one motor's true parameters, of the operator's hand and of the wall (blocks.py)
M_INV_MASS, M_K, M_VISCOUS, M_COULOMB, M_STATIC, M_STICK_V, M_GRAVITY = MOTOR.offsets
N_MOTOR = MOTOR.size
O_MASS, O_STIFFNESS, O_DAMPING = OPERATOR.offsets
(W_POSITION, W_STIFFNESS, W_DAMPING, W_MODEL, W_EXPONENT, W_HC_STIFFNESS, W_HC_DAMPING, W_LAYER,
 W_SUBSTRATE, W_TABLE_START, W_TABLE_SLOPE, W_TABLE_INTERCEPT) = WALL.offsets


def motor_rows(motor, extra_mass_kg: float = 0.0) -> np.ndarray:
    """True motor parameters in ``M_*`` row order (a hand's mass moves with the master)."""
    return np.array([1.0 / (motor.mass_kg + extra_mass_kg), motor.force_constant_n_per_a,
                     motor.viscous_n_s_per_m, motor.coulomb_n, motor.static_n,
                     motor.stick_velocity_m_s, motor.gravity_n])


@njit(inline="always", cache=True)
def motor_substep_rows(p, motor_p0, b, current, applied_force, x, v, dt):
    """:func:`~bilateral.plants.motor.motor_substep` with the motor's parameters read from rows."""
    return motor_substep(p[motor_p0 + M_INV_MASS, b], p[motor_p0 + M_K, b],
                         p[motor_p0 + M_VISCOUS, b], p[motor_p0 + M_COULOMB, b],
                         p[motor_p0 + M_STATIC, b], p[motor_p0 + M_STICK_V, b],
                         p[motor_p0 + M_GRAVITY, b], current, applied_force, x, v, dt)


@njit(inline="always", cache=True)
def hand_master_substep(p, motor_p0, oper_p0, b, current, x_int, v_int, x, v, dt):
    """One physics sub-step of the master held by the hand.

    The hand is a spring-damper to the intended motion plus a mass moving with
    the master (included in the master's inverse mass). Returns the new position
    and velocity and the force the hand exerts on the master,
    ``f_op = k_h (x_int - x) + d_h (v_int - v) - m_h a``, N.
    """
    f_spring = hand_force(p[oper_p0 + O_STIFFNESS, b], p[oper_p0 + O_DAMPING, b],
                          x_int, v_int, x, v)
    x, v, acc = motor_substep_rows(p, motor_p0, b, current, f_spring, x, v, dt)
    return x, v, f_spring - p[oper_p0 + O_MASS, b] * acc


@njit(inline="always", cache=True)
def wall_slave_substep(p, motor_p0, wall_p0, b, current, x, v, dt):
    """One physics sub-step of the slave against a linear wall (``environment.model = 'linear'``).

    Returns the new position and velocity and the wall's force on the slave
    (towards -x, >= 0), N, evaluated at the start of the sub-step. The chunks whose
    every element has a linear wall run this one (no power function per sub-step);
    :func:`contact_slave_substep` gives the same bits for them.
    """
    f_env = wall_force(p[wall_p0 + W_POSITION, b], p[wall_p0 + W_STIFFNESS, b],
                       p[wall_p0 + W_DAMPING, b], x, v)
    x, v, _acc = motor_substep_rows(p, motor_p0, b, current, -f_env, x, v, dt)
    return x, v, f_env


@njit(inline="always", cache=True)
def model_slave_substep(p, motor_p0, wall_p0, b, current, x, v, dt, curve):
    """One physics sub-step of the slave against the environment of the element's model.

    As :func:`wall_slave_substep` with
    :func:`~bilateral.plants.environment.contact_force` (linear, Hunt-Crossley,
    layered or a measured curve whose force at this sub-step's penetration is
    ``curve``, per element).
    """
    f_env = contact_force(p[wall_p0 + W_POSITION, b], p[wall_p0 + W_STIFFNESS, b],
                          p[wall_p0 + W_DAMPING, b], p[wall_p0 + W_MODEL, b],
                          p[wall_p0 + W_EXPONENT, b], p[wall_p0 + W_HC_STIFFNESS, b],
                          p[wall_p0 + W_HC_DAMPING, b], p[wall_p0 + W_LAYER, b],
                          p[wall_p0 + W_SUBSTRATE, b], curve, x, v)
    x, v, _acc = motor_substep_rows(p, motor_p0, b, current, -f_env, x, v, dt)
    return x, v, f_env


@njit(inline="always", cache=True)
def contact_slave_substep(p, motor_p0, wall_p0, b, current, x, v, dt):
    """:func:`model_slave_substep` of every model but the table (its curve's force 0): the
    chunks without a 'table' wall run this one, which vectorises."""
    return model_slave_substep(p, motor_p0, wall_p0, b, current, x, v, dt, 0.0)


@njit(inline="always", cache=True)
def table_slave_substep(p, motor_p0, wall_p0, b, current, x, v, dt):
    """:func:`model_slave_substep` with the curve of a 'table' wall
    (:func:`~bilateral.plants.environment.table_spring`): the chunks with one run it (the
    scan over the curve's segment rows is scalar code), and so does real time."""
    curve = table_spring(p, wall_p0 + W_TABLE_START, wall_p0 + W_TABLE_SLOPE,
                         wall_p0 + W_TABLE_INTERCEPT, b, x - p[wall_p0 + W_POSITION, b])
    return model_slave_substep(p, motor_p0, wall_p0, b, current, x, v, dt, curve)


@njit(inline="always", cache=True)
def nonlinear_contact(p, wall_p0, lanes):
    """Whether some lane of a chunk has a non-linear environment (its physics then runs
    :func:`contact_slave_substep` for the whole chunk; ``|``: it vectorises)."""
    out = False
    for i in range(lanes):
        out |= p[wall_p0 + W_MODEL, i] != MODEL_LINEAR
    return out


@njit(inline="always", cache=True)
def table_contact(p, wall_p0, lanes):
    """Whether some lane of a chunk has a 'table' environment (its physics then runs
    :func:`table_slave_substep` for the whole chunk)."""
    out = False
    for i in range(lanes):
        out |= p[wall_p0 + W_MODEL, i] == MODEL_TABLE
    return out


@njit(inline="always", cache=True)
def hand_master_rows_substep(p, s, i, j, dt, rows):
    """Sub-step ``j`` of the master held by the hand, on column ``i`` (``rows`` as below).

    The master's half of the physics phase: the hand's intent moves on at its
    velocity within the sample, the hand's force on the master is summed into
    ``f_op_sum``. The real-time simulated device runs this same sub-step.
    """
    motor_m, oper, _motor_s, _wall, x_m, v_m, _x_s, _v_s, i_m, _i_s, x_int, v_int, f_op, _f_env = rows
    vi = s[v_int, i]
    xm, vm, fo = hand_master_substep(p, motor_m, oper, i, s[i_m, i], s[x_int, i] + vi * (j * dt),
                                     vi, s[x_m, i], s[v_m, i], dt)
    s[f_op, i] += fo
    s[x_m, i] = xm
    s[v_m, i] = vm


@njit(inline="always", cache=True)
def wall_slave_rows_substep(p, s, i, dt, rows):
    """One sub-step of the slave against the environment, on column ``i``: the slave's half of
    the physics (any model: one column, the power function costs nothing here)."""
    _motor_m, _oper, motor_s, wall, _x_m, _v_m, x_s, v_s, _i_m, i_s, _x_int, _v_int, _f_op, f_env = rows
    xs, vs, fe = table_slave_substep(p, motor_s, wall, i, s[i_s, i], s[x_s, i], s[v_s, i], dt)
    s[f_env, i] += fe
    s[x_s, i] = xs
    s[v_s, i] = vs


@njit(inline="always", cache=True)
def hand_master_physics(p, s, lanes, n_sub, dt, rows):
    """The master's plant alone over one sample: the master's half of the hand-and-wall physics."""
    for j in range(n_sub):
        for i in range(lanes):
            hand_master_rows_substep(p, s, i, j, dt, rows)


@njit(inline="always", cache=True)
def wall_slave_physics(p, s, lanes, n_sub, dt, rows):
    """The slave's plant alone over one sample: the slave's half of the hand-and-wall physics."""
    for _j in range(n_sub):
        for i in range(lanes):
            wall_slave_rows_substep(p, s, i, dt, rows)


@dataclass(frozen=True)
class SideSteps:
    """One side of a two-device world as the real-time loop runs it: the world's own steps.

    A real-time side holds the world's ``P``/``S`` row layout with one column per
    axis (a chunk of width n) and, every tick, senses its device on its device
    band, writes the peer's newest payload into ``recv_rows``, calls ``step`` (the
    same inlined function the simulator's chunk loop calls) and sends
    ``send_rows``; the simulated device steps ``plant`` on its own copy of the
    layout. Nothing of the world is composed a second time.

    Attributes
    ----------
    name : str
        The side's device in the world's roster (:attr:`bilateral.sim.roster.Device.name`:
        ``master``, ``slave``): the key of the world's ``RT_SIDES``, the role on the
        wire, the name of its log. What the side *does* is read from the fields below,
        never from its name (:attr:`holds_operator`, ``needs_peer``, ``intent_rows``).
    dev_p, dev_s : named tuple
        This side's device bands (encoder, estimators, drive limit) in ``P`` and ``S``
        (:meth:`bilateral.layout.Layout.add`).
    step : numba function
        ``step(p, s, lanes, gain)``: the side's sample after sensing and receiving;
        ``gain`` scales the current applied (1 in simulation).
    send_rows, recv_rows : tuple of int
        State rows sent to the peer, per axis, and the rows the peer's payload goes to.
    fresh_row : int
        Row set to 1 on a tick a new payload arrived, else 0 (-1: none).
    a_ref_row : int
        The acceleration reference's row.
    intent_rows : tuple of int
        ``(x_int, v_int)`` rows the side's step reads (a master tracking the intended
        motion), else empty.
    plant : numba function
        ``plant(p, s, lanes, n_sub, dt, physics_rows)``: this side's half of the
        world's physics phase.
    physics_rows : tuple of int
        The world's physics rows (:func:`bilateral.sim.blocks.physics_rows`).
    true_rows : tuple of int
        ``(x, v, i, f_sum)``: true position, velocity, held current and the sum of
        the external force over the sub-steps of this side's plant.
    needs_peer : bool
        The side applies current only once peer data arrived.
    signals : tuple of str
        World signals beyond the device's that this side's log records.
    age_signal : str
        The world signal of the age of the peer's data ('' if none).
    recv_from : tuple of (str, tuple of int)
        A world of more than two devices: ``(sender, rows)`` per peer whose payload
        this side uses, the rows it goes to (the first is the side's primary peer:
        ``fresh_row`` and the log's link fields are its). Every other peer is heard
        for safety only (its flags, watchdog, stale data). Empty: the two-device form,
        ``recv_rows`` from the one peer.
    joints : tuple of JointRows
        A device of several joints in one column (the arm world, ``Device(role, joints=n)``):
        each joint's rows (:class:`bilateral.sim.roster.JointRows`), joint ``j`` the device's
        channel ``j`` (encoder ``j``, current ``j``); ``dev_p``/``dev_s`` are then joint 0's.
        Empty: one device band, one channel per axis column.
    joint_a_ref_rows : tuple of int
        Each joint's acceleration reference row (with ``joints``; ``a_ref_row`` is joint 0's).
    operator : bool or None
        Whether the operator holds this side's device, for a plant that is not
        ``hand_master_physics`` (None: read from ``plant``, :attr:`holds_operator`).
    profiles : callable or None
        ``profiles(scenario, t) -> (len(profile_rows), T)``: the world's inputs of each
        sample (the arm's hand intent, clutch and joint reference), written into
        ``profile_rows`` at every tick, on the side (its step reads them) and on its
        simulated device (its plant reads the hand's intent); None: ``intent_rows`` alone.
    profile_rows : tuple of int
    sum_rows : tuple of int
        The plant's external force sums over the sub-steps, zeroed by the simulated device
        before each tick's physics (with ``joints``).
    safety : callable or None
        ``safety(p, s) -> float`` on column 0 after sensing: a value above 1 is past a safety
        limit of the device (the arm's joint limits, on the encoder angles), the side's
        ``device`` cause named ``safety_name``.
    safety_name : str
    advance : numba function or None
        ``advance(master, p, s, physics_rows, n_sub, dt, intent_x, intent_v, k0, k1, current,
        f_ext)``: the simulated device's ticks of a ``plant`` that is not one of the shared
        halves (a world's phase built for one device whose hand or wall has plug-in laws:
        :mod:`bilateral.sim.plant_halves`), the world's own cached entry; None: the shared
        halves' (``realtime/devices.py``).
    """

    name: str
    dev_p: tuple
    dev_s: tuple
    step: Callable
    send_rows: tuple[int, ...]
    recv_rows: tuple[int, ...]
    fresh_row: int
    a_ref_row: int
    intent_rows: tuple[int, ...]
    plant: Callable
    physics_rows: tuple[int, ...]
    true_rows: tuple[int, int, int, int]
    needs_peer: bool = True
    signals: tuple[str, ...] = ()
    age_signal: str = ""
    recv_from: tuple = ()
    joints: tuple = ()
    joint_a_ref_rows: tuple[int, ...] = ()
    operator: bool | None = None
    profiles: Callable | None = None
    profile_rows: tuple[int, ...] = ()
    sum_rows: tuple[int, ...] = ()
    safety: Callable | None = None
    safety_name: str = ""
    advance: Callable | None = None

    def channels(self, axes: int) -> int:
        """The device's channels (encoders, currents): its joints, else one per axis column."""
        return len(self.joints) if self.joints else int(axes)

    @property
    def holds_operator(self) -> bool:
        """Whether the operator's hand holds this side's device (its plant is the hand's half).

        Such a side requests the scripted e-stop and, in the safe state, stops driving
        force back to the hand (its last current fades out); a side whose device meets
        the environment holds its position instead (:mod:`bilateral.realtime.side`).
        """
        if self.operator is not None:
            return self.operator
        return self.plant is hand_master_physics


def plant_sides(physics_rows: tuple[int, ...]) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """``true_rows`` of the master and of the slave from a world's physics rows."""
    _, _, _, _, x_m, v_m, x_s, v_s, i_m, i_s, _, _, f_op, f_env = physics_rows
    return (x_m, v_m, i_m, f_op), (x_s, v_s, i_s, f_env)


# kinds of health check (per checked row): a true position, a true velocity, an estimate, and a
# safety limit (a row that a world normalises so that |value| > 1 is past it: the arm's joint limits)
POSITION, VELOCITY, FINITE, LIMIT = 0, 1, 2, 3


@njit(inline="always", cache=True)
def _limit(kind, x_limit, v_limit):
    return x_limit if kind == POSITION else (v_limit if kind == VELOCITY else (
        1.0 if kind == LIMIT else np.inf))


@njit(inline="always", cache=True)
def first_violation(S, b, rows, kinds, x_limit, v_limit):
    """Code (1-based index into ``rows``) and value of the first bad state, (0, 0.0) if none.

    ``rows`` are the state rows checked and ``kinds`` their kind: a true position
    (limit ``x_limit``), a true velocity (``v_limit``) or an estimate that must
    only stay finite. ``not (|x| <= limit)`` is also true for NaN.
    """
    for code in range(len(rows)):
        value = S[rows[code], b]
        if not abs(value) <= _limit(kinds[code], x_limit, v_limit):
            return code + 1, value
    return 0, 0.0


@njit(inline="always", cache=True)
def any_violation(s, i, rows, kinds, x_limit, v_limit):
    """Whether column ``i`` violates a limit of :func:`first_violation` (branch-free: it vectorises)."""
    bad = False
    for r in range(len(rows)):
        bad |= not (abs(s[rows[r], i]) <= _limit(kinds[r], x_limit, v_limit))
    return bad


# -- vector chunks (see engine.py: private (rows, lanes) copies with a compile-time stride) --

# Lanes of one vector chunk. A compile-time constant, so that the chunk's private
# (rows, LANES) arrays have constant row strides: LLVM then sees every row at a
# constant offset from one base pointer, proves the rows disjoint and vectorises
# across the lanes. With the caller's (rows, B) arrays the row stride is known only
# at run time, LLVM would need an overlap check for every pair of rows, gives up
# and emits scalar code (bench/simd_report.py counts the packed instructions).
LANES = 16
# a remainder of fewer real elements than this runs one element at a time; more,
# as one vector chunk padded with copies of its last element
MIN_REAL_LANES = 4


@njit(inline="always", cache=True)
def chunk_copy(A, lo, width, lanes):
    """Columns ``lo .. lo + width - 1`` of ``A`` as a private ``(rows, lanes)`` array.

    Lanes beyond ``width`` repeat the last column (computed and discarded).
    ``lanes`` must be a literal at the call site.
    """
    a = np.empty((A.shape[0], lanes))
    for r in range(A.shape[0]):
        for i in range(lanes):
            a[r, i] = A[r, lo + (i if i < width else width - 1)]
    return a


@njit(inline="always", cache=True)
def chunk_index(index, lo, width, lanes):
    """``index[lo + i]`` per lane, padded as :func:`chunk_copy`."""
    out = np.empty(lanes, dtype=np.int64)
    for i in range(lanes):
        out[i] = index[lo + (i if i < width else width - 1)]
    return out


@njit(inline="always", cache=True)
def copy_intent(s, lanes, intent_x, intent_v, src, k, x_row, v_row):
    """Phase 1 of the hand worlds: each lane's intended motion at sample ``k`` into its rows."""
    for i in range(lanes):
        s[x_row, i] = intent_x[src[i], k]
        s[v_row, i] = intent_v[src[i], k]


@njit(inline="always", cache=True)
def chunk_record(out, s, record_rows, n_rows, k_rec, lo, width):
    """Store rows ``record_rows[:n_rows]`` of the chunk state as recorded sample ``k_rec``."""
    for r in range(n_rows):
        row = record_rows[r]
        for i in range(width):
            out[r, k_rec, lo + i] = s[row, i]


@njit(inline="always", cache=True)
def rows_at_sample_start(record_rows, sum_row_a, sum_row_b):
    """How many leading ``record_rows`` are recorded at the sample start.

    The rest (the world's sub-step sums ``sum_row_a``/``sum_row_b``, always last)
    are recorded after the physics by :func:`chunk_record_means`.
    """
    n = len(record_rows)
    while n > 0 and (record_rows[n - 1] == sum_row_a or record_rows[n - 1] == sum_row_b):
        n -= 1
    return n


@njit(inline="always", cache=True)
def rows_before_band(record_rows, first_row, last_row):
    """:func:`rows_at_sample_start` for sub-step sums in the band ``first_row .. last_row``."""
    n = len(record_rows)
    while n > 0 and first_row <= record_rows[n - 1] <= last_row:
        n -= 1
    return n


@njit(inline="always", cache=True)
def chunk_record_means(out, s, record_rows, n_start, n_sub, k_rec, lo, width):
    """Store the sub-step sums ``record_rows[n_start:]`` divided by ``n_sub`` as sample ``k_rec``."""
    for r in range(n_start, len(record_rows)):
        row = record_rows[r]
        for i in range(width):
            out[r, k_rec, lo + i] = s[row, i] / n_sub


@njit(inline="always", cache=True)
def chunk_health(s, rows, kinds, x_limit, v_limit, lanes, width, lo, k,
                 fail_code, fail_step, fail_value):
    """Check every lane (vectorised); on a violation note each failing element's first one.

    Returns whether an element of the chunk failed at sample ``k``.
    """
    bad = False
    for i in range(lanes):
        bad |= any_violation(s, i, rows, kinds, x_limit, v_limit)
    failed = False
    if bad:
        for i in range(width):
            code, value = first_violation(s, i, rows, kinds, x_limit, v_limit)
            if code != 0 and fail_code[lo + i] == 0:
                fail_code[lo + i] = code
                fail_step[lo + i] = k
                fail_value[lo + i] = value
                failed = True
    return failed


@njit(inline="always", cache=True)
def chunk_write_back(S, s, lo, width, done_step, k_done):
    """Store the chunk state in its columns of ``S`` and the last completed sample."""
    for r in range(S.shape[0]):
        for i in range(width):
            S[r, lo + i] = s[r, i]
    for i in range(width):
        done_step[lo + i] = k_done


@njit(inline="always", cache=True)
def chunk_columns(lo, width, lanes):
    """Column of ``A`` that each lane of a chunk mirrors (padded as :func:`chunk_copy`)."""
    out = np.empty(lanes, dtype=np.int64)
    for i in range(lanes):
        out[i] = lo + (i if i < width else width - 1)
    return out


@njit(inline="always", cache=True)
def chunk_copy_3d(A, lo, width, lanes):
    """:func:`chunk_copy` of an ``(rows, slots, B)`` array (a ring buffer of payloads)."""
    a = np.empty((A.shape[0], A.shape[1], lanes))
    for r in range(A.shape[0]):
        for j in range(A.shape[1]):
            for i in range(lanes):
                a[r, j, i] = A[r, j, lo + (i if i < width else width - 1)]
    return a


@njit(inline="always", cache=True)
def chunk_write_back_3d(A, a, lo, width):
    """Store the chunk's ``(rows, slots, lanes)`` copy in its columns of ``A``."""
    for r in range(A.shape[0]):
        for j in range(A.shape[1]):
            for i in range(width):
                A[r, j, lo + i] = a[r, j, i]
