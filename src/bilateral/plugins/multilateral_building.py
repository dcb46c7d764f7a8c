"""What ``worlds/multilateral.py`` needs of the plug-ins while a variant of it is built.

As :mod:`bilateral.plugins.network_building` for the network world: the package's own
``multilateral`` world is imported with :data:`BUILDING` empty, so every shape adds no band
and its hands and walls have no plug-in laws (their code and golden digests are unchanged).
:mod:`bilateral.plugins.multilateral_world` executes the world's file again under another
module name with :data:`BUILDING` set to a batch's environment laws and operator models.

How a plug-in is named for one device of several: as the world's built-in hand and wall
are, per device. Master ``i``'s hand is ``operator.i.model``, slave ``j``'s wall
``environment.j.model`` (``'impedance'`` / ``'linear'``, ``'hunt-crossley'``, ``'layered'``, or
``"package.module:attribute"``). The plug-in's parameters are its one section ``[name]``
(``[spring_damper]``), read by every device that names it.

In every shape of a variant:

* :func:`parameter_bands` appends a selection band (``operator_<i>``: master ``i``'s hand's
  code, 0 for the built-in hand) and one band per plug-in of its fields to ``P``; a wall's
  code is its own band's model row, after the built-in models (as in the network world);
* :func:`hooks` gives each master's hand and each slave's wall the laws the physics phase
  selects among (:class:`bilateral.sim.phases.Hand` / ``Wall`` ``laws``): every law runs for
  every lane and each element's is selected (selects, not branches), so a batch that mixes
  plugged and built-in devices is one vectorised loop;
* :func:`pack` writes one scenario's codes and bands.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..errors import ConfigError
from ..layout import declare
from ..parameters import param
from ..plants.environment import ENVIRONMENT_MODELS, WallParams
from ..plants.operator import OperatorParams
from ..sim._shared import W_MODEL
from . import kinds, registry
from .kinds import EnvironmentPlugin, OperatorPlugin, section_values
from .registry import ReferenceChoices

# the plug-ins of the variant being built (set by plugins.multilateral_world around the import)
BUILDING: tuple = ()


@dataclass(frozen=True)
class DeviceWallParams(WallParams):
    """Slave ``j``'s environment (``[environment.j]``); its law a built-in model or a plug-in's."""

    model: str = param("linear", choices=ReferenceChoices(ENVIRONMENT_MODELS, "environment.model"),
                       doc="'linear' k p + d ṗ; 'hunt-crossley' pⁿ (k_n + λ ṗ); 'layered' "
                           "k p + d ṗ + (k_2 - k) max(0, p - h); or a plug-in law "
                           "'package.module:attribute' (bilateral.plugins); all push only",
                       source="thesis §2.2.4 (linear); Hunt & Crossley 1975; issue 25; issue 26")


@dataclass(frozen=True)
class DeviceOperatorParams(OperatorParams):
    """Master ``i``'s operator (``[operator.i]``); the hand's force law built in or a plug-in's."""

    model: str = param("impedance", choices=ReferenceChoices(("impedance",), "operator.model"),
                       doc="'impedance': k_h (x_int - x_m) + d_h (v_int - v_m); or a plug-in "
                           "operator model 'package.module:attribute' (bilateral.plugins)",
                       source="plants/operator.py; issue 26")


# the fields that name a plug-in, per device: (the section's head, the kind's key)
_HEADS = (("operator", OperatorPlugin.key), ("environment", EnvironmentPlugin.key))


def references(sc) -> tuple[tuple[str, str, str], ...]:
    """``(field, key, reference)`` of each plug-in a multilateral scenario names, per device:
    ``("environment.2.model", "environment.model", "mylab.walls:spring_damper")``. The held
    object's slaves have no wall: their ``[environment.j]`` is unused, and so is its model."""
    devices = getattr(sc.sections.get("devices"), "masters", 0), getattr(
        sc.sections.get("devices"), "slaves", 0)
    held = getattr(sc.sections.get("devices"), "held_object", False)
    out = []
    for (head, key), count in zip(_HEADS, devices, strict=True):
        if head == "environment" and held:
            continue
        for d in range(1, count + 1):
            value = getattr(sc.sections.get(f"{head}.{d}"), "model", None)
            if registry.is_reference(value):
                out.append((f"{head}.{d}.model", key, value))
    return tuple(out)


