"""Assemble a batch of ``grasp``-world scenarios, run its loop, return a Trajectory."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import devices
from ..controllers import grasping
from ..layout import span
from . import grasp_engine as eng
from ._shared import motor_rows as _motor_row
from .assembly import check_structural, shared_columns
from .loop import run_loop
from .recording import RunEstimate, check_memory, record_counts, sample_times, select_signals
from .trajectory import Trajectory


def _param_column(sc) -> np.ndarray:
    """All kernel parameters of one scenario, in the grasp engine's row layout."""
    period = sc.sim.period_s
    col = np.zeros(eng.N_P)
    col[span(eng.MOTOR_M_P)] = _motor_row(sc.master)
    col[span(eng.MOTOR_S_P)] = _motor_row(sc.slave)
    for band, motor in ((eng.DEV_M_P, sc.master), (eng.DEV_S_P, sc.slave)):
        col[span(band)] = devices.pack_device(
            sc.estimators, motor.max_force_n, sc.encoder.resolution_m, period)
    col[span(eng.CTRL_P)] = grasping.pack_grasp(sc.controller)
    col[span(eng.OBJ_P)] = (sc.object.stiffness_n_per_m, sc.object.damping_n_s_per_m)
    return col


def assemble_grasp(scenarios: list) -> dict[str, Any]:
    """Pack per-element parameters and initial states into the kernel's ``(rows, B)`` arrays.

    Returns ``{"P", "S", "refs", "ref_row", "t"}``; :func:`run_assembled_grasp` runs them.
    Distinct references are generated once (a sweep of gains shares one).
    """
    check_structural(scenarios)
    first = scenarios[0]
    P = shared_columns(scenarios, _param_column)
    S = np.zeros((eng.N_S, len(scenarios)))
    S[eng.X_M] = [sc.master.initial_position_m for sc in scenarios]
    S[eng.X_S] = [sc.slave.initial_position_m for sc in scenarios]
    for p_band, s_band, row in ((eng.DEV_M_P, eng.DEV_M_S, eng.X_M),
                                (eng.DEV_S_P, eng.DEV_S_S, eng.X_S)):
        S[span(s_band)] = devices.initial_device_state(P[span(p_band)], S[row])
    t = sample_times(first.sim)
    rows: dict[Any, int] = {}
    refs, ref_row = [], np.zeros(len(scenarios), dtype=np.int64)
    for b, sc in enumerate(scenarios):
        if sc.reference not in rows:
            rows[sc.reference] = len(refs)
            refs.append(grasping.grasp_reference_signals(sc.reference, t))
        ref_row[b] = rows[sc.reference]
    return {"P": P, "S": S, "refs": np.ascontiguousarray(np.stack(refs)), "ref_row": ref_row, "t": t}


def run_assembled_grasp(a: dict[str, Any], scenarios: list, progress: bool = False,
                        signals=None) -> Trajectory:
    """Run arrays from :func:`assemble_grasp` (in segments of about one simulated second).

    Raises
    ------
    SimulationUnstable
        A state became non-finite or ran away; ``err.trajectory`` holds the run so far.
    """
    record = select_signals(eng.SIGNALS, eng.RECORD_ROWS, signals)
    return run_loop(eng.LOOP, a["P"], a["S"], (a["refs"], a["ref_row"]), a["t"], scenarios, progress,
                    record=record)


def simulate_grasp(scenarios: list, progress: bool = False, signals=None) -> Trajectory:
    """The ``grasp`` world's ``simulate`` entry: run a batch through its loop."""
    names, rows = select_signals(eng.SIGNALS, eng.RECORD_ROWS, signals)
    n_samples, n_rec = record_counts(scenarios[0].sim)
    n_refs = len({sc.reference for sc in scenarios})
    check_memory(RunEstimate(len(rows), n_rec, len(scenarios), 8 * (
        (eng.N_P + eng.N_S + 8) * len(scenarios) + (5 * n_refs + 1) * n_samples)))
    return run_assembled_grasp(assemble_grasp(scenarios), scenarios, progress, names)
