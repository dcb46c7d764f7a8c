"""The ``multilateral`` world with plug-in hands and walls: a variant of its module, compiled with their laws.

As :mod:`bilateral.plugins.network_world` for the network world (the same builder,
:func:`~bilateral.plugins.teleop_world.build_variant`, and the same compile cache keyed on the
plug-ins' references and source text): for the set of environment laws and operator models a
batch names (``environment.j.model``, ``operator.i.model``: per device, as the built-in hand's
and wall's fields), the world's file ``worlds/multilateral.py`` is executed again as the module
``bilateral.worlds._multilateral_plugins_<key>`` with
:data:`bilateral.plugins.multilateral_building.BUILDING` set, so that every shape of the
variant inlines the plug-ins' laws where the built-in hand's and wall's are (no Python call per
sample). The variant's preset shapes have their entries written out as the world's own, so
numba finds them in its cache again; other shapes compile in each process.

Real time (``worlds/multilateral_rt.py``) runs the sides of the variant's shape: each device
whose hand or wall has a plug-in's law steps its half of the variant's physics phase
(:mod:`bilateral.sim.plant_halves`), as in the simulation.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..errors import ConfigError, SimulationUnstable
from ..worlds import multilateral as base
from . import kinds, multilateral_building, registry
from .multilateral_building import references
from .teleop_world import build_variant

_PREFIX = "bilateral.worlds._multilateral_plugins_"


def plugin_refs(scenarios: Sequence) -> tuple[str, ...]:
    """The plug-in references the scenarios name, sorted (one variant per set); each loaded."""
    return tuple(sorted({ref for sc in scenarios for ref in multilateral_building.load_named(sc)}))


def variant(refs: Sequence[str]):
    """The world module compiled with the loaded plug-ins ``refs`` (the package's own if none)."""
    if not refs:
        return base
    return build_variant(base, _PREFIX, tuple(registry.KINDS_LOADED[r] for r in refs),
                         multilateral_building)


def world_for(scenarios: Sequence):
    """The world module that runs a batch: the variant for the plug-ins it names."""
    return variant(plugin_refs(scenarios))


def shape_of(sc):
    """The :class:`~bilateral.worlds.multilateral.Shape` of a scenario, in the variant for its
    plug-ins (the world's own without): the one its run compiles, which the analyses linearise."""
    return world_for([sc]).shape_of(sc)


def _signals(sc) -> dict:
    """Per field that names a plug-in (``environment.2.model``), the health-check signals its
    law's output reaches first: the position and velocity of its device."""
    sh = base.shape_of(sc)
    tags = [dv.tag for dv in sh.roster.devices]
    out = {}
    for field, _key, _ref in references(sc):
        head, d = field.split(".")[:2]
        tag = tags[int(d) - 1 + (sh.masters if head == "environment" else 0)]
        out[field] = (f"x_{tag}", f"v_{tag}")
    return out


def _named(sc) -> tuple:
    return tuple((field, ref) for field, _key, ref in references(sc))


def _refused(err: SimulationUnstable, scenarios: Sequence) -> ConfigError | None:
    """One line naming the plug-in whose law the non-finite value came from, else None
    (:func:`bilateral.plugins.kinds.nonfinite_refusal` on the device's signals)."""
    b = err.batch_index
    if b is None or not 0 <= b < len(scenarios):
        return None
    return kinds.nonfinite_refusal(err, scenarios, _signals(scenarios[b]), _named)


def simulate_multilateral(scenarios: list, progress: bool = False, signals=None):
    """:func:`bilateral.worlds.multilateral.simulate_multilateral` in the variant for the
    batch's plug-ins.

    A plug-in's non-finite output stops the run as any instability does (the health check
    of the compiled loop), and is reported as the plug-in's error in one line.
    """
    module = world_for(scenarios)
    try:
        return module.simulate_multilateral(scenarios, progress, signals)
    except SimulationUnstable as err:
        refused = _refused(err, scenarios)
        if refused is None:
            raise
        raise refused from None


def loaded_physics(sh, P, d: int, period_s: float, n_sub: int):
    """Device ``d``'s physics at the loaded operating point in a variant's shape ``sh``: the
    compiled loop's own sub-step of its load (its hand held at 0 or its wall, plugged or
    built in, selected by ``P``), ``n_sub`` times on lane 0 of a one-column ``S``.

    What :mod:`bilateral.analysis.multilateral_parts` linearises in place of the built-in
    ``hand_master_substep`` / ``wall_slave_substep`` calls: for a plug-in copy of the
    built-in hand or wall, the same operations on the same values (a test), so the margin is
    the built-in's exactly. The sub-step reads the current from the device's ``i_prev`` row;
    that row is the block's state, so it is set for the sub-steps and restored after.
    """
    from ..sim.phases import _device_substep

    rows, dt = sh.devs[d], period_s / n_sub
    sub = _device_substep(rows, sh.loads[d], True)
    i_row = rows.dev_s.i_prev

    def physics(S, current, u):
        held = S[i_row, 0]
        S[i_row, 0] = current
        for j in range(n_sub):
            sub(P, S, 0, j, dt)
        S[i_row, 0] = held

    return physics
