"""A world's devices as a roster: their roles, their rows, and the phases that loop over them.

The thesis states the general problem with k masters and p slaves (§1, eq 9); a
world declares its devices once, as a :class:`Roster` of :class:`Device` entries
(a role, ``master`` or ``slave``, and an index when a role has several), and the
roster places them in the world's layouts and builds the phases every device goes
through:

* :meth:`Roster.place` adds each device's true motor parameters and device band
  (encoder, velocity, DOB, RFOB, drive limit: :mod:`bilateral.devices`) to the
  parameter layout, and the true motion of every device and each device's state
  band to the state layout, in roster order (for one master and one slave: the
  bands of the two-device prefix, ``motor_m, motor_s, dev_m, dev_s`` and ``true (x_m,
  v_m, x_s, v_s), dev_m, dev_s``, row for row);
* :func:`sense_phase` builds the sensing phase of all devices, and
  :func:`uses_functional_observer` whether a chunk needs the functional observer;
* :func:`physics_phase` builds the physics phase from each device's load (the
  operator's hand, a wall, nothing);
* :func:`pack_devices` and :func:`init_devices` pack a scenario by role: device
  ``master.2`` reads its motor from section ``[master.2]``.

Why the phases are built, not looped: each device's rows must be compile-time
constants in the compiled sample, so that its lane loops vectorise
(``bench/simd_report.py``). The builders unroll the roster in Python: each device
becomes a small inlined function whose rows are constants (a closure's free
variables, which numba reads as constants and inlines as it does globals), and the
phase calls them in roster order. For one master and one slave the built phases are
the two-device phases they replace, operation for operation (the golden test).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import reduce

import numpy as np
from numba import njit

from .. import devices
from ..devices import device_functional_observer, device_sense_estimates
from ..devices import uses_functional_observer as _device_uses_fobs
from ..layout import Layout, declare, span
from ._shared import hand_master_substep, motor_rows, motor_substep_rows, wall_slave_substep
from .blocks import MOTOR

ROLES = ("master", "slave")
# the row-name tag of each role (x_m, dev_s, ...)
_ROLE_TAG = {"master": "m", "slave": "s"}
# what acts on a device in the physics phase
LOADS = ("hand", "wall", "none")
# at most this many devices of one role (n = k + p <= 6 in the multilateral worlds; room to spare)
MAX_PER_ROLE = 8


@dataclass(frozen=True)
class Device:
    """One device of a world's roster.

    Attributes
    ----------
    role : {'master', 'slave'}
    index : int
        0 for the only device of its role (section ``[master]``, rows ``x_m``), ``1 ..``
        when the role has several (section ``[master.1]``, rows ``x_m1``).
    load : {'hand', 'wall', 'none'}
        What acts on the device in the physics phase: the operator's hand (a
        spring-damper to the intended motion, its mass moving with the device), a
        one-sided wall, or nothing (a free device).
    """

    role: str
    index: int = 0
    load: str = "none"

    def __post_init__(self):
        if self.role not in ROLES:
            raise ValueError(f"device role {self.role!r}; allowed: one of {', '.join(ROLES)}")
        if not isinstance(self.index, int) or isinstance(self.index, bool) \
                or not 0 <= self.index <= MAX_PER_ROLE:
            raise ValueError(f"device index {self.index!r}; allowed: 0 .. {MAX_PER_ROLE}")
        if self.load not in LOADS:
            raise ValueError(f"device load {self.load!r}; allowed: one of {', '.join(LOADS)}")

    @property
    def name(self) -> str:
        """``master``, or ``master.1`` when the role has several devices: its scenario section."""
        return self.role if self.index == 0 else f"{self.role}.{self.index}"

    @property
    def tag(self) -> str:
        """The suffix of its rows: ``m``, ``s``, ``m1``, ..."""
        return _ROLE_TAG[self.role] + ("" if self.index == 0 else str(self.index))


@dataclass(frozen=True)
class DeviceRows:
    """Where one device lives in a world's ``P`` and ``S``.

    Attributes
    ----------
    device : Device
    motor : named tuple
        Its true motor's parameter band (``blocks.MOTOR``).
    dev_p, dev_s : named tuple
        Its device's parameter and state bands (:data:`bilateral.devices.PARAMS` / ``STATE``).
    x, v : int
        Its true position and velocity rows.
    """

    device: Device
    motor: tuple
    dev_p: tuple
    dev_s: tuple
    x: int
    v: int

    @property
    def sense_rows(self) -> tuple[int, int, int, int]:
        """``(dev_p0, dev_s0, x, v)``: what the sensing phase reads of this device."""
        return (self.dev_p.start, self.dev_s.start, self.x, self.v)


class Roster:
    """The devices of a world, in order.

    Parameters
    ----------
    *devices : Device
        A role with several devices numbers them ``1, 2, ...`` in order; a role with
        one device gives it index 0.

    Raises
    ------
    ValueError
        No device, a name twice, or a role's indices not ``0`` alone or ``1 .. n``.
    """

    def __init__(self, *devices: Device):
        if not devices:
            raise ValueError("a roster has at least one device")
        names = [d.name for d in devices]
        if len(set(names)) != len(names):
            raise ValueError(f"roster: a device twice in {names}")
        for role in ROLES:
            idx = [d.index for d in devices if d.role == role]
            if idx and idx != [0] and sorted(idx) != list(range(1, len(idx) + 1)):
                raise ValueError(f"roster: the {role}s have indices {idx}; allowed: 0 for one "
                                 f"{role}, 1 .. n for n of them")
        self.devices: tuple[Device, ...] = tuple(devices)

    @property
    def names(self) -> tuple[str, ...]:
        """The devices' names (and scenario sections), in roster order."""
        return tuple(d.name for d in self.devices)

    def count(self, role: str) -> int:
        """How many devices have ``role``."""
        return sum(d.role == role for d in self.devices)

    def true_motion(self):
        """The declaration of the true motion rows: ``x_<tag>, v_<tag>`` per device."""
        return declare("true motion", *(f"{kind}_{d.tag}" for d in self.devices for kind in ("x", "v")))

    def place(self, P: Layout, S: Layout) -> tuple[DeviceRows, ...]:
        """Add every device's bands to a world's layouts; its rows, in roster order.

        ``P`` gets the true motors (``motor_<tag>``), then the devices (``dev_<tag>``);
        ``S`` the true motion (band ``true``), then the devices' state (``dev_<tag>``).
        """
        motors = [P.add(f"motor_{d.tag}", MOTOR) for d in self.devices]
        dev_p = [P.add(f"dev_{d.tag}", devices.PARAMS) for d in self.devices]
        true = S.add("true", self.true_motion())
        dev_s = [S.add(f"dev_{d.tag}", devices.STATE) for d in self.devices]
        return tuple(DeviceRows(d, m, dp, ds, getattr(true, f"x_{d.tag}"), getattr(true, f"v_{d.tag}"))
                     for d, m, dp, ds in zip(self.devices, motors, dev_p, dev_s, strict=True))


