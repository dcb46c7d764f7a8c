"""A two-joint device in the house's loop: the coupled plant against independent joints.

    python bench/joint_world.py [--batch 1000] [--duration 2]

One slave device with two joints (``sim/roster.py``: ``Device("slave", joints=2)``),
each joint sensed by the package's device kernels (encoder, velocity, DOB, RFOB) and
driven by a PD law through its DOB towards a sine of its own, built from the house's
parts only: the roster's layouts and sensing phase, the chunk of ``sim/sample.py``,
the driver's tasks (``sim/loop.py: run_tasks``). Two plants, the same world:

* ``independent``: each joint its own linear motor (``motor_substep``, Karnopp
  friction), the roster's per-joint physics (a constant diagonal inertia);
* ``coupled``: the joints share a constant inertia matrix
  (``plants/coupled.py: CoupledInertia``), ``M^-1`` mixing both joints' forces.

Prints the batched throughput of each (system-steps/s, best of a few runs, both
measured side by side in this process) and their ratio; the issue's target is a
coupled loop at least 0.5 of the independent one. ``bench/run.py`` runs it as one row.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from bilateral import devices
from bilateral.devices import device_actuate
from bilateral.layout import Layout, span
from bilateral.plants.coupled import (
    CoupledInertia,
    CoupledInertiaParams,
    coupled_inertia_rows,
    coupled_inertia_state,
)
from bilateral.sim._shared import LANES, POSITION, VELOCITY, chunk_index, motor_rows
from bilateral.sim.loop import LoopSpec, chunk_plan
from bilateral.sim.phases import physics_phase, sense_phase
from bilateral.sim.roster import Device, Roster
from bilateral.sim.sample import chunk_runner

JOINTS = 2
ROSTER = Roster(Device("slave", joints=JOINTS))

P_LAYOUT, S_LAYOUT = Layout("joint bench parameters"), Layout("joint bench state")
(ARM,) = ROSTER.place(P_LAYOUT, S_LAYOUT)
GAINS_P = P_LAYOUT.rows("pd", "kp", "kd")
PLANT_P = P_LAYOUT.add("plant", coupled_inertia_rows(JOINTS))
N_P = P_LAYOUT.size
PLANT_S = S_LAYOUT.add("plant", coupled_inertia_state(JOINTS))
REF_S = S_LAYOUT.rows("reference", ("x_ref", JOINTS), ("v_ref", JOINTS))
N_S = S_LAYOUT.size

SENSE = sense_phase((ARM,))
PHYSICS = {"independent": physics_phase((ARM,), ((None, None),)),
           "coupled": physics_phase((ARM,), (CoupledInertia(PLANT_P.start, PLANT_S.start),))}
_J0, _J1 = ARM.joints
# each joint's rows as constants the compiled code reads: (dev_p0, dev_s0, x_enc, v_hat, i)
_ROWS0 = (_J0.dev_p.start, _J0.dev_s.start, _J0.dev_s.x_prev, _J0.dev_s.v_prev, _J0.dev_s.i_prev)
_ROWS1 = (_J1.dev_p.start, _J1.dev_s.start, _J1.dev_s.x_prev, _J1.dev_s.v_prev, _J1.dev_s.i_prev)
RECORD_ROWS = np.array([_J0.x, _J1.x, _J0.dev_s.i_prev, _J1.dev_s.i_prev], dtype=np.int64)
_HEALTH_ROWS = (_J0.x, _J1.x, _J0.v, _J1.v)
_HEALTH_KINDS = (POSITION, POSITION, VELOCITY, VELOCITY)


@njit(inline="always", cache=True)
def _prepare(p, inputs, lo, width, lanes):
    refs, ref_row = inputs
    return refs, chunk_index(ref_row, lo, width, lanes)


@njit(inline="always", cache=True)
def _joint_pd(p, s, i, rows, x_ref, v_ref):
    """PD through the joint's DOB: a_ref = k_p (x_ref - x) + k_d (v_ref - v)."""
    dev_p0, dev_s0, x_row, v_row, i_row = rows
    a_ref = p[GAINS_P.kp, i] * (x_ref - s[x_row, i]) + p[GAINS_P.kd, i] * (v_ref - s[v_row, i])
    s[i_row, i] = device_actuate(p, dev_p0, s, dev_s0, i, a_ref)


@njit(inline="always", cache=True)
def _head(p, s, work, k, lanes, period_s):
    refs, src = work
    SENSE(p, s, lanes, False)
    for i in range(lanes):
        _joint_pd(p, s, i, _ROWS0, refs[src[i], 0, k], refs[src[i], 2, k])
        _joint_pd(p, s, i, _ROWS1, refs[src[i], 1, k], refs[src[i], 3, k])


_chunk_independent = chunk_runner(_prepare, _head, PHYSICS["independent"], (), (), _HEALTH_ROWS,
                                  _HEALTH_KINDS)
