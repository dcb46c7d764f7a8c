"""Linear motor with viscous, Coulomb and static friction, and its encoder (thesis §2.1.1, §2.1.4).

Equation of motion (true plant, which the controller does not know exactly)::

    M x'' = K i - friction(x') - G + f_applied

with the stick-slip friction model of Karnopp: while ``|x'| < v_stick`` the motor
sticks unless the net driving force exceeds the static friction ``F_s``; while it
moves, ``friction = B x' + F_c sgn(x')``. The equation is integrated with
semi-implicit (symplectic) Euler on a fixed sub-step with the current held over
the control sample; a sub-step in which friction alone would reverse the motion
ends at rest instead (friction stops a motor, it never pushes it back).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from .._kernels import smaller
from ..parameters import Params, param


@dataclass(frozen=True)
class MotorParams(Params):
    """Actual (true) parameters of one linear motor and its drive."""

    mass_kg: float = param(0.55, lo=0.0, lo_open=True, hi=1e3, unit="kg",
                           doc="actual moving mass M",
                           source="assumption: nominal 0.5 kg + 10 % (thesis gives no M)")
    force_constant_n_per_a: float = param(9.5, lo=0.0, lo_open=True, hi=1e4, unit="N/A",
                                          doc="actual force constant K",
                                          source="assumption: nominal 10 N/A - 5 %")
    viscous_n_s_per_m: float = param(2.0, lo=0.0, hi=1e4, unit="N s/m",
                                     doc="viscous friction B", source="assumption")
    coulomb_n: float = param(0.3, lo=0.0, hi=1e3, unit="N", doc="kinetic Coulomb friction F_c",
                             source="assumption (below the static level)")
    static_n: float = param(0.5, lo=0.0, hi=1e3, unit="N", doc="static friction (stiction) F_s",
                            source="thesis §2.1.4: 'approximately around 0.5 N'")
    stick_velocity_m_s: float = param(1e-4, lo=0.0, lo_open=True, hi=1.0, unit="m/s",
                                      doc="below this speed the motor may stick",
                                      source="assumption (Karnopp band)")
    gravity_n: float = param(0.0, lo=-1e4, hi=1e4, unit="N",
                             doc="gravity along the axis, acting towards -x",
                             source="thesis set-up is horizontal: 0")
    max_force_n: float = param(12.0, lo=0.0, lo_open=True, hi=1e9, unit="N",
                               doc="drive limit; the current command is clipped at max_force_n / K_n",
                               source="thesis §2.1.4: 12 N")
    initial_position_m: float = param(0.0, lo=-1.0, hi=1.0, unit="m", doc="position at t = 0",
                                      source="thesis §2.2.4 starts at rest at 0")


@dataclass(frozen=True)
class EncoderParams(Params):
    """Incremental encoder."""

    resolution_m: float = param(1e-6, lo=0.0, hi=1e-2, unit="m",
                                doc="position quantum (0 = ideal sensor)",
                                source="thesis §2.1.4: Renishaw RGH41, 1 µm")


@njit(inline="always", cache=True)
def quantise(position: float, resolution: float) -> float:
    """Encoder reading: ``resolution * round(x / resolution)`` (identity when resolution = 0)."""
    if resolution > 0.0:
        return resolution * math.floor(position / resolution + 0.5)
    return position


@njit(inline="always", cache=True)
def motor_substep(
    inverse_mass: float,
    force_constant: float,
    viscous: float,
    coulomb: float,
    static: float,
    stick_velocity: float,
    gravity: float,
    current: float,
    applied_force: float,
    position: float,
    velocity: float,
    dt: float,
) -> tuple[float, float, float]:
    """Advance one motor by one physics sub-step.

    Parameters
    ----------
    inverse_mass : float
        Inverse of the moving mass, 1/kg (for the master the mass includes the
        hand's; the inverse is precomputed because a division per sub-step is
        the most expensive operation of the loop).
    force_constant : float
        Actual ``K``, N/A.
    viscous, coulomb, static, stick_velocity, gravity : float
        Friction and gravity parameters (see :class:`MotorParams`).
    current : float
        Applied current, A (held over the control sample).
    applied_force : float
        Sum of the other external forces in the +x direction, N.
    position, velocity : float
        State at the start of the sub-step.
    dt : float
        Sub-step, s.

    Returns
    -------
    position, velocity, acceleration : float
        State at the end of the sub-step and the acceleration used.
    """
    drive = force_constant * current + applied_force - gravity
    slow = abs(velocity) < stick_velocity
    stuck = slow & (abs(drive) <= static)
    direction = velocity if not slow else drive
    sign = 1.0 if direction > 0.0 else -1.0
    # breaking away, kinetic friction can at most cancel the drive (matters when the
    # static level is set below the Coulomb level: the motor must not move backwards)
    kinetic = smaller(coulomb, abs(drive)) if slow else coulomb
    friction = kinetic * sign + (0.0 if slow else viscous * velocity)
    acceleration = (drive - friction) * inverse_mass
    acceleration = 0.0 if stuck else acceleration
    new_velocity = velocity + acceleration * dt
    # friction alone must not reverse the motion within one sub-step
    reversed_by_friction = (new_velocity * velocity < 0.0) & (abs(drive) <= coulomb)
    new_velocity = 0.0 if (stuck | reversed_by_friction) else new_velocity
    return position + new_velocity * dt, new_velocity, acceleration
