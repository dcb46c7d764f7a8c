"""Sections of the ``network`` world (thesis §3.1): what differs from the delay-free world."""

from __future__ import annotations

from dataclasses import dataclass

from .._params import param
from ..controllers.master_drive import MasterDriveParams
from ..controllers.network_position import NetworkPositionParams
from ..devices import EstimatorParams
from ..network.delay import DelayParams
from ..plants.environment import WallParams
from ..plants.motor import EncoderParams, MotorParams
from ..plants.operator import OperatorParams
from .params import SimParams


@dataclass(frozen=True)
class SlaveWallParams(WallParams):
    """A wall ahead of the slave; absent unless enabled (§3.1.1-3.1.3 are free motion)."""

    enabled: bool = param(False, doc="whether the wall exists",
                          source="thesis §3.1.3: free-motion experiments; §3.1.4 adds contact")


NETWORK_SECTIONS: dict[str, type] = {
    "sim": SimParams,
    "master": MotorParams,
    "slave": MotorParams,
    "encoder": EncoderParams,
    "estimators": EstimatorParams,
    "controller": NetworkPositionParams,
    "master_drive": MasterDriveParams,
    "control_channel": DelayParams,
    "measurement_channel": DelayParams,
    "operator": OperatorParams,
    "environment": SlaveWallParams,
}
