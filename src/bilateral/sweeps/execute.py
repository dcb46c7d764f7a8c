"""Running a sweep: in-process, on a local Dask cluster, or on an existing one.

The chunk function (:func:`bilateral.sweeps.chunk.run_chunk`) is the same on every
path; the executors only decide where it runs. Results come back to this process,
which writes each chunk as it completes (:mod:`bilateral.sweeps.store`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .chunk import run_chunk, warm
from .plan import Plan, make_plan
from .store import SweepStore, to_dataset, variables

CALIBRATION_MIN_S = 0.5     # simulated seconds of the first calibration run ...
CALIBRATION_FRACTION = 0.1  # ... or this fraction of the horizon, whichever is longer


class InProcess:
    """Run chunks one after the other in this process (numba's threads share a chunk)."""

    where = "in-process"
    parallel = 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def warm(self, toml: str) -> None:
        warm(toml)

    def run_one(self, toml: str, changes, metrics, stability):
        return run_chunk(toml, changes, metrics, stability)

    def map_chunks(self, plan: Plan, toml: str, chunks: Sequence[int]) -> Iterator[tuple[int, dict]]:
        for c in chunks:
            lo, hi = plan.point_range(c)
            yield c, run_chunk(toml, plan.changes(lo, hi), plan.metrics, plan.stability)


def calibration_durations(duration_s: float) -> tuple[float, ...]:
    """Horizons of the calibration runs: two short ones (a chunk costs a fixed part, such as
    building its scenarios and the per-point metrics, plus a part per simulated second), or
    the run itself when it is short."""
    short = max(CALIBRATION_MIN_S, CALIBRATION_FRACTION * duration_s)
    if 2 * short >= duration_s:
        return (duration_s,)
    return (short, 2 * short)


def extrapolate_s(durations: tuple[float, ...], seconds: list[float], duration_s: float) -> float:
    """Time of a chunk at ``duration_s`` from the calibration runs: a line through the two
    (its slope at least 0, against noise), or the one run itself."""
    if len(durations) == 1:
        return seconds[0]
    slope = max(0.0, (seconds[1] - seconds[0]) / (durations[1] - durations[0]))
    return seconds[0] + slope * (duration_s - durations[0])


def estimate_s(seconds_per_chunk: float, chunks: int, parallel: int) -> float:
    """Wall time of ``chunks`` chunks on ``parallel`` independent slots, each taking the same time."""
    return seconds_per_chunk * -(-chunks // max(1, parallel))


def _executor(client, workers: int | None, scheduler: str | None, connect_timeout_s: float):
    if client is None and workers is None and scheduler is None:
        return InProcess()
    from .dask_exec import DaskExecutor

    return DaskExecutor(client=client, workers=workers, scheduler=scheduler,
                        connect_timeout_s=connect_timeout_s)


def _fmt_s(s: float) -> str:
    if s < 120:
        return f"{s:.3g} s"
    if s < 7200:
        return f"{s / 60:.3g} min"
    return f"{s / 3600:.3g} h"


def run_plan(plan: Plan, *, client=None, workers: int | None = None, scheduler: str | None = None,
             out: str | Path | None = None, resume: bool = False, progress: bool = False,
             announce: Callable[[str], None] | None = None, connect_timeout_s: float = 10.0,
             calibrate: bool = True, on_chunk: Callable[[int], None] | None = None):
    """Run a :class:`Plan` and return its Dataset; see :func:`sweep` for the parameters."""
    say = announce or (lambda _text: None)
    try:
        import xarray  # noqa: F401
        import zarr  # noqa: F401
    except ImportError:
        raise ConfigError("sweep", "needs xarray and zarr", 'pip install "bilateral[sweep]"') from None
    store = None
    if out is not None:
        asked = plan.chunk
        plan = SweepStore.check(Path(out), plan, resume)
        if plan.chunk != asked:
            say(f"resuming with the stored chunk size {plan.chunk} (results do not depend on it)")
        store = SweepStore(Path(out), plan)
        if store.finished():
            say(f"{out}: the sweep is complete; loading it")
            return store.load()
    done = store.done_chunks() if store is not None else set()
    todo = [c for c in range(plan.n_chunks) if c not in done]
    toml = plan.scenario.to_toml(comments=False)
    results: dict[int, dict] = {}
    with _executor(client, workers, scheduler, connect_timeout_s) as ex:
        ex.warm(toml)
        if calibrate and todo and plan.metrics:
            lo, hi = plan.point_range(todo[0])
            duration = plan.scenario.sim.duration_s
            durations = calibration_durations(duration)
            seconds: dict[float, float] = {}
            # the short run twice, its best time kept: a one-off delay in the first run
            # would otherwise flatten the line and shrink the estimate
            for d in durations + durations[:1] * (len(durations) > 1):
                sc = plan.scenario.with_changes({"sim.duration_s": d})
                started = time.perf_counter()
                ex.run_one(sc.to_toml(comments=False), plan.changes(lo, hi), plan.metrics,
                           plan.stability)
                seconds[d] = min(seconds.get(d, np.inf), time.perf_counter() - started)
            per_chunk = extrapolate_s(durations, [seconds[d] for d in durations], duration)
            left = estimate_s(per_chunk, len(todo), ex.parallel)
            say(f"{plan.n_points} points in {plan.n_chunks} chunks of {plan.chunk}"
                + (f" ({len(done)} done)" if done else "")
                + f" on {ex.where}: estimated {_fmt_s(left)} "
                f"(calibration: {_fmt_s(per_chunk)} per chunk)")
        else:
            say(f"{plan.n_points} points in {plan.n_chunks} chunks of {plan.chunk} on {ex.where}")
        if store is not None:
            store.create()
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=plan.n_points, unit="point", desc="sweep", smoothing=0.1,
                       initial=sum(np.subtract(*plan.point_range(c)[::-1]) for c in done))
        started = time.perf_counter()
        try:
            for c, result in ex.map_chunks(plan, toml, todo):
                if store is not None:
                    store.write_chunk(c, result)
                else:
                    results[c] = result
                if bar is not None:
                    lo, hi = plan.point_range(c)
                    bar.update(hi - lo)
                if on_chunk is not None:
                    on_chunk(c)
        finally:
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - started
    n_run = sum(np.subtract(*plan.point_range(c)[::-1]) for c in todo)
    if todo:
        say(f"{n_run} points in {_fmt_s(wall)} ({n_run / max(wall, 1e-9):.4g} points/s)")
    if store is not None:
        store.finish()
        return store.load()
    flat = {name: np.concatenate([results[c][name] for c in range(plan.n_chunks)])
            for name in variables(plan)}
    return to_dataset(plan, flat)


def sweep(scenario, grid: Mapping[str, Any] | None = None, values: Mapping[str, Any] | None = None,
          random: Mapping[str, str] | None = None, samples: int | None = None, seed: int = 0,
          metrics: Sequence[str] | None = None, stability: bool = False, client=None,
          workers: int | None = None, scheduler: str | None = None, chunk: int | None = None,
          out: str | Path | None = None, resume: bool = False, progress: bool = False,
          announce: Callable[[str], None] | None = None, connect_timeout_s: float = 10.0):
    """Run a scenario over a grid of keys and/or random draws; return one labelled Dataset.

    Parameters
    ----------
    scenario : Scenario
        The base; every point is ``scenario.with_changes`` of its values.
    grid : mapping of key to ``"LO:HI:N"``, ``"log:LO:HI:N"`` or a sequence of values
        One dimension per key, in order; linear or geometric, ends included.
    values : mapping of key to ``"A,B,C"`` or a sequence
        More dimensions with explicit values (numbers, words, true/false).
    random : mapping of key to a distribution
        ``uniform:LO:HI``, ``normal:SD``, ``normal:P%``, ``lognormal:S`` or ``±P%`` around
        the scenario's value; joint draws along a ``sample`` dimension. A draw outside
        the key's range is refused, not clipped (:mod:`bilateral.sweeps.plan`).
    samples : int
        Number of draws (with ``random``).
    seed : int
        Seed of the draws.
    metrics : sequence of str, optional
        Metrics kept per point (default: all of the world's); ``()`` runs no
        simulation (only with ``stability``).
    stability : bool
        Keep the exact delay margin / delay-independence of each point (network world).
    client : distributed.Client, optional
        Run on this Dask cluster.
    workers : int, optional
        Start a local Dask cluster of this many processes for the sweep.
    scheduler : str, optional
        Address of a running Dask scheduler, ``tcp://HOST:PORT``.
    chunk : int, optional
        Points per batched ``simulate`` call (the unit of work and of writing); default 256,
        fewer for long runs (:func:`bilateral.sweeps.plan.default_chunk`).
    out : path, optional
        Folder: ``sweep.toml``, per-chunk writes, and ``sweep.zarr`` at the end.
    resume : bool
        Continue the sweep in ``out``, skipping its finished chunks.
    progress : bool
        A progress bar: points done, points/s, time left.
    announce : callable, optional
        Receives the lines about the plan, the estimate and the throughput.
    connect_timeout_s : float
        How long to try to reach ``scheduler``.

    Returns
    -------
    xarray.Dataset
        Dimensions: one per swept key (and ``sample``); variables: each metric,
        ``status`` (0 ok, 1 unstable, 2 invalid), ``unstable_signal``, ``unstable_time_s``,
        ``invalid_reason`` and, with ``stability``, ``delay_margin_s``,
        ``round_trip_delay_s``, ``delay_independent``, ``stable_predicted``.
    """
    plan = make_plan(scenario, grid=grid, values=values, random=random, samples=samples, seed=seed,
                     metrics=metrics, stability=stability, chunk=chunk)
    return run_plan(plan, client=client, workers=workers, scheduler=scheduler, out=out, resume=resume,
                    progress=progress, announce=announce, connect_timeout_s=connect_timeout_s)
