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
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from arm_world import loop_seconds  # noqa: E402  (the arm bench's timing of one loop)

from bilateral.worlds import arm  # noqa: E402


def run(batch: int, duration_s: float) -> float:
    """Seconds of one batched run of ``arm-different-kinematics`` (the loop alone)."""
    return loop_seconds("arm-different-kinematics", arm.LOOPS[3], batch, duration_s)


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
