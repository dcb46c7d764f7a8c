"""The arm world's plug-in wall and hand against its built-in ones, batched, side by side in one process.

    python bench/plugin_arm_speed.py [--batch 64] [--duration 2] [--repeats 3]

``mylab.walls:spring_damper`` and ``mylab.hands:grip`` (``examples/plugin/mylab``: the linear
wall and the spring-damper hand written again) on ``arm-free-contact``, at the preset's wall
(3000 N/m, 10 N s/m) and hand (300 N/m, 8 N s/m), against the built-in wall and hand:
a variant of the arm world's loop (``bilateral/plugins/arm_world.py``) in which the tip loads
compute the built-in force and the plug-in's and select one per element. Both run through
``simulate`` end to end, the same batch and horizon, alternately, best of ``--repeats``; the
first run of each is a warm-up (compiles, or loads the compiled loop). The trajectories agree
bit for bit (checked here, exit status 1 if not).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import bilateral

PLUGIN_DIR = Path(__file__).resolve().parents[1] / "examples" / "plugin"
PLUGS = {"environment.model": "mylab.walls:spring_damper", "spring_damper.stiffness_n_per_m": 3000.0,
         "spring_damper.damping_n_s_per_m": 10.0, "operator.model": "mylab.hands:grip",
         "grip.stiffness_n_per_m": 300.0, "grip.damping_n_s_per_m": 8.0}
SIGNALS = ("x_s", "y_s", "f_env_x", "f_op_x")


def measure(batch: int, duration_s: float, repeats: int) -> dict[str, float]:
    """Element-samples per second of each, and whether the two agreed bit for bit."""
    if str(PLUGIN_DIR) not in sys.path:
        sys.path.insert(0, str(PLUGIN_DIR))
    base = bilateral.load_scenario("arm-free-contact").with_changes({"sim.duration_s": duration_s})
    pair = {"builtin": base, "plugin": base.with_changes(PLUGS)}
    n = int(round(duration_s / base.sim.period_s)) + 1
    warm = {k: bilateral.simulate(sc, batch=batch, signals=SIGNALS) for k, sc in pair.items()}
    best = dict.fromkeys(pair, float("inf"))
    for _ in range(repeats):
        for key, sc in pair.items():
            t0 = time.perf_counter()
            bilateral.simulate(sc, batch=batch, signals=SIGNALS)
            best[key] = min(best[key], time.perf_counter() - t0)
    rates = {key: batch * n / seconds for key, seconds in best.items()}
    rates["agree"] = all(np.array_equal(warm["builtin"][s], warm["plugin"][s]) for s in SIGNALS)
    return rates


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    r = measure(args.batch, args.duration, args.repeats)
    print(f"arm-free-contact batched, B = {args.batch}, {args.duration:g} s, best of {args.repeats}")
    print(f"  built-in wall and hand        {r['builtin']:12.4g} steps/s")
    print(f"  plug-in spring_damper + grip  {r['plugin']:12.4g} steps/s   "
          f"{r['plugin'] / r['builtin']:.3f} of the built-in")
    print(f"  trajectories bit for bit: {'yes' if r['agree'] else 'NO'}")
    return 0 if r["agree"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
