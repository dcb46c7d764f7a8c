"""Real time with n axes: one packet per tick carries every axis, each axis is its one-axis run."""

from __future__ import annotations

import numpy as np
import pytest
import rt_helpers as h
from test_rt_side import _delayed_pair, _handshake_pair

import bilateral as bl
from bilateral.errors import ConfigError
from bilateral.realtime import packets as pk
from bilateral.realtime.config import RealtimeConfig
from bilateral.realtime.log import log_fields

# three axes that differ in their slave, their master's reference tracking and their gains
NETWORK_3 = {"sim.axes": 3, "sim.duration_s": 1.6, "slave.mass_kg": [0.5, 0.8, 0.35],
             "master_drive.bandwidth_rad_s": [40.0, 25.0, 60.0],
             "controller.position_gain_a_per_m": [980.0, 700.0, 1200.0]}


def test_three_axis_network_pair_is_the_three_axis_simulation_bit_for_bit():
    # every axis runs the world's steps on its own column, the channels' delay schedule
    # is shared (one packet per tick carries all axes), exactly as the simulator does it
    cfg = h.config(NETWORK_3, {"realtime.soft_start_s": 0.0}, scenario="delay-step")
    p = _delayed_pair(cfg)
    r = h.record(p, 1.6 - cfg.period_s)
    traj = bl.simulate(cfg.scenario)
    n = r["t"].size
    for name in ("x_m", "x_s", "i_m", "i_s"):
        assert traj[name].shape[2] == 3
        np.testing.assert_array_equal(r[f"{name}_axes"], traj[name][0][:n], err_msg=name)
    moved = np.abs(r["x_s_axes"]).max(axis=0)
    assert np.all(moved > 0.002)
    # the axes did differ: no axis is a copy of another
    assert len({r["x_s_axes"][:, a].tobytes() for a in range(3)}) == 3


def test_an_axis_of_a_three_axis_pair_is_its_one_axis_pair_bit_for_bit():
    cfg = h.config(NETWORK_3, {"realtime.soft_start_s": 0.0}, scenario="delay-step")
    p = _delayed_pair(cfg)
    r = h.record(p, 1.2)
    one = RealtimeConfig.build(cfg.scenario.axis_scenarios()[2]).with_changes(
        {"realtime.soft_start_s": 0.0})
    r1 = h.record(_delayed_pair(one), 1.2)
    for name in ("x_m", "x_s", "i_m", "i_s"):
        np.testing.assert_array_equal(r[f"{name}_axes"][:, 2], r1[name], err_msg=name)


def test_two_axis_bilateral_pair_is_its_one_axis_pairs_bit_for_bit(tmp_path):
    # the bilateral world in real time (each side evaluates Table 2.1 with the peer's newest
    # state) with a random intent: axis a is seeded (seed, a), as in simulation
    changes = {"sim.axes": 2, "sim.duration_s": 1.0, "operator.intent": "random",
               "slave.mass_kg": [0.5, 0.7]}
    cfg = h.config(changes, {"realtime.soft_start_s": 0.1})
    logs = {role: tmp_path / f"{role}.log" for role in ("master", "slave")}
    from bilateral.realtime.run import open_log

    writers = {role: open_log(path, role, cfg, h.SESSION, "fake", 100, n_blocks=40, fsync=False)
               for role, path in logs.items()}
    p = h.pair(cfg, log_m=writers["master"], log_s=writers["slave"])
    r = h.record(p, 0.9)
    for w in writers.values():
        w.close()
    for a, one_sc in enumerate(cfg.scenario.axis_scenarios()):
        one = RealtimeConfig.build(one_sc).with_changes({"realtime.soft_start_s": 0.1})
        r1 = h.record(h.pair(one), 0.9)
        for name in ("x_m", "x_s", "i_m", "i_s"):
            np.testing.assert_array_equal(r[f"{name}_axes"][:, a], r1[name], err_msg=(name, a))
    assert not np.array_equal(r["x_m_axes"][:, 0], r["x_m_axes"][:, 1])
    # the logs hold every axis, and convert to (1, T, n) signals as a simulation's
    from bilateral.realtime.trajectory import logs_to_trajectory

    traj, headers = logs_to_trajectory(tmp_path)
    assert headers["master"]["axes"] == 2
    assert traj["x_m"].shape == traj["mode_m"].shape == (1, traj.t.size, 2)
    np.testing.assert_array_equal(traj["x_s"][0][:r["t"].size], r["x_s_axes"])
    # and `bilateral plot` takes them: the trajectory in every format, metrics per axis
    from bilateral import cli

    assert cli.main(["plot", str(tmp_path)]) == 0
    assert bl.Trajectory.load(tmp_path)["x_m"].shape == (1, traj.t.size, 2)


