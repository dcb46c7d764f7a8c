"""What ``worlds/network.py`` needs of the plug-ins while a variant of it is built.

As :mod:`bilateral.plugins.building` for the teleop world's schemes: the package's own
``network`` world is imported with :data:`BUILDING` empty, so it adds no band and its hooks
are the identity (inlined to nothing: its code and golden digests are unchanged).
:mod:`bilateral.plugins.network_world` executes the world's file again under another module
name with :data:`BUILDING` set to the batch's environment, operator and controller plug-ins:

* :func:`parameter_bands` appends a selection band (``operator``, ``controller``: each
  element's plug-in code, 0 for the built-in block) and one band per plug-in of its
  fields to ``P``; :func:`state_bands` one state band per controller plug-in to ``S``;
* :func:`hooks` gives what the world's steps call: the environment and operator laws the
  physics phase selects among (:class:`bilateral.sim.phases.Wall` / ``Hand`` ``laws``), the
  controller's master law after the built-in one and its slave law in place of eq 63's;
* :func:`pack` writes one scenario's codes and bands.

Every law runs for every lane and each element's is selected (selects, not branches), so a
batch that mixes plug-in and built-in elements is one vectorised loop.
"""

from __future__ import annotations

import dataclasses
from functools import reduce
from typing import NamedTuple

import numpy as np
from numba import njit

from ..layout import declare
from ..plants.environment import ENVIRONMENT_MODELS
from .kinds import EnvironmentPlugin, NetworkControllerPlugin, OperatorPlugin, section_values

# the plug-ins of the variant being built (set by plugins.network_world around the import)
BUILDING: tuple = ()


class Bands(NamedTuple):
    plugins: tuple
    select: object  # the selection band (None without plug-ins)
    bands: tuple  # each plug-in's parameter band
    states: tuple  # each plug-in's state band (None but for a controller with state)


def parameter_bands(P, plugins: tuple | None = None, prefix: str = "plugin") -> Bands:
    """The selection band and each plug-in's parameter band, appended to the layout ``P``.

    ``plugins``: those of the variant being built (default :data:`BUILDING`; the teleop world
    passes its environment and operator plug-ins, ``plugins/building.py``), their bands named
    ``<prefix>_<k>``.
    """
    plugins = BUILDING if plugins is None else plugins
    if not plugins:
        return Bands((), None, (), ())
    select = P.add(f"{prefix}_select", declare("plug-in selection", "operator", "controller"))
    bands = tuple(P.add(f"{prefix}_{k}", declare(f"plug-in {pl.ref}", *[f.name for f in
                                                                        dataclasses.fields(pl.params)]))
                  for k, pl in enumerate(plugins))
    return Bands(tuple(plugins), select, bands, ())


def state_bands(S, built: Bands) -> Bands:
    """Each controller plug-in's state band, appended to the layout ``S``."""
    states = tuple(S.add(f"plugin_{k}_state", declare(f"plug-in {pl.ref} state", *pl.state))
                   if isinstance(pl, NetworkControllerPlugin) and pl.state else None
                   for k, pl in enumerate(built.plugins))
    return built._replace(states=states)


def _of(built: Bands, cls: type):
    """``(code, plugin, band, state)`` of the built plug-ins of kind ``cls``: codes 1, 2, ..
    (the environment's after the built-in models, ``environment.model``'s row)."""
    first = len(ENVIRONMENT_MODELS) if cls is EnvironmentPlugin else 1
    rows = [(pl, b, s) for pl, b, s in zip(built.plugins, built.bands,
                                            built.states or (None,) * len(built.plugins), strict=True)
            if isinstance(pl, cls)]
    return [(first + k, pl, b, s) for k, (pl, b, s) in enumerate(rows)]


class Hooks(NamedTuple):
    hand_laws: tuple  # (code_row, code, law, band_start) for phases.Hand
    wall_laws: tuple  # the same for phases.Wall
    master: object  # master(p, s, lanes): after the built-in network_master_step
    slave: object  # slave(p, i, i_rx, x, v, a_builtin) -> a_ref


@njit(inline="always")
def _no_master(p, s, lanes):
    return None


@njit(inline="always")
def _builtin_slave(p, i, i_rx, x, v, a):
    return a