class Bands(NamedTuple):
    plugins: tuple
    select: object  # the hands' selection band (None without plug-ins)
    bands: tuple  # each plug-in's parameter band


def parameter_bands(P, masters: int, plugins: tuple | None = None) -> Bands:
    """The hands' selection band and each plug-in's parameter band, appended to ``P``."""
    plugins = BUILDING if plugins is None else plugins
    if not plugins:
        return Bands((), None, ())
    select = P.add("plugin_select", declare("plug-in hands", *(f"operator_{i + 1}" for i in range(masters))))
    bands = tuple(P.add(f"plugin_{k}", declare(f"plug-in {pl.ref}", *[f.name for f in
                                                                      dataclasses.fields(pl.params)]))
                  for k, pl in enumerate(plugins))
    return Bands(tuple(plugins), select, bands)


def _of(built: Bands, cls: type) -> list:
    """``(code, plugin, band)`` of the built plug-ins of kind ``cls``: codes 1, 2, .. (an
    environment's after the built-in models, in its wall's model row)."""
    first = len(ENVIRONMENT_MODELS) if cls is EnvironmentPlugin else 1
    rows = [(pl, b) for pl, b in zip(built.plugins, built.bands, strict=True) if isinstance(pl, cls)]
    return [(first + k, pl, b) for k, (pl, b) in enumerate(rows)]


def hooks(built: Bands, masters: int, wall_bands: tuple) -> tuple[tuple, tuple]:
    """``(hand_laws, wall_laws)``: per master, per slave, the ``laws`` of its
    :class:`~bilateral.sim.phases.Hand` / ``Wall``; all empty without plug-ins."""
    if not built.plugins:
        return ((),) * masters, ((),) * len(wall_bands)
    hands = tuple(tuple((getattr(built.select, f"operator_{m + 1}"), code, pl.law, band.start)
                        for code, pl, band in _of(built, OperatorPlugin)) for m in range(masters))
    walls = tuple(tuple((w.start + W_MODEL, code, pl.law, band.start)
                        for code, pl, band in _of(built, EnvironmentPlugin)) for w in wall_bands)
    return hands, walls


def builtin_wall(env):
    """``env`` with a plug-in's ``model`` read as the linear wall (its rows are packed as the
    built-in's; :func:`pack` then writes the plug-in's code in the model's row)."""
    return dataclasses.replace(env, model="linear") if registry.is_reference(env.model) else env


def pack(col: np.ndarray, sc, built: Bands, wall_bands: tuple) -> None:
    """The plug-in codes and bands of one scenario's parameter column ``col``.

    A plug-in environment is selected only where the wall exists (a disabled wall keeps the
    linear model's zero coefficients); every master is held by its hand.
    """
    named = references(sc)
    for field, key, ref in named:
        cls = EnvironmentPlugin if key == EnvironmentPlugin.key else OperatorPlugin
        found = [(code, pl, band) for code, pl, band in _of(built, cls) if pl.ref == ref]
        if not found:
            raise ConfigError(field, f"{ref!r}: a plug-in this world was not built for",
                              "bilateral.simulate (plugins/multilateral_world.py builds it)")
        code, pl, band = found[0]
        col[band.start:band.stop] = section_values(sc, pl)
        head, d = field.split(".")[:2]
        if head == "environment":
            if sc.sections[f"environment.{d}"].enabled:
                col[wall_bands[int(d) - 1].start + W_MODEL] = float(code)
        else:
            col[getattr(built.select, f"operator_{d}")] = float(code)


def load_named(sc) -> tuple[str, ...]:
    """Each plug-in ``sc`` names, loaded (a scenario unpickled in a sweep's worker was not
    validated there); their references."""
    refs = []
    for _field, key, ref in references(sc):
        kinds.LOADERS[key](ref)
        refs.append(ref)
    return tuple(refs)
