"""Worlds: the physical set-ups a scenario can describe, and where their code lives.

A *world* is one arrangement of plants, estimators and controllers with its own
sample loop: ``bilateral`` (master and slave, Table 2.1, thesis §2.2) is the
first. Each world names

- its parameter **sections** (``[section]`` tables of the scenario TOML, each a
  frozen :class:`~bilateral.parameters.Params` dataclass),
- a **check** of constraints that span sections (integrator stiffness, ...),
- the dotted paths (``"module:function"``) of its **simulate** runner,
  **metrics** function and **figures** writer. They are imported lazily so this
  module stays low in the layering (scenarios never import ``plot``).

Conventions for the three entry points (see ``docs/design.md``):

``simulate(scenarios: list[Scenario], progress: bool) -> Trajectory``
    all elements share the world and its structural keys;
``metrics(traj, scenarios) -> dict[str, ndarray (B,)]``
    the metric's module also defines ``UNITS`` and ``DESCRIPTIONS`` dicts;
``figures(traj, folder, scenario) -> list[Path]``
    PNG files written for batch element 0.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ..controllers.bilateral import BilateralParams
from ..controllers.grasping import GraspParams, GraspReferenceParams
from ..controllers.velocity import DriveParams
from ..devices import EstimatorParams
from ..observers.comparison import ComparisonParams
from ..observers.functional import FunctionalObserverParams
from ..plants.disturbance import DisturbanceParams
from ..plants.environment import WallParams
from ..plants.grasped_object import ObjectParams
from ..plants.motor import EncoderParams, MotorParams
from ..plants.operator import OperatorParams
from ..sim.network_params import NETWORK_SECTIONS
from ..sim.params import TWO_DEVICE_SECTIONS, SimParams
from .checks_fobs import check_fobs


@dataclass(frozen=True)
class World:
    """One physical set-up: its sections, cross-section check and entry points."""

    name: str
    doc: str
    sections: Mapping[str, type]
    simulate: str
    metrics: str
    figures: str
    check: Callable[[Any], None] | None = None

    def entry(self, which: str) -> Callable:
        """Import and return the ``simulate``, ``metrics`` or ``figures`` function."""
        module, _, name = getattr(self, which).partition(":")
        return getattr(importlib.import_module(module), name)

    def metric_docs(self) -> tuple[dict[str, str], dict[str, str]]:
        """``(UNITS, DESCRIPTIONS)`` of this world's metrics."""
        module = importlib.import_module(self.metrics.partition(":")[0])
        return module.UNITS, module.DESCRIPTIONS


def _check_bilateral(sc) -> None:
    from .checks import check_bilateral_integrator

    check_bilateral_integrator(sc)


def _check_grasp(sc) -> None:
    from .checks import check_grasp_integrator

    check_grasp_integrator(sc)


WORLDS: dict[str, World] = {
    "bilateral": World(
        name="bilateral",
        doc="master and slave linear motors with DOB/RFOB, bilateral control (thesis §2.2)",
        sections={
            **TWO_DEVICE_SECTIONS,
            "controller": BilateralParams,
            "operator": OperatorParams,
            "environment": WallParams,
        },
        simulate="bilateral.sim.simulate:simulate_bilateral",
        metrics="bilateral.analysis.metrics:scenario_metrics",
        figures="bilateral.plot.figures:bilateral_scenario_figures",
        check=_check_bilateral,
    ),
    "grasp": World(
        name="grasp",
        doc="two linear motors facing each other squeeze an object: grasping force control (thesis §2.3)",
        sections={
            **TWO_DEVICE_SECTIONS,
            "object": ObjectParams,
            "controller": GraspParams,
            "reference": GraspReferenceParams,
        },
        simulate="bilateral.sim.grasp_simulate:simulate_grasp",
        metrics="bilateral.analysis.grasp_metrics:grasp_scenario_metrics",
        figures="bilateral.plot.grasp_figures:grasp_scenario_figures",
        check=_check_grasp,
    ),
    "fobs": World(
        name="fobs",
        doc="one linear motor, the functional observer of thesis §2.4 against classical estimators",
        sections={
            "sim": SimParams,
            "motor": MotorParams,
            "encoder": EncoderParams,
            "estimators": EstimatorParams,
            "observer": FunctionalObserverParams,
            "comparison": ComparisonParams,
            "drive": DriveParams,
            "disturbance": DisturbanceParams,
        },
        simulate="bilateral.sim.fobs_simulate:simulate_fobs",
        metrics="bilateral.analysis.fobs_metrics:fobs_metrics",
        figures="bilateral.plot.fobs_figures:fobs_scenario_figures",
        check=check_fobs,
    ),
    "network": World(
        name="network",
        doc="master and slave over delayed control/measurement channels, network DOB (thesis §3.1)",
        sections=NETWORK_SECTIONS,
        simulate="bilateral.sim.network_simulate:simulate_network",
        metrics="bilateral.analysis.network_metrics:network_metrics",
        figures="bilateral.plot.network_figures:network_scenario_figures",
        check=_check_bilateral,
    ),
}
