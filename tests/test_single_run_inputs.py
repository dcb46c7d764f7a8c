"""What a single run keeps between runs, and its register-carried physics phase.

A study of single runs in a Python loop reuses the intended motion of the last few runs and
the packed device columns (``sim/assembly.py``, ``sim/roster.py``); a single run's physics
carries the devices' rows in registers (``sim/single_lane.py``). None of it may change a
result: a recorded intent whose file changed is read again, the kept motions are bounded,
and the register form is the lane loop's bits (``tests/test_engine.py`` and
``tests/test_network.py`` compare single runs with batch lanes; the golden test with main).
"""

from __future__ import annotations

import numpy as np

import bilateral as bl
from bilateral.sim import assembly, single_lane
from bilateral.sim.phases import Hand, Wall
from bilateral.sim.recording import sample_times
from bilateral.worlds import bilateral as world


def test_a_rerun_reuses_the_motion_and_gives_the_same_bits(base, monkeypatch):
    sc = base.with_changes({"sim.duration_s": 0.2})
    calls = []
    real = assembly.intended_motion
    monkeypatch.setattr(assembly, "intended_motion", lambda *a: calls.append(a) or real(*a))
    monkeypatch.setattr(assembly, "_RECENT", {})
    first = bl.simulate(sc)
    again = bl.simulate(sc)
    assert len(calls) == 1  # the second run found the first one's motion
    for name in first.names:
        np.testing.assert_array_equal(again[name], first[name], err_msg=name)
    # a changed operator is a motion of its own
    moved = bl.simulate(sc.with_changes({"operator.intent": "sine"}))
    assert len(calls) == 2 and not np.array_equal(moved["x_int"], first["x_int"])


def test_a_recorded_intent_is_read_again_when_its_file_changes(base, tmp_path):
    path = tmp_path / "hand.csv"
    sc = base.with_changes({"sim.duration_s": 0.2, "operator.intent": "file",
                            "operator.intent_file": str(path), "operator.intent_column": "x"})
    path.write_text("t [s],x [mm]\n0,0\n1,1\n")
    rising = bl.simulate(sc)["x_int"][0]
    path.write_text("t [s],x [mm]\n0,0\n1,-1\n")
    falling = bl.simulate(sc)["x_int"][0]
    np.testing.assert_allclose(falling, -rising, rtol=0, atol=1e-18)
    assert rising[-1] > 0


def test_the_kept_motions_are_few_and_short(base):
    t = sample_times(base.sim)
    for k in range(assembly._RECENT_MAX + 3):
        op = base.with_changes({"operator.offset_m": 1e-4 * k, "operator.intent": "sine"}).operator
        assembly._recent_motion(op, t, 0)
    assert len(assembly._RECENT) <= assembly._RECENT_MAX
    long = np.arange(assembly._RECENT_MAX_SAMPLES + 1) * base.sim.period_s
    before = dict(assembly._RECENT)
    x, _ = assembly._recent_motion(base.operator, long, 0)
    assert x.shape == long.shape and assembly._RECENT == before


def test_the_register_phase_takes_the_plain_loads_only():
    devs = (world.MASTER, world.SLAVE)
    hand, wall = world._LOADS
    assert single_lane.single_lane_physics(devs, (hand, wall)) is not None
    assert single_lane.single_lane_physics(devs, (None, wall)) is not None
    # a plug-in hand's or wall's law runs in the lane loop's own sub-step: no register form
    plugged = Hand(hand.oper_p0, hand.x_int, hand.v_int, hand.f_sum, laws=((0, 1.0, None, 0),))
    assert single_lane.single_lane_physics(devs, (plugged, wall)) is None
    plugged_wall = Wall(wall.wall_p0, wall.f_sum, laws=((0, 1.0, None, 0),))
    assert single_lane.single_lane_physics(devs, (hand, plugged_wall)) is None
    assert single_lane.single_lane_physics(devs, ((hand,), wall)) is None
    assert single_lane.single_lane_physics(devs[:1], (hand, wall)) is None


def test_a_rerun_of_one_scenario_is_assembled_once_and_gives_fresh_arrays(base, monkeypatch):
    sc = base.with_changes({"sim.duration_s": 0.2})
    builds = []
    monkeypatch.setattr(assembly, "_SINGLE", {})
    assemble = world.assemble

    def counted(scenarios):
        builds.append(len(scenarios))
        return assemble(scenarios)

    first = assembly.recent_single([sc], counted)
    first["S"][:] = np.nan  # what a run does to its state (in place) must not reach the next
    first["t"][:] = np.nan
    again = assembly.recent_single([sc], counted)
    fresh = assemble([sc])
    assert builds == [1]
    assert set(again) == set(fresh)
    for key in fresh:  # the same values as a fresh assembly, every bit
        np.testing.assert_array_equal(again[key], fresh[key], err_msg=key)
    # a with_seed copy shares every section but sim: its own entry, the same values
    seeded = assembly.recent_single([sc.with_seed(sc.sim.seed + 1)], counted)
    assert builds == [1, 1]
    np.testing.assert_array_equal(seeded["P"], fresh["P"])
    # a batch, and an intent read from a file (it may change), are assembled every time
    assembly.recent_single([sc, sc], counted)
    assembly.recent_single([sc, sc], counted)
    assert builds == [1, 1, 2, 2]
    assert len(assembly._SINGLE) == 2


def test_the_kept_assemblies_are_few_and_skip_file_intents(base, tmp_path, monkeypatch):
    monkeypatch.setattr(assembly, "_SINGLE", {})
    short = base.with_changes({"sim.duration_s": 0.05})
    for k in range(assembly._SINGLE_MAX + 3):
        assembly.recent_single([short.with_changes({"operator.offset_m": 1e-4 * k})], world.assemble)
    assert len(assembly._SINGLE) == assembly._SINGLE_MAX
    path = tmp_path / "hand.csv"
    path.write_text("t [s],x [mm]\n0,0\n1,1\n")
    recorded = short.with_changes({"operator.intent": "file", "operator.intent_file": str(path),
                                   "operator.intent_column": "x"})
    before = dict(assembly._SINGLE)
    assembly.recent_single([recorded], world.assemble)
    assert assembly._SINGLE == before


def test_a_rerun_through_simulate_gives_the_same_bits_as_the_first(base):
    sc = base.with_changes({"sim.duration_s": 0.3})
    first = bl.simulate(sc)
    again = bl.simulate(sc)
    assert first.names == again.names
    np.testing.assert_array_equal(again.t, first.t)
    for name in first.names:
        np.testing.assert_array_equal(again[name], first[name], err_msg=name)
    assert again["x_s"].shape == (1, first.t.shape[0])
    assert again.scenario_toml == [sc.to_toml(comments=False)]


def test_a_record_as_a_trajectory_is_the_checked_constructor_s():
    from bilateral.sim.trajectory import Trajectory

    record = np.arange(2 * 5 * 3, dtype=float).reshape(2, 5, 3)  # (signals, T, B)
    t = np.linspace(0.0, 0.4, 5)
    fast = Trajectory.of_record(t, ("a", "b"), record, lambda: ["x"] * 3)
    checked = Trajectory(t, {"a": record[0].T, "b": record[1].T}, ["x"] * 3)
    assert fast.names == checked.names
    for name in ("a", "b"):
        np.testing.assert_array_equal(fast[name], checked[name])
        assert fast[name].shape == (3, 5)
    assert fast.scenario_toml == checked.scenario_toml
