"""The emulated drives' plants: one axis of the simulated device, or one joint of a coupled arm,
stepped per bus cycle or on the wall clock."""

from __future__ import annotations

import math
import time

import numpy as np

from ...realtime.devices import SimulatedDevice
from ...sim._shared import M_INV_MASS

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
    axis : int
        Which axis of the scenario's ``sim.axes`` this motor is (its column of the
        simulated device; the other columns are stepped with zero current and unused).
    """

    def __init__(self, config, role: str, clock: str = "tick", load_inertia: float = 0.0,
                 axis: int = 0) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"clock {clock!r} not in {CLOCKS}")
        # compile (or load) the plant kernel now, not in the first bus cycle's reply time
        SimulatedDevice(config, role).read(1)
        self.sim = SimulatedDevice(config, role)
        if not 0 <= axis < self.sim.axes:
            raise ValueError(f"axis {axis} of a {self.sim.axes}-axis scenario")
        self.axis = axis
        self.sim.enable()
        self.clock = clock
        self.period_s = config.scenario.sim.period_s
        self.max_current_a = float(self.sim.max_current_a[axis])
        self._cmd = np.zeros(self.sim.axes)
        # the motor's band in the world's parameter rows (physics rows: motor_m_p0, oper_p0,
        # motor_s_p0, ...)
        self._motor_p0 = self.sim.rows[0 if self.sim.is_master_plant else 2]
        self.set_load(load_inertia)
        self.tick = 0
        self._t0 = math.nan
        self.current_a = 0.0

    def set_load(self, load_inertia: float) -> None:
        """Change the known load (between identification runs)."""
        row, a = self._motor_p0 + M_INV_MASS, self.axis
        if not hasattr(self, "_inv0"):
            self._inv0 = self.sim.p[row, a]
        self.sim.p[row, a] = 1.0 / (1.0 / self._inv0 + load_inertia)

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
            self.sim.read(self.tick + 1)  # the state first, then the tick (as PlantArm's)
            self.tick += 1

    def set_current(self, current_a: float) -> None:
        """The drive's current (clipped by the simulated drive to its limit)."""
        self._cmd[self.axis] = current_a
        self.sim.write_current(self._cmd)
        self.current_a = float(self.sim.current_a[self.axis])

    @property
    def position(self) -> float:
        return float(self.sim.s[self.sim.x_row, self.axis])

    @property
    def velocity(self) -> float:
        return float(self.sim.s[self.sim.v_row, self.axis])

    def truth(self) -> tuple[float, float, float, float]:
        return tuple(float(row[self.axis]) for row in self.sim.truth())


def counts(position: float, count_size: float) -> int:
    """The encoder's count: ``floor(x / size + 1/2)`` (the simulator's ``quantise`` in counts)."""
    return int(np.floor(position / count_size + 0.5))


class PlantArm:
    """The coupled plant of one arm behind n drives: the arm world's own ``ArmPlant`` sub-steps.

    One :class:`~bilateral.realtime.joint_device.SimulatedJoints` (the side's device of
    joints: ``M(q) q'' + C q' + g = tau + J^T F``, the hand or the wall on the tip) shared
    by the n emulated drives (:meth:`joint`: one id a joint). The joints are coupled, so
    they cannot advance one by one as :class:`PlantAxis` does: on the tick clock the arm
    advances one control period once every joint has taken its command of the cycle (a
    SYNC WRITE, or one CAN command frame per motor), each with its own current; on the
    wall clock every access brings the whole arm to the tick of the monotonic time.

    Parameters
    ----------
    config : RealtimeConfig
    role : str
        The arm's device name (``master``, ``slave``).
    clock : {'tick', 'wall'}
    """

    def __init__(self, config, role: str, clock: str = "tick") -> None:
        from ...realtime.joint_device import SimulatedJoints

        if clock not in CLOCKS:
            raise ValueError(f"clock {clock!r} not in {CLOCKS}")
        # compile (or load) the plant now, not in the first bus cycle's reply time
        SimulatedJoints(config, role).read(1)
        self.sim = SimulatedJoints(config, role)
        self.sim.enable()
        self.clock = clock
        self.period_s = config.scenario.sim.period_s
        self.joints = self.sim.axes
        self._cmd = np.zeros(self.joints)
        self._taken = [False] * self.joints
        self.tick = 0
        self._t0 = math.nan

    def joint(self, j: int) -> ArmJoint:
        """Joint ``j``'s drive (the plant interface of :class:`PlantAxis`)."""
        if not 0 <= j < self.joints:
            raise ValueError(f"joint {j} of a {self.joints}-joint arm")
        return ArmJoint(self, j)

    def start_clock(self) -> None:
        if math.isnan(self._t0):
            self._t0 = time.monotonic()

    def sync(self) -> None:
        if self.clock == "wall" and not math.isnan(self._t0):
            self.tick = int((time.monotonic() - self._t0) / self.period_s)
            self.sim.read(self.tick)

    def set_current(self, j: int, current_a: float) -> None:
        self._cmd[j] = current_a
        self.sim.write_current(self._cmd)

    def command_cycle(self, j: int, current_a: float) -> None:
        """Joint ``j``'s command of a cycle; the last joint's advances the arm (tick clock)."""
        self.sync()
        self.set_current(j, current_a)
        if self.clock != "tick":
            return
        self._taken[j] = True
        if all(self._taken):
            self._taken = [False] * self.joints
            # the new tick is published once the arm is there: a reader of ``tick`` in
            # another thread (the tests) must never see it ahead of the state
            self.sim.read(self.tick + 1)
            self.tick += 1

    def waiting(self, j: int) -> bool:
        """Joint ``j`` has its command of this cycle and the arm has not advanced yet."""
        return self._taken[j]


class ArmJoint:
    """One joint of a :class:`PlantArm` as one emulated drive (the interface of :class:`PlantAxis`)."""

    def __init__(self, arm: PlantArm, j: int) -> None:
        self.arm, self.j = arm, j
        self.max_current_a = float(arm.sim.max_current_a[j])

    def start_clock(self) -> None:
        self.arm.start_clock()

    def sync(self) -> None:
        self.arm.sync()

    def command_cycle(self, current_a: float) -> None:
        self.arm.command_cycle(self.j, current_a)

    def set_current(self, current_a: float) -> None:
        self.arm.set_current(self.j, current_a)

    @property
    def waiting(self) -> bool:
        return self.arm.waiting(self.j)

    @property
    def tick(self) -> int:
        """The arm's control ticks so far (every joint's)."""
        return self.arm.tick

    @property
    def current_a(self) -> float:
        return float(self.arm.sim.current_a[self.j])

    @property
    def position(self) -> float:
        return float(self.arm.sim.q[self.j])

    @property
    def velocity(self) -> float:
        return float(self.arm.sim.qd[self.j])

    def truth(self) -> tuple[float, float, float, float]:
        return tuple(float(row[self.j]) for row in self.arm.sim.truth())


def emulated_plants(config, role: str, clock: str, ids) -> dict:
    """The emulated drives of a side, by id: one :class:`PlantAxis` per axis (id ``ids[a]`` is
    axis ``a``), or, for a device of joints (an arm), the joints of one :class:`PlantArm`
    (id ``ids[j]`` is joint ``j``)."""
    from ...realtime.worlds import world_sides

    if world_sides(config.scenario)[role].joints:
        arm = PlantArm(config, role, clock)
        return {i: arm.joint(j) for j, i in enumerate(ids)}
    return {i: PlantAxis(config, role, clock, axis=a) for a, i in enumerate(ids)}
