"""Per-side controllers: the simulator's controller kernels split between two processes.

A side controller is a small step object with three methods, called once per
tick (``acceleration``, then ``commit``, then ``payload``), and some flags:

``acceleration(k, x, v, f, remote, has_remote, fresh) -> a_ref``
    the acceleration reference (m/s²) of this side at tick ``k`` from its own
    encoder position ``x`` (m), velocity ``v`` (m/s) and reaction-force estimate
    ``f`` (N), and the newest payload received from the peer (``remote``, 6
    floats; ``has_remote`` is False until the first one arrived, ``fresh`` True
    on the tick a new one arrived);
``commit(current_a, tau_hat)``
    the current actually applied this tick (after saturation and ramps; 0 while
    waiting) and the DOB estimate, for controllers with a model of their own;
``payload(out, x, v, f)``
    fill ``out`` (6 floats) with what this side sends to its peer;
``needs_peer``
    True if the side may only drive its motor once peer data arrived (until
    then the loop applies no current but still calls the controller);
``powered``
    False for a side whose motor gets no current at all (an unpowered handle);
``aux``, ``AUX_NAMES``, ``REMOTE_NAMES``, ``AGE_NAME``
    up to 4 internal values logged every tick and the trajectory signal names of
    those, of the peer's payload values and of the age of the peer's data (so a
    run's log converts to the same signals as the world's simulation).

The real-time loop owns the clock, the transport and the safety logic; the
controller does not know which one drives it. The same compiled kernels as the
simulator's sample loop do the arithmetic.
"""

from __future__ import annotations

import numpy as np

from ..controllers.bilateral import bilateral_accelerations, pack_bilateral
from ..controllers.force_delay import (
    initial_stiffness_state,
    master_force_acceleration,
    pack_force_feedback,
    pack_stiffness_adaptation,
    stiffness_update,
)
from ..controllers.master_drive import master_reference_acceleration
from ..controllers.network_position import (
    network_master_step,
    pack_network_position,
    slave_acceleration,
)
from ..controllers.smc import (
    initial_model_following_state,
    model_following_commit,
    model_following_update,
    pack_model_following,
)
from ..errors import ConfigError

N_AUX = 6  # internal values a side controller may log per tick


class BilateralSide:
    """Table 2.1 (thesis §2.2, eqs 16-22) evaluated on one side of the network.

    Each side evaluates eq 22 with its own measurement and the peer's newest
    one, and applies its own half: the master ``a_m_ref``, the slave
    ``a_s_ref``. Without delay this is exactly the simulator's centralised law;
    with delay each side sees the other's state as it was one channel delay ago
    (no delay compensation: use the network position controller for that).

    Parameters
    ----------
    params : BilateralParams
    nominal_mass_kg : float
    role : {'master', 'slave'}
    """

    name = "bilateral"
    needs_peer = True
    powered = True
    AUX_NAMES: tuple[str, ...] = ()
    REMOTE_NAMES: tuple[str, ...] = ()
    AGE_NAME = ""

    def __init__(self, params, nominal_mass_kg: float, role: str) -> None:
        self.P = np.ascontiguousarray(pack_bilateral(params, nominal_mass_kg)[:, None])
        self.is_master = role == "master"
        self.aux = np.zeros(N_AUX)

    def payload(self, out: np.ndarray, x: float, v: float, f: float) -> None:
        out[0] = x
        out[1] = v
        out[2] = f

    def commit(self, current_a: float, tau_hat: float) -> None:
        pass

    def acceleration(self, k: int, x: float, v: float, f: float, remote: np.ndarray,
                     has_remote: bool, fresh: bool) -> float:
        if self.is_master:
            return bilateral_accelerations(self.P, 0, 0, x, v, f, remote[0], remote[1], remote[2])[0]
        return bilateral_accelerations(self.P, 0, 0, remote[0], remote[1], remote[2], x, v, f)[1]


