"""Worlds: the physical set-ups a scenario can describe, and where their code lives.

A *world* is one arrangement of plants, estimators and controllers with its own
sample loop: ``bilateral`` (master and slave, Table 2.1, thesis §2.2) is the
first. Each world names

- its parameter **sections** (``[section]`` tables of the scenario TOML, each a
  frozen :class:`~bilateral.parameters.Params` dataclass),
- a **check** of constraints that span sections (integrator stiffness, ...),
- its **simulate** runner and **metrics** function (imported here, so the
  dependency is visible), and its **figures** writer: a small function of this
  module that imports ``plot`` when called (the scenario layer never imports
  ``plot`` at import time, and matplotlib is loaded only when a figure is drawn).

Conventions for the three entry points (see ``docs/design.md``):

``simulate(scenarios: list[Scenario], progress: bool) -> Trajectory``
    all elements share the world and its structural keys;
``metrics(traj, scenarios) -> dict[str, ndarray (B,)]``
    the metric's module also defines ``UNITS`` and ``DESCRIPTIONS`` dicts;
``figures(traj, folder, scenario) -> list[Path]``
    PNG files written for batch element 0.

A world whose module defines ``RT_SIDES`` (one
:class:`~bilateral.sim._shared.SideSteps` per device of its roster, keyed by the
device's name) has a real-time form, :attr:`World.realtime`: the sides, the
simulator's assembly of ``P`` and ``S`` and the rows its signals are recorded
from. A world whose roster follows the scenario (the multilateral world's ``k``
masters and ``p`` slaves) defines ``rt_sides(scenario)`` instead: its sides are then
a function of the scenario (:meth:`RealtimeForm.sides_for`). :mod:`bilateral.realtime`
reads a world only through it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ..analysis import (
    arm_metrics,
    fobs_metrics,
    grasp_metrics,
    metrics,
    multilateral_metrics,
    network_metrics,
    teleop_metrics,
)
from ..plugins import arm_world, bilateral_world, multilateral_world, network_world, teleop_world
from ..sim.checks import check_bilateral_integrator, check_grasp_integrator
from ..worlds import arm, arm_rt, bilateral, fobs, grasp, multilateral, multilateral_rt, network, teleop


@dataclass(frozen=True)
class RealtimeForm:
    """What the real-time runner needs of a world: its sides, its arrays, its signals' rows.

    Attributes
    ----------
    sides : mapping of str to SideSteps, or callable
        The world's ``RT_SIDES``: device name (``master``, ``slave``) -> that side's
        steps; the session's peers are its keys. A world whose roster is the scenario's
        (``rt_sides(scenario) -> mapping``): the callable.
    assemble : callable
        ``assemble(scenarios) -> dict`` with ``'P' (N_P, B)`` and ``'S' (N_S, B)``:
        the simulator's own packing (one column per one-axis scenario).
    signals : tuple of str
    record_rows : ndarray of int64
        The world's ``SIGNALS`` and the state row each is recorded from.
    link_stream : callable or None
        ``link_stream(scenario, sender, receiver) -> int``: the seed stream of a link's
        delay draws, for a world whose every link has its own (the multilateral world's);
        None: the two channels' streams.
    link_channel : callable or None
        ``link_channel(scenario, sender, receiver) -> DelayParams``: a link's own delay
        model where the scenario gives one per link (the multilateral world's ``[link.g]``,
        else its ``[channel]``); None: the real-time configuration's two channels.
    """

    sides: Mapping[str, Any]
    assemble: Callable[[list], dict]
    signals: tuple[str, ...]
    record_rows: Any
    link_stream: Callable | None = None
    link_channel: Callable | None = None
    # ``payload_bounds(scenario, sender, per_axis) -> (per_axis * axes,)``: the world's own
    # physical bounds of a sender's DATA values (the arm's task-space state); None: the table
    # of realtime/worlds.py
    payload_bounds: Callable | None = None

    def signal_rows(self, names) -> tuple[int, ...]:
        """The state rows the world records its signals ``names`` from."""
        return tuple(int(self.record_rows[self.signals.index(name)]) for name in names)

    @property
    def shaped(self) -> bool:
        """Whether the sides follow the scenario (a roster of the scenario's shape)."""
        return callable(self.sides)

    def sides_for(self, scenario) -> Mapping[str, Any]:
        """The sides of ``scenario``: the fixed ``RT_SIDES``, or ``rt_sides(scenario)``."""
        return self.sides(scenario) if self.shaped else self.sides


def _checked(check: Callable, assemble: Callable) -> Callable:
    """``assemble`` after ``check(scenario)`` of each scenario (refuses before any array)."""

    def checked_assemble(scenarios):
        for scenario in scenarios:
            check(scenario)
        return assemble(scenarios)

    return checked_assemble


def _realtime(module, assemble: Callable, sides: Mapping | None = None) -> RealtimeForm | None:
    """The real-time form of a world module that defines ``RT_SIDES``, else None.

    A module's ``check_realtime(scenario)``, where it has one, refuses what its
    real-time sides cannot run (raises ``ConfigError``) before they are assembled.
    """
    if sides is None:  # a module's own sides (the teleop world passes its plug-in-aware ones)
        sides = getattr(module, "RT_SIDES", None) or getattr(module, "rt_sides", None)
    if sides is None:
        return None
    check = getattr(module, "check_realtime", None)
    if check is not None:
        assemble = _checked(check, assemble)
    # a shaped world's sides log no world signals beyond the device's (its rows are per shape)
    return RealtimeForm(sides, assemble, tuple(getattr(module, "SIGNALS", ())),
                        getattr(module, "RECORD_ROWS", ()), getattr(module, "link_stream", None),
                        getattr(module, "link_channel", None), getattr(module, "payload_bounds", None))


@dataclass(frozen=True)
class World:
    """One physical set-up: its sections, cross-section check and entry points."""

    name: str
    doc: str
    sections: Mapping[str, type]
    simulate: Callable
    metrics: Callable
    metrics_module: Any  # defines UNITS and DESCRIPTIONS of the metrics
    figures: Callable
    check: Callable[[Any], None] | None = None
    #: sections shared by all axes of a device with sim.axes > 1 (one number per key)
    shared_sections: tuple[str, ...] = ("sim",)
    #: the two-process form (``bilateral rt``), None for a world without a split
    realtime: RealtimeForm | None = None

    def entry(self, which: str) -> Callable:
        """The ``simulate``, ``metrics`` or ``figures`` function."""
        return getattr(self, which)

    def metric_docs(self, scenario=None) -> tuple[dict[str, str], dict[str, str]]:
        """``(UNITS, DESCRIPTIONS)`` of this world's metrics; of a ``scenario``'s, where the
        metrics module says which it gives (``docs_for``: a world whose metrics follow its
        roster's shape, as the multilateral world's)."""
        docs_for = getattr(self.metrics_module, "docs_for", None)
        if scenario is not None and docs_for is not None:
            return docs_for(scenario)
        return self.metrics_module.UNITS, self.metrics_module.DESCRIPTIONS


def _bilateral_figures(traj, folder, scenario) -> list:
    from ..plot.figures import bilateral_scenario_figures

    return bilateral_scenario_figures(traj, folder, scenario)


def _grasp_figures(traj, folder, scenario) -> list:
    from ..plot.grasp_figures import grasp_scenario_figures

    return grasp_scenario_figures(traj, folder, scenario)


def _fobs_figures(traj, folder, scenario) -> list:
    from ..plot.fobs_figures import fobs_scenario_figures

    return fobs_scenario_figures(traj, folder, scenario)


def _network_figures(traj, folder, scenario) -> list:
    from ..plot.network_figures import network_scenario_figures

    return network_scenario_figures(traj, folder, scenario)


def _arm_figures(traj, folder, scenario) -> list:
    from ..plot.arm_figures import arm_scenario_figures

    return arm_scenario_figures(traj, folder, scenario)


def _teleop_figures(traj, folder, scenario) -> list:
    from ..plot.teleop_figures import teleop_scenario_figures

    return teleop_scenario_figures(traj, folder, scenario)


def _multilateral_figures(traj, folder, scenario) -> list:
    from ..plot.multilateral_figures import multilateral_scenario_figures

    return multilateral_scenario_figures(traj, folder, scenario)


# the teleop world's real-time sides and arrays: of the variant compiled with the loaded
# plug-in schemes (plugins/teleop_world.py), the world's own when none is loaded
_TELEOP_RT_SIDES, _TELEOP_RT_ASSEMBLE = teleop_world.realtime_parts()
# the network world's: of the variant with the loaded plug-in controllers (plugins/network_world.py)
_NETWORK_RT_SIDES, _NETWORK_RT_ASSEMBLE = network_world.realtime_parts()
# the bilateral world's: of the variant with the loaded plug-in walls and hands (plugins/bilateral_world.py)
_BILATERAL_RT_SIDES, _BILATERAL_RT_ASSEMBLE = bilateral_world.realtime_parts()

WORLDS: dict[str, World] = {
    "bilateral": World(
        name="bilateral",
        doc="master and slave linear motors with DOB/RFOB, bilateral control (thesis §2.2)",
        sections=bilateral.SECTIONS,
        # the world's own loop, or its variant compiled with the batch's plug-in walls and hands
        simulate=bilateral_world.simulate_bilateral,
        metrics=metrics.scenario_metrics,
        metrics_module=metrics,
        figures=_bilateral_figures,
        check=check_bilateral_integrator,
        # the sides and arrays of the variant with the loaded plug-in walls and hands
        realtime=_realtime(bilateral, _BILATERAL_RT_ASSEMBLE, _BILATERAL_RT_SIDES),
    ),
    "grasp": World(
        name="grasp",
        doc="two linear motors facing each other squeeze an object: grasping force control (thesis §2.3)",
        sections=grasp.SECTIONS,
        simulate=grasp.simulate_grasp,
        metrics=grasp_metrics.grasp_scenario_metrics,
        metrics_module=grasp_metrics,
        figures=_grasp_figures,
        check=check_grasp_integrator,
        realtime=_realtime(grasp, grasp.assemble_grasp),  # None while grasp.py has no RT_SIDES
    ),
    "fobs": World(
        name="fobs",
        doc="one linear motor, the functional observer of thesis §2.4 against classical estimators",
        sections=fobs.SECTIONS,
        simulate=fobs.simulate_fobs,
        metrics=fobs_metrics.fobs_metrics,
        metrics_module=fobs_metrics,
        figures=_fobs_figures,
        check=fobs.check_fobs,
    ),
    "network": World(
        name="network",
        doc="master and slave over delayed control/measurement channels, network DOB (thesis §3.1)",
        sections=network.SECTIONS,
        # the world's own loop, or its variant compiled with the batch's plug-ins
        simulate=network_world.simulate_network,
        metrics=network_metrics.network_metrics,
        metrics_module=network_metrics,
        figures=_network_figures,
        check=check_bilateral_integrator,
        shared_sections=("sim", "control_channel", "measurement_channel"),
        realtime=_realtime(network, _NETWORK_RT_ASSEMBLE, _NETWORK_RT_SIDES),
    ),
    "teleop": World(
        name="teleop",
        doc="the field's schemes (pp, pf, 4ch, wave, tdpa) over the network world's channels (issue 11)",
        sections=teleop.SECTIONS,
        # the world's own loop, or its variant compiled with the batch's plug-in schemes
        simulate=teleop_world.simulate_teleop,
        metrics=teleop_metrics.comparison_metrics,
        metrics_module=teleop_metrics,
        figures=_teleop_figures,
        check=teleop.check_teleop,
        shared_sections=("sim", "control_channel", "measurement_channel"),
        # the sides and arrays of the variant with the loaded plug-in schemes (plugins/teleop_world.py)
        realtime=_realtime(teleop, _TELEOP_RT_ASSEMBLE, _TELEOP_RT_SIDES),
    ),
    "multilateral": World(
        name="multilateral",
        doc="k masters and p slaves, control by modes (quarry matrix Q), each link delayed "
            "(thesis eq 9, issue 23)",
        sections=multilateral.SECTIONS,
        # in the variant with the batch's plug-in hands and walls (plugins/multilateral_world.py)
        simulate=multilateral_world.simulate_multilateral,
        metrics=multilateral_metrics.scenario_metrics,
        metrics_module=multilateral_metrics,
        figures=_multilateral_figures,
        check=multilateral.check_multilateral,
        shared_sections=multilateral.SHARED_SECTIONS,
        realtime=_realtime(multilateral_rt, multilateral_rt.assemble),
    ),
    "arm": World(
        name="arm",
        doc="a 2-link master arm and a 2- or 3-link slave arm: Table 2.1 in task space (issue 24)",
        sections=arm.SECTIONS,
        simulate=arm_world.simulate_arm,  # its plug-in walls and hands' variant (plugins/arm_world.py)
        metrics=arm_metrics.arm_metrics,
        metrics_module=arm_metrics,
        figures=_arm_figures,
        check=arm.check_arm,
        # every section is the whole arm's (its joints are not sim.axes columns)
        shared_sections=tuple(arm.SECTIONS),
        # each arm one device of n joints (worlds/arm_rt.py)
        realtime=_realtime(arm_rt, arm_rt.assemble),
    ),
}
