"""Assemble and run a batch of ``network``-world scenarios (the loop of :mod:`.network_engine`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import devices
from ..controllers.force_delay import initial_stiffness_state, pack_force_feedback, pack_stiffness_adaptation
from ..controllers.master_drive import pack_master_drive
from ..controllers.network_position import pack_network_position
from ..controllers.smc import initial_model_following_state, pack_model_following
from ..errors import ConfigError
from ..layout import span
from . import network_engine as eng
from ._shared import motor_rows as _motor_row
from .assembly import (
    channel_inputs,
    channel_world_estimate,
    check_structural,
    distinct_intents,
    shared_columns,
)
from .loop import run_loop
from .recording import check_memory, record_counts, sample_times, select_signals
from .trajectory import Trajectory


def _param_column(sc) -> np.ndarray:
    """All kernel parameters of one scenario, in the network engine's row layout."""
    period = sc.sim.period_s
    hand = sc.master_drive.mode == "hand"
    op = sc.operator
    col = np.zeros(eng.N_P)
    col[span(eng.MOTOR_M_P)] = _motor_row(sc.master, op.hand_mass_kg if hand else 0.0)
    col[span(eng.MOTOR_S_P)] = _motor_row(sc.slave)
    for band, motor in ((eng.DEV_M_P, sc.master), (eng.DEV_S_P, sc.slave)):
        col[span(band)] = devices.pack_device(
            sc.estimators, motor.max_force_n, sc.encoder.resolution_m, period)
    col[span(eng.CTRL_P)] = pack_network_position(sc.controller, sc.estimators, period)
    col[span(eng.DRIVE_P)] = pack_master_drive(sc.master_drive)
    # the hand is attached only when it moves the master; a reference drives it otherwise
    col[span(eng.OPER_P)] = ((op.hand_mass_kg, op.hand_stiffness_n_per_m,
                              op.hand_damping_n_s_per_m) if hand else (0.0, 0.0, 0.0))
    env = sc.environment
    col[span(eng.WALL_P)] = (
        env.position_m, env.stiffness_n_per_m if env.enabled else 0.0,
        env.damping_n_s_per_m if env.enabled else 0.0)
    # force under delay: the master knows where the environment is (§3.2.2)
    if sc.force.feedback != "none" and not hand:
        raise ConfigError("force.feedback", f"{sc.force.feedback!r} needs a handle moved by the hand",
                          "'none' with master_drive.mode = 'reference'; or master_drive.mode = 'hand'")
    col[span(eng.SMC_P)] = pack_model_following(sc.compensation, sc.estimators, period)
    col[span(eng.FORCE_P)] = pack_force_feedback(
        sc.force, sc.estimators.nominal_mass_kg, env.position_m, period)
    col[span(eng.ADAPT_P)] = pack_stiffness_adaptation(
        sc.adaptation, period, env.position_m + sc.force.wall_position_error_m)
    return col


def assemble_network(scenarios: list) -> dict[str, Any]:
    """Parameters, initial state, delivery plans, ring buffer and intents of a batch."""
    check_structural(scenarios)
    first = scenarios[0]
    t = sample_times(first.sim)
    n_samples = t.shape[0]
    batch = len(scenarios)
    P = shared_columns(scenarios, _param_column)
    S = np.zeros((eng.N_S, batch))
    S[eng.X_M] = [sc.master.initial_position_m for sc in scenarios]
    S[eng.X_S] = [sc.slave.initial_position_m for sc in scenarios]
    for p_band, s_band, row in ((eng.DEV_M_P, eng.DEV_M_S, eng.X_M),
                                (eng.DEV_S_P, eng.DEV_S_S, eng.X_S)):
        S[span(s_band)] = devices.initial_device_state(P[span(p_band)], S[row])
    # until the first measurement arrives the master holds its assumption about the slave
    S[eng.X_D] = [sc.controller.assumed_slave_initial_position_m for sc in scenarios]
    S[eng.CTRL_S.x_hat] = S[eng.X_D]
    S[eng.MEAS_SEQ] = -1.0
    S[eng.CTRL_SEQ] = -1.0
    S[eng.AGE_MEAS] = np.nan
    S[eng.AGE_CTRL] = np.nan
    S[span(eng.SMC_S)] = initial_model_following_state(S[eng.X_S])
    S[span(eng.ADAPT_S)] = np.concatenate(
        [initial_stiffness_state(sc.adaptation) for sc in scenarios], axis=1)

    return {"P": P, "S": S, **channel_inputs(scenarios, n_samples, eng.N_RING),
            **distinct_intents(scenarios, t), "t": t}


def simulate_network(scenarios: list, progress: bool = False, signals=None) -> Trajectory:
    """Run a batch of ``network``-world scenarios; see :func:`bilateral.sim.simulate.simulate`."""
    first = scenarios[0]
    names, rows = select_signals(eng.SIGNALS, eng.RECORD_ROWS, signals)
    n_samples, n_rec = record_counts(first.sim)
    check_memory(channel_world_estimate(scenarios, len(rows), n_rec, n_samples, eng.N_P, eng.N_S,
                                        eng.N_RING))
    a = assemble_network(scenarios)
    inputs = (a["ring"], a["plan_meas"], a["plan_ctrl"], a["intent_x"], a["intent_v"], a["intent_row"])
    return run_loop(eng.LOOP, a["P"], a["S"], inputs, a["t"], scenarios, progress,
                    record=(names, rows))
