"""Environment on the slave side: a wall with spring-damper contact that only pushes (§2.2.4)."""

from __future__ import annotations

from dataclasses import dataclass

from numba import njit

from ..parameters import Params, param


@dataclass(frozen=True)
class WallParams(Params):
    """A wall ahead of the slave in the +x direction."""

    enabled: bool = param(True, doc="whether the wall exists")
    position_m: float = param(0.007, lo=-1.0, hi=1.0, unit="m", doc="wall surface position",
                              source="thesis §2.2.4: 7 mm from the initial position")
    stiffness_n_per_m: float = param(5000.0, lo=0.0, hi=1e8, unit="N/m", doc="contact stiffness",
                                     source="assumption: a stiff rubber pad")
    damping_n_s_per_m: float = param(20.0, lo=0.0, hi=1e6, unit="N s/m", doc="contact damping",
                                     source="assumption")


@njit(inline="always", cache=True)
def wall_force(position_m: float, stiffness: float, damping: float, x: float, v: float) -> float:
    """Contact force the wall exerts on the slave, towards -x, N (>= 0).

    ``f = max(0, k (x - x_w) + d v)`` while ``x > x_w``, else 0: the wall only
    pushes, and the damper cannot pull the slave back when it leaves.
    """
    penetration = x - position_m
    force = stiffness * penetration + damping * v
    return force if (penetration > 0.0) & (force > 0.0) else 0.0
