"""A plug-in wall and hand in ``bilateral rt``: the network and teleop worlds' sides and devices.

The plug-ins are ``examples/plugin/mylab``'s copies of the built-in blocks (the package fixture
of ``test_plugin_kinds.py``): ``walls:spring_damper`` the linear wall, ``hands:grip`` the
operator's spring-damper hand, the same arithmetic in the same order. In real time each side's
simulated device steps its half of the plug-in variant's physics phase
(``sim/plant_halves.py``: the slave against the plug-in wall, the master held by the plug-in
hand, their laws compiled in), and ``test_plugin_kinds.py`` / ``test_plugin_teleop.py`` show
the plugged simulation to be the built-in one bit for bit. So the sides, in lockstep, must
reproduce the built-in simulation *bit for bit* (the check is exact: no tolerance to choose),
and two processes on loopback must too wherever no tick was skipped and no packet came off
its delivery plan (both counted from the logs; otherwise the tracking bound of
``test_rt_loopback.py``'s scheme test, derived there). A broken plug-in is refused in one line
before any socket is opened.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from test_plugin_kinds import HAND, WALL, package  # noqa: F401  (the package fixture)
from test_rt_loopback import (
    KEY_HEX,
    _check_log_complete,
    _free_port,
    _launch,
    _summary,
    _ticks_skipped,
)

import bilateral as bl
from bilateral.cli import main
from bilateral.realtime.log import column, read_log
from bilateral.realtime.trajectory import logs_to_trajectory

# the plug-ins' sections carry the built-in blocks' values
PLUGS = {"environment.model": WALL, "operator.model": HAND}


def test_the_network_sides_run_a_plugin_wall_and_hand_as_the_simulator(package):  # noqa: F811
    import rt_helpers as h
    from test_plugin_kinds import CHANGES

    from bilateral.plugins import network_world
    from bilateral.realtime.run import incoming_schedule

    # delay-contact with the hand on the master and 10 ms channels: the slave meets the 2 kN/m
    # wall within the 1.5 s run (f_env about 5 N), so both plugged blocks act
    cfg = h.config({**CHANGES, **PLUGS, "spring_damper.stiffness_n_per_m": 2000.0},
                   {"realtime.soft_start_s": 0.0}, scenario="delay-contact")
    sides = network_world._realtime_variant().RT_SIDES
    assert sides["slave"].plant is not network_world.base.RT_SIDES["slave"].plant
    p = h.pair(cfg, incoming_schedule(cfg, "slave"), incoming_schedule(cfg, "master"))
    r = h.record(p, CHANGES["sim.duration_s"] - cfg.period_s)
    sim = bl.simulate(bl.load_scenario("delay-contact").with_changes(CHANGES))
    n = r["x_s"].size
    for name in ("x_m", "x_s", "i_m", "i_s"):
        np.testing.assert_array_equal(r[name], sim[name][0][:n], err_msg=name)
    # the device's external force of a tick is the mean over the sample before it (its physics)
    np.testing.assert_array_equal(p.slave.device.truth()[2][0], sim["f_env"][0][n - 1])
    assert np.abs(sim["f_env"][0][:n]).max() > 1.0 and np.abs(r["x_m"]).max() > 3e-3


# teleop-pp over 50 ms + U(0, 10 ms) each way with its 10 kN/m wall moved to 1 mm, as
# test_plugin_teleop.py: the hand's intent reaches 3 mm at 0.63 s, the slave presses the wall
TELEOP = {"sim.duration_s": 1.0, "environment.position_m": 0.001}
TELEOP_PLUGS = {**PLUGS, "spring_damper.stiffness_n_per_m": 10000.0,
                "spring_damper.damping_n_s_per_m": 20.0}


def test_the_teleop_sides_run_a_plugin_wall_and_hand_as_the_simulator(package):  # noqa: F811
    import rt_helpers as h

    from bilateral.realtime.run import incoming_schedule

    # (this compiles the variant's sides and plant halves into the cache the processes of the
    # loopback test below then load, rather than both compiling them at once)
    cfg = h.config({**TELEOP, **TELEOP_PLUGS}, {"realtime.soft_start_s": 0.0}, scenario="teleop-pp")
    p = h.pair(cfg, incoming_schedule(cfg, "slave"), incoming_schedule(cfg, "master"))
    r = h.record(p, TELEOP["sim.duration_s"] - cfg.period_s)
    sim = bl.simulate(bl.load_scenario("teleop-pp").with_changes(TELEOP))
    n = r["x_s"].size
    for name in ("x_m", "x_s", "i_m", "i_s"):
        np.testing.assert_array_equal(r[name], sim[name][0][:n], err_msg=name)
    assert np.abs(sim["f_env"][0][:n]).max() > 0.5


def _run_loopback(tmp_path, changes: dict, scenario: str):
    """``test_rt_loopback.py``'s pair of processes, waited for up to 5 min: on a cold compile
    cache of a loaded machine each process compiles for over a minute before its handshake."""
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    addr, out = f"127.0.0.1:{_free_port()}", tmp_path / "run"
    slave = _launch("slave", addr, out, key, changes, scenario)
    master = _launch("master", addr, out, key, changes, scenario)
    try:
        _, m_err = master.communicate(timeout=300)
        _, s_err = slave.communicate(timeout=300)
    finally:  # a process still running after the wait is not left behind
        for proc in (master, slave):
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    return master.returncode, slave.returncode, out, m_err, s_err


def test_two_processes_on_loopback_run_a_plugin_wall_and_hand_as_the_simulation(
        package, tmp_path, monkeypatch):  # noqa: F811
    changes = TELEOP
    plugged = {**changes, "environment.enabled": "true", **TELEOP_PLUGS}
    # each side's process imports the plug-ins from the package's folder
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(package), os.environ.get("PYTHONPATH", "")]))
    rc_m, rc_s, out, m_err, s_err = _run_loopback(tmp_path, plugged, "teleop-pp")
    assert (rc_m, rc_s) == (0, 0), m_err + s_err
    for role in ("master", "slave"):
        s = _summary(out, role)
        assert s["packets"]["rx_bad_mac"] == 0 and s["packets"]["rx_wrong_session"] == 0
        assert s["entry_causes"] in (["shutdown"], ["shutdown", "peer_shutdown"])
        _check_log_complete(out, role, s)
    sc = bl.load_scenario("teleop-pp").with_changes(changes)
    sim = bl.simulate(sc)
    # on the simulation's ticks 0, 1, ...: a late first tick is skipped (test_rt_loopback.py)
    traj, _ = logs_to_trajectory(out, sim.t.size)
    period = sc.sim.period_s
    n = int((traj.t <= sc.sim.duration_s - period / 2).sum())  # the shutdown ramp is not the run's
    # the wall pushed (f_env: the slave's device's mean over the tick before, so a tick behind)
    assert np.nanmax(traj["f_env"][0][:n]) > 0.5 and np.abs(sim["f_env"][0][:n]).max() > 0.5
    skipped = len(_ticks_skipped(out, n))
    off_plan, extra_delay_s = 0, 0.0
    for role, age in (("master", "age_meas"), ("slave", "age_ctrl")):
        header, rec = read_log(out / f"{role}.log")
        k = column(header, rec, "k").astype(np.int64)
        use = k < n
        k = k[use]
        planned = np.where(np.isfinite(sim[age][0][k]), k - np.round(sim[age][0][k] / period), -1)
        behind = planned - column(header, rec, "remote_seq")[use]
        off_plan += int(np.sum(behind != 0))
        extra_delay_s = max(extra_delay_s, float(np.max(behind, initial=0)) * period)
    if skipped == 0 and off_plan == 0:
        for name in ("x_m", "x_s", "i_m", "i_s"):
            np.testing.assert_array_equal(traj[name][0][:n], sim[name][0][:n], err_msg=name)
        for name in ("f_env", "f_op"):
            np.testing.assert_array_equal(traj[name][0][1:n], sim[name][0][:n - 1], err_msg=name)
    else:
        # a skipped tick holds both currents a period longer, a packet behind its plan is older
        # by that much: the tracking error may grow by the motion over that time
        cut = bl.Trajectory(traj.t[:n], {k: v[:, :n] for k, v in traj.signals.items()},
                            traj.scenario_toml)
        got = sc.spec.entry("metrics")(cut, [sc])["tracking_error_rms_m"][0]
        want = sc.spec.entry("metrics")(sim, [sc])["tracking_error_rms_m"][0]
        allowance = np.abs(sim["v_m"][0]).max() * (skipped * period + extra_delay_s)
        assert got <= 2 * want + allowance, (got, want, skipped, off_plan, extra_delay_s)


@pytest.mark.parametrize("role", ["master", "slave"])
def test_a_broken_plugin_is_refused_in_one_line_before_any_socket(
        package, tmp_path, capsys, monkeypatch, role):  # noqa: F811
    from bilateral.realtime import run

    opened = []
    monkeypatch.setattr(run, "open_udp", lambda *a, **k: opened.append(a))
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    where = ["--listen", "127.0.0.1:9"] if role == "slave" else ["--peer", "127.0.0.1:9"]
    ref = "mylab.broken:non_finite"
    assert main(["rt", role, "teleop-pp", *where, "--key", str(key), "--out", str(tmp_path / "o"),
                 "--set", f"environment.model={ref}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and ref in err and "returns nan at rest" in err, err
    assert not opened and not (tmp_path / "o").exists()
