"""MIT-mode CAN motors, torque-commanded (kp = kd = 0), on python-can.

Per tick, per motor: one command frame carrying the torque ``K_t i`` (the
loop's current through the drive's torque constant), answered by one
feedback frame. The feedback of the command sent at tick ``k - 1`` is the
reading of tick ``k`` (the motor's state one period after it took the
command, as the simulated device's); a motor that has not answered within
``frame_timeout_ms`` of its frame is held for up to ``BAD_TICKS_ALLOWED``
ticks, then ``no_status``. An error frame (bus-off: ``bus_off``, else
``error_frame``), a send the bus refuses (``bus_off``), a feedback state other
than enabled (overload, over-temperature, voltage, current: named) or a
position jump are faults. Torque off: the disable frame, acknowledged. A bus
that is gone (shut down, interface down: python-can's CanOperationError) is
``port_lost``; disable and close are then best-effort.
"""

from __future__ import annotations

import time

from ..errors import ConfigError
from . import causes as hc
from . import mit
from .device import HardwareDevice, check_device_axes, drive_limits_a
from .dynamixel import BAD_TICKS_ALLOWED
from .spec import count_size, torque_constants

STATE_CAUSES = {
    mit.STATE_OVERVOLTAGE: (hc.HW_ELECTRICAL, "over-voltage"),
    mit.STATE_UNDERVOLTAGE: (hc.HW_ELECTRICAL, "under-voltage"),
    mit.STATE_OVERCURRENT: (hc.HW_ELECTRICAL, "over-current"),
    mit.STATE_MOS_OVERTEMP: (hc.HW_OVERHEAT, "MOS over-temperature"),
    mit.STATE_ROTOR_OVERTEMP: (hc.HW_OVERHEAT, "rotor over-temperature"),
    mit.STATE_LOST_COMM: (hc.HW_NO_STATUS, "lost communication"),
    mit.STATE_OVERLOAD: (hc.HW_OVERLOAD, "overload"),
    mit.STATE_DISABLED: (hc.HW_DISABLED, "disabled"),
}
CAN_ERR_BUSOFF = 0x00000040


