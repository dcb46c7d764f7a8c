"""Live tuning and the operator's stop, off the browser: which fields, which values, both
sides at one tick (two sides in lockstep on the in-memory link), and the view's decimation
and ring (issue 27)."""

from __future__ import annotations

import numpy as np
import pytest
import rt_helpers as h

import bilateral as bl
from bilateral.analysis.stability import stability_report
from bilateral.realtime import packets as pk
from bilateral.realtime.causes import cause_names
from bilateral.realtime.link import C
from bilateral.realtime.tuning import Tuner, check_change, tunables
from bilateral.realtime.worlds import world_arrays
from bilateral.view.decimate import minmax_columns
from bilateral.view.feed import CHANNELS, HEAD, RING0, block_floats, read_rows


def test_tunables_are_the_flagged_gains():
    keys = [t.key for t in tunables(bl.load_scenario("delay-step"))]
    for key in ("force.force_gain", "controller.position_gain_a_per_m",
                "controller.velocity_gain_a_s_per_m", "estimators.dob_cutoff_rad_s"):
        assert key in keys
    # the scaling alpha, beta and the gains of the delay-free controller
    keys = [t.key for t in tunables(bl.load_scenario("bilateral-free-contact"))]
    for key in ("controller.force_gain", "controller.position_scale", "controller.force_scale"):
        assert key in keys
    # a state's meaning would change with these: never tunable
    assert "estimators.nominal_mass_kg" not in keys and "sim.period_s" not in keys


@pytest.fixture(scope="module")
def network():
    return bl.load_scenario("delay-step")


def test_a_change_is_checked_against_its_range(network):
    d = check_change(network, "force.force_gain", 1e4)
    assert not d.accepted
    assert "force.force_gain" in d.reason and "1000" in d.reason  # the field and its range
    assert not check_change(network, "sim.duration_s", 1.0).accepted  # not tunable
    assert not check_change(network, "force.force_gain", "2").accepted  # not a number


def test_a_change_is_checked_against_the_stability_command(network):
    ok = check_change(network, "force.force_gain", 2.0)
    assert ok.accepted, ok.reason
    bad = check_change(network, "controller.position_gain_a_per_m", 1e6)
    assert not bad.accepted and "unstable" in bad.reason
    # the same verdict as `bilateral stability` (discrete_loop at the run's round trip)
    verdict = stability_report(network.with_changes({"controller.position_gain_a_per_m": 1e6}),
                               ["discrete_loop"])[0]
    assert verdict.stable is False and verdict.summary() in bad.reason


def test_a_world_without_delay_analysis_says_so():
    d = check_change(bl.load_scenario("bilateral-free-contact"), "controller.force_gain", 2.0)
    assert d.accepted and "range only" in d.reason


def test_both_sides_apply_a_change_at_one_tick_and_refuse_forgeries():
    cfg = h.config({"sim.duration_s": 2.0}, {"realtime.soft_start_s": 0.0})
    p = h.pair(cfg)
    p.master.tuner, p.slave.tuner = Tuner(cfg.scenario), Tuner(cfg.scenario)
    index = [t.key for t in p.master.tuner.fields].index("controller.force_gain")
    p.run_until(0.3)
    before = p.master.p.copy()
    apply_tick = p.master.request_tune(p.k, 257, index, 2.0)
    assert apply_tick == p.k + p.master.tune_lead_ticks
    p.step(2)  # the TUNE crosses the in-memory wire, the slave's tuner gets it
    # no waiting for the tuners' threads: what they have not built by the tick, the loop builds
    # a forged TUNE (another key) and a repeat of the change are no change
    forged = pk.Codec(b"x" * 32, "master")
    buf = bytearray(pk.MAX_PACKET_SIZE)
    n = forged.encode_values(buf, pk.TUNE, 0, h.SESSION, 99, p.clock.now(), 0.0,
                             (float(apply_tick), float(index), 50.0, 1e6, 0.0, 0.0))
    p.wire_m.send(bytes(buf[:n]))
    p.master.link.send_tune(257, index, 7.0, apply_tick, 0, p.clock.now())
    p.run_until((apply_tick + 20) * p.period)
    expected, _ = world_arrays(cfg.scenario.with_changes({"controller.force_gain": 2.0}))
    for side in (p.master, p.slave):
        assert [(c["tick"], c["key"], c["value"]) for c in side.tunings] == [
            (apply_tick, "controller.force_gain", 2.0)]
        np.testing.assert_array_equal(side.p, expected)
    assert not np.array_equal(before, expected)  # the gain has rows of its own in P
    assert p.slave.link.counters[C["rx_bad_mac"]] >= 1
    for t in (p.master.tuner, p.slave.tuner):
        t.close()


def test_operator_stop_is_named_on_both_sides():
    cfg = h.config({"sim.duration_s": 2.0}, {"realtime.soft_start_s": 0.0})
    p = h.pair(cfg)
    p.run_until(0.2)
    p.master.request_operator_stop()
    p.run_until(0.3)
    for side in (p.master, p.slave):
        assert "operator_stop" in cause_names(side.entry_causes), cause_names(side.entry_causes)
    assert p.master.faulted and p.slave.faulted  # a stop, not the end of the run (exit 4)


def test_minmax_keeps_every_column_extreme():
    rng = np.random.default_rng(7)
    t = np.arange(10_000) * 1e-3
    y = rng.normal(size=(2, t.size))
    y[0, 4321] = 50.0  # a spike one sample long
    tc, yc = minmax_columns(t, y, 0.0, 10.0, 300)
    assert tc.size <= 600 and yc.shape == (2, tc.size)
    assert yc[0].max() == 50.0
    col = np.minimum((t / 10.0 * 300).astype(int), 299)
    for c in (0, 17, 129, 299):
        sel = col == c
        j = int(np.searchsorted(np.unique(col), c))
        assert yc[1, 2 * j] == y[1, sel].min() and yc[1, 2 * j + 1] == y[1, sel].max()


def test_the_ring_drops_rows_the_loop_overwrote():
    rows = 64
    block = np.zeros(block_floats(rows))
    ring = block[RING0:].reshape(rows, len(CHANNELS))
    for k in range(100):  # the loop's writes: row, then head
        ring[k % rows, 0] = k
        block[HEAD] = k + 1
    got, head = read_rows(block, 0, rows)
    assert head == 100
    np.testing.assert_array_equal(got[:, 0], np.arange(100 - rows + 1, 100))
    got, _ = read_rows(block, 95, rows)
    np.testing.assert_array_equal(got[:, 0], np.arange(95, 100))


def _children(pid: int) -> list[int]:
    from pathlib import Path

    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


@pytest.mark.skipif(not __import__("os").path.isdir("/proc/self"), reason="needs /proc to list processes")
def test_a_closed_view_leaves_no_process_behind():
    # the server process starts a process for the stability checks and, at once, its first
    # (compiling) check; the view closed meanwhile, that busy process once stayed an orphan
    # for ever (~200 MB each). Both must be gone after close, whatever the check was doing.
    import os
    import time

    from bilateral.view.launch import start_live

    view = start_live(h.config(scenario="delay-step"), "master", "127.0.0.1", 0, timeout_s=120.0)
    server_pid = view.process.pid
    deadline = time.monotonic() + 120.0
    workers = _children(server_pid)
    while not workers and time.monotonic() < deadline:
        time.sleep(0.05)
        workers = _children(server_pid)
    assert workers, "the server process started no checking process"
    view.close()
    assert not view.process.is_alive()

    def alive(pid):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True

    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(p) for p in workers), f"left behind: {workers}"
