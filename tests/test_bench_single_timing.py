"""bench/single_timing.py: the single-run rows take turns in blocks, each call timed alone.

The benchmark's ratio of the engine's single run to the hand-fused loop is read from these
figures (bench/run.py); what is checked here is the schedule, not a speed: every row gets
the same number of calls, the rows' blocks rotate so that no row always follows the same one,
the garbage collector is back as it was, and the figures are ordered (best <= p10 <= median).
"""

from __future__ import annotations

import gc
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import single_timing  # noqa: E402


def test_rows_take_turns_in_rotating_blocks_and_the_collector_is_restored():
    calls: list[str] = []
    rows = {name: (lambda name=name: calls.append(name) or len(calls)) for name in "abc"}
    gc.enable()
    timed = single_timing.interleaved_best(rows, rounds=4, block=2)
    assert gc.isenabled()
    # round r starts with row r mod 3, each row's block of 2 calls back to back
    firsts = [calls[6 * r] for r in range(4)]
    assert firsts == ["a", "b", "c", "a"]
    assert calls[:6] == ["a", "a", "b", "b", "c", "c"]
    assert calls[6:12] == ["b", "b", "c", "c", "a", "a"]
    for name in "abc":
        t = timed[name]
        assert calls.count(name) == t["calls"] == 8
        assert 0.0 <= t["best_s"] <= t["p10_s"] <= t["median_s"]
        assert calls[t["result"] - 1] == name  # the row's own last result


def test_a_disabled_collector_stays_disabled():
    gc.disable()
    try:
        single_timing.interleaved_best({"a": lambda: None}, rounds=2, block=1)
        assert not gc.isenabled()
    finally:
        gc.enable()
