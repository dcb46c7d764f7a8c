"""Simulated device backends, the recorded operator, run logs and their conversion to a Trajectory."""

from __future__ import annotations

import numpy as np
import pytest
import rt_helpers as h

import bilateral as bl
from bilateral import cli
from bilateral.errors import ConfigError
from bilateral.plants.operator import intended_motion
from bilateral.realtime.config import RealtimeConfig
from bilateral.realtime.devices import SimulatedDevice, load_recorded_intent
from bilateral.realtime.log import FIELDS, LogWriter, column, read_log
from bilateral.realtime.side import SAFE
from bilateral.realtime.trajectory import logs_to_trajectory


def test_recorded_intent_from_a_trajectory_file_plays_back_the_recorded_motion(tmp_path):
    sc = bl.load_scenario("bilateral-free-contact").with_changes({"sim.duration_s": 2.0})
    bl.simulate(sc).save(tmp_path, formats=("npz",))
    cfg = h.config({"sim.duration_s": 2.0}, {"realtime.operator_source": "file",
                                              "realtime.operator_file": str(tmp_path / "trajectory.npz")})
    dev = SimulatedDevice(cfg, "master")
    t = np.arange(dev.intent_x.shape[1]) * cfg.period_s
    x_ref, _ = intended_motion(sc.operator, t, sc.sim.seed)
    n = int(round(2.0 / cfg.period_s)) + 1  # the recording ends at 2 s: held beyond
    np.testing.assert_allclose(dev.intent_x[0, :n], x_ref[:n], atol=1e-15)


def test_recorded_intent_from_csv_and_bad_files(tmp_path):
    path = tmp_path / "hand.csv"
    # the simulator's format (plants/recorded.py): a header naming each column and its unit
    path.write_text("t [s],x_int [mm]\n0,0\n1,2\n2,2\n")
    t = np.linspace(0, 2, 201)
    x, v = load_recorded_intent(path, t)
    np.testing.assert_allclose(x, np.interp(t, [0, 1, 2], [0, 0.002, 0.002]))
    assert abs(v[50] - 0.002) < 1e-9  # slope of the first segment
    (tmp_path / "bad.csv").write_text("t [s],x_int [m]\n0,0\n0,1\n")
    with pytest.raises(ConfigError, match="realtime.operator_file: bad.csv column 't': does not "
                                          "increase strictly"):
        load_recorded_intent(tmp_path / "bad.csv", t)
    (tmp_path / "bare.csv").write_text("t,x_int\n0,0\n1,0.001\n")
    with pytest.raises(ConfigError, match="bare.csv column 't': declares no unit"):
        load_recorded_intent(tmp_path / "bare.csv", t)
    with pytest.raises(ConfigError, match="realtime.operator_file"):
        load_recorded_intent(tmp_path / "missing.npz", t)
    with pytest.raises(ConfigError, match="realtime.operator_file"):
        h.config(rt={"realtime.operator_source": "file"})


def test_scripted_operator_moves_the_handle_exactly_along_the_intent():
    cfg = h.config({"sim.duration_s": 1.0}, {"realtime.operator_source": "script"})
    dev = SimulatedDevice(cfg, "master")
    dev.enable()
    dev.write_current(np.array([1.0]))  # ignored by a kinematically driven handle
    for k in (1, 250, 700):
        dev.read(k)
        assert dev.truth()[0][0] == dev.intent_x[0, k] and dev.truth()[1][0] == dev.intent_v[0, k]


def test_device_clips_current_and_ignores_commands_when_disabled():
    cfg = h.config()
    dev = SimulatedDevice(cfg, "slave")
    dev.write_current(np.array([5.0]))
    assert dev.current_a[0] == 0.0  # not enabled
    dev.enable()
    dev.write_current(np.array([5.0]))
    assert dev.current_a[0] == dev.max_current_a[0] == pytest.approx(12.0 / 10.0)
    dev.write_current(np.array([-5.0]))
    assert dev.current_a[0] == -dev.max_current_a[0]
    dev.disable()
    assert dev.current_a[0] == 0.0


def test_log_writer_is_readable_while_open_and_drops_a_torn_record(tmp_path):
    path = tmp_path / "x.log"
    log = LogWriter(path, {"role": "slave", "period_s": 0.001}, block_records=10, n_blocks=4,
                    fsync=False)
    for k in range(35):
        row = log.row()
        row[:] = k
        log.commit()
    # three full blocks have been handed to the writer; give it a moment
    for _ in range(200):
        if path.stat().st_size >= 12 + 30 * 8 * len(FIELDS):
            break
        import time

        time.sleep(0.005)
    header, rec = read_log(path)
    assert rec.shape[0] >= 30 and np.all(column(header, rec, "k") == np.arange(rec.shape[0]))
    log.close()
    header, rec = read_log(path)
    assert rec.shape[0] == 35
    # a process killed mid-write leaves a torn record: it is dropped, the rest is intact
    with open(path, "ab") as f:
        f.write(b"\x01" * 100)
    header, rec = read_log(path)
    assert rec.shape[0] == 35 and column(header, rec, "k")[-1] == 34


