"""Device interface of the real-time loop (n axes), and a simulated backend stepping the world's plant.

A device is what the loop talks to on each side: it reads the encoders and the
currents of its n axes, takes n current commands, and can be enabled and
disabled. The loop's estimators (velocity, DOB, RFOB: :mod:`bilateral.devices`)
and the world's step sit above it and do not know whether the motors are real.

:class:`SimulatedDevice` steps the world's own plant phase (its side's half of
the world's physics phase, :func:`bilateral.sim._shared.hand_master_physics` or
``wall_slave_physics``, or with a plug-in hand's or wall's law the world's phase built for
that one device, :func:`bilateral.sim.plant_halves.plant_halves`: ``motor_substep`` with
Karnopp friction, the hand impedance on the master, the wall on the slave) on
its own copy of the world's row layout, one column per axis, through one control
period per tick, with the currents held over the period exactly as the
simulator's sample loop does: there is no second integrator. A real drive is a
subclass of :class:`DeviceInterface`; ``docs/realtime.md`` ("Writing a driver")
and :mod:`bilateral.realtime.driver_template` show what to fill in.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..plants.motor import quantise
from ..plants.operator import intended_motion, intent_seed
from ..sim._shared import hand_master_physics, wall_slave_physics
from ..sim.plant_halves import tick_force, tick_inputs


class DeviceInterface(ABC):
    """What the real-time loop needs from the motors and drives of one side (n axes).

    Every method is called from the loop, once per tick, so it must return
    within a few tens of microseconds and must not allocate or block. Arrays
    are of shape ``(axes,)``, axis ``a`` of the scenario's ``sim.axes``.

    Attributes
    ----------
    axes : int
        Number of axes (motors) of the device.
    max_current_a : ndarray, shape (axes,)
        Each drive's own current limit, A (commands are clipped to it).
    """

    axes: int = 1
    max_current_a: np.ndarray

    @abstractmethod
    def enable(self) -> None:
        """Power the drives (current commands take effect from now on)."""

    @abstractmethod
    def disable(self) -> None:
        """Cut the drives' currents (and their power stages where they have one). Idempotent."""

    @abstractmethod
    def read(self, tick: int) -> tuple[np.ndarray, np.ndarray]:
        """Encoder positions (m) and measured currents (A) at the start of tick ``tick``.

        Two ``(axes,)`` arrays owned by the device (preallocated, valid until the
        next call).
        """

    @abstractmethod
    def write_current(self, current_a: np.ndarray) -> None:
        """Command the currents ``(axes,)``, A, held until the next command."""

    def truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """True positions, velocities, external forces and operator intents, ``(axes,)`` each.

        NaN for a real device (only a simulation knows them).
        """
        nan = self.__dict__.get("_nan_truth")
        if nan is None:
            nan = self._nan_truth = tuple(np.full((4, self.axes), math.nan))
        return nan


