"""Drive of the single-motor functional-observer experiments (thesis §2.4.3).

The thesis drives one linear motor in two ways: with constant or trapezoidal
velocity references (Figs 2.16, 2.17), and with current pulses (Fig 2.18). It
does not give the velocity controller; here it is acceleration control through
the classical DOB (thesis §2.1.2) with a proportional velocity loop::

    a_ref = dv_ref/dt + K_v (v_ref - v_fb),   i = sat((M_n a_ref + d_hat) / K_n)

``mode = "current"`` applies the current profile open loop instead,
``i = sat(i_profile)``.
"""

from __future__ import annotations

from dataclasses import dataclass

from numba import njit

from ..parameters import Params, param
from ..profiles import INTERPOLATIONS, check_profile

DRIVE_MODES = ("current", "velocity")
FEEDBACK_SOURCES = ("pseudo_derivative", "functional_observer", "exact")


@dataclass(frozen=True)
class DriveParams(Params):
    """How the motor is driven: an open-loop current profile or a velocity loop."""

    mode: str = param("velocity", choices=DRIVE_MODES,
                      doc="'current': apply the current profile; 'velocity': follow the velocity profile")
    current_times_s: tuple = param((0.0,), lo=0.0, hi=1e5, unit="s",
                                   doc="breakpoints of the current profile (first 0, increasing)")
    current_values_a: tuple = param((0.0,), lo=-1e3, hi=1e3, unit="A",
                                    doc="current at each breakpoint (clipped at the drive limit)")
    current_interpolation: str = param("step", choices=INTERPOLATIONS,
                                       doc="current profile between breakpoints")
    velocity_times_s: tuple = param((0.0,), lo=0.0, hi=1e5, unit="s",
                                    doc="breakpoints of the velocity reference (first 0, increasing)")
    velocity_values_m_s: tuple = param((0.0,), lo=-10.0, hi=10.0, unit="m/s",
                                       doc="velocity reference at each breakpoint")
    velocity_interpolation: str = param("step", choices=INTERPOLATIONS,
                                        doc="velocity reference between breakpoints")
    velocity_gain_rad_s: float = param(
        50.0, lo=0.0, lo_open=True, hi=1e4, unit="rad/s", doc="velocity loop gain K_v",
        source="assumption: thesis gives no gain; 4x below the 200 rad/s velocity filter so "
               "the loop is not limited by the filter lag")
    feedback: str = param("pseudo_derivative", choices=FEEDBACK_SOURCES,
                          doc="velocity fed back by the loop",
                          source="assumption: the classical filtered derivative, so that every "
                                 "estimator is compared on the same logged motion")
    dob_compensation: bool = param(True, doc="add the DOB estimate to the current (acceleration control)",
                                   source="thesis §2.1.2")

    def __post_init__(self) -> None:
        super().__post_init__()
        check_profile("current_times_s", self.current_times_s, "current_values_a",
                      self.current_values_a)
        check_profile("velocity_times_s", self.velocity_times_s, "velocity_values_m_s",
                      self.velocity_values_m_s)


@njit(inline="always", cache=True)
def velocity_loop_current(velocity_ref, acceleration_ff, velocity_fb, gain, d_hat, nominal_mass,
                          nominal_force_constant, max_current):
    """``i = sat((M_n (a_ff + K_v (v_ref - v_fb)) + d_hat) / K_n)``, A (``d_hat = 0`` without DOB)."""
    a_ref = acceleration_ff + gain * (velocity_ref - velocity_fb)
    current = (nominal_mass * a_ref + d_hat) / nominal_force_constant
    return min(max(current, -max_current), max_current)
