"""The ``bilateral`` world with plug-in walls and hands: a variant of its module, compiled with their laws.

As :mod:`bilateral.plugins.network_world` for the network world (the same builder,
:func:`~bilateral.plugins.teleop_world.build_variant`, and the same compile cache keyed on
the plug-ins' references and source text): for the set of environment laws and operator
models a batch names (``environment.model``, ``operator.model``), the world's file
``worlds/bilateral.py`` is executed again as the module
``bilateral.worlds._bilateral_plugins_<key>`` with
:data:`bilateral.plugins.network_building.BUILDING` set. The variant appends a selection band
and one band per plug-in to ``P`` (the state layout is the world's), and its physics phase's
hand and wall select their law per element (:class:`bilateral.sim.phases.Hand` / ``Wall``
``laws``: every law runs, each element's is selected), so a batch that mixes plugged and
built-in elements is one vectorised loop and each element is its own run.

Real time runs the variant compiled with every loaded environment law and operator model
(:func:`realtime_parts`, as :mod:`bilateral.plugins.network_world`): the sides call its steps,
and each side's simulated device steps its half of the variant's physics phase (``RT_SIDES``
plants, :mod:`bilateral.sim.plant_halves`), so a plug-in wall meets the slave and a plug-in
hand holds the master as in the simulation.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..errors import SimulationUnstable
from ..worlds import bilateral as base
from . import kinds, network_building, registry
from .kinds import plugin_refs
from .teleop_world import _Sides, build_variant

_PREFIX = "bilateral.worlds._bilateral_plugins_"

# the health-check signals a plug-in's non-finite force reaches first, per field: the wall's
# the slave's motion, the hand's the master's (the loop checks x and v before the estimates)
_SIGNALS = {"environment.model": ("x_s", "v_s"), "operator.model": ("x_m", "v_m")}


def variant(refs: Sequence[str]):
    """The world module compiled with the loaded plug-ins ``refs`` (the package's own if none)."""
    if not refs:
        return base
    return build_variant(base, _PREFIX, tuple(registry.KINDS_LOADED[r] for r in refs),
                         network_building)


def world_for(scenarios: Sequence):
    """The world module that runs a batch: the variant for the plug-ins it names."""
    return variant(plugin_refs(scenarios))


def simulate_bilateral(scenarios: list, progress: bool = False, signals=None):
    """:func:`bilateral.worlds.bilateral.simulate_bilateral` in the variant for the batch's plug-ins.

    A plug-in's non-finite force stops the run as any instability does (the loop's health
    check), and is reported as the plug-in's error in one line
    (:func:`~bilateral.plugins.kinds.nonfinite_refusal`).
    """
    module = world_for(scenarios)
    try:
        return module.simulate_bilateral(scenarios, progress, signals)
    except SimulationUnstable as err:
        refused = kinds.nonfinite_refusal(err, scenarios, _SIGNALS)
        if refused is None:
            raise
        raise refused from None


def _realtime_variant():
    """The variant real time runs: compiled with every loaded environment law and operator model
    (a side's process loads those its scenario names before it asks for its steps and its
    arrays, so both come from this one variant; a network controller is not this world's)."""
    refs = sorted(r for r, p in registry.KINDS_LOADED.items()
                  if isinstance(p, kinds.EnvironmentPlugin | kinds.OperatorPlugin))
    return variant(tuple(refs))


def _assemble_realtime(scenarios: list) -> dict:
    plugin_refs(scenarios)  # each named plug-in loaded (and checked) before the variant is chosen
    return _realtime_variant().assemble(scenarios)


def realtime_parts():
    """``(sides, assemble)`` of the bilateral world's real-time form, plug-in walls and hands
    included (the state layout, the signals and their rows are the world's own in every variant)."""
    return _Sides(_realtime_variant, base), _assemble_realtime
