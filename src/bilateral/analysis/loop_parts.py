"""The parts of a linearised loop: Block, Link, Port, LoopParts, and the registry of worlds.

:data:`WORLDS` maps a world's name to the function that builds its loop
(``build(scenario, *, operating_point) -> LoopParts``), filled with
:func:`register_world` by the builders of the shipped worlds
(:mod:`bilateral.analysis.two_port_worlds`, :mod:`bilateral.analysis.two_port_teleop`).
The two-port (:mod:`bilateral.analysis.two_port`) imports the builders and this module;
the builders import only this module: a base both import, so there is no circle.

Ports. A loop's external ports are those of the roster's devices that meet a hand or an
environment (:mod:`bilateral.sim.roster`, load ``"hand"`` or ``"wall"``), one
:class:`Port` each, in roster order (:func:`roster_ports`). Port ``k`` has an external
force input ``f_k`` held over the sample and the device's velocity ``v_k`` at ``t_k`` as
its output; the sign of the force follows the field's two-port convention (Hannaford
1989), so that the two-device worlds keep their ``f_h``, ``f_e``:

* an operator port (load ``"hand"``): ``f_k`` is the force the operator applies *on*
  the device, ``+x`` (``f_h``); ``sign = +1``;
* an environment port (load ``"wall"``): ``f_k`` is the force the device applies *on*
  the environment, ``+x``; the environment pushes the device with ``-f_k`` (``f_e``);
  ``sign = -1``.

The force acting on device ``k`` is then ``sign_k f_k``, and the power flowing into the
loop through port ``k`` is ``sign_k f_k v_k``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..sim.roster import PAIR, Device, Roster


@dataclass(frozen=True)
class Block:
    """A linear one-sample map with named inputs and outputs."""

    name: str
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    state_rows: tuple[int, ...] = ()  # the engine's state rows of the states, if it has any


@dataclass(frozen=True)
class Link:
    """Output ``source`` of one block is input ``target`` of another, ``delay_samples`` later."""

    source: str
    target: str
    delay_samples: int


# the port's force input of a device by its load, and the sign of that force on the device
_PORT_FORCE = {"hand": "f_h", "wall": "f_e"}
_PORT_SIGN = {"hand": 1.0, "wall": -1.0}
# the device that keeps the bare name (f_h, f_e) of its load: today's two-device worlds
_PLAIN = {"hand": ("master", 0), "wall": ("slave", 0)}


@dataclass(frozen=True)
class Port:
    """One external port of a loop: a roster device that meets a hand or an environment.

    Attributes
    ----------
    device : str
        The roster device's name (``master``, ``slave``, ``master.1``, ...).
    load : {'hand', 'wall'}
        An operator port (``hand``) or an environment port (``wall``).
    force : str
        The loop's external input: the port force ``f_k`` (N), held over the sample.
    velocity : str
        The loop's output: the device's velocity ``v_k`` (m/s) at ``t_k``.
    """

    device: str
    load: str
    force: str
    velocity: str

    def __post_init__(self):
        if self.load not in _PORT_SIGN:
            raise ValueError(f"port load {self.load!r}; allowed: one of {', '.join(_PORT_SIGN)}")

    @property
    def sign(self) -> float:
        """``+1`` when ``f_k`` acts on the device (hand), ``-1`` when it is the device's force
        on the environment (wall): the force on the device is ``sign * f_k``."""
        return _PORT_SIGN[self.load]

    @property
    def kind(self) -> str:
        """``"operator"`` or ``"environment"``."""
        return "operator" if self.load == "hand" else "environment"

    @classmethod
    def of(cls, device: Device) -> Port:
        """The port of a roster device: force ``f_h`` / ``f_e`` (with ``_<tag>`` for every
        device but the master at a hand and the slave at a wall), velocity ``v_<tag>``."""
        if device.load not in _PORT_SIGN:
            raise ValueError(f"device {device.name!r} has load {device.load!r}: no port "
                             "(a port is a device that meets a hand or a wall)")
        plain = (device.role, device.index) == _PLAIN[device.load]
        force = _PORT_FORCE[device.load] + ("" if plain else f"_{device.tag}")
        return cls(device.name, device.load, force, f"v_{device.tag}")


def roster_ports(roster: Roster) -> tuple[Port, ...]:
    """One :class:`Port` per device of ``roster`` whose load is a hand or a wall, in roster
    order (for :data:`~bilateral.sim.roster.PAIR`: ``master`` with ``f_h``, ``v_m`` and
    ``slave`` with ``f_e``, ``v_s``)."""
    return tuple(Port.of(dev) for dev in roster.devices if dev.load in _PORT_SIGN)


# the ports of one master held by the hand and one slave at the wall (every shipped world)
PAIR_PORTS = roster_ports(PAIR)


@dataclass(frozen=True)
class LoopParts:
    """A linearised loop: its blocks, the links between them, its sample period and its ports.

    ``ports`` (default :data:`PAIR_PORTS`) names, for each device of the world's roster
    that meets a hand or a wall, its force input and its velocity output among the
    blocks' inputs no link feeds and the blocks' outputs.
    """

    blocks: tuple[Block, ...]
    links: tuple[Link, ...]
    period_s: float
    notes: tuple[str, ...] = ()
    ports: tuple[Port, ...] = PAIR_PORTS

    @property
    def inputs(self) -> tuple[str, ...]:
        fed = {ln.target for ln in self.links}
        return tuple(n for blk in self.blocks for n in blk.inputs if n not in fed)

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(n for blk in self.blocks for n in blk.outputs)


# world name -> function(scenario) -> LoopParts (filled by two_port_worlds and two_port_teleop)
WORLDS: dict[str, Callable] = {}


def register_world(name: str):
    """Decorator: ``@register_world("network") def parts(scenario) -> LoopParts``."""
    def add(build: Callable) -> Callable:
        WORLDS[name] = build
        return build
    return add
