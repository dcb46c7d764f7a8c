"""Dynamixel X-series servos in current-control mode, on the official SDK (Protocol 2.0).

Each tick: one GroupSyncRead of present current, velocity and position
(addresses 126-135) and one GroupSyncWrite of goal current (102). The status
packets are read one by one with the SDK's ``readRx`` so that their error byte
is kept: an *alert* bit makes the backend read ``Hardware Error Status`` (70)
and name the cause (overload, overheat, electrical, encoder); a missing or
corrupt status packet is held for up to ``BAD_TICKS_ALLOWED`` ticks, then it
is ``no_status`` / ``corrupt_status``. Torque is enabled at the start and
switched off, acknowledged servo by servo, in the safe state. A port that
vanishes (the adapter unplugged: pyserial's SerialException, EIO) is
``port_lost``; disable and close are then best-effort. The servo's own Bus
Watchdog (98) is armed at the loop's first tick, so a process killed mid-run
(kill -9: no safe state of its own) leaves servos that stop themselves.

Bus time per tick (:func:`tick_bus_time_s`): 28 + 25 N bytes of 10 bits (sync
read instruction 14 + N, N status packets of 21, sync write 14 + 3 N), N return
delays and two USB turnarounds. A period below it is refused with one line.
"""

from __future__ import annotations

import math
import termios
import time

from ..errors import ConfigError
from . import causes as hc
from . import dxl_protocol as dp
from .device import HardwareDevice, check_device_axes, drive_limits_a
from .spec import count_size

# consecutive ticks with a missing or corrupt status packet that are bridged by the last
# reading (2 ms at 1 kHz: one lost packet on a noisy bus is not yet a fault)
BAD_TICKS_ALLOWED = 2
# what a vanished port raises through the SDK (pyserial's SerialException is an OSError)
PORT_ERRORS = (OSError, termios.error)


def bus_watchdog_units(params, config) -> int:
    """The Bus Watchdog value (20 ms units, 0 off) for ``params.bus_watchdog_ms``.

    -1 derives it from the side's own stall limit (rounded up): the servo stops itself no
    sooner than the side would have named the stall, so a stall the loop survives never
    leaves it with a servo that ignores its goal current.
    """
    ms = params.bus_watchdog_ms
    if ms < 0:
        rt = config.realtime
        ms = 1e3 * min(rt.stall_timeout_s, rt.watchdog_timeout_s)
    return 0 if ms == 0 else max(1, min(127, math.ceil(ms / (1e3 * dp.BUS_WATCHDOG_UNIT_S) - 1e-9)))


def tick_bus_time_s(n_servos: int, baud: int, turnaround_us: float = 125.0,
                    return_delay_us: float = 0.0) -> float:
    """Bus time of one control tick (sync read + sync write) for ``n_servos`` at ``baud``, s."""
    n_bytes = 28 + 25 * n_servos
    return 10.0 * n_bytes / baud + n_servos * return_delay_us * 1e-6 + 2.0 * turnaround_us * 1e-6


def max_rate_hz(n_servos: int, baud: int, turnaround_us: float = 125.0,
                return_delay_us: float = 0.0) -> float:
    """The highest control rate the bus allows (1 / :func:`tick_bus_time_s`), Hz."""
    return 1.0 / tick_bus_time_s(n_servos, baud, turnaround_us, return_delay_us)


def _port_handler(port_name: str, latency_timer_ms: float):
    from dynamixel_sdk import PortHandler

    class Port(PortHandler):
        # the SDK gives a status packet 2 x its 16 ms LATENCY_TIMER + 2 ms: far beyond a
        # control period; the adapter's configured latency timer bounds the wait instead
        def setPacketTimeout(self, packet_length):  # noqa: N802 (SDK name)
            self.packet_start_time = self.getCurrentTime()
            self.packet_timeout = (self.tx_time_per_byte * packet_length
                                   + 2.0 * latency_timer_ms + 0.5)

        # the SDK polls a non-blocking port in a busy loop; under SCHED_FIFO that starves
        # everything else on the core. A read that blocks up to 0.2 ms for the bytes it
        # wants (select in pyserial) returns as soon as they are there and yields the CPU
        def setupPort(self, cflag_baud):  # noqa: N802 (SDK name)
            ok = super().setupPort(cflag_baud)
            self.ser.timeout = 2e-4
            return ok

    return Port(port_name)


