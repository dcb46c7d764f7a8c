"""Emulated hardware in the lockstep pair of rt_helpers: both sides on Dynamixel or CAN emulators."""

from __future__ import annotations

import contextlib
import sys

import numpy as np
from rt_helpers import KEY, SESSION, Pair

from bilateral.hardware.can_mit import CanMitDevice
from bilateral.hardware.dynamixel import DynamixelDevice
from bilateral.hardware.emulators.dynamixel_pty import DynamixelEmulator, velocity_lsb
from bilateral.hardware.emulators.mit_can import MitEmulator
from bilateral.hardware.emulators.plant import emulated_plants
from bilateral.hardware.spec import count_size, parse_device_spec, torque_constants
from bilateral.realtime.devices import SimulatedDevice
from bilateral.realtime.link import Link
from bilateral.realtime.packets import Codec
from bilateral.realtime.run import peer_bounds
from bilateral.realtime.side import Side
from bilateral.realtime.timing import FakeClock
from bilateral.realtime.transport import mock_pair

# lockstep runs: the SDK waits for each status packet; timing is not under test there (a
# missing packet is waited for 2 x 100 ms), and a loaded CI machine, whose stalls of the
# whole process reach tens of ms, must not make three in a row late (nor trip the servo's
# Bus Watchdog between two ticks: kill -9 in test_hw_loopback.py tests it on a wall clock)
DXL_Q, CAN_Q = "latency_timer_ms=100&bus_watchdog_ms=0", "frame_timeout_ms=200"


@contextlib.contextmanager
def fast_thread_switching():
    """The SDK busy-waits for the emulator thread in the same process: switch every 0.1 ms."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


def _plants(cfg, role: str, clock: str, ids) -> dict:
    """One emulated motor per id: id ``ids[a]`` is axis ``a`` of the scenario (an arm: joint
    ``a`` of one coupled plant, :func:`~bilateral.hardware.emulators.plant.emulated_plants`)."""
    return emulated_plants(cfg, role, clock, ids)


def dynamixel(cfg, role: str, query: str = "", ids=(1,), clock: str = "tick"):
    """``(device, emulator)``: servos ``ids`` on a started pty emulator of the side's plant."""
    q = f"ids={','.join(map(str, ids))}&{DXL_Q}&{query}".strip("&")
    _, params = parse_device_spec(f"dynamixel:pty?{q}")
    size = count_size(params, cfg.scenario)
    emu = DynamixelEmulator(_plants(cfg, role, clock, ids), size,
                            params.current_unit_a, velocity_lsb(params, size)).start()
    _, params = parse_device_spec(f"dynamixel:{emu.port}?{q}")
    dev = DynamixelDevice(params, cfg, role)
    dev.moves_in_wall_time = clock == "wall"
    return dev, emu


def can_mit(cfg, role: str, query: str = "", ids=(1,), clock: str = "tick",
            channel: str | None = None):
    """``(device, emulator)``: motors ``ids`` on a started virtual-bus emulator of the side's plant."""
    channel = channel or f"hw-test-{role}-{id(cfg)}"
    q = f"ids={','.join(map(str, ids))}&interface=virtual&{CAN_Q}&{query}".strip("&")
    _, params = parse_device_spec(f"can:{channel}?{q}")
    k_t = dict(zip(ids, torque_constants(params, cfg.scenario, role), strict=True))
    emu = MitEmulator(_plants(cfg, role, clock, ids), params, k_t, channel).start()
    dev = CanMitDevice(params, cfg, role)
    dev.moves_in_wall_time = clock == "wall"
    return dev, emu


def pair_with(cfg, dev_m, dev_s, start_s: float = 100.0, log_m=None, log_s=None) -> Pair:
    """rt_helpers.pair with the given devices."""
    clock = FakeClock(start_s)
    wire_m, wire_s = mock_pair()
    rt, period = cfg.realtime, cfg.period_s
    axes = cfg.scenario.sim.axes
    link_m = Link(wire_m, Codec(KEY, "master", axes), SESSION, 0.0, start_s, period, rt, None,
                  bounds=peer_bounds(cfg, "master"))
    link_s = Link(wire_s, Codec(KEY, "slave", axes), SESSION, 0.0, start_s, period, rt, None,
                  bounds=peer_bounds(cfg, "slave"))
    master = Side("master", cfg, dev_m, link_m, clock, start_s, log_m)
    slave = Side("slave", cfg, dev_s, link_s, clock, start_s, log_s)
    return Pair(cfg, clock, master, slave, wire_m, wire_s, start_s)


def run_positions(p: Pair, n: int, truth_m, truth_s) -> np.ndarray:
    """Step ``n`` ticks; ``(n, 2, axes)`` true positions (master, slave) after each."""
    out = np.full((n, 2, p.cfg.scenario.sim.axes), np.nan)
    for j in range(n):
        p.step(1)
        out[j, 0] = truth_m()
        out[j, 1] = truth_s()
    return out


def run_settled(p: Pair, n: int, plants_m, plants_s, timeout_s: float = 5.0) -> np.ndarray:
    """Step ``n`` ticks; ``(n, 2, axes)`` true positions of the emulated plants after each tick's
    current command has been served.

    A backend's write returns once the command is sent; the emulator's thread steps its plant
    (tick clock: one period per command) when it serves it, so reading the plant right after
    the tick would race it. Row ``j`` is the plants after command ``j``: the state of tick
    ``j + 1``, which a simulated device shows after tick ``j + 1``'s read.
    """
    import time

    plants = [*plants_m, *plants_s]
    out = np.full((n, 2, len(plants_m)), np.nan)
    for j in range(n):
        p.step(1)
        deadline = time.monotonic() + timeout_s
        while any(pl.tick < j + 1 for pl in plants):
            if time.monotonic() > deadline:
                raise AssertionError(f"tick {j}: plant ticks {[pl.tick for pl in plants]}")
            time.sleep(0)
        out[j, 0] = [pl.position for pl in plants_m]
        out[j, 1] = [pl.position for pl in plants_s]
    return out


class Perturbed(SimulatedDevice):
    """A simulated device whose plant gets ``di`` more current, or whose encoder reads ``dx`` more,
    at tick ``at`` only (impulse responses of the loop's error dynamics)."""

    def __init__(self, cfg, role, at: int, di: float = 0.0, dx: float = 0.0) -> None:
        super().__init__(cfg, role)
        self.at, self.di, self.dx = at, di, dx
        self._k = 0

    def read(self, tick: int):
        self._k = tick
        x, i = super().read(tick)
        return (x + self.dx if tick == self.at else x), i

    def write_current(self, current_a) -> None:
        super().write_current(current_a)
        if self._k == self.at:
            self.current_a += self.di