_chunk_coupled = chunk_runner(_prepare, _head, PHYSICS["coupled"], (), (), _HEALTH_ROWS, _HEALTH_KINDS)


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_independent(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _chunk_independent(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_independent(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _chunk_independent(P, S, inputs, cfg, status, b, 1, 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_coupled(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _chunk_coupled(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_coupled(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _chunk_coupled(P, S, inputs, cfg, status, b, 1, 1)


SIGNALS = ("x_j0", "x_j1", "i_j0", "i_j1")
LOOPS = {
    "independent": LoopSpec(SIGNALS, RECORD_ROWS, ("x_j0", "x_j1", "v_j0", "v_j1"), _HEALTH_KINDS,
                            _vector_independent, _one_lane_independent, world="joint bench"),
    "coupled": LoopSpec(SIGNALS, RECORD_ROWS, ("x_j0", "x_j1", "v_j0", "v_j1"), _HEALTH_KINDS,
                        _vector_coupled, _one_lane_coupled, world="joint bench"),
}


def assemble(batch: int, n_samples: int, period_s: float = 1e-3, coupling_kg: float = 0.15):
    """``P``, ``S`` and the inputs of a batch: the default devices, a PD per joint, two sines."""
    from bilateral.plants.motor import MotorParams

    motor = MotorParams()
    est = devices.EstimatorParams()
    col = np.zeros(N_P)
    for joint in ARM.joints:
        col[span(joint.motor)] = motor_rows(motor)
        col[span(joint.dev_p)] = devices.pack_device(est, motor.max_force_n, 1e-6, period_s)
    # a 20 rad/s loop, critically damped, through the DOB (acceleration control)
    col[GAINS_P.kp], col[GAINS_P.kd] = 400.0, 40.0
    col[span(PLANT_P)] = CoupledInertiaParams(
        ((motor.mass_kg, coupling_kg), (coupling_kg, motor.mass_kg)), (motor.force_constant_n_per_a,) * 2,
        (motor.viscous_n_s_per_m,) * 2).pack()
    P = np.ascontiguousarray(np.repeat(col[:, None], batch, axis=1))
    S = np.zeros((N_S, batch))
    for joint in ARM.joints:
        S[span(joint.dev_s)] = devices.initial_device_state(P[span(joint.dev_p)], S[joint.x])
    t = np.arange(n_samples) * period_s
    refs = np.zeros((1, 4, n_samples))
    for j, (amp, w) in enumerate(((0.01, 2.0), (0.02, 7.0))):
        refs[0, j] = amp * np.sin(w * t)
        refs[0, 2 + j] = amp * w * np.cos(w * t)
    return P, S, (refs, np.zeros(batch, dtype=np.int64))


def run(plant: str, batch: int, n_samples: int, period_s: float = 1e-3) -> tuple[float, np.ndarray]:
    """Seconds of one batched run of ``plant`` (the loop alone) and its record ``(4, T, B)``."""
    spec = LOOPS[plant]
    P, S, inputs = assemble(batch, n_samples, period_s)
    out = np.empty((len(SIGNALS), n_samples, batch))
    fail_code = np.zeros(batch, dtype=np.int64)
    status = (out, RECORD_ROWS, fail_code, np.full(batch, -1, dtype=np.int64), np.zeros(batch),
              np.zeros(batch, dtype=np.int64))
    cfg = (period_s, 10, 1, 1.0, 20.0, 0, n_samples)
    n_vector, first_one = chunk_plan(batch)
    start = time.perf_counter()
    if n_vector:
        spec.vector_tasks(P, S, inputs, cfg, status, 0, n_vector)
    if first_one < batch:
        spec.one_lane_tasks(P, S, inputs, cfg, status, first_one, batch)
    seconds = time.perf_counter() - start
    if fail_code.any():
        raise RuntimeError(f"{plant}: the joint bench went unstable")
    return seconds, out


def measure(batch: int = 1000, duration_s: float = 2.0, repeats: int = 3) -> dict[str, float]:
    """System-steps/s of both plants, side by side (best of ``repeats``, after a warm-up run)."""
    n = int(round(duration_s / 1e-3))
    rates = {}
    for plant in LOOPS:
        run(plant, 16, 10)  # compile (or load) the batched path
    for plant in LOOPS:
        best = min(run(plant, batch, n)[0] for _ in range(repeats))
        rates[plant] = batch * n / best
    rates["ratio"] = rates["coupled"] / rates["independent"]
    return rates


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=2.0)
    args = ap.parse_args()
    r = measure(args.batch, args.duration)
    print(f"independent joints  {r['independent']:.3g} system-steps/s")
    print(f"coupled joints      {r['coupled']:.3g} system-steps/s")
    print(f"coupled / independent = {r['ratio']:.2f} (target >= 0.5)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