def hooks(built: Bands, wall_model_row: int, rows: dict) -> Hooks:
    """The laws and hooks of the variant; the identity without plug-ins.

    ``rows``: the world's rows the controller's laws read and write: ``x_m``, ``v_m``
    (the master's measured position and velocity), ``x_d``, ``v_d`` (the slave's as
    received), ``period``, ``mass``, ``kn`` (in ``P``: the built-in controller's band) and
    ``i_c``, ``x_hat``, ``v_hat`` (the built-in controller's outputs, overwritten for an
    element that selects the plug-in).
    """
    if not built.plugins:
        return Hooks((), (), _no_master, _builtin_slave)
    hand = tuple((built.select.operator, code, pl.law, band.start)
                 for code, pl, band, _ in _of(built, OperatorPlugin))
    wall = tuple((wall_model_row, code, pl.law, band.start)
                 for code, pl, band, _ in _of(built, EnvironmentPlugin))
    masters, slaves = [_no_master], [_builtin_slave]
    for code, pl, band, state in _of(built, NetworkControllerPlugin):
        st = state.start if state is not None else 0
        masters.append(_master_one(pl.master, built.select.controller, code, band.start, st, rows))
        slaves.append(_slave_one(pl.slave, built.select.controller, code, band.start, rows))
    return Hooks(hand, wall, reduce(_chain_master, masters), reduce(_chain_slave, slaves))


def _master_one(law, code_row: int, code: float, c: int, st: int, rows: dict):
    x_m, v_m, x_d, v_d = rows["x_m"], rows["v_m"], rows["x_d"], rows["v_d"]
    period, mass, kn = rows["period"], rows["mass"], rows["kn"]
    i_c_row, x_hat_row, v_hat_row = rows["i_c"], rows["x_hat"], rows["v_hat"]

    @njit(inline="always")
    def master(p, s, lanes):
        for i in range(lanes):
            i_c, x_hat, v_hat = law(p, c, s, st, i, s[x_m, i], s[v_m, i], s[x_d, i], s[v_d, i],
                                    p[period, i], p[mass, i], p[kn, i])
            on = p[code_row, i] == code
            s[i_c_row, i] = i_c if on else s[i_c_row, i]
            s[x_hat_row, i] = x_hat if on else s[x_hat_row, i]
            s[v_hat_row, i] = v_hat if on else s[v_hat_row, i]

    return master


def _slave_one(law, code_row: int, code: float, c: int, rows: dict):
    mass, kn = rows["mass"], rows["kn"]

    @njit(inline="always")
    def slave(p, i, i_rx, x, v, a):
        mine = law(p, c, i, i_rx, x, v, p[mass, i], p[kn, i])
        return mine if p[code_row, i] == code else a

    return slave


def _chain_master(first, second):
    @njit(inline="always")
    def both(p, s, lanes):
        first(p, s, lanes)
        second(p, s, lanes)

    return both


def _chain_slave(first, second):
    @njit(inline="always")
    def both(p, i, i_rx, x, v, a):
        return second(p, i, i_rx, x, v, first(p, i, i_rx, x, v, a))

    return both


def builtin_wall(env):
    """``env`` with a plug-in's ``model`` read as the linear wall (its rows are packed as the
    built-in's, and :func:`pack` then writes the plug-in's code in the model's row)."""
    from .registry import is_reference

    return dataclasses.replace(env, model="linear") if is_reference(env.model) else env


def pack(col: np.ndarray, sc, built: Bands, wall_model_row: int, hand_attached: bool) -> None:
    """The plug-in codes and bands of one scenario's parameter column ``col``.

    A plug-in environment is selected only where the wall exists (a disabled wall keeps the
    linear model's zero coefficients), a plug-in hand only where it holds the master.
    """
    from ..errors import ConfigError
    from .kinds import references

    named = dict(references(sc))
    if not named:
        return
    for cls in (EnvironmentPlugin, OperatorPlugin, NetworkControllerPlugin):
        ref = named.get(cls.key)
        if ref is None:
            continue
        found = [(code, pl, band) for code, pl, band, _ in _of(built, cls) if pl.ref == ref]
        if not found:
            raise ConfigError(cls.key, f"{ref!r}: a plug-in this world was not built for",
                              "bilateral.simulate (plugins/network_world.py builds it)")
        code, pl, band = found[0]
        col[band.start:band.stop] = section_values(sc, pl)
        if cls is EnvironmentPlugin:
            col[wall_model_row] = float(code) if sc.environment.enabled else col[wall_model_row]
        elif cls is OperatorPlugin:
            col[built.select.operator] = float(code) if hand_attached else 0.0
        else:
            col[built.select.controller] = float(code)
