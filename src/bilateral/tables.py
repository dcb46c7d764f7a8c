"""Plain-text tables printed by the command line (``bilateral run``, ``bilateral rt plot``)."""

from __future__ import annotations

import numpy as np


def format_metrics_table(metrics: dict, units: dict, descriptions: dict) -> str:
    """One line per metric: name, value (batch: mean, min, max), unit, meaning."""
    rows = []
    batch = len(next(iter(metrics.values())))
    for name, values in metrics.items():
        finite = values[np.isfinite(values)]
        if finite.size == 0:
            text = "n/a"
        elif batch == 1:
            text = f"{finite[0]:.4g}"
        else:
            text = f"{finite.mean():.4g} (min {finite.min():.4g}, max {finite.max():.4g})"
        rows.append((name, text, units.get(name, ""), descriptions.get(name, "")))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    w2 = max(len(r[2]) for r in rows)
    lines = [f"{'metric':<{w0}}  {'value':>{w1}}  {'unit':<{w2}}  meaning"]
    lines += [f"{a:<{w0}}  {b:>{w1}}  {c:<{w2}}  {d}" for a, b, c, d in rows]
    return "\n".join(lines)