# the roster of every world with one master and one slave
PAIR = Roster(Device("master", load="hand"), Device("slave", load="wall"))


# -- phases over the roster: built in Python, each device's rows constants --------------------

def _chain_column(first: Callable, second: Callable) -> Callable:
    """``first(p, s, i)`` then ``second(p, s, i)`` (inlined; numba's inliner takes no ``*args``)."""

    @njit(inline="always")
    def both(p, s, i):
        first(p, s, i)
        second(p, s, i)

    return both


def _chain_lanes(first: Callable, second: Callable) -> Callable:
    """``first(p, s, lanes)`` then ``second(p, s, lanes)`` (inlined)."""

    @njit(inline="always")
    def both(p, s, lanes):
        first(p, s, lanes)
        second(p, s, lanes)

    return both


def _chain_substep(first: Callable, second: Callable) -> Callable:
    """``first(p, s, i, j, dt)`` then ``second(p, s, i, j, dt)`` (inlined)."""

    @njit(inline="always")
    def both(p, s, i, j, dt):
        first(p, s, i, j, dt)
        second(p, s, i, j, dt)

    return both


def _either(first: Callable, second: Callable) -> Callable:
    """``first(p, i) | second(p, i)`` (inlined; ``|``, not ``or``: it vectorises)."""

    @njit(inline="always")
    def either(p, i):
        return first(p, i) | second(p, i)

    return either


def _fobs_one(rows: DeviceRows) -> Callable:
    dev_p0, dev_s0, x, _v = rows.sense_rows

    @njit(inline="always")
    def one(p, s, i):
        device_functional_observer(p, dev_p0, s, dev_s0, i, s[x, i])

    return one


def _estimates_one(rows: DeviceRows) -> Callable:
    dev_p0, dev_s0, x, v = rows.sense_rows

    @njit(inline="always")
    def one(p, s, lanes):
        for i in range(lanes):
            device_sense_estimates(p, dev_p0, s, dev_s0, i, s[x, i], s[v, i])

    return one


def sense_phase(devs: Sequence[DeviceRows]) -> Callable:
    """The sensing phase of ``devs``: ``sense(p, s, lanes, with_fobs)``.

    The functional observer first (when ``with_fobs``; every device in one lane loop),
    then one lane loop per device (encoder, velocity, DOB, RFOB): smaller loop bodies
    vectorise better, and each device reads only its own rows, so the devices' order
    changes no result.
    """
    fobs = reduce(_chain_column, [_fobs_one(d) for d in devs])
    estimates = reduce(_chain_lanes, [_estimates_one(d) for d in devs])

    @njit(inline="always")
    def sense(p, s, lanes, with_fobs):
        if with_fobs:
            for i in range(lanes):
                fobs(p, s, i)
        estimates(p, s, lanes)

    return sense


