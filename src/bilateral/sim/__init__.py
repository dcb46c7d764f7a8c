"""The sample loop, its results and batching."""

from .simulate import simulate
from .trajectory import Trajectory

__all__ = ["Trajectory", "simulate"]
