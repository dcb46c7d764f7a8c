"""Controllers that turn device measurements into acceleration references."""

from .bilateral import BilateralParams, bilateral_accelerations, pack_bilateral
from .grasping import GraspParams, GraspReferenceParams, grasp_accelerations, pack_grasp

__all__ = ["BilateralParams", "GraspParams", "GraspReferenceParams", "bilateral_accelerations",
           "grasp_accelerations", "pack_bilateral", "pack_grasp"]
