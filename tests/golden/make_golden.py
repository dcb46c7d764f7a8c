"""Regenerate the golden trajectories of every shipped preset.

Run from the repository root, on the commit whose results are the reference::

    python tests/golden/make_golden.py                    # every run
    python tests/golden/make_golden.py --only teleop-pp   # one run; the others kept as they are

It writes ``tests/golden/presets.json``: for every preset (a single run) and for
one batched run per world, every recorded signal's shape and the SHA-256 of its
float64 bytes (bit-for-bit identity), plus its sum and maximum magnitude, which
say how far off a mismatching signal is. ``tests/test_golden.py`` compares the
current code against it. ``--only NAME`` (repeatable) recomputes just the named
runs (a preset's name, or a batched run's key such as ``teleop-schemes@batch17``)
and leaves every other entry of the file byte for byte: a new preset then adds its
own digests without re-recording, and so silently re-blessing, everyone else's.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

import bilateral as bl
from bilateral.scenarios import list_scenarios

HERE = Path(__file__).resolve().parent
OUT = HERE / "presets.json"

# batched runs: one per world, a full vector chunk plus a one-lane remainder where the
# world's loop is chunked, so the padded and one-lane paths are both covered
BATCH = 17
BATCH_PRESETS = ("bilateral-free-contact", "grasp-step-force", "fobs-disturbance", "teleop-delay",
                 "multilateral-2m1s", "arm-free-contact")
# the teleop world batched (teleop-delay above is the network world): its five scheme presets
# in turn, element b with seed + b, so one vector chunk mixes every scheme (the loop selects
# each element's law per lane) and the one-lane remainder runs one more
TELEOP_SCHEME_PRESETS = ("teleop-pp", "teleop-pf", "teleop-4ch", "teleop-wave", "teleop-tdpa")
TELEOP_BATCH_KEY = f"teleop-schemes@batch{BATCH}"


def signal_digest(values: np.ndarray) -> dict:
    """Shape, SHA-256 of the C-ordered float64 bytes, sum and max magnitude of one signal."""
    arr = np.ascontiguousarray(values, dtype="<f8")
    finite = arr[np.isfinite(arr)]
    return {
        "shape": list(arr.shape),
        "sha256": hashlib.sha256(arr.tobytes()).hexdigest(),
        "sum": float(finite.sum()) if finite.size else 0.0,
        "max_abs": float(np.abs(finite).max()) if finite.size else 0.0,
    }


def trajectory_digest(traj) -> dict:
    return {name: signal_digest(traj[name]) for name in ["t", *traj.names]}


def teleop_scheme_batch() -> list:
    """The mixed-scheme batch of the teleop world: ``BATCH`` scenarios, the scheme presets in turn."""
    presets = [bl.load_scenario(name) for name in TELEOP_SCHEME_PRESETS]
    return [presets[b % len(presets)].with_seed(presets[b % len(presets)].sim.seed + b)
            for b in range(BATCH)]


def golden_runs():
    """Yield (key, scenario or list of scenarios, batch) for every run of the golden set."""
    for sc in list_scenarios():
        yield sc.name, sc, None
    for name in BATCH_PRESETS:
        sc = bl.load_scenario(name)
        yield f"{name}@batch{BATCH}", sc, BATCH
    yield TELEOP_BATCH_KEY, teleop_scheme_batch(), None


def golden_keys() -> list[str]:
    """Every key of the golden set, without building any scenario of the batches."""
    return [sc.name for sc in list_scenarios()] + [f"{n}@batch{BATCH}" for n in BATCH_PRESETS] + [
        TELEOP_BATCH_KEY]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="regenerate tests/golden/presets.json")
    parser.add_argument("--only", action="append", metavar="NAME", default=[],
                        help="recompute only this run (repeatable); the other entries stay as they are")
    args = parser.parse_args(argv)
    keys = golden_keys()
    unknown = [k for k in args.only if k not in keys]
    if unknown:
        print(f"make_golden: error: --only {unknown[0]!r} is not a golden run (allowed: one of "
              + ", ".join(keys) + ")", file=sys.stderr)
        return 2
    data = json.loads(OUT.read_text()) if args.only and OUT.exists() else {}
    wanted = set(args.only)
    for key, sc, batch in golden_runs():
        if wanted and key not in wanted:
            continue
        print(f"  {key}", flush=True)
        data[key] = trajectory_digest(bl.simulate(sc, batch=batch))
    OUT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {OUT.name}: {len(wanted) or len(data)} of {len(data)} runs recomputed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
