"""An external force on the motor, given as a time profile (thesis §2.4.3, Fig 2.19)."""

from __future__ import annotations

from dataclasses import dataclass

from ..parameters import Params, param
from ..profiles import INTERPOLATIONS, check_profile


@dataclass(frozen=True)
class DisturbanceParams(Params):
    """External force acting on the motor in +x, held over each control sample.

    Holding it over the sample (sampled at ``t_k``) is an assumption: it makes the
    lumped disturbance of a frictionless plant piecewise constant, so that the
    observers' step responses can be checked against their exact sampled forms.
    """

    times_s: tuple = param((0.0,), lo=0.0, hi=1e5, unit="s",
                           doc="breakpoints of the external force (first 0, increasing)")
    values_n: tuple = param((0.0,), lo=-1e4, hi=1e4, unit="N",
                            doc="external force at each breakpoint, +x")
    interpolation: str = param("step", choices=INTERPOLATIONS, doc="force between breakpoints")

    def __post_init__(self) -> None:
        super().__post_init__()
        check_profile("times_s", self.times_s, "values_n", self.values_n)
