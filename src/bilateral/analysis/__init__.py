"""Analysis of runs: transparency metrics and fitted decay rates."""

from .metrics import bilateral_metrics, decay_rate, scenario_metrics

__all__ = ["bilateral_metrics", "decay_rate", "scenario_metrics"]
