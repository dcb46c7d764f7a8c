"""Row declarations of the blocks that have no module of their own, and the two-device prefix.

The device (:data:`bilateral.devices.PARAMS` / ``STATE``) and the controllers
(``PARAMS`` / ``STATE`` of their modules) declare their rows beside their kernels;
the true plant's blocks (motor, operator's hand, wall, grasped object) are
declared here. :func:`two_device_params` / :func:`two_device_state` add the prefix
shared by every world of a master and a slave (``bilateral``, ``grasp``,
``network``, ``teleop``): the true motors, the true motion and both devices.
"""

from __future__ import annotations

from .. import devices
from ..layout import Layout, declare

# one motor's true parameters (inv_mass: 1 / moving mass, a hand's mass included)
MOTOR = declare("motor", "inv_mass", "k", "viscous", "coulomb", "static", "stick_v", "gravity")
# the operator's hand: a mass moving with the master, a spring-damper to the intended motion
OPERATOR = declare("operator", "mass", "stiffness", "damping")
# the wall: a one-sided spring-damper at a position
WALL = declare("wall", "position", "stiffness", "damping")
# the grasped object: a spring-damper between the two actuators
OBJECT = declare("object", "stiffness", "damping")
# the true motion of master and slave
TRUE_MOTION = declare("true motion", "x_m", "v_m", "x_s", "v_s")


def two_device_params(P: Layout) -> tuple:
    """Add the true motors and the devices of master and slave to a parameter layout.

    Returns the bands ``(motor_m, motor_s, dev_m, dev_s)``.
    """
    return (P.add("motor_m", MOTOR), P.add("motor_s", MOTOR),
            P.add("dev_m", devices.PARAMS), P.add("dev_s", devices.PARAMS))


def two_device_state(S: Layout) -> tuple:
    """Add the true motion and the devices' state of master and slave to a state layout.

    Returns the bands ``(true, dev_m, dev_s)``; ``true`` has rows ``x_m, v_m, x_s, v_s``.
    """
    return S.add("true", TRUE_MOTION), S.add("dev_m", devices.STATE), S.add("dev_s", devices.STATE)


def sense_rows(dev_m_p, dev_s_p, true, dev_m_s, dev_s_s) -> tuple[int, ...]:
    """The rows of the two-device sensing phase (``_shared.sense_two_devices``)."""
    return (dev_m_p.start, dev_m_s.start, true.x_m, true.v_m,
            dev_s_p.start, dev_s_s.start, true.x_s, true.v_s)


def physics_rows(motor_m, oper, motor_s, wall, true, dev_m_s, dev_s_s,
                 x_int: int, v_int: int, f_op_sum: int, f_env_sum: int) -> tuple[int, ...]:
    """The rows of the hand-and-wall physics phase (``_shared.hand_and_wall_physics``)."""
    return (motor_m.start, oper.start, motor_s.start, wall.start,
            true.x_m, true.v_m, true.x_s, true.v_s, dev_m_s.i_prev, dev_s_s.i_prev,
            x_int, v_int, f_op_sum, f_env_sum)
