"""Dynamixel X-series servos (Protocol 2.0) on a pseudo-terminal, moving like the project's plant.

The official SDK opens :attr:`DynamixelEmulator.port` as its serial port. The
emulator keeps a control table per servo (model number, return delay,
operating mode, current limit, torque enable, hardware error status, goal and
present current, velocity, position), checks each instruction's CRC (a bad
one is answered with the CRC result code), and answers PING, READ, WRITE,
SYNC READ and REBOOT, and applies SYNC WRITE. A SYNC WRITE of goal current
starts a control period of the plants (:class:`~.plant.PlantAxis`); a SYNC
READ answers their quantised state (cycles are counted in SYNC READs). The Bus
Watchdog (98) acts as the e-manual says: armed (1-127, 20 ms units), a servo
that receives no instruction packet for that long sets its goal current to 0,
ignores goal writes and reads -1 (0xFF) until 0 is written. Faults for tests:
:meth:`at` schedules a change at a cycle (a servo falls silent, a burst of
corrupt status packets, a hardware error bit, a position jump).
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty

from .. import dxl_protocol as dp
from .plant import as_a_device, counts


class Servo:
    """The control table and the plant of one servo."""

    def __init__(self, dxl_id: int, plant, count_size: float, current_unit_a: float,
                 velocity_lsb: float) -> None:
        self.id = dxl_id
        self.plant = plant
        self.count_size = count_size
        self.current_unit_a = current_unit_a
        self.velocity_lsb = velocity_lsb
        t = bytearray(256)
        t[dp.MODEL_NUMBER:dp.MODEL_NUMBER + 2] = dp.XM430_W350.to_bytes(2, "little")
        t[6] = 48  # firmware version
        t[7] = dxl_id
        t[dp.RETURN_DELAY] = 250
        t[dp.OPERATING_MODE] = 3  # factory: position control
        limit = min(1193, int(plant.max_current_a / current_unit_a))  # XM430 factory: 1193
        t[dp.CURRENT_LIMIT:dp.CURRENT_LIMIT + 2] = limit.to_bytes(2, "little")
        t[dp.PRESENT_TEMPERATURE] = 30
        self.table = t
        self.silent = False
        self.corrupt = 0
        self.offset = 0.0  # position jump injected, scenario units
        self.heard_s = time.monotonic()  # the last instruction packet (the Bus Watchdog)
        self.refresh()

    @property
    def torque(self) -> bool:
        return self.table[dp.TORQUE_ENABLE] == 1

    def error_byte(self, result: int = 0) -> int:
        return result | (dp.ERR_ALERT if self.table[dp.HARDWARE_ERROR] else 0)

    def set_hardware_error(self, bits: int) -> None:
        """A hardware error (overload, overheat...): the servo also switches its torque off."""
        self.table[dp.HARDWARE_ERROR] = bits
        self.table[dp.TORQUE_ENABLE] = 0
        self.plant.set_current(0.0)

    @property
    def watchdog_tripped(self) -> bool:
        return self.table[dp.BUS_WATCHDOG] == 0xFF

    def check_watchdog(self, now_s: float) -> None:
        """Trip the Bus Watchdog if armed and nothing was heard for its time."""
        units = self.table[dp.BUS_WATCHDOG]
        if 1 <= units <= 127 and now_s - self.heard_s > units * dp.BUS_WATCHDOG_UNIT_S:
            self.table[dp.BUS_WATCHDOG] = 0xFF
            self.table[dp.GOAL_CURRENT:dp.GOAL_CURRENT + 2] = b"\x00\x00"
            self.apply_goal()

    def apply_goal(self, cycle: bool = False) -> None:
        goal = int.from_bytes(self.table[dp.GOAL_CURRENT:dp.GOAL_CURRENT + 2], "little", signed=True)
        limit = int.from_bytes(self.table[dp.CURRENT_LIMIT:dp.CURRENT_LIMIT + 2], "little")
        goal = max(-limit, min(limit, goal))
        on = self.torque and self.table[dp.OPERATING_MODE] == dp.MODE_CURRENT
        current = goal * self.current_unit_a if on else 0.0
        if cycle:
            self.plant.command_cycle(current)
        else:
            self.plant.sync()
            self.plant.set_current(current)

    def refresh(self) -> None:
        """Present current, velocity and position from the plant."""
        t = self.table
        cur = int(round(self.plant.current_a / self.current_unit_a))
        vel = int(round(self.plant.velocity / self.velocity_lsb))
        pos = counts(self.plant.position + self.offset, self.count_size)
        t[dp.PRESENT_CURRENT:dp.PRESENT_CURRENT + 2] = cur.to_bytes(2, "little", signed=True)
        t[dp.PRESENT_VELOCITY:dp.PRESENT_VELOCITY + 4] = vel.to_bytes(4, "little", signed=True)
        t[dp.PRESENT_POSITION:dp.PRESENT_POSITION + 4] = (pos & 0xFFFFFFFF).to_bytes(4, "little")

    def write(self, address: int, data: bytes, cycle: bool = False) -> int:
        """Write the table; the result code (0, or access/range error). ``cycle``: a SYNC WRITE
        of the goal current, the start of a control period."""
        if address + len(data) > 256 or address < 0:
            return dp.ERR_DATA_RANGE
        if address < dp.EEPROM_END and self.torque:
            return dp.ERR_ACCESS  # EEPROM area: torque off first
        if address <= dp.TORQUE_ENABLE < address + len(data) and data[dp.TORQUE_ENABLE - address] \
                and self.table[dp.HARDWARE_ERROR]:
            return dp.ERR_ACCESS  # a servo in hardware error needs a reboot
        if self.watchdog_tripped and address <= dp.GOAL_CURRENT < address + len(data):
            return dp.ERR_ACCESS  # tripped: goal values are read-only until 98 is cleared
        self.table[address:address + len(data)] = data
        if self.torque:
            self.plant.start_clock()
        if address <= dp.TORQUE_ENABLE < address + len(data) or \
                address <= dp.GOAL_CURRENT < address + len(data):
            self.apply_goal(cycle and address == dp.GOAL_CURRENT)
        return 0


class DynamixelEmulator:
    """Servos on one pseudo-terminal; :meth:`start` serves it from a thread.

    Parameters
    ----------
    plants : dict of id -> PlantAxis
    count_size : float
        Scenario units per count (:func:`bilateral.hardware.spec.count_size`).
    current_unit_a : float
        Goal/present current LSB, A.
    velocity_lsb : float
        Present velocity LSB in scenario units/s.
    """

    def __init__(self, plants: dict, count_size: float, current_unit_a: float = 2.69e-3,
                 velocity_lsb: float = 0.229 / 60 * 2 * math.pi) -> None:
        self.servos = {i: Servo(i, p, count_size, current_unit_a, velocity_lsb)
                       for i, p in plants.items()}
        self.master_fd, self.slave_fd = os.openpty()
        tty.setraw(self.slave_fd)
        self.port = os.ttyname(self.slave_fd)
        self.cycles = 0
        self.crc_errors_seen = 0
        self.log = []  # (cycle, instruction, id) of every write and torque change, for tests
        self._events: list = []
        self._stop = threading.Event()
        self._thread = None
        self._parser = dp.Parser()

    # -- control from tests --------------------------------------------------------------------
    def at(self, cycle: int, action) -> None:
        """Call ``action(emulator)`` before answering the SYNC READ of bus cycle ``cycle``."""
        self._events.append((int(cycle), action))
        self._events.sort(key=lambda e: e[0])

    def start(self) -> DynamixelEmulator:
        self._thread = threading.Thread(target=self._serve, name="dynamixel-emulator", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        for fd in (self.master_fd, self.slave_fd):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> DynamixelEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the bus ---------------------------------------------------------------------------------
    def _serve(self) -> None:
        as_a_device()
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master_fd], [], [], 0.02)
            now = time.monotonic()
            for servo in self.servos.values():
                servo.check_watchdog(now)
            if not ready:
                continue
            try:
                data = os.read(self.master_fd, 4096)
            except OSError:
                return
            self._parser.feed(data)
            out = bytearray()
            for dxl_id, inst, params, ok in self._parser.packets():
                for servo in self.servos.values():
                    # (every servo hears every packet; a real one resets its watchdog on
                    # instructions to it, which every packet of the loop is)
                    servo.heard_s = now
                out += self._handle(dxl_id, inst, params, ok)
            if out:
                os.write(self.master_fd, bytes(out))

    def _reply(self, servo: Servo, result: int = 0, data: bytes = b"") -> bytes:
        if servo.silent:
            return b""
        corrupt = servo.corrupt > 0
        if corrupt:
            servo.corrupt -= 1
        return dp.status(servo.id, servo.error_byte(result), data, corrupt)

    def _handle(self, dxl_id: int, inst: int, params: bytes, ok: bool) -> bytes:
        servo = self.servos.get(dxl_id)
        if not ok:
            self.crc_errors_seen += 1
            return self._reply(servo, dp.ERR_CRC) if servo is not None else b""
        if inst == dp.SYNC_READ:
            return self._sync_read(params)
        if inst == dp.SYNC_WRITE:
            address = params[0] | (params[1] << 8)
            length = params[2] | (params[3] << 8)
            for j in range(4, len(params) - length, length + 1):
                target = self.servos.get(params[j])
                if target is not None and not target.silent:
                    target.write(address, params[j + 1:j + 1 + length], cycle=True)
                    if address == dp.TORQUE_ENABLE:
                        self.log.append((self.cycles, "torque", params[j], params[j + 1]))
            return b""
        if servo is None:
            return b""
        if inst == dp.PING:
            return self._reply(servo, 0, bytes(servo.table[0:3]))
        if inst == dp.READ:
            address = params[0] | (params[1] << 8)
            length = params[2] | (params[3] << 8)
            if address + length > 256:
                return self._reply(servo, dp.ERR_DATA_RANGE)
            return self._reply(servo, 0, bytes(servo.table[address:address + length]))
        if inst == dp.WRITE:
            address = params[0] | (params[1] << 8)
            result = servo.write(address, params[2:]) if not servo.silent else 0
            if address == dp.TORQUE_ENABLE and not servo.silent:
                self.log.append((self.cycles, "torque", dxl_id, params[2]))
            return self._reply(servo, result)
        if inst == dp.REBOOT:
            servo.table[dp.HARDWARE_ERROR] = 0
            servo.table[dp.TORQUE_ENABLE] = 0
            servo.apply_goal()
            return self._reply(servo)
        return self._reply(servo, dp.ERR_INSTRUCTION)

    def _sync_read(self, params: bytes) -> bytes:
        address = params[0] | (params[1] << 8)
        length = params[2] | (params[3] << 8)
        while self._events and self._events[0][0] <= self.cycles:
            self._events.pop(0)[1](self)
        for servo in self.servos.values():
            servo.plant.sync()
            servo.refresh()
        self.cycles += 1
        out = bytearray()
        for dxl_id in params[4:]:
            servo = self.servos.get(dxl_id)
            if servo is not None:
                out += self._reply(servo, 0, bytes(servo.table[address:address + length]))
        return bytes(out)


def velocity_lsb(params, count_size: float) -> float:
    """Present-velocity LSB in scenario units/s: rev/min of the motor through its counts."""
    return params.velocity_unit_rev_min / 60.0 * params.counts_per_rev * count_size

