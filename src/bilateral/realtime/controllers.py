"""Per-side controllers: the simulator's controller kernels split between two processes.

A side controller is a small step object with two methods, called once per tick
(``acceleration`` first, then ``payload``), and two flags:

``acceleration(k, x, v, f, remote, has_remote) -> a_ref``
    the acceleration reference (m/s²) of this side at tick ``k`` from its own
    encoder position ``x`` (m), velocity ``v`` (m/s) and reaction-force estimate
    ``f`` (N), and the newest payload received from the peer (``remote``, 6
    floats; ``has_remote`` is False until the first one arrived);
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
from ..controllers.master_drive import master_reference_acceleration
from ..controllers.network_position import (
    network_master_step,
    pack_network_position,
    slave_acceleration,
)
from ..errors import ConfigError

N_AUX = 4  # internal values a side controller may log per tick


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

    def acceleration(self, k: int, x: float, v: float, f: float, remote: np.ndarray,
                     has_remote: bool) -> float:
        if self.is_master:
            return bilateral_accelerations(self.P, 0, 0, x, v, f, remote[0], remote[1], remote[2])[0]
        return bilateral_accelerations(self.P, 0, 0, remote[0], remote[1], remote[2], x, v, f)[1]


class NetworkPositionMaster:
    """Master of the network position controller (thesis §3.1.2, eqs 56-58, 63, 65).

    Every tick, from the start (it needs no slave data: until the first
    measurement it uses the assumed initial slave position): the network DOB
    estimates the slave from its delayed measurement (``remote[0:2]`` = the
    slave's encoder position and velocity), the PD of eq 65 gives the control
    current ``i_c`` that is sent (``out[0]``). The master itself is moved as the
    scenario's ``[master_drive]`` says: position-controlled along the intended
    motion (``reference``), or an unpowered handle moved by the hand (``hand``).
    The kernels are the network simulator's (``network_master_step``,
    ``master_reference_acceleration``).
    """

    name = "network_position"
    needs_peer = False
    AUX_NAMES = ("x_hat", "v_hat", "tau_nw_hat", "i_c")
    REMOTE_NAMES = ("x_d", "v_d")
    AGE_NAME = "age_meas"

    def __init__(self, scenario) -> None:
        from ..controllers import network_position as npc
        from ..controllers.master_drive import pack_master_drive
        from ..plants.operator import intended_motion

        period = scenario.sim.period_s
        self._npc = npc
        self.P = np.ascontiguousarray(pack_network_position(scenario.controller, scenario.estimators,
                                                            period)[:, None])
        self.S = np.zeros((npc.N_STATE, 1))
        assumed = scenario.controller.assumed_slave_initial_position_m
        self.S[npc.S_X_HAT, 0] = assumed
        self.x_assumed = assumed
        self.drive = np.ascontiguousarray(np.array(pack_master_drive(scenario.master_drive))[:, None])
        self.powered = scenario.master_drive.mode != "hand"
        n = int(round(scenario.sim.duration_s / period)) + 2
        x_ref, v_ref = intended_motion(scenario.operator, np.arange(n) * period, scenario.sim.seed)
        self.x_ref = np.ascontiguousarray(x_ref)
        self.v_ref = np.ascontiguousarray(v_ref)
        self.i_c = 0.0
        self.aux = np.zeros(N_AUX)
        self.aux[0] = assumed

    def acceleration(self, k: int, x: float, v: float, f: float, remote: np.ndarray,
                     has_remote: bool) -> float:
        x_d = remote[0] if has_remote else self.x_assumed
        v_d = remote[1] if has_remote else 0.0
        self.i_c, x_hat, v_hat = network_master_step(self.P, 0, self.S, 0, 0, x, v, x_d, v_d)
        aux = self.aux
        aux[0] = x_hat
        aux[1] = v_hat
        aux[2] = self.S[self._npc.S_TAU_NW, 0]
        aux[3] = self.i_c
        if not self.powered:
            return 0.0
        j = min(k, self.x_ref.shape[0] - 1)
        return master_reference_acceleration(self.drive, 0, 0, self.x_ref[j], self.v_ref[j], x, v)

    def payload(self, out: np.ndarray, x: float, v: float, f: float) -> None:
        out[0] = self.i_c
        out[1] = x
        out[2] = v


class NetworkPositionSlave:
    """Slave of the network position controller: ``a_s = b (i_rx - K_P x_s - K_D v_s)`` (eq 63).

    ``i_rx`` is the newest control current received (``remote[0]``); the slave
    sends its encoder position and velocity (``out[0:2]``) for the master's
    network DOB. Kernel: the network simulator's ``slave_acceleration``.
    """

    name = "network_position"
    needs_peer = True
    powered = True
    AUX_NAMES: tuple[str, ...] = ()
    REMOTE_NAMES = ("i_rx",)
    AGE_NAME = "age_ctrl"

    def __init__(self, scenario) -> None:
        self.P = np.ascontiguousarray(pack_network_position(scenario.controller, scenario.estimators,
                                                            scenario.sim.period_s)[:, None])
        self.aux = np.zeros(N_AUX)

    def acceleration(self, k: int, x: float, v: float, f: float, remote: np.ndarray,
                     has_remote: bool) -> float:
        return slave_acceleration(self.P, 0, 0, remote[0] if has_remote else 0.0, x, v)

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
        return NetworkPositionMaster(sc) if role == "master" else NetworkPositionSlave(sc)
    raise ConfigError("world", f"no real-time side controller for world {sc.world!r}",
                      "bilateral, network")