class CanMitDevice(HardwareDevice):
    """The motors ``params.ids`` on ``params.channel`` (n-axis device contract).

    Parameters
    ----------
    params : CanParams
    config : RealtimeConfig
    role : {'master', 'slave'}
    emulator : MitEmulator, optional
        Started with the device (``emulate = true``) and closed with it.
    """

    kind = "can"

    def __init__(self, params, config, role: str, emulator=None) -> None:
        import can

        sc = config.scenario
        check_device_axes(params, sc, role)
        super().__init__(params, count_size(params, sc), drive_limits_a(sc, role), sc.sim.period_s)
        # each motor's current -> torque constant (an arm's joints may differ: N_j K_t,j)
        self.k_t_axes = torque_constants(params, sc, role)
        self.k_t = float(self.k_t_axes[0])
        for a in range(self.axes):
            self.max_current_a[a] = min(self.max_current_a[a], params.t_max / self.k_t_axes[a])
        for i in params.ids:
            if not 1 <= i <= 15:
                raise ConfigError("device.ids", f"{i}: the feedback frame carries 4 id bits",
                                  "motor ids 1..15")
        self._can = can
        self.emulator = emulator
        self.moves_in_wall_time = not (params.emulate and params.emulate_clock == "tick")
        kwargs = {"bitrate": params.bitrate} if params.interface != "virtual" else {}
        try:
            self.bus = can.Bus(interface=params.interface, channel=params.channel,
                               receive_own_messages=False, **kwargs)
        except Exception as err:  # python-can: CanInterfaceNotImplementedError, OSError...
            if emulator is not None:
                emulator.close()
            raise ConfigError("device.channel", f"cannot open {params.interface}:{params.channel}: "
                              f"{err}", "an up CAN interface (ip link set can0 up type can "
                              "bitrate 1000000)") from None
        self.open = True
        self.timeout_s = params.frame_timeout_ms * 1e-3
        self.index = {i: a for a, i in enumerate(self.ids)}
        self._msgs = [can.Message(arbitration_id=i, is_extended_id=False, data=bytes(8))
                      for i in self.ids]
        self._seen = [False] * self.axes
        self._pending = False
        self._fb_tick = -1
        self._bad_ticks = 0
        self.state = [0] * self.axes
        try:
            if not self._special(mit.DISABLE):
                missing = [i for a, i in enumerate(self.ids) if not self._seen[a]]
                raise ConfigError("device.ids", f"motor(s) {missing} on {params.channel} did not "
                                  "answer", "the motors' CAN ids, bit rate and termination")
            if params.zero_at_start:
                self.set_zero()
        except BaseException:
            self.close()
            raise

    # -- frames ------------------------------------------------------------------------------------
    def _send(self, a: int, data: bytes) -> bool:
        msg = self._msgs[a]
        msg.data = bytearray(data)
        if self.hw_causes & hc.HW_PORT_LOST:
            return False
        try:
            self.bus.send(msg, timeout=self.timeout_s)
        except self._can.CanError as err:
            if self._is_lost(err):
                self.port_lost(err)
            else:
                self.fault(hc.HW_BUS_OFF, f"motor {self.ids[a]}: the bus refused a frame ({err})")
            return False
        return True

    def _is_lost(self, err: BaseException) -> bool:
        """Whether ``err`` says the bus itself is gone (shut down, interface down or removed),
        not that it refused one frame."""
        import errno

        if getattr(self.bus, "_is_shutdown", False):
            return True
        code = getattr(err, "error_code", None) or getattr(err.__cause__, "errno", None)
        return code in (errno.ENETDOWN, errno.ENODEV, errno.ENXIO, errno.EBADF)

    def _recv(self, timeout_s: float):
        """One frame or None; a bus that is gone is ``port_lost`` (None from then on)."""
        if self.hw_causes & hc.HW_PORT_LOST:
            return None
        try:
            return self.bus.recv(timeout_s)
        except (self._can.CanError, OSError) as err:
            self.port_lost(err)
            return None

    def _collect(self) -> int:
        """Wait for one feedback per motor; 0, or the cause of what went wrong."""
        seen = self._seen
        for a in range(self.axes):
            seen[a] = False
        left = self.axes
        deadline = time.perf_counter() + self.timeout_s
        lim = self.params
        while True:
            if left:
                wait = deadline - time.perf_counter()
                msg = self._recv(wait) if wait > 0 else None
                if msg is None:
                    return hc.HW_PORT_LOST if self.hw_causes & hc.HW_PORT_LOST else hc.HW_NO_STATUS
            else:
                # every motor has answered: take what else is queued too (answers that came
                # after an earlier timeout), so that the reading is the newest and no backlog
                # of old frames builds up behind it
                msg = self._recv(0.0)
                if msg is None:
                    return hc.HW_PORT_LOST if self.hw_causes & hc.HW_PORT_LOST else 0
            if msg.is_error_frame:
                if msg.arbitration_id & CAN_ERR_BUSOFF:
                    self.fault(hc.HW_BUS_OFF, "the CAN controller went bus-off")
                else:
                    self.fault(hc.HW_ERROR_FRAME,
                               f"CAN error frame (class {msg.arbitration_id:#x})")
                return hc.HW_BUS_OFF
            if msg.arbitration_id != lim.host_id or len(msg.data) != 8:
                continue
            motor_id, state, p, v, t = mit.unpack_feedback(bytes(msg.data), lim)
            a = self.index.get(motor_id)
            if a is None:
                continue
            if not seen[a]:
                seen[a] = True
                left -= 1
            self.state[a] = state
            self.position[a] = p
            self.velocity[a] = v
            self.current[a] = t / self.k_t_axes[a]

    def _drain(self) -> None:
        """Drop the frames already received (answers to frames before this one)."""
        while self._recv(0.0) is not None:
            pass

    def _special(self, frame: bytes) -> bool:
        """Send a special frame to every motor and wait for the answers (setup: may block)."""
        self._drain()
        for a in range(self.axes):
            if not self._send(a, frame):
                return False
        return self._collect() == 0

    # -- the device contract -------------------------------------------------------------------
    def set_zero(self) -> None:
        """Make the present position the motors' zero (before enabling)."""
        if not self._special(mit.SET_ZERO):
            raise ConfigError("device.ids", "set zero was not acknowledged", "answering motors")

    def enable(self) -> None:
        if not self._special(mit.ENABLE):
            self.fault(hc.HW_NO_STATUS, "enable was not acknowledged")
        # the enable's answers are this tick's reading (fresh: every motor's present state);
        # asking again would send a command frame, one more period of an emulated plant on
        # the tick clock than the loop's ticks (its intent one tick ahead of the loop's)
        self._fb_tick = self.tick
        self.enabled = True

    def disable(self) -> None:
        """The disable frame to every motor, acknowledged (three tries). Idempotent."""
        if not self.open:
            return
        if self._pending:
            self._collect_quiet()  # the answers to the last command first
        self._drain()
        ok = False
        for _ in range(3):
            if self.hw_causes & hc.HW_PORT_LOST:
                break  # best-effort: nothing can be sent; not acknowledged (said)
            try:
                for a in range(self.axes):
                    self.bus.send(self._can.Message(arbitration_id=self.ids[a], data=mit.DISABLE,
                                                    is_extended_id=False), timeout=self.timeout_s)
            except self._can.CanError as err:
                if self._is_lost(err):
                    self.port_lost(err)
                continue
            if self._collect_quiet():
                ok = True
                break
        self.torque_off_ok = ok if self.torque_off_ok is None else (self.torque_off_ok and ok)
        self.enabled = False
        self._pending = False

    def _collect_quiet(self) -> bool:
        saved = (self.hw_causes, self.fault_text, self.fault_tick)
        pos, cur = self.position.copy(), self.current.copy()
        got = self._collect() == 0
        if self.hw_causes & hc.HW_PORT_LOST and not saved[0] & hc.HW_PORT_LOST:
            saved = (saved[0] | hc.HW_PORT_LOST, saved[1] or self.fault_text,
                     saved[2] if saved[0] else self.fault_tick)  # a lost bus stays lost
        self.hw_causes, self.fault_text, self.fault_tick = saved
        if self.hw_causes:
            self.position[:], self.current[:] = pos, cur
        return got

    def read(self, tick: int):
        self.tick = tick
        if self.hw_causes or tick == self._fb_tick:
            return self.position, self.current
        t0 = time.perf_counter()
        if not self._pending:
            # nothing in flight (the first reading): ask without moving (disabled: a disable
            # frame; enabled: the held command)
            self._t_asked = t0
            for a in range(self.axes):
                if not self._send(a, self._frame(a) if self.enabled else mit.DISABLE):
                    return self.position, self.current
        bad = self._collect()
        self._pending = False
        self.record_bus(time.perf_counter() - t0 + self._t_write)
        if self.hw_causes:
            return self.position, self.current
        if bad:
            self._bad_ticks += 1
            if self._bad_ticks > BAD_TICKS_ALLOWED:
                missing = [i for a, i in enumerate(self.ids) if not self._seen[a]]
                self.fault(hc.HW_NO_STATUS, f"motor(s) {missing}: no feedback frame for "
                           f"{self._bad_ticks} ticks")
            return self.position, self.current
        self._bad_ticks = 0
        self._fb_tick = tick
        if self.enabled:
            for a in range(self.axes):
                if self.state[a] != mit.STATE_ENABLED:
                    cause, what = STATE_CAUSES.get(self.state[a], (hc.HW_HARDWARE_ERROR, "error"))
                    self.fault(cause, f"motor {self.ids[a]}: {what} (state {self.state[a]:#x})")
                    return self.position, self.current
        jump = self.check_jump(tick, self._t_asked)  # the feedback answers the last command
        if jump >= 0:
            self.fault(hc.HW_POSITION_JUMP, self.jump_text(jump, "motor"))
        return self.position, self.current

    _t_write = 0.0
    _t_asked = 0.0

    def _frame(self, a: int) -> bytes:
        return mit.pack_command(0.0, 0.0, 0.0, 0.0, self.command[a] * self.k_t_axes[a], self.params)

    def write_current(self, current) -> None:
        self.clip_command(current)  # a NaN is 0, as on the Dynamixel backend
        if not self.enabled or self.hw_causes:
            return
        t0 = self._t_asked = time.perf_counter()
        for a in range(self.axes):
            if not self._send(a, self._frame(a)):
                return
        self._pending = True
        self._t_write = time.perf_counter() - t0

    def close(self) -> None:
        if self.open:
            try:
                self.disable()
            finally:
                try:
                    self.bus.shutdown()
                except (self._can.CanError, OSError):
                    pass  # best-effort: a bus already gone
                self.open = False
        if self.emulator is not None:
            self.emulator.close()
            self.emulator = None
