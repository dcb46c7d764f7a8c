"""One emulated axis: the simulated device's plant, stepped per bus cycle or on the wall clock."""

from __future__ import annotations

import math
import time

import numpy as np

from ...realtime.devices import Q_INV_MASS, Z_F_EXT, Z_V, Z_X, Z_X_INT, SimulatedDevice

CLOCKS = ("tick", "wall")
# an emulator's thread answers as a device does, whatever else runs: SCHED_FIFO just below
# the loop's default 80 where permitted (root, rtprio), else as it is
EMULATOR_PRIORITY = 70


def as_a_device() -> None:
    """Give the calling (emulator) thread real-time priority where the system permits it."""
    try:
        import os

        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(EMULATOR_PRIORITY))
    except (AttributeError, OSError):
        pass


class PlantAxis:
    """The plant of one side of a real-time configuration, as a motor behind a drive.

    Parameters
    ----------
    config : RealtimeConfig
    role : {'master', 'slave'}
        The master carries the simulated hand and the operator's intent, the
        slave the scenario's wall (exactly :class:`SimulatedDevice`).
    clock : {'tick', 'wall'}
        ``'tick'``: each new current command (:meth:`command_cycle`) advances
        the plant by one control period with that current, as the simulated
        device does per tick (deterministic: lockstep tests). ``'wall'``: every
        bus access (:meth:`sync`) first brings the plant to the control tick
        given by the monotonic time since the drive was first enabled
        (:meth:`start_clock`), with the held current (real time, for runs;
        before that the plant and the operator's intent wait).
    load_inertia : float
        Added to the moving mass/inertia (a known load for ``identify``), kg or kg·m².
    """

    def __init__(self, config, role: str, clock: str = "tick", load_inertia: float = 0.0) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"clock {clock!r} not in {CLOCKS}")
        # compile (or load) the plant kernel now, not in the first bus cycle's reply time
        SimulatedDevice(config, role).read(1)
        self.sim = SimulatedDevice(config, role)
        self.sim.enable()
        self.clock = clock
        self.period_s = self.sim.period_s
        self.max_current_a = self.sim.max_current_a
        self.set_load(load_inertia)
        self.tick = 0
        self._t0 = math.nan
        self.current_a = 0.0

    def set_load(self, load_inertia: float) -> None:
        """Change the known load (between identification runs)."""
        q = self.sim.q
        if not hasattr(self, "_inv0"):
            self._inv0 = q[Q_INV_MASS]
        q[Q_INV_MASS] = 1.0 / (1.0 / self._inv0 + load_inertia)

    def start_clock(self) -> None:
        """The drive is enabled: the wall clock's tick 0 is now (only the first call counts)."""
        if math.isnan(self._t0):
            self._t0 = time.monotonic()

    def sync(self) -> None:
        """A bus access on the wall clock: advance to now with the held current."""
        if self.clock == "wall" and not math.isnan(self._t0):
            now = time.monotonic()
            self.tick = int((now - self._t0) / self.period_s)
            self.sim.read(self.tick)

    def command_cycle(self, current_a: float) -> None:
        """A new current command: held from now (tick clock: over one period, then the next)."""
        self.sync()
        self.set_current(current_a)
        if self.clock == "tick":
            self.tick += 1
            self.sim.read(self.tick)

    def set_current(self, current_a: float) -> None:
        """The drive's current (clipped by the simulated drive to its limit)."""
        self.sim.write_current(current_a)
        self.current_a = self.sim.current_a

    @property
    def position(self) -> float:
        return float(self.sim.z[Z_X])

    @property
    def velocity(self) -> float:
        return float(self.sim.z[Z_V])

    def truth(self) -> tuple[float, float, float, float]:
        z = self.sim.z
        return float(z[Z_X]), float(z[Z_V]), float(z[Z_F_EXT]), float(z[Z_X_INT])


def counts(position: float, count_size: float) -> int:
    """The encoder's count: ``floor(x / size + 1/2)`` (the simulator's ``quantise`` in counts)."""
    return int(np.floor(position / count_size + 0.5))
