"""Regenerate the golden trajectories of every shipped preset.

Run from the repository root, on the commit whose results are the reference::

    python tests/golden/make_golden.py

It writes ``tests/golden/presets.json``: for every preset (a single run) and for
one batched run per world, every recorded signal's shape and the SHA-256 of its
float64 bytes (bit-for-bit identity), plus its sum and maximum magnitude, which
say how far off a mismatching signal is. ``tests/test_golden.py`` compares the
current code against it.
"""

from __future__ import annotations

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
BATCH_PRESETS = ("bilateral-free-contact", "grasp-step-force", "fobs-disturbance", "teleop-delay")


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


def golden_runs():
    """Yield (key, scenario, batch) for every run of the golden set."""
    for sc in list_scenarios():
        yield sc.name, sc, None
    for name in BATCH_PRESETS:
        sc = bl.load_scenario(name)
        yield f"{name}@batch{BATCH}", sc, BATCH


def main() -> int:
    data = {}
    for key, sc, batch in golden_runs():
        print(f"  {key}", flush=True)
        data[key] = trajectory_digest(bl.simulate(sc, batch=batch))
    OUT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {OUT.name}: {len(data)} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
