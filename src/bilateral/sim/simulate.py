"""Run a (batch of) scenario(s) in its world and return a Trajectory: world-independent.

:func:`simulate` expands the batch (:func:`expand_batch`), splits devices with
``sim.axes = n > 1`` into one-axis columns (:mod:`.axes`) and calls the world's
runner, ``scenario.spec.simulate`` (one module per world in :mod:`bilateral.worlds`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import ConfigError
from .axes import flat_axes, run_axes
from .recording import parse_signal_list
from .trajectory import Trajectory


def expand_batch(scenario, batch: int | None = None,
                 sweep: Mapping[str, Sequence[Any]] | None = None) -> list:
    """The list of per-element scenarios for ``simulate``.

    ``batch=B`` gives B copies whose ``sim.seed`` is ``seed + b`` (only random
    elements differ); ``sweep={"key": values, ...}`` gives one element per value
    (all value lists of equal length). Both may be combined only if ``B`` equals
    the sweep length.
    """
    if isinstance(scenario, list | tuple):
        if batch is not None or sweep:
            raise ConfigError("batch", "give either a list of scenarios or batch/sweep", "one")
        return list(scenario)
    n = None
    if sweep:
        lengths = {k: len(v) for k, v in sweep.items()}
        if len(set(lengths.values())) != 1:
            raise ConfigError("sweep", f"value lists differ in length: {lengths}", "equal lengths")
        n = next(iter(lengths.values()))
    if batch is not None:
        if isinstance(batch, bool) or not isinstance(batch, int | np.integer) or batch < 1:
            raise ConfigError("batch", f"{batch!r} is not a positive integer", "1, 2, ...")
        if n is not None and n != batch:
            raise ConfigError("batch", f"{batch} differs from the sweep length {n}",
                              f"batch = {n} or leave it out")
        n = int(batch)
    n = n or 1
    seed = scenario.sim.seed
    out = []
    for b in range(n):
        changes: dict[str, Any] = {}
        if sweep:
            changes.update({k: (v[b].item() if hasattr(v[b], "item") else v[b])
                            for k, v in sweep.items()})
        element = scenario.with_changes(changes) if changes else scenario
        if "sim.seed" not in changes and n > 1:
            element = element.with_seed(seed + b)
        out.append(element)
    return out


def simulate(scenario, batch: int | None = None, sweep: Mapping[str, Sequence[Any]] | None = None,
             *, progress: bool = False, signals: str | Sequence[str] | None = None) -> Trajectory:
    """Simulate a scenario (or a batch of them) and return its :class:`Trajectory`.

    Parameters
    ----------
    scenario : Scenario or list of Scenario
        What to run. A list runs one batch element per scenario.
    batch : int, optional
        Number of copies, each with ``sim.seed + b``.
    sweep : mapping of dotted key to sequence, optional
        Per-element values, e.g. ``{"controller.force_gain": [0.5, 1, 2]}``.
    progress : bool
        Show a progress bar on a terminal when the run is expected to take more
        than about 2 s (the horizon is run in segments; state is explicit, so
        segments continue exactly).
    signals : str or sequence of str, optional
        Record only these signals (``"x_m,x_s"`` or ``["x_m", "x_s"]``; ``t`` is
        always there); default all. The values are those of a full run; memory
        and time fall with the number of signals.

    Returns
    -------
    Trajectory
        Signals of shape ``(B, T)``, ``T = duration / (period * record_every) + 1``;
        ``(B, T, n)`` for devices with ``sim.axes = n > 1`` (:mod:`.axes`: axis ``a``
        of element ``b`` runs as column ``b n + a`` of the one-axis loop).

    Raises
    ------
    ConfigError
        A bad or inconsistent parameter, an unknown signal, or a run whose
        memory estimate exceeds the limit (:mod:`bilateral.sim.recording`;
        nothing is allocated then).
    SimulationUnstable
        A state became non-finite or ran away; ``err.trajectory`` holds the run
        up to that point.
    """
    scenarios = expand_batch(scenario, batch, sweep)
    worlds = {sc.world for sc in scenarios}
    if len(worlds) != 1:
        raise ConfigError("world", f"a batch mixes worlds {sorted(worlds)}", "one world per batch")
    run_world = scenarios[0].spec.simulate
    wanted = parse_signal_list(signals)
    axes = {sc.sim.axes for sc in scenarios}
    if len(axes) != 1:
        raise ConfigError("sim.axes", f"differs across the batch ({sorted(axes)})",
                          "the same value for every element")
    if axes == {1}:
        return run_world(flat_axes(scenarios), progress, wanted)
    return run_axes(lambda flat: run_world(flat, progress, wanted), scenarios)