def test_log_drops_and_counts_records_when_the_disk_falls_behind(tmp_path):
    log = LogWriter(tmp_path / "y.log", {"role": "master", "period_s": 0.001}, block_records=4,
                    n_blocks=2, fsync=False)
    log._busy[:] = [True, True]  # both blocks still being written
    assert log.row() is None and log.dropped == 1
    log._busy[:] = [False, False]
    log.close()


def test_lockstep_logs_convert_to_a_trajectory_with_metrics_and_plot(tmp_path):
    cfg = h.config({"sim.duration_s": 1.5})
    head = {"period_s": cfg.period_s, "config": cfg.to_toml(),
            "scenario": cfg.scenario.to_toml(comments=False), "scheduling": "fake clock"}
    log_m = LogWriter(tmp_path / "master.log", {**head, "role": "master"}, 100, fsync=False)
    log_s = LogWriter(tmp_path / "slave.log", {**head, "role": "slave"}, 100, fsync=False)
    p = h.pair(cfg, log_m=log_m, log_s=log_s)
    while not (p.master.finished and p.slave.finished):
        p.step()
    log_m.close()
    log_s.close()
    traj, headers = logs_to_trajectory(tmp_path)
    assert set(headers) == {"master", "slave"}
    n = p.k
    assert traj.t.size == n
    _, rec_m = read_log(tmp_path / "master.log")
    assert rec_m[-1, FIELDS.index("mode")] == SAFE
    # the trajectory's signals are the logged ones, joined on the tick
    _, rec_s = read_log(tmp_path / "slave.log")
    np.testing.assert_array_equal(traj["x_s"][0], rec_s[:, FIELDS.index("x_true")])
    sc = bl.Scenario.from_toml(traj.scenario_toml[0])
    metrics = sc.spec.entry("metrics")(traj, [sc])
    assert np.isfinite(metrics["position_error_rms_m"][0])
    assert cli.main(["plot", str(tmp_path)]) == 0
    for name in ("trajectory.npz", "realtime_timing.png", "fig_2_5_tracking.png"):
        assert (tmp_path / name).is_file()
    assert bl.Trajectory.load(tmp_path)["x_m"].shape == (1, n)


def test_channels_are_given_once():
    sc = bl.load_scenario("delay-step")
    with pytest.raises(ConfigError, match="control_channel"):
        RealtimeConfig.build(sc, {"control_channel": {"constant_s": 0.1}})
    cfg = RealtimeConfig.build(sc)
    assert cfg.control_channel is sc.control_channel


def test_config_hash_changes_with_any_field():
    a = h.config()
    assert a.digest() == h.config().digest()
    assert a.digest() != h.config({"slave.mass_kg": 0.56}).digest()
    assert a.digest() != h.config(rt={"realtime.watchdog_timeout_s": 0.2}).digest()


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert cli.main(["rt", "keygen", str(tmp_path / "k")]) == 0
    assert cli.main(["rt", "keygen", str(tmp_path / "k")]) == 2  # never overwrites a key
    code = cli.main(["rt", "slave", "bilateral-free-contact", "--listen", "nowhere",
                     "--key", str(tmp_path / "k")])
    assert code == 2 and "--listen" in capsys.readouterr().err
    code = cli.main(["rt", "master", "bilateral-free-contact", "--peer", "127.0.0.1:1",
                     "--key", str(tmp_path / "k"), "--set", "realtime.watchdog_timeout_s=0"])
    assert code == 2 and "realtime.watchdog_timeout_s" in capsys.readouterr().err
    assert cli.main(["plot", str(tmp_path / "nothing")]) == 2
    assert cli.main(["rt", "show", "delay-step"]) == 0
    shown = capsys.readouterr().out
    assert "[realtime]" in shown and "# a side goes safe" in shown
    assert h.config(scenario="delay-step").digest().hex() in shown


