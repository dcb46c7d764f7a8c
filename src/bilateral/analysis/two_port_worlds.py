"""The two-port models of the shipped worlds: their sample loops linearised around rest.

Each entry of :data:`bilateral.analysis.loop_parts.WORLDS` takes a scenario and returns
its :class:`~bilateral.analysis.loop_parts.LoopParts`: the blocks are Jacobians (exact:
every map is linear once the nonlinear parts are removed) of one sample of *the
world's own kernels*, called in the order of its engine, as
:mod:`bilateral.analysis.discrete_loop` does for the stability test. What is removed
(see :func:`linear_scenario`): Coulomb and static friction, gravity, encoder
quantisation, the drive limit, and the stick band of the motor model (below
``stick_velocity_m_s`` the motor model drops its viscous term; the linear model keeps
it at every speed). The hand and the wall are not part of the two-port: the operator
force ``f_h`` acts on the master's own mass (the hand's mass belongs to the operator)
and ``-f_e`` on the slave, both held over the sample as the engines hold the currents.

``bilateral`` world (:mod:`bilateral.worlds.bilateral`): one block, the whole delay-free
loop (sensing, Table 2.1, actuation, physics sub-steps).

``network`` world (:mod:`bilateral.worlds.network`): a slave block (sensing, then,
after the control packet of this sample has arrived, actuation with the
model-following compensation, physics) and a master block (sensing, network DOB and
PD, the handle's drive or force loop, physics), joined by the measurement channel
(``x_s``, ``v_s``, ``F̂_s``, ``N_m`` samples) and the control channel (``i_c``,
``N_c`` samples). ``N = ceil(mean delay / T)``: the delay of an order-preserving
channel without jitter; jitter, loss and duplicates are not in the linear model. Two
further parts are nonlinear: the estimated force ``K̂ max(0, x̂_s - x_w)`` of eq 79
is linearised at the operating point ``"rest"`` out of contact (0: its wall out of
reach, the adaptation idle) or at ``"contact"`` in contact with the converged
``K̂ = K_e`` of the scenario's wall (the slope ``K̂``); the adaptation itself is held
(it is a slow parameter estimate, not part of the loop's dynamics). The sign term
``μ sgn σ`` of the model-following SMC is left out (``μ = 0``: a relay has no
linearisation at 0).
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers.bilateral import bilateral_accelerations
from ..controllers.force_delay import master_force_acceleration
from ..controllers.master_drive import master_reference_acceleration
from ..controllers.network_position import network_master_step, slave_acceleration
from ..controllers.smc import model_following_commit, model_following_update
from ..devices import (
    device_actuate,
    device_functional_observer,
    device_sense_estimates,
    uses_functional_observer,
)
from ..plants.motor import motor_substep
from ..sim._shared import M_INV_MASS, M_K, M_VISCOUS
from .discrete_loop import _jacobian, _linear_scenario
from .loop_parts import Block, Link, LoopParts, Port, register_world, roster_ports


def linear_scenario(scenario):
    """The scenario without its nonlinear parts and without the hand's mass (see module doc);
    a plug-in hand or wall, the two-port's terminations, as the built-in ones."""
    from .local_wall import builtin_terminations

    # (any world whose hand and wall are one `operator` and one `environment` section)
    scenario = builtin_terminations(scenario)
    sc = _linear_scenario(scenario).with_changes({"operator.hand_mass_kg": 0.0})
    if scenario.world == "network":
        sc = sc.with_changes({"compensation.switching_gain_m_s2": 0.0})
    return sc


def _sense(P, S, dev_p0, dev_s0, x, v):
    """The device's sensing as the engines run it (the functional observer only when used)."""
    if uses_functional_observer(P, dev_p0, 0):
        device_functional_observer(P, dev_p0, S, dev_s0, 0, x)
    device_sense_estimates(P, dev_p0, S, dev_s0, 0, x, v)


def _physics(P, S, motor_p0, x_row, v_row, current, force, period, n_sub):
    """``n_sub`` motor sub-steps with the current and the external force held (linear part)."""
    x, v = S[x_row, 0], S[v_row, 0]
    dt = period / n_sub
    for _ in range(n_sub):
        # stick velocity 0: the viscous term at every speed (the linear part of the plant)
        x, v, _acc = motor_substep(P[motor_p0 + M_INV_MASS, 0], P[motor_p0 + M_K, 0],
                                   P[motor_p0 + M_VISCOUS, 0], 0.0, 0.0, 0.0, 0.0,
                                   current, force, x, v, dt)
    S[x_row, 0], S[v_row, 0] = x, v


