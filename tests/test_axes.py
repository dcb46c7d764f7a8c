"""Devices with n independent axes (``sim.axes``): shapes, per-axis values, equality with n one-axis runs."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.io import loadmat

import bilateral as bl
from bilateral.plants.operator import intent_seed
from bilateral.sim.trajectory import Trajectory


def _equal(one: Trajectory, many: Trajectory, b: int, a: int) -> bool:
    return all(np.array_equal(one[name][0], many[name][b, :, a], equal_nan=True) for name in many.names)


@pytest.mark.parametrize("preset,changes", [
    ("bilateral-free-contact", {"controller.force_gain": [1.0, 0.5, 2.0],
                                "environment.position_m": [0.003, 0.004, 0.006]}),
    ("delay-step", {"master.mass_kg": [0.5, 0.6, 0.7], "control_channel.constant_s": 0.1}),
])
def test_n_axes_equal_n_one_axis_runs_bit_for_bit(preset, changes):
    # axis a of element b must be the one-axis run with the a-th values, sim.axis = a and the
    # element's seed: a random intent makes every axis (and element) different
    base = bl.load_scenario(preset).with_changes({"sim.duration_s": 0.6, "operator.intent": "random",
                                                  "sim.seed": 7})
    sc = base.with_changes({"sim.axes": 3, **changes})
    many = bl.simulate(sc, batch=2)
    assert many["x_m"].shape == (2, many.t.size, 3)
    assert many.axes == 3
    for b in range(2):
        for a in range(3):
            one_changes = {key: (value[a] if isinstance(value, list) else value)
                           for key, value in changes.items()}
            one = bl.simulate(base.with_changes({**one_changes, "sim.axis": a, "sim.seed": 7 + b}))
            assert _equal(one, many, b, a), (b, a)
    # the axes really differ (per-axis values and per-axis intents)
    assert not np.array_equal(many["x_int"][0, :, 0], many["x_int"][0, :, 1])
    assert not np.array_equal(many["x_m"][0, :, 1], many["x_m"][0, :, 2])


def test_one_axis_keeps_its_shape_and_its_intent():
    sc = bl.load_scenario("bilateral-free-contact").with_changes({"sim.duration_s": 0.2,
                                                                  "operator.intent": "random"})
    traj = bl.simulate(sc)
    assert traj["x_m"].shape == (1, traj.t.size) and traj.axes == 1
    # axis 0 keeps the run's seed (a one-axis run is unchanged), other axes a pair
    assert intent_seed(sc.sim) == sc.sim.seed
    assert intent_seed(sc.with_changes({"sim.axis": 2}).sim) == (sc.sim.seed, 2)


def test_axis_scenarios_take_their_entries():
    sc = bl.load_scenario("delay-step").with_changes({"sim.axes": 2, "master.mass_kg": [0.4, 0.8]})
    ones = sc.axis_scenarios()
    assert [o.master.mass_kg for o in ones] == [0.4, 0.8]
    assert [(o.sim.axes, o.sim.axis) for o in ones] == [(1, 0), (1, 1)]
    assert ones[0].slave == sc.slave  # a scalar key is every axis's value
    # the resolved TOML holds the list and loads back to the same scenario
    assert bl.Scenario.from_toml(sc.to_toml()) == sc


@pytest.mark.parametrize("changes,key,allowed", [
    ({"sim.axes": 0}, "sim.axes", "[1, 16]"),
    ({"sim.axes": 17}, "sim.axes", "[1, 16]"),
    ({"sim.axes": 2, "master.mass_kg": [0.5, 0.6, 0.7]}, "master.mass_kg", "a list of 2"),
    ({"master.mass_kg": [0.5, -1.0]}, "master.mass_kg[1]", "(0, 1000]"),
    ({"sim.axes": 2, "control_channel.constant_s": [0.1, 0.2]}, "control_channel.constant_s",
     "one number"),
    ({"sim.axes": 2, "sim.axis": 1}, "sim.axis", "0 when sim.axes > 1"),
])
def test_bad_axes_input_names_the_key_and_the_allowed_values(changes, key, allowed):
    with pytest.raises(bl.ConfigError) as info:
        bl.load_scenario("delay-step").with_changes(changes)
    assert info.value.key == key
    assert allowed in str(info.value)


def test_cli_refuses_a_wrong_list_length_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bilateral", "run", "delay-step", "--set", "sim.axes=3",
                           "--set", "slave.mass_kg=[0.5,0.6]", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "slave.mass_kg" in lines[0] and "a list of 3" in lines[0]


def test_unstable_axis_is_named_and_the_others_kept():
    sc = bl.load_scenario("bilateral-free-contact").with_changes({
        "sim.duration_s": 4.0, "sim.axes": 2, "controller.force_gain": [1.0, 30.0],
        "master.max_force_n": 1e6, "slave.max_force_n": 1e6})
    with pytest.raises(bl.SimulationUnstable) as info:
        bl.simulate(sc)
    err = info.value
    assert (err.batch_index, err.axis) == (0, 1)
    assert "axis 1" in str(err)
    x = err.trajectory["x_m"]
    assert x.shape[2] == 2 and np.isfinite(x[0, :, 0][err.trajectory.t < err.time_s]).all()


def test_files_keep_the_axes(tmp_path):
    sc = bl.load_scenario("bilateral-free-contact").with_changes({"sim.duration_s": 0.05, "sim.axes": 2})
    traj = bl.simulate(sc)
    traj.save(tmp_path)
    back = Trajectory.load(tmp_path)
    assert back["x_m"].shape == traj["x_m"].shape == (1, traj.t.size, 2)
    assert np.array_equal(back["f_op"], traj["f_op"])
    assert loadmat(tmp_path / "trajectory.mat")["x_s"].shape == (1, traj.t.size, 2)
    head = (tmp_path / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert head[:3] == ["t", "x_m[0] [m]", "x_m[1] [m]"]
    rows = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    assert rows.shape == (traj.t.size, 1 + 2 * len(traj.names))
    np.testing.assert_allclose(rows[:, 2], traj["x_m"][0, :, 1], rtol=1e-8, atol=1e-15)
