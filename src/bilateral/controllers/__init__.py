"""Controllers that turn device measurements into acceleration references."""

from .bilateral import BilateralParams, bilateral_accelerations, pack_bilateral

__all__ = ["BilateralParams", "bilateral_accelerations", "pack_bilateral"]
