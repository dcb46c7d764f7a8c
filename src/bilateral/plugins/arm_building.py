"""What ``worlds/arm.py`` needs of the plug-ins while a variant of it is built.

As :mod:`bilateral.plugins.network_building` for the network world: the package's own ``arm``
world is imported with :data:`BUILDING` empty, so :func:`parameter_bands` adds no row, the
tip loads get no law and the world's code and golden digests are unchanged.
:mod:`bilateral.plugins.arm_world` executes the world's file again under another module name
with :data:`BUILDING` set to the batch's environment laws and operator models; then each of
the world's shapes (a slave of 2 or 3 joints) appends to its ``P``, after every row of its own:

* a selection band ``plugin_select`` (rows ``operator``, ``environment``: each element's
  plug-in code, 0 for the built-in hand and wall, 1, 2, .. for the plug-ins of that kind);
* one band ``plugin_<k>`` per plug-in, its fields in declaration order (``c`` of its law).

The tip loads (:class:`bilateral.plants.tip_loads.TipHand`, ``TipWall``) select each
element's law among the built-in and the plug-ins' (selects, not branches), so a batch that
mixes plugged and built-in elements is one vectorised loop.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from ..errors import ConfigError
from ..layout import declare
from .kinds import EnvironmentPlugin, OperatorPlugin, references, section_values

# the plug-ins of the variant being built (set by plugins.arm_world around the import)
BUILDING: tuple = ()


class Bands(NamedTuple):
    plugins: tuple
    select: object  # the selection band (None without plug-ins)
    bands: tuple  # each plug-in's parameter band


def parameter_bands(P) -> Bands:
    """The selection band and each plug-in's parameter band of :data:`BUILDING`, appended to
    the layout ``P``; nothing without plug-ins."""
    if not BUILDING:
        return Bands((), None, ())
    select = P.add("plugin_select", declare("plug-in selection", "operator", "environment"))
    bands = tuple(P.add(f"plugin_{k}", declare(f"plug-in {pl.ref}",
                                               *[f.name for f in dataclasses.fields(pl.params)]))
                  for k, pl in enumerate(BUILDING))
    return Bands(tuple(BUILDING), select, bands)


def _of(built: Bands, cls: type) -> list:
    """``(code, plugin, band)`` of the built plug-ins of kind ``cls``, codes 1, 2, .."""
    rows = [(pl, b) for pl, b in zip(built.plugins, built.bands, strict=True) if isinstance(pl, cls)]
    return [(1 + k, pl, b) for k, (pl, b) in enumerate(rows)]


def hand_laws(built: Bands) -> tuple:
    """``(code_row, code, law, c)`` of each operator model, for :class:`TipHand` ``laws``."""
    return tuple((built.select.operator, float(code), pl.law, band.start)
                 for code, pl, band in _of(built, OperatorPlugin))


def wall_laws(built: Bands) -> tuple:
    """``(code_row, code, law, c)`` of each environment law, for :class:`TipWall` ``laws``."""
    return tuple((built.select.environment, float(code), pl.law, band.start)
                 for code, pl, band in _of(built, EnvironmentPlugin))


def pack(col: np.ndarray, sc, built: Bands) -> None:
    """The plug-in codes and bands of one scenario's parameter column ``col``.

    A plug-in wall is selected only where the wall exists (a disabled wall keeps the
    built-in's zero coefficients: it never pushes).
    """
    named = dict(references(sc))
    if not named:
        return
    for cls, row, on in ((OperatorPlugin, "operator", True),
                         (EnvironmentPlugin, "environment", sc.environment.enabled)):
        ref = named.get(cls.key)
        if ref is None:
            continue
        found = [(code, pl, band) for code, pl, band in _of(built, cls) if pl.ref == ref]
        if not found:
            raise ConfigError(cls.key, f"{ref!r}: a plug-in this world was not built for",
                              "bilateral.simulate (plugins/arm_world.py builds it)")
        code, pl, band = found[0]
        col[band.start:band.stop] = section_values(sc, pl)
        col[getattr(built.select, row)] = float(code) if on else 0.0
