"""The ``grasp`` world: two actuators facing each other squeeze one object (thesis §2.3).

This file is the whole world: its scenario sections (:data:`SECTIONS`), its row
layouts, its sample, the compiled entries and :data:`LOOP`, the packing of a batch
(:func:`assemble_grasp`) and its runner :func:`simulate_grasp`.

A sample is the update map ``x[k+1] = f(k, x[k], u[k])``: ``x`` the columns of
``S`` (true motion, both devices' filters, the currents held), ``u[k]`` the
references at ``t_k``. In the order operator -> master -> controller -> channel ->
slave -> environment (the references take the operator's place; no channel: the
law of Table 2.2 reads both devices of the same sample; the object is the
environment), sample ``k`` (time ``t_k = k T``) is processed as::

    1. references x_o_ref, its derivatives, F_ref and F_ref' at t_k (generated
                  beforehand from the [reference] section; derivatives analytic)
    2. master     encoder, velocity, DOB, RFOB              (device_sense)
    3. slave      encoder, velocity, DOB, RFOB              (device_sense)
    4. controller Table 2.2 -> a_m_ref, a_s_ref             (grasp_accelerations)
    5. actuation  DOB compensation, saturation -> i_m, i_s  (device_actuate; the
                  saturated current is what the DOB sees next sample)
    6. record     the signals at t_k
    7. physics    n_sub sub-steps: the object force from the squeeze at the start
                  of the sub-step (push only), then master (-F) and slave (+F),
                  currents held
    8. health     record the sample mean of the object force; stop if a state is
                  non-finite or runs away

Why this order: each device reads only its own rows, so sensing both first
changes nothing; the law needs both sides' estimates of ``t_k``; the object force
of a sub-step is computed before either motor moves, so both see the same force
(action and reaction); the signals are recorded before the physics (the sub-step
mean ``f_obj`` after it), and health is checked on ``x[k+1]``.

Both actuators share one axis and one positive direction (errata E6), so the
squeeze is ``x_m - x_s`` and the centre is ``(x_m + x_s)/2``. The layout follows
:mod:`bilateral.worlds.bilateral`: one parameter array ``P`` (rows, B), one state array
``S`` (rows, B), bands assembled in ``P_LAYOUT`` / ``S_LAYOUT``; the batch is
cut into chunks of ``LANES`` elements, each copied into private
``(rows, LANES)`` arrays so that the compiler can vectorise across the lanes, with
the lanes innermost in every phase. The references are generated beforehand (one
row per distinct reference, like the bilateral world's intended motions). There
is no reduction across the batch and no ``fastmath``: a batch of B is bit-for-bit
B single runs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ..controllers import grasping
from ..controllers.grasping import (
    GraspParams,
    GraspReferenceParams,
    grasp_accelerations,
    modelled_grasp_force,
)
from ..devices import device_actuate, device_sense
from ..layout import Layout, span
from ..plants.grasped_object import ObjectParams, object_force
from ..sim._shared import (
    FINITE,
    LANES,
    POSITION,
    VELOCITY,
    chunk_index,
    motor_substep_rows,
)
from ..sim.assembly import check_structural, shared_columns
from ..sim.blocks import OBJECT
from ..sim.loop import LoopSpec, run_loop
from ..sim.params import TWO_DEVICE_SECTIONS
from ..sim.recording import RunEstimate, check_memory, record_counts, sample_times, select_signals
from ..sim.roster import Device, Roster, init_devices, pack_devices
from ..sim.sample import chunk_runner
from ..sim.trajectory import Trajectory

# the scenario's sections ([name] tables), in TOML order
SECTIONS: dict[str, type] = {
    **TWO_DEVICE_SECTIONS,
    "object": ObjectParams,
    "controller": GraspParams,
    "reference": GraspReferenceParams,
}

# parameter layout: the two-device prefix (blocks.py), the controller, the object
# the two actuators gripping the object: free devices (the object couples them in _object_physics)
GRASP_PAIR = Roster(Device("master"), Device("slave"))
P_LAYOUT = Layout("grasp parameters")
S_LAYOUT = Layout("grasp state")
# the devices (sim/roster.py): true motors and devices in P, true motion and devices in S
MASTER, SLAVE = GRASP_PAIR.place(P_LAYOUT, S_LAYOUT)
MOTOR_M_P, MOTOR_S_P, DEV_M_P, DEV_S_P = MASTER.motor, SLAVE.motor, MASTER.dev_p, SLAVE.dev_p
CTRL_P = P_LAYOUT.add("ctrl", grasping.PARAMS)
OBJ_P = P_LAYOUT.add("obj", OBJECT)
N_P = P_LAYOUT.size

# state layout: true plant, the two devices, and per-sample scratch values
TRUE, DEV_M_S, DEV_S_S = S_LAYOUT.bands["true"], MASTER.dev_s, SLAVE.dev_s
X_M, V_M, X_S, V_S = TRUE.x_m, TRUE.v_m, TRUE.x_s, TRUE.v_s
A_M_REF, A_S_REF, X_O, F_G_HAT, F_OBJ_SUM = S_LAYOUT.scalars(
    "sample", "a_m_ref", "a_s_ref", "x_o", "f_g_hat", "f_obj_sum")
# the references at t_k, rows in the order of grasping.REFERENCE_SIGNALS
X_O_REF, V_O_REF, A_O_REF, F_G_REF, DF_G_REF = S_LAYOUT.scalars(
    "reference", "x_o_ref", "v_o_ref", "a_o_ref", "f_g_ref", "df_g_ref")
N_S = S_LAYOUT.size

SIGNALS = (
    "x_m", "x_s", "v_m", "v_s",
    "x_m_enc", "x_s_enc", "v_m_hat", "v_s_hat",
    "f_m_hat", "f_s_hat", "d_m_hat", "d_s_hat",
    "i_m", "i_s", "a_m_ref", "a_s_ref",
    "x_o", "x_o_ref", "v_o_ref", "f_g_ref", "f_g_hat",
    "f_obj",
)
RECORD_ROWS = np.array([
    X_M, X_S, V_M, V_S,
    DEV_M_S.x_prev, DEV_S_S.x_prev, DEV_M_S.v_prev, DEV_S_S.v_prev,
    DEV_M_S.f_hat, DEV_S_S.f_hat, DEV_M_S.d_hat, DEV_S_S.d_hat, DEV_M_S.i_prev, DEV_S_S.i_prev,
    A_M_REF, A_S_REF, X_O, X_O_REF, V_O_REF, F_G_REF, F_G_HAT, F_OBJ_SUM,
], dtype=np.int64)

HEALTH_SIGNALS = ("x_m", "x_s", "v_m", "v_s", "d_m_hat", "d_s_hat", "f_m_hat", "f_s_hat")
_HEALTH_ROWS = (X_M, X_S, V_M, V_S, DEV_M_S.d_hat, DEV_S_S.d_hat, DEV_M_S.f_hat, DEV_S_S.f_hat)
_HEALTH_KINDS = (POSITION, POSITION, VELOCITY, VELOCITY, FINITE, FINITE, FINITE, FINITE)



@njit(inline="always", cache=True)
def _prepare(p, inputs, lo, width, lanes):
    """The chunk's reference rows per lane."""
    refs, ref_row = inputs
    return refs, chunk_index(ref_row, lo, width, lanes)


