"""Cold compile time of every world's loop, each path in a fresh process and a fresh cache.

    python bench/compile_times.py              # every world
    python bench/compile_times.py network      # some of them (both network rows)
    python bench/compile_times.py --rounds 3   # three rounds, then each cell's best and worst

For each world it runs one preset in new processes with an empty
``NUMBA_CACHE_DIR``: a single run (compiles the one-lane path), a batch of
``LANES`` (compiles the vector path) and a batch of 1000 (the vector path, and
for the worlds with delayed channels the compiled delivery plans, which batches
of fewer than ``COMPILED_PLANS_FROM`` schedules build with NumPy), and once more
with the cache filled (loads it). Prints the wall time of the first ``simulate`` call of each
and, in brackets, the CPU time the child process spent in it: on a shared machine the wall
time moves with the other load, the CPU time much less (it is what a quiet machine's wall
time would be, the one thread of a compile). The engines' ``COMPILE_S`` constants (the
compile notice's estimate) come from this table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

# (world, preset) per row: the network world twice, its plain loop (delay-step) and its whole loop
# (teleop-delay: the SMC compensation and force reconstruction; this row was labelled "teleop"
# before, though it is the network world); the teleop world itself on compare-wall (every scheme);
# the arm world twice, since each slave joint count is a loop of its own (2 joints: the two arms
# share one body, worlds/arm_pair.py; 3 joints: the per-arm bodies)
ROWS = (("bilateral", "bilateral-free-contact"), ("grasp", "grasp-step-force"),
        ("network", "delay-step"), ("network", "teleop-delay"), ("fobs", "fobs-disturbance"),
        ("teleop", "compare-wall"), ("multilateral", "multilateral-2m1s"), ("arm", "arm-free-contact"),
        ("arm", "arm-different-kinematics"))
PRESETS = dict(ROWS[:3] + ROWS[4:-1])

SCRIPT = """
import json, sys, time
import bilateral as bl
from bilateral.sim._shared import LANES
sc = bl.load_scenario(sys.argv[1]).with_changes({"sim.duration_s": 0.05})
path = sys.argv[2]
batch = None if path == "single" else LANES if path == "batch" else int(path)
start, cpu = time.perf_counter(), time.process_time()
bl.simulate(sc, batch=batch)
print(json.dumps({"seconds": time.perf_counter() - start, "cpu_s": time.process_time() - cpu}))
"""


def first_call_s(preset: str, path: str, cache: str) -> tuple[float, float]:
    """Wall and CPU seconds of the first ``simulate`` call in a fresh process."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    env.pop("BILATERAL_CACHE_DIR", None)
    done = subprocess.run([sys.executable, "-c", SCRIPT, preset, path], env=env, check=True,
                          capture_output=True, text=True)
    out = json.loads(done.stdout.strip().splitlines()[-1])
    return out["seconds"], out["cpu_s"]


def _cell(wall_cpu: tuple[float, float], width: int) -> str:
    wall, cpu = wall_cpu
    return f"{wall:.1f} ({cpu:.1f})".rjust(width)


def _row_cells(preset: str) -> list[tuple[float, float]]:
    """Single, batched, B = 1000 and cached (wall, CPU) of one preset, each in a fresh cache."""
    with tempfile.TemporaryDirectory() as c1, tempfile.TemporaryDirectory() as c2, \
            tempfile.TemporaryDirectory() as c3:
        single = first_call_s(preset, "single", c1)
        batched = first_call_s(preset, "batch", c2)
        large = first_call_s(preset, "1000", c3)
        cached = first_call_s(preset, "single", c1)
    return [single, batched, large, cached]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("worlds", nargs="*", help=f"worlds to time (default all): {', '.join(PRESETS)}")
    parser.add_argument("--rounds", type=int, default=1, help="whole tables to take (default 1)")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.worlds) - set(PRESETS))
    if unknown:
        print(f"unknown world {unknown[0]!r}; allowed: {', '.join(PRESETS)}", file=sys.stderr)
        return 2
    if not 1 <= args.rounds <= 20:
        print(f"--rounds {args.rounds}: allowed 1 to 20", file=sys.stderr)
        return 2
    rows = [(world, preset) for world, preset in ROWS if not args.worlds or world in args.worlds]
    header = (f"{'world':<10} {'preset':<24} {'single-run s':>13} {'batched s':>13} {'B=1000 s':>13} "
              f"{'cached s':>13}")
    taken: dict[tuple[str, str], list[list[tuple[float, float]]]] = {row: [] for row in rows}
    for r in range(args.rounds):
        if args.rounds > 1:
            print(f"round {r + 1} of {args.rounds}")
        print(header + "   (wall (CPU) of the first simulate call)")
        for world, preset in rows:
            cells = _row_cells(preset)
            taken[(world, preset)].append(cells)
            print(f"{world:<10} {preset:<24} " + " ".join(_cell(c, 13) for c in cells), flush=True)
    if args.rounds > 1:
        print(f"best (worst) CPU s of {args.rounds} rounds")
        print(header)
        for (world, preset), rounds in taken.items():
            cpu = [[cells[j][1] for cells in rounds] for j in range(4)]
            print(f"{world:<10} {preset:<24} "
                  + " ".join(f"{min(c):.1f} ({max(c):.1f})".rjust(13) for c in cpu), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
