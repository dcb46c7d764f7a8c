"""A measured-curve wall (``environment.model = 'table'``) beside the built-in walls, batched.

    python bench/table_wall.py [--batch 256] [--duration 1] [--repeats 3]

One process, the same batch and horizon, alternately, best of ``--repeats`` (the first run
of each is a warm-up: it compiles, or loads the compiled loop): the network world pressed
into its wall from the start (``delay-force-adaptive``, 10 ms each way) with the linear wall,
the Hunt-Crossley model, and a table wall whose 32-point curve is the linear wall's line
(dyadic points: the same bits as the linear wall, checked here, exit status 1 if not).
Prints element-samples per second and each one's ratio to the linear wall. A chunk with a
table wall runs its own physics body, whose scan of the 31 segments is scalar code.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import bilateral


def scenarios(duration_s: float, folder: Path) -> dict:
    base = bilateral.load_scenario("delay-force-adaptive").with_changes({
        "sim.duration_s": duration_s, "environment.position_m": -0.0005,
        "control_channel.constant_s": 0.01, "measurement_channel.constant_s": 0.01,
        "control_channel.variable": "none", "measurement_channel.variable": "none"})
    k = base.environment.stiffness_n_per_m
    p = np.arange(32) * 2.0**-12  # dyadic: every slope k and intercept 0 exactly
    curve = folder / "line.csv"
    rows = "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(p, k * p, strict=True))
    curve.write_text("p [m],f [N]\n" + rows)
    return {"linear": base,
            "hunt-crossley": base.with_changes({"environment.model": "hunt-crossley"}),
            "table": base.with_changes({"environment.model": "table",
                                        "environment.curve_file": str(curve)})}


def measure(batch: int, duration_s: float, repeats: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        runs = scenarios(duration_s, Path(tmp))
        n = int(round(duration_s / runs["linear"].sim.period_s)) + 1
        warm = {k: bilateral.simulate(sc, batch=batch, signals="x_s") for k, sc in runs.items()}
        best = dict.fromkeys(runs, float("inf"))
        for _ in range(repeats):
            for key, sc in runs.items():
                t0 = time.perf_counter()
                bilateral.simulate(sc, batch=batch, signals="x_s")
                best[key] = min(best[key], time.perf_counter() - t0)
    rates = {key: batch * n / seconds for key, seconds in best.items()}
    rates["agree"] = bool(np.array_equal(warm["linear"]["x_s"], warm["table"]["x_s"]))
    return rates


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    r = measure(args.batch, args.duration, args.repeats)
    print(f"network world, B = {args.batch}, {args.duration:g} s, best of {args.repeats}")
    for key in ("linear", "hunt-crossley", "table"):
        print(f"{key:<14} {r[key]:>12.4g} element-samples/s  {r[key] / r['linear']:.2f} x linear")
    print(f"table on the linear line == linear wall bit for bit: {r['agree']}")
    return 0 if r["agree"] else 1


if __name__ == "__main__":
    sys.exit(main())