class NetworkPositionMaster:
    """Master of the network world (thesis §3.1.2-3.2: eqs 56-58, 63, 65, 77-79).

    Every tick, from the start (it needs no slave data: until the first
    measurement it uses the assumed initial slave position), in the network
    simulator's order: the stiffness estimate ``K̂`` from the newest slave pair
    (``x_d``, ``f_d``; once per new packet), the network DOB and the PD of eq 65
    giving the control current ``i_c`` that is sent (``out[0]``), and the
    master's own acceleration: position control along the intended motion
    (``master_drive.mode = 'reference'``), or for a handle moved by the hand
    either no current or its local force loop with the delayed or the estimated
    slave force (``[force]``). The slave's payload is its encoder position,
    velocity and reaction-force estimate (``remote[0:3]``). The kernels are the
    network simulator's.
    """

    name = "network_position"
    needs_peer = False
    AUX_NAMES = ("x_hat", "v_hat", "tau_nw_hat", "i_c", "f_s_used", "k_hat")
    REMOTE_NAMES = ("x_d", "v_d", "f_s_delayed")
    AGE_NAME = "age_meas"

    def __init__(self, scenario, operator_file: str = "") -> None:
        from ..controllers import force_delay
        from ..controllers import network_position as npc
        from ..controllers.master_drive import pack_master_drive
        from ..plants.operator import intended_motion, intent_seed
        from .devices import load_recorded_intent

        period = scenario.sim.period_s
        est = scenario.estimators
        self._npc = npc
        self.P = np.ascontiguousarray(pack_network_position(scenario.controller, est, period)[:, None])
        self.S = np.zeros((npc.N_STATE, 1))
        assumed = scenario.controller.assumed_slave_initial_position_m
        self.S[npc.S_X_HAT, 0] = assumed
        self.x_assumed = assumed
        self.drive = np.ascontiguousarray(np.array(pack_master_drive(scenario.master_drive))[:, None])
        hand = scenario.master_drive.mode == "hand"
        force, wall = scenario.force, scenario.environment.position_m
        self.force_on = force.feedback != "none"
        if self.force_on and not hand:
            raise ConfigError("force.feedback", f"{force.feedback!r} needs a handle moved by the hand",
                              "'none' with master_drive.mode = 'reference'; or master_drive.mode = 'hand'")
        self.hand = hand
        self.powered = not hand or self.force_on
        self.Pf = np.ascontiguousarray(pack_force_feedback(force, est.nominal_mass_kg, wall,
                                                           period)[:, None])
        self.Sf = np.zeros((force_delay.N_FORCE_STATE, 1))
        self.Pa = np.ascontiguousarray(pack_stiffness_adaptation(
            scenario.adaptation, period, wall + force.wall_position_error_m)[:, None])
        self.Sa = np.ascontiguousarray(initial_stiffness_state(scenario.adaptation))
        n = int(round(scenario.sim.duration_s / period)) + 2
        t = np.arange(n) * period
        # the reference a position-controlled master follows: the scenario's intended motion,
        # or the recorded one (realtime.operator_source = 'file')
        x_ref, v_ref = (load_recorded_intent(operator_file, t) if operator_file
                        else intended_motion(scenario.operator, t, intent_seed(scenario.sim)))
        self.x_ref = np.ascontiguousarray(x_ref)
        self.v_ref = np.ascontiguousarray(v_ref)
        self.i_c = 0.0
        self.aux = np.zeros(N_AUX)
        self.aux[0] = assumed

    def acceleration(self, k: int, x: float, v: float, f: float, remote: np.ndarray,
                     has_remote: bool, fresh: bool) -> float:
        x_d = remote[0] if has_remote else self.x_assumed
        v_d = remote[1] if has_remote else 0.0
        f_d = remote[2] if has_remote else 0.0
        k_hat = stiffness_update(self.Pa, 0, self.Sa, 0, 0, x_d, f_d, fresh)
        self.i_c, x_hat, v_hat = network_master_step(self.P, 0, self.S, 0, 0, x, v, x_d, v_d)
        a_f, f_used = master_force_acceleration(self.Pf, 0, self.Sf, 0, 0, f, f_d, x_hat, k_hat)
        aux = self.aux
        aux[0] = x_hat
        aux[1] = v_hat
        aux[2] = self.S[self._npc.S_TAU_NW, 0]
        aux[3] = self.i_c
        aux[4] = f_used
        aux[5] = k_hat
        if self.hand:
            return a_f if self.force_on else 0.0
        j = min(k, self.x_ref.shape[0] - 1)
        return master_reference_acceleration(self.drive, 0, 0, self.x_ref[j], self.v_ref[j], x, v)

    def commit(self, current_a: float, tau_hat: float) -> None:
        pass

    def payload(self, out: np.ndarray, x: float, v: float, f: float) -> None:
        out[0] = self.i_c
        out[1] = x
        out[2] = v


