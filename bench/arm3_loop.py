"""The ``arm`` world's 3-joint-slave loop alone, batched: seconds per run, best of a few.

    python bench/arm3_loop.py [--batch 1000] [--duration 2] [--repeats 5]

A batch of ``arm-different-kinematics`` (a 2-link master, a 3-link slave) through the world's
compiled loop of that shape (``worlds/arm.py``, ``LOOPS[3]``) on the assembled arrays, after a
warm-up run that compiles (or loads) the batched path. Prints every run's seconds: compare
two checkouts by running this in each, alternated, on the same machine (``bench/README.md``,
"The arm world's 3-joint slave").
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import bilateral
from bilateral.sim.loop import chunk_plan
from bilateral.worlds import arm


def run(batch: int, duration_s: float) -> float:
    """Seconds of one batched run of ``arm-different-kinematics`` (the loop alone)."""
    sc = bilateral.load_scenario("arm-different-kinematics").with_changes({"sim.duration_s": duration_s})
    scenarios = [sc] * batch
    a = arm.assemble_arm(scenarios)
    spec = arm.LOOPS[3]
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
        raise RuntimeError("the 3-joint arm bench went unstable")
    return seconds


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    run(16, 0.01)  # compile (or load) the batched path
    times = [run(args.batch, args.duration) for _ in range(args.repeats)]
    print(f"3-joint arm loop, B = {args.batch}, {args.duration:g} s: "
          + " ".join(f"{t:.3f}" for t in times) + f" s (best {min(times):.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
