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
* :func:`pack_devices` and :func:`init_devices` pack a scenario by role: device
  ``master.2`` reads its motor from section ``[master.2]``;
* its :class:`Link` entries say which device's data reaches which, through which
  delay channel.

The phases every device goes through (sensing, physics) are built from the placed
rows by :mod:`bilateral.sim.phases`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .. import devices
from ..layout import Layout, declare, span
from ._shared import motor_rows
from .blocks import MOTOR

ROLES = ("master", "slave")
# the row-name tag of each role (x_m, dev_s, ...)
_ROLE_TAG = {"master": "m", "slave": "s"}
# what acts on a device in the physics phase
LOADS = ("hand", "wall", "none")
# at most this many devices of one role (n = k + p <= 6 in the multilateral worlds; room to spare)
MAX_PER_ROLE = 8
# at most this many joints in one device
MAX_JOINTS = 16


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
        one-sided wall, or nothing (a free device, or one whose plant block over its
        joints says what acts on it).
    joints : int
        Its joints (1 .. 16): each has its own actuator, encoder and estimators (a
        device band of its own) and its own true motion rows; the device's plant
        block sees all of them in one call and may couple them (:func:`physics_phase`).
    """

    role: str
    index: int = 0
    load: str = "none"
    joints: int = 1

    def __post_init__(self):
        if self.role not in ROLES:
            raise ValueError(f"device role {self.role!r}; allowed: one of {', '.join(ROLES)}")
        if not isinstance(self.index, int) or isinstance(self.index, bool) \
                or not 0 <= self.index <= MAX_PER_ROLE:
            raise ValueError(f"device index {self.index!r}; allowed: 0 .. {MAX_PER_ROLE}")
        if self.load not in LOADS:
            raise ValueError(f"device load {self.load!r}; allowed: one of {', '.join(LOADS)}")
        if not isinstance(self.joints, int) or isinstance(self.joints, bool) \
                or not 1 <= self.joints <= MAX_JOINTS:
            raise ValueError(f"device {self.name}: joints {self.joints!r}; allowed: 1 .. {MAX_JOINTS}")

    @property
    def name(self) -> str:
        """``master``, or ``master.1`` when the role has several devices: its scenario section."""
        return self.role if self.index == 0 else f"{self.role}.{self.index}"

    @property
    def tag(self) -> str:
        """The suffix of its rows: ``m``, ``s``, ``m1``, ..."""
        return _ROLE_TAG[self.role] + ("" if self.index == 0 else str(self.index))

    @property
    def joint_tags(self) -> tuple[str, ...]:
        """The suffix of each joint's rows: the device's tag for one joint, else ``m_j0``, ``m_j1``, ..."""
        if self.joints == 1:
            return (self.tag,)
        return tuple(f"{self.tag}_j{j}" for j in range(self.joints))


@dataclass(frozen=True)
class JointRows:
    """Where one joint of a device lives in a world's ``P`` and ``S``.

    Attributes
    ----------
    motor : named tuple
        Its true actuator's parameter band (``blocks.MOTOR``).
    dev_p, dev_s : named tuple
        Its encoder and estimators' parameter and state bands (:data:`bilateral.devices.PARAMS`
        / ``STATE``): the device kernels run per joint, unchanged.
    x, v : int
        Its true position and velocity rows.
    """

    motor: tuple
    dev_p: tuple
    dev_s: tuple
    x: int
    v: int

    @property
    def sense_rows(self) -> tuple[int, int, int, int]:
        """``(dev_p0, dev_s0, x, v)``: what the sensing phase reads of this joint."""
        return (self.dev_p.start, self.dev_s.start, self.x, self.v)


@dataclass(frozen=True)
class DeviceRows:
    """Where one device lives in a world's ``P`` and ``S``: the rows of each of its joints.

    A one-joint device (every device of the shipped worlds) also reads as its joint:
    ``rows.motor``, ``rows.dev_p``, ``rows.dev_s``, ``rows.x``, ``rows.v``.
    """

    device: Device
    joints: tuple[JointRows, ...]

    def _only(self) -> JointRows:
        if len(self.joints) != 1:
            raise ValueError(f"device {self.device.name} has {len(self.joints)} joints: "
                             "address one of rows.joints")
        return self.joints[0]

    @property
    def motor(self):
        return self._only().motor

    @property
    def dev_p(self):
        return self._only().dev_p

    @property
    def dev_s(self):
        return self._only().dev_s

    @property
    def x(self) -> int:
        return self._only().x

    @property
    def v(self) -> int:
        return self._only().v

    @property
    def sense_rows(self) -> tuple[int, int, int, int]:
        return self._only().sense_rows


@dataclass(frozen=True)
class Link:
    """One device's data reaching another through a delay channel.

    Attributes
    ----------
    sender, receiver : str
        Device names of the roster (``master``, ``slave.2``, ...).
    channel : str
        The scenario section of its delay channel (``control_channel``: master to
        slave; ``measurement_channel``: slave to master).
    """

    sender: str
    receiver: str
    channel: str


class Roster:
    """The devices of a world, in order, and the links between them.

    Parameters
    ----------
    *devices : Device
        A role with several devices numbers them ``1, 2, ...`` in order; a role with
        one device gives it index 0.
    links : tuple of Link
        Which device's data reaches which, through which channel (none: the devices
        share one sample, as in the delay-free worlds).

    Raises
    ------
    ValueError
        No device, a name twice, a role's indices not ``0`` alone or ``1 .. n``, or a
        link between unknown devices, to itself, twice, or two links on one channel.
    """

    def __init__(self, *devices: Device, links: tuple[Link, ...] = ()):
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
        for link in links:
            for end in (link.sender, link.receiver):
                if end not in names:
                    raise ValueError(f"roster: link {link.sender} -> {link.receiver}: no device "
                                     f"{end!r}; allowed: one of {', '.join(names)}")
            if link.sender == link.receiver:
                raise ValueError(f"roster: link {link.sender} -> {link.receiver} to itself")
        pairs = [(link.sender, link.receiver) for link in links]
        channels = [link.channel for link in links]
        if len(set(pairs)) != len(pairs) or len(set(channels)) != len(channels):
            twice = list(zip(pairs, channels, strict=True))
            raise ValueError(f"roster: a link or a channel twice in {twice}")
        self.links: tuple[Link, ...] = tuple(links)

    @property
    def names(self) -> tuple[str, ...]:
        """The devices' names (and scenario sections), in roster order."""
        return tuple(d.name for d in self.devices)

    @property
    def channels(self) -> tuple[str, ...]:
        """The scenario sections of the links' delay channels, in link order."""
        return tuple(link.channel for link in self.links)

    def link(self, sender: str, receiver: str) -> Link:
        """The link from ``sender`` to ``receiver`` (ValueError if there is none)."""
        for link in self.links:
            if (link.sender, link.receiver) == (sender, receiver):
                return link
        raise ValueError(f"roster: no link {sender} -> {receiver}")

    def count(self, role: str) -> int:
        """How many devices have ``role``."""
        return sum(d.role == role for d in self.devices)

    def true_motion(self):
        """The declaration of the true motion rows: ``x_<tag>, v_<tag>`` per joint of every device."""
        return declare("true motion", *(f"{kind}_{tag}" for d in self.devices
                                        for tag in d.joint_tags for kind in ("x", "v")))

    def place(self, P: Layout, S: Layout) -> tuple[DeviceRows, ...]:
        """Add every device's bands to a world's layouts; its rows, in roster order.

        ``P`` gets the true actuators (``motor_<tag>``, per joint ``motor_<tag>_j<j>``),
        then the devices (``dev_<tag>``, per joint); ``S`` the true motion (band ``true``:
        ``x_<tag>, v_<tag>`` per joint), then the devices' state (``dev_<tag>``, per joint).
        A device's joints are adjacent in each, joint 0 first.
        """
        tags = [d.joint_tags for d in self.devices]
        motors = [[P.add(f"motor_{t}", MOTOR) for t in ts] for ts in tags]
        dev_p = [[P.add(f"dev_{t}", devices.PARAMS) for t in ts] for ts in tags]
        true = S.add("true", self.true_motion())
        dev_s = [[S.add(f"dev_{t}", devices.STATE) for t in ts] for ts in tags]
        return tuple(
            DeviceRows(d, tuple(JointRows(m, dp, ds, getattr(true, f"x_{t}"), getattr(true, f"v_{t}"))
                                for t, m, dp, ds in zip(ts, ms, dps, dss, strict=True)))
            for d, ts, ms, dps, dss in zip(self.devices, tags, motors, dev_p, dev_s, strict=True))


