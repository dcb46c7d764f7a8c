"""What the hardware backends share: n-axis buffers, latched named faults, bus time, the summary.

A backend is a :class:`~bilateral.realtime.devices.DeviceInterface` of n axes
(one per id, in id order, axis ``a`` of the scenario's ``sim.axes``):
``max_current_a`` of shape ``(axes,)``, ``enable``/``disable``,
``read(tick) -> (position, current)`` into arrays it owns,
``write_current(current)``, ``truth()`` (NaN: a real device); plus what
``bilateral rt`` reports about hardware (``summary``, ``save_log``, ``close``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..errors import ConfigError
from ..realtime.devices import DeviceInterface
from . import causes as hc
from .causes import hw_cause_names


def joint_arm(scenario, role: str | None):
    """The arm section of ``role`` when its real-time side is one device of joints (the arm
    world: one id a joint), else None."""
    if role is None:
        return None
    from ..realtime.worlds import RT_WORLDS, world_sides

    if scenario.world not in RT_WORLDS or not world_sides(scenario)[role].joints:
        return None
    return scenario.sections[role]


def check_device_axes(params, scenario, role: str | None = None) -> None:
    """One line when the device does not fit the scenario: its ids are not the scenario's
    ``sim.axes`` axes (one id an axis) or, for an arm, the arm's joints (one id a joint,
    revolute: ``axis_kind = rotary``), or its ``axis_kind`` is not ``sim.axis_kind`` (counts
    would be read as rad in a scenario of metres, or the reverse)."""
    arm = joint_arm(scenario, role)
    if arm is not None:
        ids = tuple(params.ids)
        if params.axis_kind != "rotary":
            raise ConfigError("device.axis_kind", f"{params.axis_kind!r} for the {role} arm's "
                              "revolute joints", "axis_kind=rotary in the device spec")
        if len(ids) != arm.joints:
            raise ConfigError("device.ids", f"the device has {len(ids)} axes (ids="
                              f"{','.join(map(str, ids))}), the {role} arm has {arm.joints} joints",
                              f"{arm.joints} ids, one a joint in joint order")
        return
    if params.axis_kind != scenario.sim.axis_kind:
        raise ConfigError("device.axis_kind", f"{params.axis_kind!r} (the device's counts in "
                          f"{'rad' if params.axis_kind == 'rotary' else 'm'}), the scenario "
                          f"sim.axis_kind = {scenario.sim.axis_kind!r}",
                          f"axis_kind={scenario.sim.axis_kind} in the device spec, or a scenario "
                          f"with sim.axis_kind = {params.axis_kind!r}")
    n, ids = scenario.sim.axes, tuple(params.ids)
    if len(ids) != n:
        raise ConfigError("device.ids", f"the device has {len(ids)} axes (ids="
                          f"{','.join(map(str, ids))}), the scenario sim.axes = {n}",
                          f"{n} ids, or sim.axes = {len(ids)}")


def drive_limits_a(scenario, role: str) -> np.ndarray:
    """Each axis's current limit, A: its motor's ``max_force_n`` over its nominal ``K``
    (an arm's joint: its ``max_currents_a``)."""
    arm = joint_arm(scenario, role)
    if arm is not None:
        return np.array(arm.max_currents_a, dtype=float)
    out = []
    for sc in scenario.axis_scenarios():
        motor = sc.master if role == "master" else sc.slave
        out.append(motor.max_force_n / sc.estimators.nominal_force_constant_n_per_a)
    return np.array(out, dtype=float)


class HardwareDevice(DeviceInterface):
    """Base of the backends: buffers, fault latch, position-jump check, per-tick bus time.

    Parameters
    ----------
    params : AxisParams
        With ``ids`` (one axis each).
    count_size : float
        Scenario units per count (rad or m).
    max_current_a : float or array_like, shape (axes,)
        The loop's current limit per axis, A (:func:`drive_limits_a`).
    period_s : float
    n_log : int
        Ticks of bus time kept (a ring; the summary covers the kept ones).
    """

    kind = "hardware"
    #: the axes move in wall-clock time (hardware; emulators on the wall clock). False for
    #: emulated plants that advance one period per tick (lockstep runs), where the wall time
    #: between readings says nothing about the motion
    moves_in_wall_time = True

    def __init__(self, params, count_size: float, max_current_a, period_s: float,
                 n_log: int = 1 << 16) -> None:
        self.params = params
        self.ids = tuple(params.ids)
        self.axes = len(self.ids)
        self.count_size = float(count_size)
        self.period_s = float(period_s)
        self.max_current_a = np.array(np.broadcast_to(np.asarray(max_current_a, dtype=float),
                                                      (self.axes,)))
        self.position = np.zeros(self.axes)
        self.current = np.zeros(self.axes)
        self.velocity = np.zeros(self.axes)
        self.command = np.zeros(self.axes)
        self._nan3 = np.full(self.axes, math.nan)
        self._last_pos = np.full(self.axes, math.nan)
        self._last_tick = -1
        self._last_asked_s = math.nan
        self.hw_causes = 0
        self.fault_text = ""
        self.fault_tick = -1
        self.enabled = False
        self.bus_s = np.full(n_log, math.nan)
        self.n_bus = 0
        self.tick = 0
        self.torque_off_ok = None

    # -- faults ----------------------------------------------------------------------------------
    @property
    def faulted(self) -> bool:
        return self.hw_causes != 0

    def fault(self, cause: int, text: str) -> None:
        """Latch a named cause (the first one's text is kept): the last good reading is held,
        the current is zero from now on, and :attr:`faulted` makes the loop go safe."""
        if not self.hw_causes:
            self.fault_text = text
            self.fault_tick = self.tick
            self.position[:] = self._last_pos if np.all(np.isfinite(self._last_pos)) else 0.0
        self.hw_causes |= cause
        self.current[:] = 0.0
        self.command[:] = 0.0

    def port_lost(self, err: BaseException) -> None:
        """The port or bus vanished under the loop (``err``): latch ``port_lost``; from now on
        nothing is sent (disable and close are best-effort)."""
        self.fault(hc.HW_PORT_LOST, f"{self.kind} port lost: {type(err).__name__}: {err}")

    def clip_command(self, current) -> None:
        """``command`` from ``current``: clipped to the limit; zero when disabled, faulted or
        not finite (NaN compares false both ways: it must not reach the wire, nor raise)."""
        lim = self.max_current_a
        for a in range(self.axes):
            c = current[a] if (self.enabled and not self.hw_causes) else 0.0
            if not math.isfinite(c):
                c = 0.0
            self.command[a] = lim[a] if c > lim[a] else (-lim[a] if c < -lim[a] else c)

    def check_jump(self, tick: int, asked_s: float) -> int:
        # (the reading is kept as the last good one only when no axis jumped)
        """The first axis whose new position moved further than ``max_speed`` allows, or -1.

        ``asked_s`` is when the request this reading answers was sent (``perf_counter``):
        the reading is of a moment after it. The time an axis had to move is the ticks
        between the readings; on the wall clock (:attr:`moves_in_wall_time`) at least from
        the previous reading's request to now, because a process stalled between a request
        and its answer (or between an answer and its reading) lets the axis move for the
        whole stall while the tick count says one period (seen on emulators: 120 ms
        stalls, 4-7 mm at 2 m/s "in 1 tick").
        """
        if self._last_tick >= 0:
            dt = max(1, tick - self._last_tick) * self.period_s
            if self.moves_in_wall_time:
                dt = max(dt, time.perf_counter() - self._last_asked_s)
            allowed = self.params.max_speed * dt + 2.0 * self.count_size
            for a in range(self.axes):
                if abs(self.position[a] - self._last_pos[a]) > allowed:
                    return a
        self._last_pos[:] = self.position
        self._last_tick = tick
        self._last_asked_s = asked_s
        return -1

    def jump_text(self, a: int, what: str) -> str:
        return (f"{what} {self.ids[a]}: position jumped from {self._last_pos[a]:.6g} to "
                f"{self.position[a]:.6g} in {self.tick - self._last_tick} tick(s) "
                f"(max_speed {self.params.max_speed:g}/s)")

    def record_bus(self, seconds: float) -> None:
        self.bus_s[self.n_bus % self.bus_s.shape[0]] = seconds
        self.n_bus += 1

    def truth(self):
        return self._nan3, self._nan3, self._nan3, self._nan3

    # -- end of run ----------------------------------------------------------------------------
    def cause_names(self) -> list[str]:
        return hw_cause_names(self.hw_causes)

    def summary(self) -> dict:
        """Bus time percentiles, the device causes and whether the torque-off was acknowledged."""
        kept = self.bus_s[:min(self.n_bus, self.bus_s.shape[0])]
        kept = kept[np.isfinite(kept)]
        pct = {f"p{q:g}_us": float(np.percentile(kept, q) * 1e6) if kept.size else math.nan
               for q in (50, 99, 99.9)}
        pct["max_us"] = float(kept.max() * 1e6) if kept.size else math.nan
        return {"kind": self.kind, "ids": list(self.ids), "bus_time": pct,
                "bus_transactions": int(self.n_bus), "causes": self.cause_names(),
                "fault": self.fault_text, "fault_tick": int(self.fault_tick),
                "torque_off_acknowledged": self.torque_off_ok}

    def save_log(self, path) -> None:
        """Per-tick bus time (s) of the kept ticks, as ``.npz`` (``bus_s``, ``first``)."""
        n = self.bus_s.shape[0]
        if self.n_bus <= n:
            bus, first = self.bus_s[:self.n_bus], 0
        else:
            j = self.n_bus % n
            bus, first = np.concatenate([self.bus_s[j:], self.bus_s[:j]]), self.n_bus - n
        np.savez(path, bus_s=bus, first=first, causes=np.array(self.cause_names()),
                 fault=np.array(self.fault_text))
