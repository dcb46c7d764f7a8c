"""Runs of devices with n independent axes, as one-axis runs of ``B n`` batch columns.

The axes of a Cartesian set-up do not interact (:mod:`bilateral.scenarios.axes`),
so axis ``a`` of batch element ``b`` is batch column ``b n + a`` of the world's
one-axis loop: every world gets n axes without a line of kernel code, the
compiled loops stay the ones the benchmarks measure, and a run with n axes is
n one-axis runs bit for bit (each column's arithmetic never reads another
column). The columns of one element are adjacent, so that the coupled
multi-joint dynamics planned next can read them together.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..errors import SimulationUnstable
from .trajectory import Trajectory


def flat_axes(scenarios: Sequence) -> list:
    """The one-axis scenarios of every element, element-major (column ``b n + a``)."""
    return [one for sc in scenarios for one in sc.axis_scenarios()]


def stack_axes(flat: Trajectory, n_axes: int, scenarios: Sequence) -> Trajectory:
    """A trajectory of ``B n`` one-axis columns as ``B`` elements with signals ``(B, T, n)``."""
    batch = len(scenarios)
    signals = {name: value.reshape(batch, n_axes, value.shape[1]).transpose(0, 2, 1)
               for name, value in flat.signals.items()}
    return Trajectory(flat.t, signals, lambda: [sc.to_toml(comments=False) for sc in scenarios])


def unflatten_axes(flat: Trajectory, n_axes: int) -> Trajectory:
    """Signals ``(B, T, n)`` as ``(B n, T)`` one-axis columns (the inverse of :func:`stack_axes`)."""
    if n_axes == 1:
        return flat
    signals = {name: value.transpose(0, 2, 1).reshape(-1, value.shape[1])
               for name, value in flat.signals.items()}
    return Trajectory(flat.t, signals)


def run_axes(run_one_axis: Callable[[list], Trajectory], scenarios: Sequence) -> Trajectory:
    """Run ``scenarios`` (all with the same ``sim.axes = n``) through a one-axis runner.

    ``run_one_axis(flat_scenarios)`` is the world's simulate on ``B n`` one-axis
    scenarios. A failure names the element and the axis; its ``trajectory`` and
    ``failures`` are per element (the earliest failing axis of each).
    """
    n_axes = scenarios[0].sim.axes
    try:
        flat = run_one_axis(flat_axes(scenarios))
    except SimulationUnstable as err:
        b, a = divmod(err.batch_index, n_axes)
        new = SimulationUnstable(err.signal, err.time_s, b, err.value, err.limit, axis=a)
        failures: dict[int, tuple[str, float]] = {}
        for column, (signal, time_s) in sorted(getattr(err, "failures", {}).items()):
            element = column // n_axes
            if element not in failures or time_s < failures[element][1]:
                failures[element] = (signal, time_s)
        new.failures = failures
        if getattr(err, "trajectory", None) is not None:
            new.trajectory = stack_axes(err.trajectory, n_axes, scenarios)
        raise new from None
    return stack_axes(flat, n_axes, scenarios)


def axis_metrics(metrics: dict[str, np.ndarray], batch: int, n_axes: int) -> dict[str, np.ndarray]:
    """Per-column metrics ``(B n,)`` as one ``(B,)`` entry per axis, named ``name[a]``."""
    if n_axes == 1:
        return metrics
    out = {}
    for name, values in metrics.items():
        per_axis = np.asarray(values).reshape(batch, n_axes)
        for a in range(n_axes):
            out[f"{name}[{a}]"] = per_axis[:, a]
    return out
