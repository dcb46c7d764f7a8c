"""Every shipped preset reproduces its golden trajectory bit for bit.

The golden digests (``tests/golden/presets.json``) were recorded by
``tests/golden/make_golden.py`` before the loops were restructured; a change of
the sample loops, layouts or kernels that alters any recorded value of any
signal of any preset, single or batched, fails here and names the signal.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

import bilateral as bl

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(GOLDEN_DIR))
from make_golden import golden_runs, signal_digest  # noqa: E402

GOLDEN = json.loads((GOLDEN_DIR / "presets.json").read_text())
RUNS = list(golden_runs())


def test_golden_set_covers_every_preset():
    names = {sc.name for sc in bl.list_scenarios()}
    assert names <= set(GOLDEN), f"presets without golden data: {sorted(names - set(GOLDEN))}"


@pytest.mark.parametrize(("key", "scenario", "batch"), RUNS, ids=[r[0] for r in RUNS])
def test_preset_matches_golden_bit_for_bit(key, scenario, batch):
    expected = GOLDEN[key]
    traj = bl.simulate(scenario, batch=batch)
    got = {name: signal_digest(traj[name]) for name in ["t", *traj.names]}
    assert sorted(got) == sorted(expected), "signal names changed"
    wrong = [
        f"{name}: sum {got[name]['sum']!r} (golden {expected[name]['sum']!r}), "
        f"max |.| {got[name]['max_abs']!r} (golden {expected[name]['max_abs']!r})"
        for name in expected
        if got[name]["shape"] != expected[name]["shape"] or got[name]["sha256"] != expected[name]["sha256"]
    ]
    assert not wrong, f"{key} differs from its golden trajectory:\n  " + "\n  ".join(wrong)