class DynamixelDevice(HardwareDevice):
    """The servos ``params.ids`` on ``params.port``, one axis each (n-axis device contract).

    Parameters
    ----------
    params : DynamixelParams
    config : RealtimeConfig
    role : {'master', 'slave'}
    """

    kind = "dynamixel"

    def __init__(self, params, config, role: str) -> None:
        sc = config.scenario
        check_device_axes(params, sc, role)
        size = count_size(params, sc)
        super().__init__(params, size, drive_limits_a(sc, role), sc.sim.period_s)
        need = tick_bus_time_s(self.axes, params.baud, params.turnaround_us, params.return_delay_us)
        if need > self.period_s:
            raise ConfigError("device.baud", f"{self.axes} servo(s) at {params.baud} bit/s need "
                              f"{need * 1e6:.0f} µs per tick, the period is {self.period_s * 1e6:.0f} µs"
                              f" (at most {1.0 / need:.0f} Hz)",
                              "a higher baud rate, fewer servos per port, or a longer sim.period_s")
        self.bus_estimate_s = need
        self.watchdog_units = bus_watchdog_units(params, config)
        self._armed = False
        self.current_unit_a = params.current_unit_a
        self.velocity_lsb = params.velocity_unit_rev_min / 60.0 * params.counts_per_rev * size
        from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler

        self._ok = COMM_SUCCESS
        self.port = _port_handler(params.port, params.latency_timer_ms)
        try:
            opened = self.port.openPort() and self.port.setBaudRate(params.baud)
        except Exception as err:  # pyserial: SerialException, OSError
            raise ConfigError("device.port", f"cannot open {params.port!r}: {err}",
                              "the adapter's serial port, readable and writable by this user "
                              "(group dialout)") from None
        if not opened:
            raise ConfigError("device.baud", f"{params.baud} is not a baud rate of the SDK",
                              "57600, 115200, 1000000, 2000000, 3000000, 4000000, ...")
        self.ph = PacketHandler(2.0)
        self.open = True
        try:
            self._setup()
        except BaseException:
            self.close()
            raise
        self.reader = GroupSyncRead(self.port, self.ph, dp.SYNC_READ_ADDRESS, dp.SYNC_READ_LENGTH)
        self.writer = GroupSyncWrite(self.port, self.ph, dp.GOAL_CURRENT, 2)
        for dxl_id in self.ids:
            self.reader.addParam(dxl_id)
            self.writer.addParam(dxl_id, [0, 0])
        self._bad_ticks = 0
        self._t_write = 0.0

    # -- setup (before the loop: blocking is allowed) --------------------------------------------
    def _check(self, what: str, dxl_id: int, result: int, error: int) -> None:
        if result != self._ok:
            raise ConfigError("device.ids", f"servo {dxl_id} on {self.params.port}: {what}: "
                              f"{self.ph.getTxRxResult(result)}",
                              "the ids, baud rate and wiring of docs/hardware.md")
        if error & 0x7F:
            raise ConfigError("device.ids", f"servo {dxl_id}: {what}: "
                              f"{self.ph.getRxPacketError(error)}", "a servo of the X series")

    def _setup(self) -> None:
        ph, port = self.ph, self.port
        limits = []
        for dxl_id in self.ids:
            model, result, error = ph.ping(port, dxl_id)
            self._check("ping", dxl_id, result, error)
            if error & dp.ERR_ALERT:
                hw, _, _ = ph.read1ByteTxRx(port, dxl_id, dp.HARDWARE_ERROR)
                raise ConfigError("device.ids", f"servo {dxl_id} is in hardware error {hw:#04x}",
                                  "reboot the servo (Dynamixel Wizard) and check the cause")
            self._check("torque off", dxl_id, *ph.write1ByteTxRx(port, dxl_id, dp.TORQUE_ENABLE, 0))
            # a watchdog tripped by an earlier run makes the goal current read-only: clear it
            self._check("bus watchdog", dxl_id, *ph.write1ByteTxRx(port, dxl_id, dp.BUS_WATCHDOG, 0))
            delay = int(round(self.params.return_delay_us / 2.0))
            self._check("return delay", dxl_id, *ph.write1ByteTxRx(port, dxl_id, dp.RETURN_DELAY, delay))
            self._check("operating mode", dxl_id,
                        *ph.write1ByteTxRx(port, dxl_id, dp.OPERATING_MODE, dp.MODE_CURRENT))
            limit, result, error = ph.read2ByteTxRx(port, dxl_id, dp.CURRENT_LIMIT)
            self._check("current limit", dxl_id, result, error)
            limits.append(limit * self.current_unit_a)
        for a, limit in enumerate(limits):
            self.max_current_a[a] = min(self.max_current_a[a], limit)

    # -- the device contract ---------------------------------------------------------------------
    def enable(self) -> None:
        try:
            for dxl_id in self.ids:
                result, error = self.ph.write1ByteTxRx(self.port, dxl_id, dp.TORQUE_ENABLE, 1)
                if result != self._ok or error:
                    self._name_error(dxl_id, result, error)
        except PORT_ERRORS as err:
            self.port_lost(err)
        self.enabled = True

    def _arm_watchdog(self) -> None:
        # at the first tick, not in enable(): the loop starts a start delay after it, and
        # the watchdog must not trip before the first goal current
        self._armed = True
        if not self.watchdog_units:
            return
        for dxl_id in self.ids:
            result, error = self.ph.write1ByteTxRx(self.port, dxl_id, dp.BUS_WATCHDOG,
                                                   self.watchdog_units)
            if result != self._ok or error:
                self._name_error(dxl_id, result, error)

    def disable(self) -> None:
        """Goal current 0, then torque off servo by servo (three tries each). Idempotent."""
        if not self.open:
            return
        self.command[:] = 0.0
        acknowledged = True
        try:
            if self.hw_causes & hc.HW_PORT_LOST:
                raise OSError("the port is lost")
            self._send()
            for dxl_id in self.ids:
                for _ in range(3):
                    result, error = self.ph.write1ByteTxRx(self.port, dxl_id, dp.TORQUE_ENABLE, 0)
                    if result == self._ok:
                        break
                    self.port.clearPort()
                else:
                    acknowledged = False
                if self._armed and self.watchdog_units:
                    # torque is off: an idle servo must not read as tripped later
                    self.ph.write1ByteTxRx(self.port, dxl_id, dp.BUS_WATCHDOG, 0)
        except PORT_ERRORS as err:
            # best-effort: the torque-off cannot be acknowledged (said in the summary)
            if not self.hw_causes & hc.HW_PORT_LOST:
                self.port_lost(err)
            acknowledged = False
        self.torque_off_ok = acknowledged if self.torque_off_ok is None else (
            self.torque_off_ok and acknowledged)
        self.enabled = False

    def read(self, tick: int):
        self.tick = tick
        if self.hw_causes:
            return self.position, self.current
        try:
            return self._read(tick)
        except PORT_ERRORS as err:
            self.port_lost(err)
            return self.position, self.current

    def _read(self, tick: int):
        t0 = time.perf_counter()
        ph, port = self.ph, self.port
        if self._bad_ticks:
            port.clearPort()  # the rest of a broken reply must not be read as the next one
        result = self.reader.txPacket()
        bad = 0
        if result == self._ok:
            for a, dxl_id in enumerate(self.ids):
                data, result, error = ph.readRx(port, dxl_id, dp.SYNC_READ_LENGTH)
                if result == self._ok and len(data) != dp.SYNC_READ_LENGTH:
                    result = -3002  # a status packet of another instruction: out of step
                if result != self._ok:
                    bad = hc.HW_CORRUPT if result == -3002 else hc.HW_NO_STATUS
                    bad_id = dxl_id
                    break
                if error:
                    self.record_bus(time.perf_counter() - t0 + self._t_write)
                    self._name_error(dxl_id, result, error)
                    return self.position, self.current
                raw = bytes(data)
                self.current[a] = int.from_bytes(raw[0:2], "little", signed=True) * self.current_unit_a
                self.velocity[a] = int.from_bytes(raw[2:6], "little", signed=True) * self.velocity_lsb
                self.position[a] = int.from_bytes(raw[6:10], "little", signed=True) * self.count_size
        else:
            bad, bad_id = hc.HW_NO_STATUS, self.ids[0]
        self.record_bus(time.perf_counter() - t0 + self._t_write)
        if bad:
            self._bad_ticks += 1
            if self._bad_ticks > BAD_TICKS_ALLOWED:
                what = "no status packet" if bad == hc.HW_NO_STATUS else "corrupt status packets"
                self.fault(bad, f"servo {bad_id}: {what} for {self._bad_ticks} ticks")
            return self.position, self.current  # the last reading, held
        self._bad_ticks = 0
        jump = self.check_jump(tick, t0)  # the sync read was sent after t0
        if jump >= 0:
            self.fault(hc.HW_POSITION_JUMP, self.jump_text(jump, "servo"))
        return self.position, self.current

    def write_current(self, current) -> None:
        self.clip_command(current)
        if self.hw_causes & hc.HW_PORT_LOST:
            return
        t0 = time.perf_counter()
        try:
            if self.enabled and not self._armed:
                self._arm_watchdog()
            self._send()
        except PORT_ERRORS as err:
            self.port_lost(err)
        self._t_write = time.perf_counter() - t0

    def _send(self) -> None:
        unit = self.current_unit_a
        for a, dxl_id in enumerate(self.ids):
            c = self.command[a]
            goal = int(round(c / unit)) if math.isfinite(c) else 0
            goal &= 0xFFFF
            self.writer.changeParam(dxl_id, [goal & 0xFF, goal >> 8])
        self.writer.txPacket()

    def _name_error(self, dxl_id: int, result: int, error: int) -> None:
        if error & dp.ERR_ALERT:
            hw, r2, _ = self.ph.read1ByteTxRx(self.port, dxl_id, dp.HARDWARE_ERROR)
            bits = hw if r2 == self._ok else 0
            names = []
            cause = 0
            for bit, c, name in ((dp.HWERR_OVERLOAD, hc.HW_OVERLOAD, "overload"),
                                 (dp.HWERR_OVERHEAT, hc.HW_OVERHEAT, "overheating"),
                                 (dp.HWERR_ELECTRICAL, hc.HW_ELECTRICAL, "electrical shock"),
                                 (dp.HWERR_INPUT_VOLTAGE, hc.HW_ELECTRICAL, "input voltage"),
                                 (dp.HWERR_ENCODER, hc.HW_ENCODER, "motor encoder")):
                if bits & bit:
                    cause |= c
                    names.append(name)
            self.fault(cause or hc.HW_HARDWARE_ERROR,
                       f"servo {dxl_id}: hardware error {bits:#04x} ({', '.join(names) or 'alert'})")
        elif result != self._ok:
            self.fault(hc.HW_NO_STATUS, f"servo {dxl_id}: {self.ph.getTxRxResult(result)}")
        else:
            self.fault(hc.HW_HARDWARE_ERROR, f"servo {dxl_id}: {self.ph.getRxPacketError(error)}")

    def summary(self) -> dict:
        out = super().summary()
        out["bus_estimate_us"] = self.bus_estimate_s * 1e6
        out["max_rate_hz"] = 1.0 / self.bus_estimate_s
        return out

    def close(self) -> None:
        """Disable, then close the port; best-effort (a lost port raises nothing). Idempotent."""
        if self.open:
            try:
                self.disable()
            finally:
                try:
                    self.port.closePort()
                except PORT_ERRORS:
                    pass
                self.open = False
