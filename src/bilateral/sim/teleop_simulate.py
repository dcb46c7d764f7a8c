"""Assemble and run a batch of ``teleop``-world scenarios (the loop of :mod:`.teleop_engine`).

The world's sections are those of the ``network`` world's devices, operator,
environment and channels, with the field's schemes as ``[controller]``
(:class:`~bilateral.controllers.teleop.params.TeleopParams`); the master is always
the handle held by the operator's hand.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .. import devices
from ..controllers.teleop.params import TeleopParams, check_scheme_fields, pack_teleop
from ..layout import span
from ..network.delay import DelayParams
from ..plants.operator import OperatorParams
from ..worlds.network import SlaveWallParams
from . import teleop_engine as eng
from ._shared import motor_rows
from .assembly import (
    channel_inputs,
    channel_world_estimate,
    check_structural,
    distinct_intents,
    shared_columns,
)
from .loop import run_loop
from .params import TWO_DEVICE_SECTIONS
from .recording import check_memory, record_counts, sample_times, select_signals
from .trajectory import UNITS, Trajectory

# units of the signals this world adds (csv headers, mat files)
UNITS.update({name: UNITS.get(name, unit) for name, unit in (
    ("f_h_meas", "N"), ("f_e_meas", "N"), ("a_m_hat", "m/s^2"), ("a_s_hat", "m/s^2"),
    ("f_m_cmd", "N"), ("f_s_cmd", "N"), ("x_s_rx", "m"),
    ("x_m_rx", "m"), ("x_sd", "m"), ("wave_u_m", "sqrt(W)"), ("wave_v_s", "sqrt(W)"),
    ("po_master_j", "J"), ("po_slave_j", "J"), ("pc_damping_m", "N s/m"), ("pc_damping_s", "N s/m"))})

TELEOP_SECTIONS: dict[str, type] = {
    **TWO_DEVICE_SECTIONS,
    "controller": TeleopParams,
    "control_channel": DelayParams,       # master -> slave
    "measurement_channel": DelayParams,   # slave -> master
    "operator": OperatorParams,
    "environment": SlaveWallParams,
}


def check_teleop(sc) -> None:
    """The integrator limits of the two-device worlds, and no field of another scheme."""
    from ..scenarios.checks import check_bilateral_integrator

    check_bilateral_integrator(sc)
    check_scheme_fields(sc.controller)


def _param_column(sc) -> np.ndarray:
    """All kernel parameters of one scenario, in the teleop engine's row layout."""
    period = sc.sim.period_s
    op = sc.operator
    col = np.zeros(eng.N_P)
    col[span(eng.MOTOR_M_P)] = motor_rows(sc.master, op.hand_mass_kg)
    col[span(eng.MOTOR_S_P)] = motor_rows(sc.slave)
    for band, motor in ((eng.DEV_M_P, sc.master), (eng.DEV_S_P, sc.slave)):
        col[span(band)] = devices.pack_device(
            sc.estimators, motor.max_force_n, sc.encoder.resolution_m, period)
    col[span(eng.CTRL_P)] = pack_teleop(sc.controller, sc.estimators.nominal_mass_kg, period)
    col[span(eng.OPER_P)] = (op.hand_mass_kg, op.hand_stiffness_n_per_m, op.hand_damping_n_s_per_m)
    env = sc.environment
    col[span(eng.WALL_P)] = (env.position_m, env.stiffness_n_per_m if env.enabled else 0.0,
                             env.damping_n_s_per_m if env.enabled else 0.0)
    return col


def initial_state(P: np.ndarray, scenarios: Sequence) -> np.ndarray:
    """``S (N_S, B)`` at rest: devices at their initial positions, receivers empty."""
    S = np.zeros((eng.N_S, len(scenarios)))
    S[eng.X_M] = [sc.master.initial_position_m for sc in scenarios]
    S[eng.X_S] = [sc.slave.initial_position_m for sc in scenarios]
    for p_band, s_band, row in ((eng.DEV_M_P, eng.DEV_M_S, eng.X_M),
                                (eng.DEV_S_P, eng.DEV_S_S, eng.X_S)):
        S[span(s_band)] = devices.initial_device_state(P[span(p_band)], S[row])
    # until the first packet arrives each side holds the other at its own start, at rest
    S[eng.XB] = S[eng.X_S]
    S[eng.XF] = S[eng.X_M]
    S[eng.X_SD] = S[eng.X_S]
    S[eng.SEQ_B] = -1.0
    S[eng.SEQ_F] = -1.0
    S[eng.AGE_B] = np.nan
    S[eng.AGE_F] = np.nan
    return S


def assemble_teleop(scenarios: list) -> dict:
    """Parameters, initial state, delivery plans, ring buffer and intents of a batch."""
    check_structural(scenarios)
    first = scenarios[0]
    t = sample_times(first.sim)
    n_samples = t.shape[0]
    P = shared_columns(scenarios, _param_column)
    S = initial_state(P, scenarios)
    return {"P": P, "S": S, **channel_inputs(scenarios, n_samples, eng.N_RING),
            **distinct_intents(scenarios, t), "t": t}


def simulate_teleop(scenarios: list, progress: bool = False, signals=None) -> Trajectory:
    """Run a batch of ``teleop``-world scenarios; see :func:`bilateral.sim.simulate.simulate`."""
    first = scenarios[0]
    names, rows = select_signals(eng.SIGNALS, eng.RECORD_ROWS, signals)
    n_samples, n_rec = record_counts(first.sim)
    check_memory(channel_world_estimate(scenarios, len(rows), n_rec, n_samples, eng.N_P, eng.N_S,
                                        eng.N_RING))
    a = assemble_teleop(scenarios)
    inputs = (a["ring"], a["plan_meas"], a["plan_ctrl"], a["intent_x"], a["intent_v"], a["intent_row"])
    return run_loop(eng.LOOP, a["P"], a["S"], inputs, a["t"], scenarios, progress,
                    record=(names, rows))
