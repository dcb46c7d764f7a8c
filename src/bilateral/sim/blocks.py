"""Row declarations of the blocks that have no module of their own.

The device (:data:`bilateral.devices.PARAMS` / ``STATE``) and the controllers
(``PARAMS`` / ``STATE`` of their modules) declare their rows beside their kernels;
the true plant's blocks (motor, operator's hand, wall, grasped object) are
declared here. A world's devices (their true motors, true motion and device bands)
are placed by its roster (:mod:`bilateral.sim.roster`).
"""

from __future__ import annotations

from ..layout import declare
from ..plants.environment import TABLE_SEGMENTS

# one motor's true parameters (inv_mass: 1 / moving mass, a hand's mass included)
MOTOR = declare("motor", "inv_mass", "k", "viscous", "coulomb", "static", "stick_v", "gravity")
# the operator's hand: a mass moving with the master, a spring-damper to the intended motion
OPERATOR = declare("operator", "mass", "stiffness", "damping")
# the environment: a push-only contact at a position, its model and each model's coefficients
# (plants/environment.py: contact_force, environment_rows)
WALL = declare("wall", "position", "stiffness", "damping", "model", "exponent", "hc_stiffness",
               "hc_damping", "layer", "substrate_stiffness", ("table_start", TABLE_SEGMENTS),
               ("table_slope", TABLE_SEGMENTS), ("table_intercept", TABLE_SEGMENTS))
# the grasped object: a spring-damper between the two actuators
OBJECT = declare("object", "stiffness", "damping")


def physics_rows(motor_m, oper, motor_s, wall, true, dev_m_s, dev_s_s,
                 x_int: int, v_int: int, f_op_sum: int, f_env_sum: int) -> tuple[int, ...]:
    """The rows of the real-time sides' plant halves (``_shared.hand_master_physics``, ...)."""
    return (motor_m.start, oper.start, motor_s.start, wall.start,
            true.x_m, true.v_m, true.x_s, true.v_s, dev_m_s.i_prev, dev_s_s.i_prev,
            x_int, v_int, f_op_sum, f_env_sum)