@njit(inline="always", cache=True)
def _head(p, s, work, k, lanes, period_s):
    """Phases 1-5 of sample ``k`` (the rest: :mod:`bilateral.sim.sample`)."""
    refs, src = work
    # 1: references at t_k (generated beforehand, derivatives analytic)
    for i in range(lanes):
        s[X_O_REF, i] = refs[src[i], 0, k]
        s[V_O_REF, i] = refs[src[i], 1, k]
        s[A_O_REF, i] = refs[src[i], 2, k]
        s[F_G_REF, i] = refs[src[i], 3, k]
        s[DF_G_REF, i] = refs[src[i], 4, k]
    for i in range(lanes):
        # 2-3: sensing and estimation on both devices
        x_m_enc, v_m_hat, d_m, f_m = device_sense(p, DEV_M_P.start, s, DEV_M_S.start, i,
                                                  s[X_M, i], s[V_M, i])
        x_s_enc, v_s_hat, d_s, f_s = device_sense(p, DEV_S_P.start, s, DEV_S_S.start, i,
                                                  s[X_S, i], s[V_S, i])
        # 4: Table 2.2 (eq 37 corrected)
        a_m, a_s = grasp_accelerations(p, CTRL_P.start, i, x_m_enc, v_m_hat, x_s_enc, v_s_hat,
                                       s[X_O_REF, i], s[V_O_REF, i], s[A_O_REF, i],
                                       s[F_G_REF, i], s[DF_G_REF, i])
        # 5: through the DOBs; the saturated current is stored for the next sample
        device_actuate(p, DEV_M_P.start, s, DEV_M_S.start, i, a_m)
        device_actuate(p, DEV_S_P.start, s, DEV_S_S.start, i, a_s)
        s[A_M_REF, i] = a_m
        s[A_S_REF, i] = a_s
        s[X_O, i] = 0.5 * (s[X_M, i] + s[X_S, i])
        s[F_G_HAT, i] = modelled_grasp_force(p, CTRL_P.start, i, x_m_enc, v_m_hat, x_s_enc, v_s_hat)
        s[F_OBJ_SUM, i] = 0.0