def test_n_axis_packets_round_trip_and_another_axis_count_is_refused():
    three = pk.Codec(h.KEY, "master", 3)
    assert three.data_size == 48 + 3 * 48 + 16  # version 4: a 48-byte header
    buf = bytearray(three.data_size)
    vals = np.arange(18.0)
    n = three.encode_values(buf, pk.DATA, 0, 1, 5, 1.0, 0.0, vals)
    assert n == three.data_size and pk.axes(buf) == 3
    assert pk.Codec(h.KEY, "slave", 3).check(buf, n) == pk.OK
    assert pk.values(buf) == tuple(vals)
    # authentic, but from a peer with another axis count: refused, never read as one axis
    assert pk.Codec(h.KEY, "slave", 1).check(buf, n) == pk.BAD_AXES
    with pytest.raises(ConfigError, match="sim.axes"):
        pk.Codec(h.KEY, "slave", 17)
    assert log_fields(2, ("x_hat",))[-2:] == ("world.x_hat[0]", "world.x_hat[1]")


def test_a_peer_with_another_axis_count_is_refused_at_the_handshake_with_one_line():
    cfg1 = h.config({"sim.duration_s": 1.0}, {"realtime.handshake_timeout_s": 0.5})
    cfg2 = h.config({"sim.duration_s": 1.0, "sim.axes": 2}, {"realtime.handshake_timeout_s": 0.5})
    out = _handshake_pair(cfg2, cfg1)
    for role in ("master", "slave"):
        err = out[role]
        assert isinstance(err, ConfigError), (role, err)
        assert err.key == "sim.axes" and "\n" not in str(err)
    assert "have 1 axes, this side's 2" in str(out["master"])
    assert "have 2 axes, this side's 1" in str(out["slave"])


class _OneAxisDrive:
    """A stand-in driver with one axis, for a scenario with two."""

    axes = 1
    max_current_a = np.array([1.0])

    def read(self, tick):
        return np.zeros(1), np.zeros(1)


def test_a_device_with_another_axis_count_is_refused_and_the_template_cannot_move_a_motor():
    from bilateral.realtime.devices import DeviceInterface
    from bilateral.realtime.driver_template import LinearMotorDriverTemplate
    from bilateral.realtime.link import Link
    from bilateral.realtime.side import Side
    from bilateral.realtime.timing import FakeClock
    from bilateral.realtime.transport import mock_pair

    cfg = h.config({"sim.duration_s": 1.0, "sim.axes": 2})
    link = Link(mock_pair()[0], pk.Codec(h.KEY, "master", 2), 1, 0.0, 0.0, cfg.period_s, cfg.realtime)
    with pytest.raises(ConfigError, match="--device: the device has 1 axes, the scenario sim.axes = 2"):
        Side("master", cfg, _OneAxisDrive(), link, FakeClock(), 0.0)
    with pytest.raises(NotImplementedError):
        LinearMotorDriverTemplate(cfg, "slave")

    class Bare(DeviceInterface):
        axes = 3
        enable = disable = write_current = lambda self, *a: None  # noqa: E731
        read = lambda self, tick: (np.zeros(3), np.zeros(3))  # noqa: E731

    truth = Bare().truth()
    assert len(truth) == 4 and all(t.shape == (3,) and np.isnan(t).all() for t in truth)


def test_a_recorded_intent_of_n_axes_gives_each_axis_its_column(tmp_path):
    from bilateral.realtime.devices import load_recorded_intent

    path = tmp_path / "hand.csv"
    path.write_text("t [s],x_int[0] [m],x_int[1] [m]\n0,0,0\n1,0.002,-0.001\n2,0.002,-0.001\n")
    t = np.linspace(0, 2, 201)
    x, v = load_recorded_intent(path, t, axes=2)
    assert x.shape == v.shape == (2, 201)
    np.testing.assert_allclose(x[1], np.interp(t, [0, 1, 2], [0, -0.001, -0.001]))
    with pytest.raises(ConfigError, match=r"realtime.operator_file: hand.csv column 'x_int\[2\]': "
                                          "is not in the file"):
        load_recorded_intent(path, t, axes=3)