class NetworkPositionSlave:
    """Slave of the network world: eq 63 plus the model-following compensation (§3.1.4).

    ``a_s = b (i_rx - K_P x_s - K_D v_s)`` with ``i_rx`` the newest control
    current received (``remote[0]``), plus ``b u`` of the model-following sliding
    mode controller when ``[compensation]`` is enabled; the virtual slave runs
    the same law on its own state, and the compensation actually applied (after
    saturation and ramps) is fed back to it (:meth:`commit`). The slave sends its
    encoder position, velocity and reaction-force estimate (``out[0:3]``).
    Kernels: the network simulator's ``slave_acceleration``,
    ``model_following_update`` and ``model_following_commit``.
    """

    name = "network_position"
    needs_peer = True
    powered = True
    AUX_NAMES = ("x_virtual", "sigma", "u_smc")
    REMOTE_NAMES = ("i_rx",)
    AGE_NAME = "age_ctrl"

    def __init__(self, scenario) -> None:
        from ..controllers import smc

        est = scenario.estimators
        period = scenario.sim.period_s
        self._smc = smc
        self.P = np.ascontiguousarray(pack_network_position(scenario.controller, est, period)[:, None])
        self.Pm = np.ascontiguousarray(pack_model_following(scenario.compensation, est, period)[:, None])
        self.Sm = np.ascontiguousarray(initial_model_following_state(
            np.array([scenario.slave.initial_position_m])))
        self.enabled = bool(scenario.compensation.enabled)
        self.mass_kg = est.nominal_mass_kg
        self.force_constant = est.nominal_force_constant_n_per_a
        self.i_rx = 0.0
        self.a_s = 0.0
        self.aux = np.zeros(N_AUX)
        self.aux[0] = scenario.slave.initial_position_m

    def acceleration(self, k: int, x: float, v: float, f: float, remote: np.ndarray,
                     has_remote: bool, fresh: bool) -> float:
        self.i_rx = remote[0] if has_remote else 0.0
        self.a_s = slave_acceleration(self.P, 0, 0, self.i_rx, x, v)
        u, sigma, _dx = model_following_update(self.Pm, 0, self.Sm, 0, 0, x, v)
        self.aux[1] = sigma
        return self.a_s + self.Pm[self._smc.P_B, 0] * u

    def commit(self, current_a: float, tau_hat: float) -> None:
        # the compensation actually applied: the current less the slave law's share of it
        u_applied = (current_a - (self.mass_kg * self.a_s + tau_hat) / self.force_constant
                     if self.enabled else 0.0)
        smc = self._smc
        a_virtual = slave_acceleration(self.P, 0, 0, self.i_rx, self.Sm[smc.S_X_V, 0],
                                       self.Sm[smc.S_V_V, 0])
        model_following_commit(self.Sm, 0, 0, a_virtual, u_applied)
        self.aux[0] = self.Sm[smc.S_X_V, 0]
        self.aux[2] = u_applied

    def payload(self, out: np.ndarray, x: float, v: float, f: float) -> None:
        out[0] = x
        out[1] = v
        out[2] = f


def make_side_controller(config, role: str):
    """The side controller of the scenario's world, for ``role``."""
    sc = config.scenario
    if sc.world == "bilateral":
        return BilateralSide(sc.controller, sc.estimators.nominal_mass_kg, role)
    if sc.world == "network":
        if role == "slave":
            return NetworkPositionSlave(sc)
        rt = config.realtime
        return NetworkPositionMaster(sc, rt.operator_file if rt.operator_source == "file" else "")
    raise ConfigError("world", f"no real-time side controller for world {sc.world!r}",
                      "bilateral, network")
