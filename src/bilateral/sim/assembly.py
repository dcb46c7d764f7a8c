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
from ..plants.operator import intended_motion, intent_seed
from .params import STRUCTURAL


def check_structural(scenarios: Sequence, keys: Sequence[str] = STRUCTURAL) -> None:
    """Refuse a batch whose elements differ in a key that shapes the loop (one line, the key).

    ``keys`` are dotted keys (``STRUCTURAL``: the time base and recording, plus a
    world's own, e.g. the fobs world's offline window). Read as attributes of the
    sections, since a batch has thousands of elements.
    """
    split = [key.partition(".") for key in keys]
    ref = [getattr(scenarios[0].sections[section], name) for section, _, name in split]
    for b, sc in enumerate(scenarios[1:], start=1):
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
                xi, vi = intended_motion(op, t, intent_seed(sc.sim))
                rows_x.append(xi)
                rows_v.append(vi)
                by_value[(op, seed)] = row
            by_identity[ident] = row
        row_of[b] = row
    return {"intent_x": np.ascontiguousarray(np.stack(rows_x)),
            "intent_v": np.ascontiguousarray(np.stack(rows_v)), "intent_row": row_of}
