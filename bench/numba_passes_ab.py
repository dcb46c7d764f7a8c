"""CPU time of a cold compile with and without the compile-time patches of numba.

    python bench/numba_passes_ab.py                      # every patch of this round, 3 rounds
    python bench/numba_passes_ab.py --rounds 5 --as-is use_defs stmt_lists,use_defs
    python bench/numba_passes_ab.py --calls              # also the Python call count (cProfile)

Each variant leaves the parts of numba named by ``BILATERAL_NUMBA_AS_IS`` as they are
(``bilateral._numba_passes.install``; ``-`` patches everything). For each preset
(the arm world's 3-joint single run, the network world's ``delay-step`` and the teleop
world's ``compare-wall`` batched) every variant runs in a fresh process with an empty
cache, the variants alternated round by round, so that the load of a shared machine
falls on all of them alike. Printed per preset and variant: the best and the worst CPU
time (``time.process_time``) of the first ``simulate`` call, and the ratio of the
bests to the all-patched variant. ``--calls`` counts the Python function calls of the
same compile under cProfile, a figure that does not move with the load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

PRESETS = (("arm-different-kinematics", 1), ("delay-step", 8), ("compare-wall", 8))

SCRIPT = """
import cProfile, json, pstats, sys, time
import bilateral as bl
sc = bl.load_scenario(sys.argv[1]).with_changes({"sim.duration_s": 0.05})
batch = int(sys.argv[2])
kw = {} if batch == 1 else {"batch": batch}
if sys.argv[3] == "calls":
    profile = cProfile.Profile()
    profile.runcall(bl.simulate, sc, **kw)
    print(json.dumps({"calls": pstats.Stats(profile).total_calls}))
else:
    cpu = time.process_time()
    bl.simulate(sc, **kw)
    print(json.dumps({"cpu_s": time.process_time() - cpu}))
"""


def cold(preset: str, batch: int, as_is: str, what: str) -> float:
    """CPU seconds (or the call count) of the first ``simulate`` in a fresh process and cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "BILATERAL_CACHE_DIR": cache,
               "BILATERAL_NUMBA_AS_IS": "" if as_is == "-" else as_is}
        done = subprocess.run([sys.executable, "-c", SCRIPT, preset, str(batch), what], env=env,
                              check=True, capture_output=True, text=True)
    out = json.loads(done.stdout.strip().splitlines()[-1])
    return out["calls" if what == "calls" else "cpu_s"]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--as-is", nargs="*", default=["stmt_lists,use_defs"],
                        help="variants besides '-' (all patched): BILATERAL_NUMBA_AS_IS values")
    parser.add_argument("--calls", action="store_true", help="also count Python calls (cProfile)")
    parser.add_argument("--presets", nargs="*", default=[p for p, _ in PRESETS])
    args = parser.parse_args(argv)
    variants = ["-", *args.as_is]
    rows = [(p, b) for p, b in PRESETS if p in args.presets]
    cpu: dict = {(p, v): [] for p, _ in rows for v in variants}
    for r in range(args.rounds):
        for preset, batch in rows:
            # alternate the order each round: neither variant always runs first
            for v in variants if r % 2 == 0 else variants[::-1]:
                cpu[preset, v].append(cold(preset, batch, v, "cpu"))
    for preset, _ in rows:
        best = min(cpu[preset, "-"])
        for v in variants:
            runs = cpu[preset, v]
            print(f"{preset:26s} as_is={v:28s} cpu best {min(runs):6.2f} s  worst {max(runs):6.2f} s"
                  f"  best/best(all patched) {min(runs) / best:5.3f}")
    if args.calls:
        for preset, batch in rows:
            for v in variants:
                n = cold(preset, batch, v, "calls")
                print(f"{preset:26s} as_is={v:28s} python calls {n / 1e6:7.2f} million")


if __name__ == "__main__":
    main()
