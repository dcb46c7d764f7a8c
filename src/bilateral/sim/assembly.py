"""Packing a batch of scenarios into a world's arrays: what every world's assembly shares.

Both helpers share work between batch elements without changing any element's
values: elements whose sections are the same objects (the copies of a batch,
``with_seed``) share one parameter column, and elements whose operator and (for a
random intent) seed are equal share one intended motion.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..plants.operator import intended_motion, intent_seed


def shared_columns(scenarios: Sequence, pack: Callable[[object], np.ndarray]) -> np.ndarray:
    """``P`` of shape ``(rows, B)``: ``pack(sc)`` per element, once per distinct set of sections.

    Keyed by the identity of the sections other than ``sim`` (cheap; the copies of a
    batch share their section objects) and the period; equal but distinct objects get
    their own, equal, column.
    """
    columns: dict[tuple, np.ndarray] = {}
    picked = []
    for sc in scenarios:
        key = tuple(id(v) for k, v in sc.sections.items() if k != "sim") + (sc.sim.period_s,)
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
