"""The parts of a linearised loop: :class:`Block`, :class:`Link`, :class:`LoopParts`, and the registry.

:data:`WORLDS` maps a world's name to the function that builds its loop
(``build(scenario, *, operating_point) -> LoopParts``), filled with
:func:`register_world` by the builders of the shipped worlds
(:mod:`bilateral.analysis.two_port_worlds`, :mod:`bilateral.analysis.two_port_teleop`).
The two-port (:mod:`bilateral.analysis.two_port`) imports the builders and this module;
the builders import only this module: a base both import, so there is no circle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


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


@dataclass(frozen=True)
class LoopParts:
    """A linearised loop: its blocks, the links between them and its sample period."""

    blocks: tuple[Block, ...]
    links: tuple[Link, ...]
    period_s: float
    notes: tuple[str, ...] = ()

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
