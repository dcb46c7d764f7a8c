"""A simulated device of several coupled joints: the world's own plant block over its joints.

:class:`SimulatedJoints` is :class:`~bilateral.realtime.devices.SimulatedDevice` for a side
whose device is one column of joints (:attr:`bilateral.sim._shared.SideSteps.joints`: an
arm): its own copy of the world's ``P``/``S`` (the simulator's assembly), and per tick, as
the simulator's sample does before its physics phase, the world's profiles at the tick's
start in their rows (the hand's intended point), the plant's force sums zeroed, the held
currents in each joint's current row, then the side's ``plant`` (the world's physics phase
of that device: ``ArmPlant``'s coupled ``M(q)`` sub-steps with the hand or the wall on the
tip; with a plug-in wall or hand, the arm's half of the plug-in variant's phase, their laws
compiled in: :func:`bilateral.worlds.arm_rt.sides_of_variant`). There is no second
integrator: its motion is the simulation's for the same currents.
"""

from __future__ import annotations

import math

import numpy as np

from ..plants.motor import quantise
from .devices import DeviceInterface
from .worlds import gather, scatter, world_arrays, world_sides, write_profile


class SimulatedJoints(DeviceInterface):
    """The world's plant of one side whose device has n coupled joints, one period per tick.

    Parameters
    ----------
    config : RealtimeConfig
    role : str
        The side's device name (a key of its world's sides with ``joints``).

    Notes
    -----
    ``axes`` is the joint count (the device's channels); ``read`` gives the joints'
    encoder angles (rad, quantised as the simulator's encoder) and currents (A).
    ``truth()``: true joint angles and velocities per joint; the tip's external force
    (the hand's on the master, the wall's on the slave: sample means, N) and the hand's
    intended tip point (m) in channels 0 and 1 (x, y), NaN in any further channel.
    """

    def __init__(self, config, role: str) -> None:
        sc = config.scenario
        side = world_sides(sc)[role]
        if not side.joints:
            raise ValueError(f"the {role} side of world {sc.world!r} has no joints")
        self.p, self.s = world_arrays(sc)
        joints = side.joints
        n = self.axes = len(joints)
        self.plant = side.plant
        self.n_sub = int(sc.sim.substeps)
        self.dt = sc.sim.period_s / self.n_sub
        ticks = int(round(sc.sim.duration_s / sc.sim.period_s)) + 2
        self.profile = np.ascontiguousarray(side.profiles(sc, np.arange(ticks) * sc.sim.period_s))
        self.profile_rows = np.array(side.profile_rows, dtype=np.int64)
        self.sum_rows = np.array(side.sum_rows, dtype=np.int64)
        self._cols = np.zeros(n, dtype=np.int64)
        self._i_rows = np.array([j.dev_s.i_prev for j in joints], dtype=np.int64)
        self._x_rows = np.array([j.x for j in joints], dtype=np.int64)
        self._v_rows = np.array([j.v for j in joints], dtype=np.int64)
        self.resolution_rad = np.array([self.p[j.dev_p.resolution, 0] for j in joints])
        self.max_current_a = np.array([self.p[j.dev_p.max_current, 0] for j in joints])
        self.position = np.zeros(n)
        self.current_a = np.zeros(n)
        self.q, self.qd = np.zeros(n), np.zeros(n)
        self.f_ext, self.x_int = np.full(n, math.nan), np.full(n, math.nan)
        self.tick = 0
        self.enabled = False
        self._truth = (self.q, self.qd, self.f_ext, self.x_int)
        self._update_truth()

    def enable(self) -> None:
        self.enabled = True

    def disable(self) -> None:
        self.enabled = False
        self.current_a[:] = 0.0

    def advance(self, tick: int) -> None:
        """Ticks ``self.tick .. tick - 1`` of the plant, the currents held (the simulator's sample)."""
        p, s = self.p, self.s
        for k in range(self.tick, tick):
            write_profile(s, self.profile_rows, self.profile, k)
            for row in self.sum_rows:
                s[row, 0] = 0.0
            scatter(s, self._i_rows, self._cols, self.current_a)
            self.plant(p, s, 1, self.n_sub, self.dt, 0)
        self.tick = max(self.tick, tick)
        self._update_truth()

    def _update_truth(self) -> None:
        s = self.s
        gather(self.q, s, self._x_rows, self._cols)
        gather(self.qd, s, self._v_rows, self._cols)
        if self.tick > 0:
            for c, row in enumerate(self.sum_rows[:2]):
                self.f_ext[c] = s[row, 0] / self.n_sub
        # the hand's intended tip point: the profiles' first two rows (x_int, y_int)
        k = min(self.tick, self.profile.shape[1] - 1)
        self.x_int[:2] = self.profile[:2, k]

    def read(self, tick: int) -> tuple[np.ndarray, np.ndarray]:
        if tick > self.tick:
            self.advance(tick)
        for c in range(self.axes):
            self.position[c] = quantise(self.q[c], self.resolution_rad[c])
        return self.position, self.current_a

    def write_current(self, current_a: np.ndarray) -> None:
        if not self.enabled:
            self.current_a[:] = 0.0
            return
        np.clip(current_a, -self.max_current_a, self.max_current_a, out=self.current_a)

    def truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self._truth
