"""One chunk of a sweep: build its points' scenarios, run them as batches, keep per point.

This is the unit of work a Dask worker runs (and the in-process path runs the same
function). It depends only on its arguments, and each point's numbers only on the
point: the batched loops compute every element with the same IEEE operations
whatever the batch (``docs/design.md``), and an element that goes unstable is
taken out and the rest rerun, so a failure never shortens a neighbour's run. That
is why a sweep's dataset does not depend on the chunk size, the number of workers,
or in-process against cluster execution.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from ..errors import ConfigError, SimulationUnstable
from .plan import default_chunk

OK, UNSTABLE, INVALID = 0, 1, 2
STATUS_MEANINGS = "ok unstable invalid"
STABILITY_VARS = ("delay_margin_s", "round_trip_delay_s", "delay_independent", "stable_predicted")


@functools.lru_cache(maxsize=8)
def _scenario(toml_text: str):
    from ..scenarios import Scenario

    return Scenario.from_toml(toml_text)


def _point_changes(changes: dict[str, np.ndarray], i: int) -> dict[str, Any]:
    return {k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in changes.items()}


def _element_metrics(metrics_fn, traj, j: int, scenario) -> dict[str, float]:
    """The metrics of batch element ``j`` alone.

    One element at a time because a world's metrics may decide *which* metrics
    apply from the whole batch (the contact group when any element has a wall):
    computed alone, a point's metrics cannot depend on its neighbours in a chunk.
    """
    from ..sim import Trajectory

    one = Trajectory(traj.t, {k: v[j:j + 1] for k, v in traj.signals.items()})
    return {k: float(np.asarray(v, dtype=float).reshape(-1)[0])
            for k, v in metrics_fn(one, [scenario]).items()}


def _simulate_isolating(scenarios: list, metrics_fn, signals=None) -> tuple[dict, dict]:
    """Metrics of every stable element, and ``{index: (signal, time)}`` of the unstable ones.

    ``signals``: the signals to record (those the kept metrics read), None for all.
    """
    from ..sim import simulate

    pending = list(range(len(scenarios)))
    failed: dict[int, tuple[str, float]] = {}
    while pending:
        batch = [scenarios[i] for i in pending]
        try:
            traj = simulate(batch, signals=signals)
        except SimulationUnstable as err:
            found = getattr(err, "failures", None) or {err.batch_index: (err.signal, err.time_s)}
            for j, info in found.items():
                failed[pending[j]] = info
            gone = {pending[j] for j in found}
            pending = [i for i in pending if i not in gone]
            continue
        return {i: _element_metrics(metrics_fn, traj, j, scenarios[i])
                for j, i in enumerate(pending)}, failed
    return {}, failed


def _run_group(scenarios: list, metrics_fn, signals=None) -> tuple[dict, dict, dict]:
    """As :func:`_simulate_isolating`; a batch refused as a whole is retried point by point."""
    try:
        return (*_simulate_isolating(scenarios, metrics_fn, signals), {})
    except ConfigError:
        pass
    values, failed, invalid = {}, {}, {}
    for j, sc in enumerate(scenarios):
        try:
            v, f = _simulate_isolating([sc], metrics_fn, signals)
        except ConfigError as err:   # e.g. a combination the world's assembly refuses
            invalid[j] = str(err)
            continue
        if v:
            values[j] = v[0]
        if f:
            failed[j] = f[0]
    return values, failed, invalid


def run_chunk(scenario_toml: str, changes: dict[str, np.ndarray], metrics: tuple[str, ...],
              stability: bool) -> dict[str, np.ndarray]:
    """Run the points of one chunk.

    Parameters
    ----------
    scenario_toml : str
        The base scenario (``Scenario.to_toml``; parsed once per process).
    changes : dict of key to ndarray (n,)
        The swept values of each point.
    metrics : tuple of str
        Metrics to keep; empty: no simulation.
    stability : bool
        Add the exact delay margin of each point's built loop (:data:`STABILITY_VARS`).

    Returns
    -------
    dict of str to ndarray (n,)
        ``status`` (int8: :data:`OK`, :data:`UNSTABLE`, :data:`INVALID`),
        ``unstable_signal`` and ``invalid_reason`` (str, empty if none),
        ``unstable_time_s``, one float array per metric (NaN where not ok) and the
        stability variables.
    """
    base = _scenario(scenario_toml)
    n = len(next(iter(changes.values())))
    status = np.zeros(n, dtype=np.int8)
    reason = np.full(n, "", dtype=object)
    signal = np.full(n, "", dtype=object)
    t_fail = np.full(n, np.nan)
    out = {m: np.full(n, np.nan) for m in metrics}
    scenarios: dict[int, Any] = {}
    for i in range(n):
        try:
            scenarios[i] = base.with_changes(_point_changes(changes, i))
        except ConfigError as err:
            status[i], reason[i] = INVALID, str(err)
    if metrics and scenarios:
        from ..sim.params import STRUCTURAL

        metrics_fn, signals = _measurement(base, metrics)
        groups: dict[tuple, list[int]] = {}
        for i, sc in scenarios.items():   # a batch shares its structural keys
            groups.setdefault(tuple(sc.get(k) for k in STRUCTURAL), []).append(i)
        # a chunk larger than the record's memory bound runs as several batches
        batch = default_chunk(base)
        parts = [members[k:k + batch] for members in groups.values()
                 for k in range(0, len(members), batch)]
        for members in parts:
            values, failed, invalid = _run_group([scenarios[i] for i in members], metrics_fn, signals)
            for j, text in invalid.items():
                status[members[j]], reason[members[j]] = INVALID, text
            for j, info in failed.items():
                i = members[j]
                status[i], signal[i], t_fail[i] = UNSTABLE, info[0], info[1]
            for j, row in values.items():
                for m in metrics:   # a metric that does not apply to this point stays NaN
                    out[m][members[j]] = row.get(m, np.nan)
    result = {"status": status, "unstable_signal": signal, "unstable_time_s": t_fail,
              "invalid_reason": reason, **out}
    if stability:
        result.update(_stability(scenarios, n))
    return result


def _measurement(base, metrics: tuple[str, ...]):
    """``(metrics function, signals to record)`` for keeping ``metrics`` of ``base``'s world.

    Only the signals the kept metrics read are recorded (``analysis.metric_needs``):
    the record of a chunk, and its time, fall with them; the kept metrics' values
    are those of a full run. A metric without an entry in the table needs everything.
    """
    from ..analysis.metric_needs import NEEDS, partial_metrics, world_signals

    world_metrics = base.spec.entry("metrics")
    every = world_signals(base.world)
    table = NEEDS.get(base.world, {})
    needed = {name for m in metrics for name in table.get(m, every)}
    signals = [name for name in every if name in needed] if needed < set(every) else None

    def measure(traj, scenarios):
        return partial_metrics(world_metrics, base.world, traj, scenarios)[0]

    return measure, signals


def _stability(scenarios: dict[int, Any], n: int) -> dict[str, np.ndarray]:
    from ..analysis.stability_map import point_stability

    margin = np.full(n, np.nan)
    delay = np.full(n, np.nan)
    independent = np.zeros(n, dtype=bool)
    stable = np.zeros(n, dtype=bool)
    from ..plugins.kinds import references

    # the built loop's closed form models the built-in blocks: a point that names a plug-in
    # gets the compiled loop's exact margin (its own laws and parameters), never the built-in's
    plugged = {i for i, sc in scenarios.items() if references(sc)}
    for model, chosen in (("real_loop", sorted(set(scenarios) - plugged)),
                          ("compiled_loop", sorted(plugged))):
        if not chosen:
            continue
        idx = np.array(chosen)
        r = point_stability([scenarios[i] for i in idx], model)
        margin[idx], delay[idx] = r["margin_s"], r["delay_s"]
        independent[idx], stable[idx] = r["delay_independent"], r["stable"]
    return dict(zip(STABILITY_VARS, (margin, delay, independent, stable), strict=True))


def warm(scenario_toml: str) -> float:
    """Load (or compile) the world's kernels and metrics in this process: one point, a few samples."""
    import time

    from ..sim import simulate

    base = _scenario(scenario_toml)
    started = time.perf_counter()
    short = base.with_changes({"sim.duration_s": 10 * base.sim.period_s})
    try:   # the metrics too: their first call imports the analysis modules
        base.spec.entry("metrics")(simulate(short), [short])
    except SimulationUnstable:
        pass
    return time.perf_counter() - started