def block_from_step(name, step, rows, n_state_rows, inputs, outputs):
    """Jacobian block of ``step(S, u) -> y`` acting on the state rows ``rows`` of an ``S``.

    ``step`` runs one sample of a side on a ``(n_state_rows, 1)`` state array (its
    world's layout) for the inputs ``u`` (named ``inputs``) and returns the outputs (named
    ``outputs``); how a world's side step functions become a two-port block (a new world
    or scheme: build its blocks with this, join them with :class:`Link`, register).
    """
    rows = np.asarray(rows, dtype=np.int64)

    def flat(state, u):
        S = np.zeros((n_state_rows, 1))
        S[rows, 0] = state
        y = step(S, u)
        return S[rows, 0].copy(), np.asarray(y, dtype=float)

    a, b, c, d = _jacobian(flat, rows.size, len(inputs))
    # rows the loop never touches (the functional observer's when it is not selected):
    # an identity column and row, no input, no output; they only add poles at z = 1
    eye = np.eye(rows.size)
    idle = np.array([np.array_equal(a[:, j], eye[:, j]) and np.array_equal(a[j], eye[j])
                     and not b[j].any() and not c[:, j].any() for j in range(rows.size)])
    keep = ~idle
    return Block(name, a[np.ix_(keep, keep)], b[keep], c[:, keep], d, tuple(inputs), tuple(outputs),
                 tuple(int(r) for r in rows[keep]))


# the built-in block that stands in for a plug-in of each field in a two-port's linear model
_BUILTIN_BLOCK = {"environment.model": "linear", "operator.model": "impedance"}


def builtin_hand_and_wall(scenario):
    """``scenario`` with the built-in hand and linear wall in place of plug-in ones (its other
    fields kept): the hand and the wall terminate the two-port, they are not in it."""
    from ..plugins.kinds import references
    from ..plugins.registry import KINDS_LOADED

    named = [(key, ref) for key, ref in references(scenario) if key in _BUILTIN_BLOCK]
    if not named:
        return scenario
    data = scenario.to_dict()
    for key, ref in named:
        head, _, field = key.partition(".")
        data.pop(KINDS_LOADED[ref].name, None)
        data[head][field] = _BUILTIN_BLOCK[key]
    return type(scenario).from_dict(data)  # (with_changes would refuse the section left behind)


@register_world("bilateral")
def bilateral_parts(scenario, operating_point: str = "rest") -> LoopParts:
    """The delay-free loop of :mod:`bilateral.worlds.bilateral` as one block (inputs ``f_h, f_e``)."""
    from ..worlds import bilateral as eng
    from ..worlds.bilateral import _param_column

    # the hand and the wall terminate the two-port (not in it): a plug-in's is replaced by the
    # built-in block before packing (transparency.py refuses a plug-in wall where it needs one)
    lin = linear_scenario(builtin_hand_and_wall(scenario))
    P = _param_column(lin)[:, None].copy()
    period, n_sub = lin.sim.period_s, lin.sim.substeps
    dm, ds = eng.DEV_M_S, eng.DEV_S_S

    def step(S, u):
        f_h, f_e = u
        _sense(P, S, eng.DEV_M_P.start, dm.start, S[eng.X_M, 0], S[eng.V_M, 0])
        _sense(P, S, eng.DEV_S_P.start, ds.start, S[eng.X_S, 0], S[eng.V_S, 0])
        y = [S[eng.X_M, 0], S[eng.V_M, 0], S[eng.X_S, 0], S[eng.V_S, 0],
             S[dm.f_hat, 0], S[ds.f_hat, 0]]
        a_m, a_s = bilateral_accelerations(
            P, eng.CTRL_P.start, 0, S[dm.x_prev, 0], S[dm.v_prev, 0], S[dm.f_hat, 0],
            S[ds.x_prev, 0], S[ds.v_prev, 0], S[ds.f_hat, 0])
        i_m = device_actuate(P, eng.DEV_M_P.start, S, dm.start, 0, a_m)
        i_s = device_actuate(P, eng.DEV_S_P.start, S, ds.start, 0, a_s)
        _physics(P, S, eng.MOTOR_M_P.start, eng.X_M, eng.V_M, i_m, f_h, period, n_sub)
        _physics(P, S, eng.MOTOR_S_P.start, eng.X_S, eng.V_S, i_s, -f_e, period, n_sub)
        return y + [i_m, i_s]

    rows = [eng.X_M, eng.V_M, eng.X_S, eng.V_S, *range(dm.start, dm.stop),
            *range(ds.start, ds.stop)]
    blk = block_from_step("loop", step, rows, eng.N_S, ("f_h", "f_e"),
                 ("x_m", "v_m", "x_s", "v_s", "f_m_hat", "f_s_hat", "i_m", "i_s"))
    return LoopParts((blk,), (), period, ports=world_ports(eng))