@pytest.mark.parametrize("preset, seconds, extra", [
    ("delay-step", 2.0, ()),
    # the slave reaches the wall at 3 mm after about 5.5 s
    ("teleop-delay", 7.0, ("f_s_delayed", "f_s_used", "k_hat", "x_virtual", "sigma", "u_smc")),
])
def test_network_run_logs_give_the_simulators_signals_and_metrics(tmp_path, preset, seconds, extra):
    from bilateral.realtime.run import incoming_schedule, open_log

    cfg = h.config({"sim.duration_s": seconds}, {"realtime.soft_start_s": 0.0}, scenario=preset)
    logs = {}
    p = h.pair(cfg, incoming_schedule(cfg, "slave"), incoming_schedule(cfg, "master"))
    for role, side in (("master", p.master), ("slave", p.slave)):
        # a fake clock ticks far faster than 1 kHz: give the writer room for the whole run
        # (a writer that falls behind drops records rather than block the loop)
        logs[role] = side.log = open_log(tmp_path / f"{role}.log", role, cfg, h.SESSION, "fake",
                                         100, n_blocks=int(seconds * 10) + 2, fsync=False)
    p.run_until(seconds - cfg.period_s)
    for log in logs.values():
        log.close()
    traj, _ = logs_to_trajectory(tmp_path)
    sim = bl.simulate(cfg.scenario)
    n = traj.t.size
    for name in ("x_m", "x_s", "x_hat", "v_hat", "tau_nw_hat", "i_c", "x_d", "v_d", "i_rx",
                 *extra):
        np.testing.assert_array_equal(traj[name][0], sim[name][0][:n], err_msg=name)
    for name in ("age_meas", "age_ctrl"):
        np.testing.assert_allclose(traj[name][0], sim[name][0][:n], atol=1e-9, err_msg=name)
    assert np.all(traj["recorded_m"] == 1) and np.all(traj["recorded_s"] == 1)
    assert logs["master"].dropped == 0 and logs["slave"].dropped == 0
    sc = cfg.scenario
    got = sc.spec.entry("metrics")(traj, [sc])
    # the same ticks: the simulation has one more sample, at t = duration
    sim_n = bl.Trajectory(sim.t[:n], {k: v[:, :n] for k, v in sim.signals.items()})
    want = sc.spec.entry("metrics")(sim_n, [sc])
    for name in ("tracking_error_rms_m", "prediction_error_rms_m", "static_position_ratio"):
        np.testing.assert_allclose(got[name], want[name], rtol=1e-9, err_msg=name)
    if extra:
        assert np.abs(sim["f_s_used"][0][:n]).max() > 0  # the force loop was exercised


def test_skipped_ticks_are_interpolated_and_marked(tmp_path):
    cfg = h.config({"sim.duration_s": 1.0})
    head = {"period_s": cfg.period_s, "config": cfg.to_toml(),
            "scenario": cfg.scenario.to_toml(comments=False)}
    for role in ("master", "slave"):
        log = LogWriter(tmp_path / f"{role}.log", {**head, "role": role}, 10, fsync=False)
        for k in range(100):
            if role == "slave" and 40 <= k < 45:
                continue  # an overrun of five ticks
            row = log.row()
            row[:] = 0.0
            row[FIELDS.index("k")] = k
            row[FIELDS.index("x_true")] = 1e-3 * k
            log.commit()
        log.close()
    traj, _ = logs_to_trajectory(tmp_path)
    assert traj.t.size == 100 and np.allclose(np.diff(traj.t), cfg.period_s)
    np.testing.assert_allclose(traj["x_s"][0], 1e-3 * np.arange(100))
    assert traj["recorded_s"][0][40:45].sum() == 0 and traj["recorded_s"][0].sum() == 95


def test_realtime_config_file_and_dotted_changes(tmp_path):
    from bilateral.realtime.command import build_config

    path = tmp_path / "rt.toml"
    path.write_text("[realtime]\nwatchdog_timeout_s = 0.3\n\n[control_channel]\nconstant_s = 0.2\n"
                    'variable = "uniform"\nvariable_s = 0.01\n')
    cfg = build_config("bilateral-free-contact", {"controller.force_gain": 0.5,
                                                  "realtime.soft_start_s": 0.1}, path)
    assert cfg.realtime.watchdog_timeout_s == 0.3 and cfg.realtime.soft_start_s == 0.1
    assert cfg.control_channel.constant_s == 0.2 and cfg.measurement_channel.constant_s == 0.0
    assert cfg.scenario.controller.force_gain == 0.5
    # a network-world scenario's channels are scenario fields
    net = build_config("delay-step", {"control_channel.constant_s": 0.3}, None)
    assert net.control_channel.constant_s == 0.3 == net.scenario.control_channel.constant_s
    path.write_text("[realtme]\n")
    with pytest.raises(ConfigError, match="realtme"):
        build_config("bilateral-free-contact", {}, path)
    path.write_text("[realtime]\nwatchdog_timeout = 1\n")
    with pytest.raises(ConfigError, match="realtime.watchdog_timeout"):
        build_config("bilateral-free-contact", {}, path)


def test_recorded_intent_is_also_the_network_masters_reference(tmp_path):
    path = tmp_path / "ref.csv"
    path.write_text("t [s],x_int [m]\n0,0\n1,0.001\n2,0.001\n")
    cfg = h.config({"sim.duration_s": 2.0}, {"realtime.operator_source": "file",
                                              "realtime.operator_file": str(path)},
                   scenario="delay-step")
    p = h.pair(cfg)
    master = p.master
    np.testing.assert_array_equal(master.intent_x, master.device.intent_x)
    assert master.intent_x[0, 1000] == pytest.approx(0.001)
    # the master's step tracks it: the world's intent rows hold it at the tick's start
    p.step(1001)
    assert master.s[master.steps.intent_rows[0], 0] == master.intent_x[0, 1000]