def uses_functional_observer(devs: Sequence[DeviceRows]) -> Callable:
    """``used(p, lanes)``: whether some lane of a chunk selects the functional observer on a device.

    The observer then runs for the whole chunk; its outputs are unused otherwise, and
    it costs about 7 % of the loop.
    """
    any_device = reduce(_either, [_device_fobs(d.dev_p.start) for d in devs])

    @njit(inline="always")
    def used(p, lanes):
        out = False
        for i in range(lanes):
            out |= any_device(p, i)
        return out

    return used


def _device_fobs(dev_p0: int) -> Callable:
    @njit(inline="always")
    def one(p, i):
        return _device_uses_fobs(p, dev_p0, i)

    return one


@dataclass(frozen=True)
class Hand:
    """The operator's hand on a device: its band, the intent rows and the force sum's row."""

    oper_p0: int
    x_int: int
    v_int: int
    f_sum: int


@dataclass(frozen=True)
class Wall:
    """A one-sided wall on a device: its band and the force sum's row."""

    wall_p0: int
    f_sum: int


def _substep_one(rows: DeviceRows, load) -> Callable:
    """One physics sub-step of one device under its load, on column ``i`` (inlined)."""
    motor_p0, x, v, i_row = rows.motor.start, rows.x, rows.v, rows.dev_s.i_prev
    if isinstance(load, Hand):
        oper_p0, x_int, v_int, f_sum = load.oper_p0, load.x_int, load.v_int, load.f_sum

        @njit(inline="always")
        def sub(p, s, i, j, dt):
            # the intent moves on at its velocity within the sample
            vi = s[v_int, i]
            xn, vn, fo = hand_master_substep(p, motor_p0, oper_p0, i, s[i_row, i],
                                             s[x_int, i] + vi * (j * dt), vi, s[x, i], s[v, i], dt)
            s[f_sum, i] += fo
            s[x, i] = xn
            s[v, i] = vn
    elif isinstance(load, Wall):
        wall_p0, f_sum = load.wall_p0, load.f_sum

        @njit(inline="always")
        def sub(p, s, i, j, dt):
            xn, vn, fe = wall_slave_substep(p, motor_p0, wall_p0, i, s[i_row, i], s[x, i], s[v, i], dt)
            s[f_sum, i] += fe
            s[x, i] = xn
            s[v, i] = vn
    elif load is None:
        @njit(inline="always")
        def sub(p, s, i, j, dt):
            xn, vn, _acc = motor_substep_rows(p, motor_p0, i, s[i_row, i], 0.0, s[x, i], s[v, i], dt)
            s[x, i] = xn
            s[v, i] = vn
    else:
        raise ValueError(f"device {rows.device.name}: load {load!r}; allowed: Hand, Wall or None")
    return sub


def physics_phase(devs: Sequence[DeviceRows], loads: Sequence) -> Callable:
    """The physics phase: ``physics(p, s, lanes, n_sub, dt, rows)``, currents held over the sample.

    ``loads[d]`` is what acts on device ``d``: a :class:`Hand`, a :class:`Wall` or
    ``None``. Every device in one lane loop per sub-step (that vectorises best); each
    reads only its own rows and its load's. ``rows`` is unused (the rows are the
    phase's constants); it keeps the signature of :mod:`bilateral.sim.sample`'s physics.
    """
    if len(loads) != len(devs):
        raise ValueError(f"{len(devs)} devices, {len(loads)} loads")
    body = reduce(_chain_substep, [_substep_one(d, load) for d, load in zip(devs, loads, strict=True)])

    @njit(inline="always")
    def physics(p, s, lanes, n_sub, dt, rows):
        for j in range(n_sub):
            for i in range(lanes):
                body(p, s, i, j, dt)

    return physics


# -- packing a scenario by role ----------------------------------------------------------------

def pack_devices(col: np.ndarray, sc, devs: Sequence[DeviceRows], hand_mass_kg: float = 0.0) -> None:
    """Fill every device's true motor and device band of one parameter column, by role.

    Device ``d`` reads its motor from the scenario's section ``d.name`` (``[master]``,
    ``[master.1]``, ...); the encoder and estimators are the scenario's. The hand's
    mass moves with the devices the hand holds (their inverse mass includes it).
    """
    for rows in devs:
        motor = sc.sections[rows.device.name]
        extra = hand_mass_kg if rows.device.load == "hand" else 0.0
        col[span(rows.motor)] = motor_rows(motor, extra)
        col[span(rows.dev_p)] = devices.pack_device(
            sc.estimators, motor.max_force_n, sc.encoder.resolution_m, sc.sim.period_s)


def init_devices(S: np.ndarray, P: np.ndarray, scenarios: Sequence, devs: Sequence[DeviceRows]) -> None:
    """Every device at rest at its initial position: its true motion and its device state.

    Each device's filters start in their steady state at its position
    (:func:`~bilateral.devices.initial_device_state`).
    """
    for rows in devs:
        S[rows.x] = [sc.sections[rows.device.name].initial_position_m for sc in scenarios]
    for rows in devs:
        S[span(rows.dev_s)] = devices.initial_device_state(P[span(rows.dev_p)], S[rows.x])
