"""The physical world: linear motors, encoders, the environment and the operator's hand."""

from .environment import WallParams, wall_force
from .grasped_object import ObjectParams, object_force
from .motor import EncoderParams, MotorParams, motor_substep, quantise
from .operator import OperatorParams, hand_force, intended_motion

__all__ = [
    "EncoderParams",
    "MotorParams",
    "ObjectParams",
    "OperatorParams",
    "WallParams",
    "hand_force",
    "intended_motion",
    "object_force",
    "motor_substep",
    "quantise",
    "wall_force",
]