def world_ports(eng) -> tuple[Port, ...]:
    """The ports of a world module's roster devices (``eng.MASTER``, ``eng.SLAVE``: their
    placed rows, :mod:`bilateral.sim.roster`): the master at the hand, the slave at the wall."""
    from ..sim.roster import Roster

    return roster_ports(Roster(eng.MASTER.device, eng.SLAVE.device))


def channel_samples(channel, period_s: float) -> int:
    """Samples of delay of a channel in the linear model: ``ceil(mean delay / T)`` (1e-6 tolerance)."""
    return max(0, math.ceil(channel.mean_delay_s / period_s - 1e-6))


@register_world("network")
def network_parts(scenario, operating_point: str = "rest") -> LoopParts:
    """Slave and master blocks of :mod:`bilateral.worlds.network` and their two channels.

    A plug-in controller (``controller.law``) runs as in its variant of the world
    (:mod:`bilateral.plugins.network_world`): the variant's hooks after the built-in kernels,
    its master law's outputs and state in place of theirs (the same compiled functions the
    variant's loop inlines); the variant only appends rows, so every row named here is the same.
    """
    from ..plugins.network_world import world_for
    from ..worlds import network as eng

    lin = linear_scenario(scenario)
    world = world_for([lin])  # the package's own world without a plug-in controller
    P = world._param_column(lin)[:, None].copy()
    period, n_sub = lin.sim.period_s, lin.sim.substeps
    ds, dm = eng.DEV_S_S, eng.DEV_M_S
    if operating_point == "contact":
        # eq 79 in contact with the converged estimate K̂ = K_e (E18, E19): the master's
        # wall far behind, so K̂ max(0, x̂_s - x_w) is affine over every perturbation
        P[eng.FORCE_P.wall, 0] = -1e3
        from .local_wall import local_wall

        # a measured table: K̂ converges to its local slope 1 cm deep (analysis/local_wall.py)
        k_hat = local_wall(scenario, "the two-port in contact")[0]
    else:
        # eq 79 out of contact: the master's wall out of reach (module docstring)
        P[eng.FORCE_P.wall, 0] = 1e30
        k_hat = lin.adaptation.initial_stiffness_n_per_m

    def slave_step(S, u):
        i_rx, f_e = u
        _sense(P, S, eng.DEV_S_P.start, ds.start, S[eng.X_S, 0], S[eng.V_S, 0])
        x_enc, v_hat = S[ds.x_prev, 0], S[ds.v_prev, 0]
        y = [x_enc, v_hat, S[ds.f_hat, 0], S[eng.X_S, 0], S[eng.V_S, 0]]
        # step 9 of the engine: actuation with the model-following compensation
        a_s = world._PLUGIN_SLAVE(P, 0, i_rx, x_enc, v_hat,
                                  slave_acceleration(P, eng.CTRL_P.start, 0, i_rx, x_enc, v_hat))
        u_s, _sigma, _dx = model_following_update(P, eng.SMC_P.start, S, eng.SMC_S.start, 0, x_enc,
                                                  v_hat)
        i_s = device_actuate(P, eng.DEV_S_P.start, S, ds.start, 0, a_s + P[eng.SMC_P.b, 0] * u_s)
        u_applied = i_s - (P[eng.DEV_S_P.mn, 0] * a_s + S[ds.d_hat, 0]) / P[eng.DEV_S_P.kn, 0]
        u_applied = u_applied if P[eng.SMC_P.enabled, 0] > 0.5 else 0.0
        a_v = world._PLUGIN_SLAVE(P, 0, i_rx, S[eng.SMC_S.x_v, 0], S[eng.SMC_S.v_v, 0],
                                  slave_acceleration(P, eng.CTRL_P.start, 0, i_rx, S[eng.SMC_S.x_v, 0],
                                                     S[eng.SMC_S.v_v, 0]))
        model_following_commit(S, eng.SMC_S.start, 0, a_v, u_applied)
        _physics(P, S, eng.MOTOR_S_P.start, eng.X_S, eng.V_S, S[ds.i_prev, 0], -f_e,
                 period, n_sub)
        return y + [i_s]

    def master_step(S, u):
        x_d, v_d, f_d, f_h = u
        x_m, v_m = S[eng.X_M, 0], S[eng.V_M, 0]
        _sense(P, S, eng.DEV_M_P.start, dm.start, x_m, v_m)
        x_enc, v_hat = S[dm.x_prev, 0], S[dm.v_prev, 0]
        f_m_hat = S[dm.f_hat, 0]
        network_master_step(P, eng.CTRL_P.start, S, eng.CTRL_S.start, 0, x_enc, v_hat, x_d, v_d)
        # a plug-in's law reads the received measurement from its rows, and overwrites the
        # outputs (identity without one)
        S[eng.X_D, 0], S[eng.V_D, 0] = x_d, v_d
        world._PLUGIN_MASTER(P, S, 1)
        i_c, x_hat = S[eng.CTRL_S.i_c, 0], S[eng.CTRL_S.x_hat, 0]
        # step 9c: the reference tracking (reference 0 in the two-port), or the handle
        hand = P[eng.DRIVE_P.mode_hand, 0] > 0.5
        a_m = master_reference_acceleration(P, eng.DRIVE_P.start, 0, 0.0, 0.0, x_enc, v_hat)
        a_f, _f_used = master_force_acceleration(P, eng.FORCE_P.start, S, eng.FORCE_S.start, 0, f_m_hat,
                                                 f_d,
                                                 x_hat, k_hat)
        force_on = P[eng.FORCE_P.mode, 0] > 0.5
        a_m = (a_f if force_on else 0.0) if hand else a_m
        device_actuate(P, eng.DEV_M_P.start, S, dm.start, 0, a_m)
        if hand and not force_on:
            S[dm.i_prev, 0] = 0.0  # an unpowered handle, as in the engine
        i_m = S[dm.i_prev, 0]
        _physics(P, S, eng.MOTOR_M_P.start, eng.X_M, eng.V_M, i_m, f_h, period, n_sub)
        return [i_c, x_m, v_m, f_m_hat, i_m, x_hat]

    slave_rows = [eng.X_S, eng.V_S, *range(ds.start, ds.stop),
                  *range(eng.SMC_S.start, eng.SMC_S.stop)]
    master_rows = [eng.X_M, eng.V_M, *range(dm.start, dm.stop),
                   *range(eng.CTRL_S.start, eng.CTRL_S.stop),
                   *range(eng.FORCE_S.start, eng.FORCE_S.stop),
                   # a plug-in controller's own state (none in the package's world)
                   *[r for band in world.PLUGIN_P.states if band is not None
                     for r in range(band.start, band.stop)]]
    slave = block_from_step("slave", slave_step, slave_rows, world.N_S, ("i_rx", "f_e"),
                   ("x_s_enc", "v_s_hat", "f_s_hat", "x_s", "v_s", "i_s"))
    master = block_from_step("master", master_step, master_rows, world.N_S, ("x_d", "v_d", "f_d", "f_h"),
                    ("i_c", "x_m", "v_m", "f_m_hat", "i_m", "x_hat"))
    n_m = channel_samples(scenario.measurement_channel, period)
    n_c = channel_samples(scenario.control_channel, period)
    links = (Link("x_s_enc", "x_d", n_m), Link("v_s_hat", "v_d", n_m), Link("f_s_hat", "f_d", n_m),
             Link("i_c", "i_rx", n_c))
    return LoopParts((slave, master), links, period,
                     (f"delays: measurement {n_m}, control {n_c} samples (mean delay, no jitter)",),
                     ports=world_ports(eng))