# the roster of every world with one master and one slave (held by the hand, at the wall)
PAIR = Roster(Device("master", load="hand"), Device("slave", load="wall"))
# the same pair across a network: a delay channel each way
NETWORK_PAIR = Roster(*PAIR.devices, links=(Link("master", "slave", "control_channel"),
                                            Link("slave", "master", "measurement_channel")))


# -- packing a scenario by role ----------------------------------------------------------------

@lru_cache(maxsize=64)
def _device_column(est, max_force_n: float, resolution_m: float, period_s: float) -> np.ndarray:
    """:func:`~bilateral.devices.pack_device`, once per distinct set of its arguments (frozen
    sections: a study of single runs that changes a gain packs its devices once; read only,
    the callers copy it into their column)."""
    col = devices.pack_device(est, max_force_n, resolution_m, period_s)
    col.flags.writeable = False
    return col


def pack_devices(col: np.ndarray, sc, devs: Sequence[DeviceRows], hand_mass_kg: float = 0.0) -> None:
    """Fill every device's true actuators and device bands of one parameter column, by role.

    Device ``d`` reads its motor from the scenario's section ``d.name`` (``[master]``,
    ``[master.1]``, ...), every joint the same; the encoder and estimators are the
    scenario's. The hand's mass moves with the devices the hand holds (their inverse
    mass includes it).
    """
    for rows in devs:
        motor = sc.sections[rows.device.name]
        extra = hand_mass_kg if rows.device.load == "hand" else 0.0
        motor_col = motor_rows(motor, extra)
        device_col = _device_column(sc.estimators, motor.max_force_n, sc.encoder.resolution_m,
                                    sc.sim.period_s)
        for joint in rows.joints:
            col[span(joint.motor)] = motor_col
            col[span(joint.dev_p)] = device_col


def init_devices(S: np.ndarray, P: np.ndarray, scenarios: Sequence, devs: Sequence[DeviceRows]) -> None:
    """Every device at rest at its initial position: its true motion and its device state.

    Every joint of a device starts at the device section's position; each joint's
    filters start in their steady state there (:func:`~bilateral.devices.initial_device_state`).
    """
    for rows in devs:
        x0 = [sc.sections[rows.device.name].initial_position_m for sc in scenarios]
        for joint in rows.joints:
            S[joint.x] = x0
    for rows in devs:
        for joint in rows.joints:
            S[span(joint.dev_s)] = devices.initial_device_state(P[span(joint.dev_p)], S[joint.x])
