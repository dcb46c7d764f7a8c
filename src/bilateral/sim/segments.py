"""Running a world's sample loop in segments, and turning its health codes into an error.

Every world's ``simulate`` does the same around its kernel: run the horizon in
segments of about one simulated second (so a progress bar can move; the state is
explicit, so segments continue exactly), stop at the first segment in which an
element failed, and raise :class:`~bilateral.errors.SimulationUnstable` naming
the first failure with the partial trajectory attached.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..errors import SafetyStop, SimulationUnstable
from ..progress import Progress
from ._shared import LIMIT, POSITION, VELOCITY


def run_in_segments(run_segment: Callable[[int, int], None], n_samples: int, record_every: int,
                    period_s: float, fail_code: np.ndarray, progress: bool = False,
                    name: str = "") -> None:
    """Call ``run_segment(k0, k1)`` over ``0 <= k < n_samples`` until an element fails.

    Segments are whole recording intervals of about one simulated second when a
    progress bar may be shown; without one, the horizon is one call and no bar is
    built (every call of a compiled loop costs a dispatch, and the bar's set-up reads
    the environment and the stream: together about 20 µs of a 10 s single run's
    0.2 ms outside its kernel, measured), and the cut does not change the result.
    """
    if not progress:
        if n_samples > 0:
            run_segment(0, n_samples)
        return
    seg = max(record_every, (int(round(1.0 / period_s)) // record_every) * record_every)
    elements = fail_code.shape[0]

    def describe(done: float, elapsed_s: float) -> str:
        done_s = done * period_s
        return (f"{done_s:.4g}/{n_samples * period_s:.4g} s simulated × {elements} element"
                f"{'s' if elements > 1 else ''}, {done_s * elements / max(elapsed_s, 1e-9):.3g} "
                "element-seconds/s")

    # on a terminal only, and only for work expected to last more than ~2 s (bilateral.progress)
    with Progress(n_samples, describe, name, enabled=progress) as bar:
        for k0 in range(0, n_samples, seg):
            k1 = min(n_samples, k0 + seg)
            run_segment(k0, k1)
            bar.update(k1)
            if fail_code.any():
                break


def blank_unrun(out: np.ndarray, done_step: np.ndarray, record_every: int) -> None:
    """Set to NaN the recorded samples after each element's last completed sample."""
    for b in range(out.shape[2]):
        out[:, done_step[b] // record_every + 1:, b] = np.nan


def unstable_error(t: np.ndarray, fail_code: np.ndarray, fail_step: np.ndarray,
                   fail_value: np.ndarray, health_signals: Sequence[str],
                   health_kinds: Sequence[int], sim) -> SimulationUnstable | None:
    """The error for the earliest failing element, or None if none failed.

    ``health_kinds[code - 1]`` says which limit applied (``_shared.POSITION``,
    ``VELOCITY`` or ``FINITE``); ``sim`` is the scenario's ``SimParams``.
    """
    if not np.count_nonzero(fail_code):
        return None
    failed = np.flatnonzero(fail_code)
    b = failed[np.argmin(fail_step[failed])]
    code = int(fail_code[b])
    kind = health_kinds[code - 1]
    limit = (sim.runaway_position_m if kind == POSITION else
             sim.runaway_velocity_m_s if kind == VELOCITY else 1.0 if kind == LIMIT else float("inf"))
    # a safety limit is a named stop, not an instability
    cls = SafetyStop if kind == LIMIT else SimulationUnstable
    err = cls(health_signals[code - 1], float(t[fail_step[b]]), int(b), float(fail_value[b]), limit)
    # every element flagged by now, not only the first: a sweep records each one and reruns
    # the others (each failure is a property of its element alone, so it is final)
    err.failures = {int(e): (health_signals[int(fail_code[e]) - 1], float(t[fail_step[e]]))
                    for e in failed}
    return err
