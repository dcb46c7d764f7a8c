"""MIT-mode motors on a python-can bus (the virtual one in tests), moving like the project's plant.

Each motor answers every frame to its id with a feedback frame
(:mod:`bilateral.hardware.mit`). A command frame is one bus cycle: the motor
takes ``t + kp (p - x) + kd (v - x')`` as its torque, turns it into the drive
current through ``torque_constant`` and holds it; the plant
(:class:`~.plant.PlantAxis`) advances and the feedback is the new state.
Special frames enable, disable and zero the motor (no cycle). Faults for tests
(:meth:`MitEmulator.at`): a motor falls silent, a bus-off (an error frame, then
silence), a motor error state, a position jump.
"""

from __future__ import annotations

import threading

from .. import mit
from .plant import as_a_device

CAN_ERR_BUSOFF = 0x00000040  # linux/can/error.h: the controller went bus-off


class Motor:
    def __init__(self, motor_id: int, plant, torque_constant: float) -> None:
        self.id = motor_id
        self.plant = plant
        self.k = torque_constant
        self.enabled = False
        self.state_override = None  # an injected error state
        self.silent = False
        self.zero = 0.0
        self.offset = 0.0
        self.torque = 0.0

    @property
    def state(self) -> int:
        if self.state_override is not None:
            return self.state_override
        return mit.STATE_ENABLED if self.enabled else mit.STATE_DISABLED


class MitEmulator:
    """Motors on one python-can channel; :meth:`start` serves it from a thread.

    Parameters
    ----------
    plants : dict of id -> PlantAxis or ArmJoint
        An arm's joints (:class:`~.plant.ArmJoint`) advance together once each has its
        command of the cycle: a joint's feedback waits for that, so that every motor answers
        the same state of the arm.
    limits : CanParams (``p_max, v_max, t_max, kp_max, kd_max``, ``host_id``)
    torque_constant : float or dict of id -> float
        The drive's current → torque constant (N·m/A or N/A), or each motor's.
    channel, interface : str
    """

    def __init__(self, plants: dict, limits, torque_constant: float, channel: str,
                 interface: str = "virtual") -> None:
        import can

        self.limits = limits
        k = torque_constant if isinstance(torque_constant, dict) else dict.fromkeys(plants, torque_constant)
        self.motors = {i: Motor(i, p, float(k[i])) for i, p in plants.items()}
        self._deferred: list = []  # joints whose feedback waits for their arm's cycle
        self.bus = can.Bus(interface=interface, channel=channel, receive_own_messages=False)
        self._can = can
        self.cycles = 0
        self.log = []  # (cycle, 'enable'|'disable'|'zero', id)
        self._events: list = []
        self._stop = threading.Event()
        self._thread = None
        self.bus_off = False

    def at(self, cycle: int, action) -> None:
        """Call ``action(emulator)`` before the command frame of bus cycle ``cycle``."""
        self._events.append((int(cycle), action))
        self._events.sort(key=lambda e: e[0])

    def go_bus_off(self) -> None:
        """The bus goes off: one error frame, then no motor answers."""
        self.bus.send(self._can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True,
                                        is_extended_id=False, data=bytes(8)))
        self.bus_off = True

    def start(self) -> MitEmulator:
        self._thread = threading.Thread(target=self._serve, name="mit-emulator", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.bus.shutdown()

    def __enter__(self) -> MitEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _serve(self) -> None:
        as_a_device()
        while not self._stop.is_set():
            msg = self.bus.recv(0.02)
            if msg is None or msg.is_error_frame or self.bus_off:
                continue
            motor = self.motors.get(msg.arbitration_id)
            if motor is None or len(msg.data) != 8:
                continue
            data = bytes(msg.data)
            if data in mit.SPECIAL:
                if data == mit.ENABLE:
                    motor.enabled = True
                    motor.plant.start_clock()
                elif data == mit.DISABLE:
                    motor.enabled = False
                    motor.plant.sync()
                    motor.plant.set_current(0.0)
                else:
                    motor.zero = motor.plant.position
                self.log.append((self.cycles, {mit.ENABLE: "enable", mit.DISABLE: "disable",
                                               mit.SET_ZERO: "zero"}[data], motor.id))
            else:
                if motor.id == min(self.motors):
                    while self._events and self._events[0][0] <= self.cycles:
                        self._events.pop(0)[1](self)
                    self.cycles += 1
                if self.bus_off:
                    continue
                self._command(motor, data)
                if getattr(motor.plant, "waiting", False):
                    self._deferred.append(motor)  # its arm advances with the last joint's command
                    continue
            if not motor.silent and not self.bus_off:
                motor.plant.sync()
                for other in self._deferred:
                    if not other.silent:
                        self._feedback(other)
                self._deferred.clear()
                self._feedback(motor)

    def _command(self, motor: Motor, data: bytes) -> None:
        p, v, kp, kd, t = mit.unpack_command(data, self.limits)
        plant = motor.plant
        x = plant.position - motor.zero
        tau = t + kp * (p - x) + kd * (v - plant.velocity)
        on = motor.enabled and motor.state_override is None
        plant.command_cycle(tau / motor.k if on else 0.0)
        motor.torque = plant.current_a * motor.k

    def _feedback(self, motor: Motor) -> None:
        plant = motor.plant
        d = mit.pack_feedback(motor.id, motor.state, plant.position - motor.zero + motor.offset,
                              plant.velocity, motor.torque, self.limits)
        self.bus.send(self._can.Message(arbitration_id=self.limits.host_id, data=d,
                                        is_extended_id=False))
