"""Figures (matplotlib is imported lazily, only by the functions here)."""

from .figures import save_bilateral_figures

__all__ = ["save_bilateral_figures"]
