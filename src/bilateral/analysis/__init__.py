"""Analysis of runs: transparency metrics and fitted decay rates; the loops as two-ports."""

from .control_systems import linear_system
from .metrics import bilateral_metrics, decay_rate, scenario_metrics
from .two_port import hybrid_model

__all__ = ["bilateral_metrics", "decay_rate", "hybrid_model", "linear_system", "scenario_metrics"]
