"""The ``arm`` world with plug-in walls and hands: a variant of its module, compiled with their laws.

As :mod:`bilateral.plugins.network_world` for the network world (the same builder,
:func:`~bilateral.plugins.teleop_world.build_variant`, and the same compile cache keyed on
the plug-ins' references and source text): for the set of environment laws and operator
models a batch names (``environment.model``, ``operator.model``), the world's file
``worlds/arm.py`` is executed again as the module ``bilateral.worlds._arm_plugins_<key>``
with :data:`bilateral.plugins.arm_building.BUILDING` set, so the laws are inlined into the
tip loads of both shapes (plants/tip_loads.py: the wall's law along its normal, the hand's
per task axis), with no Python call per sample.

The analyses read the same variant: :func:`world_for` is what ``analysis/arm_loop.py``'s
compiled sample runs, so the exact margin of a plugged hand is that of its own law.
Real time runs the same variant (``worlds/arm_rt.py``): the sides' arrays are its packing and
each side's simulated arm steps its half of its physics (``RT_PLANTS``, cached entries of the
variant's copy of the world file), the slave against the plug-in wall, the master held by the
plug-in hand.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..errors import SimulationUnstable
from ..worlds import arm as base
from . import arm_building, kinds, registry
from .kinds import plugin_refs
from .teleop_world import build_variant

_PREFIX = "bilateral.worlds._arm_plugins_"


def variant(refs: Sequence[str]):
    """The world module compiled with the loaded plug-ins ``refs`` (the package's own if none)."""
    if not refs:
        return base
    return build_variant(base, _PREFIX, tuple(registry.KINDS_LOADED[r] for r in refs), arm_building)


def world_for(scenarios: Sequence):
    """The world module that runs a batch: the variant for the plug-ins it names."""
    return variant(plugin_refs(scenarios))


# the health-check signals a plug-in's non-finite force reaches (its arm's tip, joint speeds and
# joint DOB estimates: the arm's health rows, worlds/arm.py)
_SIGNALS = {key: (f"x_{tag}", f"y_{tag}", *(f"{sig}_{tag}{j}{end}" for sig, end in (("qd", ""), ("d", "_hat"))
                                             for j in range(3)))
            for key, tag in (("environment.model", "s"), ("operator.model", "m"))}


def simulate_arm(scenarios: list, progress: bool = False, signals=None):
    """:func:`bilateral.worlds.arm.simulate_arm` in the variant for the batch's plug-ins.

    A plug-in law's non-finite force stops the run as any instability does (the health
    check of the compiled loop), and is reported as the plug-in's error in one line.
    """
    module = world_for(scenarios)
    try:
        return module.simulate_arm(scenarios, progress, signals)
    except SimulationUnstable as err:
        refused = kinds.nonfinite_refusal(err, scenarios, _SIGNALS)
        if refused is None:
            raise
        raise refused from None


_BUILTIN = {"environment.model": "linear", "operator.model": "impedance"}


def builtin_loads(scenario):
    """``scenario`` with the built-in wall and hand in place of its plug-ins (their sections
    dropped): the two-port's carriers are the built-in loads (analysis/arm_two_port.py)."""
    named = kinds.references(scenario)
    if not named:
        return scenario
    data = scenario.to_dict()
    for key, ref in named:
        head, _, field = key.partition(".")
        data[head][field] = _BUILTIN[key]
        data.pop(registry.KINDS_LOADED[ref].name, None)
    return type(scenario).from_dict(data)
