"""The ``network`` world with plug-in blocks: a variant of its module, compiled with their laws.

As :mod:`bilateral.plugins.teleop_world` for the teleop world's schemes (the same builder,
:func:`~bilateral.plugins.teleop_world.build_variant`, and the same compile cache keyed on
the plug-ins' references and source text): for the set of environment laws, operator models
and network controllers a batch names (``environment.model``, ``operator.model``,
``controller.law``), the world's file ``worlds/network.py`` is executed again as the module
``bilateral.worlds._network_plugins_<key>`` with
:data:`bilateral.plugins.network_building.BUILDING` set, so the plug-ins' laws are inlined
where the built-in blocks' are (no Python call per sample).

Real time runs the variant compiled with every loaded plug-in of these kinds: the sides call
its steps (a plug-in controller's laws inlined), and each side's simulated device steps its
half of the variant's physics phase (``RT_SIDES`` plants, :mod:`bilateral.sim.plant_halves`),
so a plug-in wall meets the slave and a plug-in hand holds the master as in the simulation.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..errors import ConfigError, SimulationUnstable
from ..worlds import network as base
from . import kinds, network_building, registry
from .kinds import plugin_refs
from .teleop_world import _Sides, build_variant

_PREFIX = "bilateral.worlds._network_plugins_"


def variant(refs: Sequence[str]):
    """The world module compiled with the loaded plug-ins ``refs`` (the package's own if none)."""
    if not refs:
        return base
    return build_variant(base, _PREFIX, tuple(registry.KINDS_LOADED[r] for r in refs),
                         network_building)


def world_for(scenarios: Sequence):
    """The world module that runs a batch: the variant for the plug-ins it names."""
    return variant(plugin_refs(scenarios))


# the signals a non-finite plug-in output reaches first (the health check's rows), per field
_SIGNALS = {"environment.model": ("x_s", "v_s"), "operator.model": ("x_m", "v_m"),
            "controller.law": ("x_hat", "v_hat", "x_s", "v_s")}


def _refused(err: SimulationUnstable, scenarios: Sequence) -> ConfigError | None:
    """One line naming the plug-in whose law the non-finite value came from, else None."""
    return kinds.nonfinite_refusal(err, scenarios, _SIGNALS)


def simulate_network(scenarios: list, progress: bool = False, signals=None):
    """:func:`bilateral.worlds.network.simulate_network` in the variant for the batch's plug-ins.

    A plug-in's non-finite output stops the run as any instability does (the health check
    of the compiled loop), and is reported as the plug-in's error in one line.
    """
    module = world_for(scenarios)
    try:
        return module.simulate_network(scenarios, progress, signals)
    except SimulationUnstable as err:
        refused = _refused(err, scenarios)
        if refused is None:
            raise
        raise refused from None


def _realtime_variant():
    """The variant real time runs: compiled with every loaded environment law, operator model
    and network controller (a side's process loads those its scenario names before it asks
    for its steps and its arrays, so both come from this one variant)."""
    refs = sorted(r for r, p in registry.KINDS_LOADED.items() if isinstance(p, kinds.KINDS))
    return variant(tuple(refs))


def _assemble_realtime(scenarios: list) -> dict:
    plugin_refs(scenarios)  # each named plug-in loaded (and checked) before the variant is chosen
    return _realtime_variant().assemble_network(scenarios)


def realtime_parts():
    """``(sides, assemble)`` of the network world's real-time form, plug-ins included (the
    state layout's rows of the world's own signals are the same in every variant)."""
    return _Sides(_realtime_variant, base), _assemble_realtime
