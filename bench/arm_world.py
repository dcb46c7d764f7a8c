"""The ``arm`` world batched: coupled two-link arms against the same world with independent joints.

    python bench/arm_world.py [--batch 1000] [--duration 2]

A batch of ``arm-free-contact`` runs (two-link master and slave, task-space Table 2.1, the
wall at 45 deg) through the world's own loop (``worlds/arm.py``), and through the same
world whose arm plants have independent joints (``ArmPlant(coupled=False)``: each joint its
constant nominal inertia, the tip loads' ``J^T F`` kept, no ``M(q)``, Coriolis, gravity or
Cholesky): the same layouts, sensing, kinematics, law and actuation, so the ratio is the
price of the coupled dynamics. Both loops alone on the assembled arrays, best of a few
runs, side by side in this process; the issue's target is >= 0.5. ``bench/run.py`` runs it
as one row and checks the target.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

import bilateral
from bilateral.sim._shared import LANES
from bilateral.sim.loop import LoopSpec, chunk_plan
from bilateral.worlds import arm

_INDEPENDENT = arm._variant(2, coupled=False)
_chunk_independent = _INDEPENDENT.run_chunk


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_independent(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _chunk_independent(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_independent(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _chunk_independent(P, S, inputs, cfg, status, b, 1, 1)


_COUPLED = arm.LOOPS[2]
LOOPS = {
    "coupled": _COUPLED,
    "independent": LoopSpec(_COUPLED.signals, _COUPLED.record_rows, _COUPLED.health_signals,
                            _COUPLED.health_kinds, _vector_independent, _one_lane_independent,
                            world="arm bench (independent joints)"),
}


def loop_seconds(preset: str, spec: LoopSpec, batch: int, duration_s: float) -> float:
    """Seconds of one batched run of ``preset`` through the arm loop ``spec`` alone, on the
    assembled arrays (``bench/arm3_loop.py`` times the 3-joint slave's loop with it too)."""
    sc = bilateral.load_scenario(preset).with_changes({"sim.duration_s": duration_s})
    scenarios = [sc] * batch
    a = arm.assemble_arm(scenarios)
    n = a["t"].size
    rows = spec.record_rows
    out = np.empty((len(rows), n, batch))
    fail = np.zeros(batch, dtype=np.int64)
    status = (out, rows, fail, np.full(batch, -1, dtype=np.int64), np.zeros(batch),
              np.zeros(batch, dtype=np.int64))
    s = sc.sim
    cfg = (s.period_s, s.substeps, 1, s.runaway_position_m, s.runaway_velocity_m_s, 0, n)
    inputs = (a["profiles"], a["profile_row"])
    n_vector, first_one = chunk_plan(batch)
    start = time.perf_counter()
    if n_vector:
        spec.vector_tasks(a["P"], a["S"], inputs, cfg, status, 0, n_vector)
    if first_one < batch:
        spec.one_lane_tasks(a["P"], a["S"], inputs, cfg, status, first_one, batch)
    seconds = time.perf_counter() - start
    if fail.any():
        raise RuntimeError(f"{preset} ({spec.world}): the arm bench went unstable")
    return seconds


def run(plant: str, batch: int, duration_s: float) -> float:
    """Seconds of one batched run of ``arm-free-contact`` (the loop alone) with ``plant``."""
    return loop_seconds("arm-free-contact", LOOPS[plant], batch, duration_s)


def measure(batch: int = 1000, duration_s: float = 2.0, repeats: int = 3) -> dict[str, float]:
    """System-steps/s of both plants, side by side (best of ``repeats``, after a warm-up run)."""
    n = int(round(duration_s / 1e-3)) + 1
    for plant in LOOPS:
        run(plant, 16, 0.01)  # compile (or load) the batched path
    rates = {plant: batch * n / min(run(plant, batch, duration_s) for _ in range(repeats))
             for plant in LOOPS}
    rates["ratio"] = rates["coupled"] / rates["independent"]
    return rates


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=2.0)
    args = ap.parse_args()
    r = measure(args.batch, args.duration)
    print(f"independent joints  {r['independent']:.3g} system-steps/s")
    print(f"coupled arms        {r['coupled']:.3g} system-steps/s")
    print(f"coupled / independent = {r['ratio']:.2f} (target >= 0.5)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
