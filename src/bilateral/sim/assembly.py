"""Packing a batch of scenarios into a world's arrays: what every world's assembly shares.

Both helpers share work between batch elements without changing any element's
values: elements whose sections are the same objects (the copies of a batch,
``with_seed``) share one parameter column, and elements whose operator and (for a
random intent) seed are equal share one intended motion.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..errors import ConfigError
from ..network.channel import CONTROL_STREAM, MEASUREMENT_STREAM, PLAN_DTYPE, delivery_plan
from ..plants.environment import environment_rows
from ..plants.operator import intended_motion, intent_seed
from .loop import allocate_record
from .params import STRUCTURAL
from .recording import RunEstimate, ring_length_bound


def check_structural(scenarios: Sequence, keys: Sequence[str] = STRUCTURAL) -> None:
    """Refuse a batch whose elements differ in a key that shapes the loop (one line, the key).

    ``keys`` are dotted keys (``STRUCTURAL``: the time base and recording, plus a
    world's own, e.g. the fobs world's offline window). Read as attributes of the
    sections, since a batch has thousands of elements.
    """
    split = [key.partition(".") for key in keys]
    ref = [getattr(scenarios[0].sections[section], name) for section, _, name in split]
    # a with_seed copy of element 0's scenario (the same sections token) differs from it in
    # sim.seed alone: nothing to compare unless the seed is one of the keys
    token = scenarios[0].__dict__.get("_sections_token") if "sim.seed" not in keys else None
    for b, sc in enumerate(scenarios[1:], start=1):
        if token is not None and sc.__dict__.get("_sections_token") is token:
            continue
        for key, (section, _, name), value in zip(keys, split, ref, strict=True):
            mine = getattr(sc.sections[section], name)
            if mine != value:
                raise ConfigError(key, f"differs across the batch (element {b}: {mine!r}, "
                                  f"element 0: {value!r})", "the same value for every element")


def shared_columns(scenarios: Sequence, pack: Callable[[object], np.ndarray]) -> np.ndarray:
    """``P`` of shape ``(rows, B)``: ``pack(sc)`` per element, once per distinct set of sections.

    Keyed by the identity of the sections other than ``sim`` (cheap; the copies of a
    batch share their section objects, and a token that says so) and the period;
    equal but distinct objects get their own, equal, column.
    """
    columns: dict[tuple, np.ndarray] = {}
    picked = []
    for sc in scenarios:
        token = sc.__dict__.get("_sections_token")  # shared by with_seed copies
        key = ((id(token),) if token is not None else
               tuple(id(v) for k, v in sc.sections.items() if k != "sim")) + (sc.sim.period_s,)
        if key not in columns:
            columns[key] = pack(sc)
        picked.append(columns[key])
    return np.ascontiguousarray(np.stack(picked, axis=1))


def section_columns(scenarios: Sequence, section: str,
                    make: Callable[[object], np.ndarray]) -> np.ndarray:
    """``(rows, B)``: ``make(sc.sections[section])`` (a ``(rows, 1)`` column) per element, made
    once per distinct section object (a batch's ``with_seed`` copies share theirs)."""
    made: dict[int, int] = {}
    columns = []
    index = np.empty(len(scenarios), dtype=np.int64)
    for b, sc in enumerate(scenarios):
        one = sc.sections[section]
        if id(one) not in made:
            made[id(one)] = len(columns)
            columns.append(make(one))
        index[b] = made[id(one)]
    return np.concatenate(columns, axis=1)[:, index]


def wall_rows(env) -> tuple[float, ...]:
    """An environment's rows (``blocks.WALL``): its position, model and coefficients (0 when
    it is absent): :func:`bilateral.plants.environment.environment_rows`."""
    return environment_rows(env)


# the intended motions of the last few runs, by value: a study that reruns one operator in
# a Python loop (a gain at a time, a notebook cell again) computes its motion once. Only the
# intents that are pure functions of the section and the seed (not a file, which may change),
# and only short ones (a bound on the memory held)
_RECENT: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_RECENT_MAX = 4
_RECENT_MAX_SAMPLES = 250_000  # 4 MB per motion (position and velocity)
_PURE_INTENTS = ("hold", "waypoints", "sine", "random")


def _recent_motion(op, t: np.ndarray, seed) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~bilateral.plants.operator.intended_motion`, kept for the next runs that ask for
    the same motion on the same time grid (the arrays are shared: the loops only read them)."""
    n = t.shape[0]
    if op.intent not in _PURE_INTENTS or n > _RECENT_MAX_SAMPLES or n < 2:
        return intended_motion(op, t, seed)
    # t = k T: its length and step fix it; the seed matters to the random intent alone
    key = (op, seed if op.intent == "random" else None, n, float(t[1]), float(t[-1]))
    hit = _RECENT.get(key)
    if hit is None:
        hit = intended_motion(op, t, seed)
        if len(_RECENT) >= _RECENT_MAX:
            _RECENT.pop(next(iter(_RECENT)))
        _RECENT[key] = hit
    return hit


# the assembled arrays of the last few single runs, by their scenario: a study of single runs
# in a Python loop (a notebook cell again, a Monte Carlo loop of ``with_seed`` copies with a
# fixed operator, a benchmark) packs its parameters, initial state and time grid once (about
# 0.1 ms of a 10 s single run's 0.2 ms outside its kernel, measured on the bilateral world).
# Keyed by the scenario's sections token (one per constructed scenario, shared by its
# ``with_seed`` copies, which share every section but ``sim``; the entry holds the token, so
# its id is not reused while the entry lives) and its ``sim`` section by value. Only pure
# intents (a file may change) and short runs (a bound on the memory held).
_SINGLE: dict[tuple, tuple[object, dict[str, np.ndarray]]] = {}
_SINGLE_MAX = 4


def recent_single(scenarios: Sequence, assemble: Callable[[list], dict]) -> dict[str, np.ndarray]:
    """``assemble(scenarios)``, kept for the next single runs of the same scenario.

    A batch, a scenario without a sections token, an intent read from a file, or a run of
    more than ``_RECENT_MAX_SAMPLES`` samples is assembled afresh. A hit gives fresh copies of
    every array the run writes or hands out (``P``, ``S``, ``t``, ``intent_row``); the
    intended motions are shared as :func:`distinct_intents` shares them (the loops only read
    them). The values are those of a fresh assembly: copies of the first one's.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The batch (reused only when it is one element).
    assemble : callable
        The world's ``assemble(scenarios) -> dict`` of arrays (part of the key: each world,
        and each plug-in variant of a world, keeps its own).

    Returns
    -------
    dict of str to ndarray
        What ``assemble(scenarios)`` returns.
    """
    scenarios = list(scenarios)
    if len(scenarios) != 1:
        return assemble(scenarios)
    sc = scenarios[0]
    token = sc.__dict__.get("_sections_token")
    sim = sc.sim
    if (token is None or getattr(sc.operator, "intent", "file") not in _PURE_INTENTS
            or sim.duration_s > _RECENT_MAX_SAMPLES * sim.period_s):
        return assemble(scenarios)
    key = (assemble, id(token), sim)
    try:
        hit = _SINGLE.get(key)
    except TypeError:  # a section field that is not hashable: no key, no reuse
        return assemble(scenarios)
    if hit is None:
        arrays = assemble(scenarios)
        if len(_SINGLE) >= _SINGLE_MAX:  # the oldest out (None, None: another thread took it)
            _SINGLE.pop(next(iter(_SINGLE), None), None)
        _SINGLE[key] = (token, {k: v.copy() for k, v in arrays.items()})
        return arrays
    return {k: v if k in ("intent_x", "intent_v") else v.copy() for k, v in hit[1].items()}


def distinct_intents(scenarios: Sequence, t: np.ndarray) -> dict[str, np.ndarray]:
    """The distinct intended motions ``intent_x``, ``intent_v`` (R, T) and each element's row.

    An element's motion depends on its ``operator`` section and, for a random intent,
    its seed. Looked up by identity first (cheap for the copies of a batch), then by
    value, so that equal operators of a sweep share one row too.
    """
    by_identity: dict[tuple, int] = {}
    by_value: dict[tuple, int] = {}
    rows_x, rows_v = [], []
    row_of = np.zeros(len(scenarios), dtype=np.int64)
    for b, sc in enumerate(scenarios):
        op = sc.operator
        seed = intent_seed(sc.sim) if op.intent == "random" else None
        ident = (id(op), seed)
        row = by_identity.get(ident)
        if row is None:
            row = by_value.get((op, seed))
            if row is None:
                row = len(rows_x)
                xi, vi = _recent_motion(op, t, intent_seed(sc.sim))
                rows_x.append(xi)
                rows_v.append(vi)
                by_value[(op, seed)] = row
            by_identity[ident] = row
        row_of[b] = row
    if len(rows_x) == 1:  # one motion (a single run, the copies of a batch): no stacking copy
        return {"intent_x": np.ascontiguousarray(rows_x[0]).reshape(1, -1),
                "intent_v": np.ascontiguousarray(rows_v[0]).reshape(1, -1),
                "intent_row": row_of}
    return {"intent_x": np.ascontiguousarray(np.stack(rows_x)),
            "intent_v": np.ascontiguousarray(np.stack(rows_v)), "intent_row": row_of}


def count_intents(scenarios: Sequence) -> int:
    """At most how many intended motions :func:`distinct_intents` makes (for memory estimates).

    Counted by the identity of the operator sections: cheap for a thousand copies, and
    never below the count by value that :func:`distinct_intents` reaches.
    """
    return len({(id(sc.operator), intent_seed(sc.sim) if sc.operator.intent == "random" else None)
                for sc in scenarios})


def channel_inputs(scenarios: Sequence, n_samples: int, n_ring_rows: int) -> dict[str, np.ndarray]:
    """The two delayed channels of a batch: ``plan_ctrl``, ``plan_meas`` (B, T) and the ``ring``.

    The control channel (master to slave) and the measurement channel (slave to
    master) of each element, drawn from the children ``(sim.seed, stream)`` of its
    seed (:func:`bilateral.network.channel.delivery_plan`); the ring buffer of
    ``n_ring_rows`` payload rows is as long as the longest delay of either needs.
    """
    period = scenarios[0].sim.period_s
    seeds = [sc.sim.seed for sc in scenarios]
    plan_c, len_c = delivery_plan([sc.control_channel for sc in scenarios], n_samples, period,
                                  [(s, CONTROL_STREAM) for s in seeds], _allocate_plan)
    plan_m, len_m = delivery_plan([sc.measurement_channel for sc in scenarios], n_samples, period,
                                  [(s, MEASUREMENT_STREAM) for s in seeds], _allocate_plan)
    ring = np.zeros((n_ring_rows, max(len_c, len_m), len(scenarios)))
    return {"ring": ring, "plan_meas": plan_m, "plan_ctrl": plan_c}


def _allocate_plan(batch: int, n_samples: int) -> np.ndarray:
    # the record's allocation (allocate_record: no huge-page stall on first touch),
    # as flat bytes for the (B, T) int32 plan, which is written before it is read
    count = batch * n_samples
    flat = allocate_record(1, 1, (count + 1) // 2)[0, 0].view(PLAN_DTYPE)
    return flat[:count].reshape(batch, n_samples)


def channel_world_estimate(scenarios: Sequence, n_signals: int, n_records: int, n_samples: int,
                           n_params: int, n_state: int, n_ring_rows: int) -> RunEstimate:
    """Memory of a run of a world with two delayed channels, before anything is allocated.

    Parameters, state and the ring per element, the two int32 ``(B, T)`` delivery
    plans (one 8-byte word per element and sample together) and the draws they are
    built from (two), and the distinct intended motions.
    """
    batch = len(scenarios)
    ring = ring_length_bound([c for sc in scenarios for c in (sc.control_channel, sc.measurement_channel)],
                             scenarios[0].sim.period_s, n_samples)
    return RunEstimate(n_signals, n_records, batch, 8 * (
        (n_params + n_state + n_ring_rows * ring + 8) * batch + 3 * n_samples * batch
        + (2 * count_intents(scenarios) + 1) * n_samples))
