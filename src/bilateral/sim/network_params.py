"""Sections of the ``network`` world (thesis §3.1): what differs from the delay-free world."""

from __future__ import annotations

from dataclasses import dataclass

from ..controllers.force_delay import FORCE_FEEDBACK_KINDS, ForceFeedbackParams, StiffnessAdaptationParams
from ..controllers.master_drive import MasterDriveParams
from ..controllers.network_position import NetworkPositionParams
from ..controllers.smc import ModelFollowingParams
from ..network.delay import DelayParams
from ..parameters import param
from ..plants.environment import WallParams
from ..plants.operator import OperatorParams
from .params import TWO_DEVICE_SECTIONS


@dataclass(frozen=True)
class SlaveWallParams(WallParams):
    """A wall ahead of the slave; absent unless enabled (§3.1.1-3.1.3 are free motion)."""

    enabled: bool = param(False, doc="whether the wall exists",
                          source="thesis §3.1.3: free-motion experiments; §3.1.4 adds contact")


NETWORK_SECTIONS: dict[str, type] = {
    **TWO_DEVICE_SECTIONS,
    "controller": NetworkPositionParams,
    "master_drive": MasterDriveParams,
    "control_channel": DelayParams,
    "measurement_channel": DelayParams,
    "operator": OperatorParams,
    "environment": SlaveWallParams,
}


# -- force under delay (thesis §3.1.4-3.2): off unless a scenario turns it on ---------------

@dataclass(frozen=True)
class NetworkCompensationParams(ModelFollowingParams):
    """Model-following SMC on the slave (§3.1.4); off unless enabled."""

    enabled: bool = param(False, doc="apply the compensation u (the virtual plant and σ run either way)",
                          source="thesis §3.1.4: added for environment contact")


@dataclass(frozen=True)
class NetworkForceParams(ForceFeedbackParams):
    """The handle's local force loop (§3.2); 'none' keeps the unpowered handle of §3.1."""

    feedback: str = param("none", choices=FORCE_FEEDBACK_KINDS,
                          doc="'none': unpowered handle (§3.1); 'delayed': F_s(t - D_m), eq 78; "
                              "'estimated': K̂ max(0, x̂_s - x_w), eq 79 (master_drive.mode = 'hand')",
                          source="thesis §3.2.1 (delayed), §3.2.2 (estimated)")


NETWORK_SECTIONS.update({
    "compensation": NetworkCompensationParams,
    "force": NetworkForceParams,
    "adaptation": StiffnessAdaptationParams,
})