@njit(inline="always", cache=True)
def _object_physics(p, s, lanes, n_sub, dt, rows):
    """7: both motors see the same object force, computed before either moves (``rows`` unused)."""
    for _j in range(n_sub):
        for i in range(lanes):
            x_m = s[X_M, i]
            v_m = s[V_M, i]
            x_s = s[X_S, i]
            v_s = s[V_S, i]
            f_obj = object_force(p[OBJ_P.stiffness, i], p[OBJ_P.damping, i],
                                 x_m - x_s, v_m - v_s)
            x_m, v_m, _ = motor_substep_rows(p, MOTOR_M_P.start, i, s[DEV_M_S.i_prev, i],
                                             -f_obj, x_m, v_m, dt)
            x_s, v_s, _ = motor_substep_rows(p, MOTOR_S_P.start, i, s[DEV_S_S.i_prev, i],
                                             f_obj, x_s, v_s, dt)
            s[F_OBJ_SUM, i] += f_obj
            s[X_M, i] = x_m
            s[V_M, i] = v_m
            s[X_S, i] = x_s
            s[V_S, i] = v_s


# samples k_start <= k < k_end of elements lo .. lo + width - 1: _head, then 6 (record), 7
# (_object_physics), 8 (the mean of f_obj, health) and the write-back as every world
# (sim/sample.py); inputs = (refs, ref_row): the distinct references (R, 5, T) and each
# element's row
_run_chunk = chunk_runner(_prepare, _head, _object_physics, (), (F_OBJ_SUM,), _HEALTH_ROWS,
                          _HEALTH_KINDS)


# cold compile of one path (single-run or batched), s, measured by bench/compile_times.py
COMPILE_S = 5


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _run_chunk(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _run_chunk(P, S, inputs, cfg, status, b, 1, 1)


# the grasping loop (tasks and record as in bilateral.sim.loop)
LOOP = LoopSpec(SIGNALS, RECORD_ROWS, HEALTH_SIGNALS, _HEALTH_KINDS, _vector_chunk, _one_lane,
                world="grasp", compile_s=COMPILE_S)


# -- packing a batch of scenarios into P, S and the references, and the world's runner -------

def _param_column(sc) -> np.ndarray:
    """All kernel parameters of one scenario, in the row layout ``P_LAYOUT``."""
    col = np.zeros(N_P)
    pack_devices(col, sc, (MASTER, SLAVE))
    col[span(CTRL_P)] = grasping.pack_grasp(sc.controller)
    col[span(OBJ_P)] = (sc.object.stiffness_n_per_m, sc.object.damping_n_s_per_m)
    return col


def assemble_grasp(scenarios: list) -> dict[str, Any]:
    """Pack per-element parameters and initial states into the kernel's ``(rows, B)`` arrays.

    Returns ``{"P", "S", "refs", "ref_row", "t"}``; :func:`run_assembled_grasp` runs them.
    Distinct references are generated once (a sweep of gains shares one).
    """
    check_structural(scenarios)
    first = scenarios[0]
    P = shared_columns(scenarios, _param_column)
    S = np.zeros((N_S, len(scenarios)))
    init_devices(S, P, scenarios, (MASTER, SLAVE))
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
    record = select_signals(SIGNALS, RECORD_ROWS, signals)
    return run_loop(LOOP, a["P"], a["S"], (a["refs"], a["ref_row"]), a["t"], scenarios, progress,
                    record=record)


def simulate_grasp(scenarios: list, progress: bool = False, signals=None) -> Trajectory:
    """The ``grasp`` world's ``simulate`` entry: run a batch through its loop."""
    names, rows = select_signals(SIGNALS, RECORD_ROWS, signals)
    n_samples, n_rec = record_counts(scenarios[0].sim)
    n_refs = len({sc.reference for sc in scenarios})
    check_memory(RunEstimate(len(rows), n_rec, len(scenarios), 8 * (
        (N_P + N_S + 8) * len(scenarios) + (5 * n_refs + 1) * n_samples)))
    return run_assembled_grasp(assemble_grasp(scenarios), scenarios, progress, names)