def load_recorded_intent(path: str | Path, t: np.ndarray, axes: int = 1, column: str = "x_int",
                         until_s: float | None = None, axis_kind: str = "linear"
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Intended motion from a file, resampled on the tick times ``t``: the simulator's reader.

    :func:`bilateral.plants.recorded.recorded_motion` (the formats of
    ``operator.intent = 'file'``: a ``.csv`` with a header ``t [s], x_int [mm]``, an
    ``.npz`` or ``.mat`` with ``t``, the column and their units, a run's own
    ``trajectory.npz``), piecewise-linear between the recorded samples, the velocity the
    slope of the segment. One axis reads ``column``; axis ``a`` of ``axes > 1`` reads
    ``column[a]`` (a trajectory's ``(1, T, n)`` signal, or a CSV column named so). The
    recording must cover ``t <= until_s`` (the run; every tick by default); the ticks
    after it hold its last position at rest. Returns ``(T,)`` arrays for ``axes = 1``,
    else ``(axes, T)``; an unfit file is refused in one line naming it and the column.
    """
    from ..plants.operator import INTENT_LIMIT_M
    from ..plants.recorded import recorded_motion

    t = np.asarray(t, dtype=float)
    n = t.size if until_s is None else int(np.searchsorted(t, until_s + 1e-12, side="right"))
    xs, vs = [], []
    for a in range(axes):
        name = column if axes == 1 else f"{column}[{a}]"
        x, v = recorded_motion(path, name, t[:n], "linear", "realtime.operator_file",
                               INTENT_LIMIT_M, axis_kind)
        # past the recording's end (the shutdown ramp's ticks) the intent rests where it ended
        xs.append(np.concatenate([x, np.full(t.size - n, x[-1])]))
        vs.append(np.concatenate([v, np.zeros(t.size - n)]))
    x, v = np.stack(xs), np.stack(vs)
    return (x[0], v[0]) if axes == 1 else (x, v)


def _operator_of(sc, role: str | None):
    """The operator section and intent seed of the master ``role`` in one axis scenario.

    ``master`` (or no role): ``[operator]``, seeded by
    :func:`~bilateral.plants.operator.intent_seed`; ``master.i`` of a world with an
    operator per master (the multilateral world's ``[operator.i]``): its own section and
    the seed its simulator gives it (:func:`bilateral.worlds.multilateral._operator_seed`).
    """
    _, dot, index = (role or "").partition(".")
    name = f"operator.{index}" if dot else "operator"
    if dot and name in sc.sections:
        from ..worlds.multilateral import _operator_seed

        return sc.sections[name], _operator_seed(sc.sim, int(index))
    return sc.operator, intent_seed(sc.sim)


def operator_intent(config, role: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The intended motion of every axis on the run's ticks, ``(axes, ticks)`` each.

    The scenario's (axis ``a`` seeded by :func:`~bilateral.plants.operator.intent_seed`,
    as in simulation; the master ``role``'s own operator where each master has one) or
    the recorded one (``realtime.operator_source = 'file'``).
    Two ticks past the duration: the loop runs on into the shutdown ramp, where the
    last value is held. The master's simulated hand follows it and a
    position-controlled network master tracks it.
    """
    sc, rt = config.scenario, config.realtime
    period = sc.sim.period_s
    t = np.arange(int(round(sc.sim.duration_s / period)) + 2) * period
    axes = sc.axis_scenarios()
    if rt.operator_source == "file":
        x, v = load_recorded_intent(rt.operator_file, t, len(axes), rt.operator_column,
                                    sc.sim.duration_s, sc.sim.axis_kind)
        x, v = np.atleast_2d(x), np.atleast_2d(v)
    else:
        motions = [_scenario_motion(op, t, seed, sc.sim.duration_s)
                   for op, seed in (_operator_of(a, role) for a in axes)]
        x, v = np.stack([m[0] for m in motions]), np.stack([m[1] for m in motions])
    return np.ascontiguousarray(x), np.ascontiguousarray(v)


def _scenario_motion(op, t: np.ndarray, seed, until_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The scenario operator's intent on the ticks ``t``; a recorded one (``'file'``,
    ``'force-file'``) covers the run only, so the ticks after ``until_s`` hold its end."""
    if op.intent not in ("file", "force-file"):
        return intended_motion(op, t, seed)
    n = int(np.searchsorted(t, until_s + 1e-12, side="right"))
    x, v = intended_motion(op, t[:n], seed)
    return np.concatenate([x, np.full(t.size - n, x[-1])]), np.concatenate([v, np.zeros(t.size - n)])


@njit(cache=True)
def quantise_axes(out, x, resolution):
    """``out[a] = quantise(x[a], resolution[a])``: the encoder readings of n axes."""
    for a in range(out.shape[0]):
        out[a] = quantise(x[a], resolution[a])


@njit(cache=True)
def advance_world_plant(master, p, s, rows, n_sub, dt, intent_x, intent_v, k0, k1, current,
                        f_ext):
    """Ticks ``k0 .. k1 - 1`` of one side's half of the world's physics phase, currents held.

    Per tick, as the simulator's sample: the intent at the tick's start in the
    world's intent rows, the force sum zeroed, the held currents in the current
    rows, then ``hand_master_physics`` (``master``) or ``wall_slave_physics``; the
    external force's sample mean in ``f_ext``. One compiled call per tick.
    """
    lanes = s.shape[1]
    for k in range(k0, k1):
        tick_inputs(master, s, rows, intent_x, intent_v, k, current)
        if master:
            hand_master_physics(p, s, lanes, n_sub, dt, rows)
        else:
            wall_slave_physics(p, s, lanes, n_sub, dt, rows)
        tick_force(master, s, rows, n_sub, f_ext)


class SimulatedDevice(DeviceInterface):
    """The world's plant for one side, stepped one control period per tick, n axes.

    Parameters
    ----------
    config : RealtimeConfig
    role : str
        The side's device name (a key of the world's ``RT_SIDES``). A side whose
        plant is the hand's half (``hand_master_physics``) carries the operator
        (hand impedance, or a scripted or recorded intent), the other the wall.

    Notes
    -----
    Holds its own copy of the world's ``P``/``S`` (the simulator's assembly, one
    column per axis) and, per tick, sets the intent at the tick's start, zeroes
    the force sum, holds the commanded currents and calls the side's ``plant``
    (:class:`bilateral.sim._shared.SideSteps`): the simulator's sub-steps, bit for
    bit. ``realtime.operator_source = 'script'`` moves the handle exactly along the
    intent instead (no plant: a kinematic operator, ``f_ext`` NaN).
    """

    def __init__(self, config, role: str) -> None:
        from .worlds import world_arrays, world_sides

        sc = config.scenario
        side = world_sides(sc)[role]
        self.p, self.s = world_arrays(sc)
        n = self.axes = self.s.shape[1]
        if side.plant in (hand_master_physics, wall_slave_physics):
            self._advance = advance_world_plant
        elif side.advance is not None and side.operator is not None:
            # a half of the world's own phase (a plug-in's hand or wall): the world's tick loop
            self._advance = side.advance
        else:
            raise ConfigError("world", f"no simulated device for the {role} plant of world "
                              f"{sc.world!r}", "a world whose plants are _shared's halves, or "
                              "sim/plant_halves.py's with SideSteps.advance and operator")
        self.is_master_plant = side.holds_operator
        self.rows = side.physics_rows
        self.x_row, self.v_row = side.true_rows[:2]
        self.n_sub = int(sc.sim.substeps)
        self.dt = sc.sim.period_s / self.n_sub
        self.resolution_m = np.ascontiguousarray(self.p[side.dev_p.resolution])
        self.max_current_a = np.array(self.p[side.dev_p.max_current])
        if self.is_master_plant:
            self.intent_x, self.intent_v = operator_intent(config, role)
        else:
            ticks = int(round(sc.sim.duration_s / sc.sim.period_s)) + 2
            self.intent_x, self.intent_v = np.zeros((n, ticks)), np.zeros((n, ticks))
        self.kinematic = self.is_master_plant and config.realtime.operator_source == "script"
        if self.kinematic:
            self.s[self.x_row] = self.intent_x[:, 0]
            self.s[self.v_row] = self.intent_v[:, 0]
        self.f_ext = np.full(n, math.nan)
        self.x_int = np.array(self.intent_x[:, 0])
        self.position = np.zeros(n)
        self.current_a = np.zeros(n)
        self.tick = 0
        self.enabled = False
        self._truth = (self.s[self.x_row], self.s[self.v_row], self.f_ext, self.x_int)

    def enable(self) -> None:
        self.enabled = True

    def disable(self) -> None:
        self.enabled = False
        self.current_a[:] = 0.0

    def read(self, tick: int) -> tuple[np.ndarray, np.ndarray]:
        s = self.s
        last = self.intent_x.shape[1] - 1
        if tick > self.tick:
            if self.kinematic:
                s[self.x_row] = self.intent_x[:, min(tick, last)]
                s[self.v_row] = self.intent_v[:, min(tick, last)]
            else:
                # this side's half of the world's physics phase, tick by tick, currents held
                self._advance(self.is_master_plant, self.p, s, self.rows, self.n_sub, self.dt,
                              self.intent_x, self.intent_v, self.tick, tick, self.current_a,
                              self.f_ext)
            self.tick = tick
        self.x_int[:] = self.intent_x[:, min(self.tick, last)]
        quantise_axes(self.position, s[self.x_row], self.resolution_m)
        return self.position, self.current_a

    def write_current(self, current_a: np.ndarray) -> None:
        if not self.enabled:
            self.current_a[:] = 0.0
            return
        np.clip(current_a, -self.max_current_a, self.max_current_a, out=self.current_a)

    def truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self._truth
