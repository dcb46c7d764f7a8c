"""One side's tick on a fake clock and an in-memory link: watchdog, safe state, e-stop, soft start."""

from __future__ import annotations

import math
import threading
import tracemalloc

import numpy as np
import pytest
import rt_helpers as h
from conftest import FRICTIONLESS

import bilateral as bl
from bilateral.errors import ConfigError
from bilateral.realtime import handshake, packets
from bilateral.realtime import side as sd
from bilateral.realtime.link import C
from bilateral.realtime.run import incoming_schedule
from bilateral.realtime.timing import MonotonicClock, enter_realtime
from bilateral.realtime.transport import mock_pair

# the slave is moved 1 mm by the master, without a wall, so the hold has something to hold
FREE = {"environment.enabled": False, "sim.duration_s": 4.0}
DELAYED = {f"{ch}.{k}": v for ch in ("control_channel", "measurement_channel")
           for k, v in (("constant_s", 0.5), ("variable", "uniform"), ("variable_s", 0.02),
                        ("delivery", "reorder"))}


# the watchdog alone: data may grow old for a second before stale_data would name it
# (staleness has its own tests, test_rt_protocol.py)
WATCHDOG_ONLY = {"realtime.stale_margin_s": 1.0}


def _delayed_pair(cfg):
    return h.pair(cfg, incoming_schedule(cfg, "slave"), incoming_schedule(cfg, "master"))


def test_watchdog_expires_after_its_timeout_of_silence_not_before():
    cfg = h.config(FREE, WATCHDOG_ONLY)
    p = h.pair(cfg)
    p.run_until(1.0)
    assert p.slave.mode == sd.RUN
    last_data = p.slave.link.newest[3]  # local time the newest data arrived
    timeout = cfg.realtime.watchdog_timeout_s
    # the master dies: the slave keeps ticking
    while p.slave.mode == sd.RUN:
        p.step(master_alive=False)
    t_safe = p.slave.t_safe
    assert p.slave.entry_causes == sd.CAUSE_WATCHDOG
    assert timeout < t_safe - last_data <= timeout + p.period + 1e-9


def test_watchdog_never_trips_on_a_jittery_500_ms_channel():
    # the newest packet arrives in bursts and gaps (reordering); the timeout is time-based
    cfg = h.config({**FREE, "sim.duration_s": 3.0}, DELAYED)
    p = _delayed_pair(cfg)
    p.run_until(2.9)
    assert p.master.mode == sd.RUN and p.slave.mode == sd.RUN
    assert p.slave.causes == 0 and p.master.causes == 0
    assert p.slave.link.counters[C["rx_late"]] > 500  # the channel did reorder


def test_watchdog_timeout_must_exceed_the_channel_jitter():
    with pytest.raises(ConfigError, match="realtime.watchdog_timeout_s"):
        h.config(FREE, {**DELAYED, "control_channel.variable_s": 0.2})


def test_packet_age_window_must_exceed_the_delay():
    with pytest.raises(ConfigError, match="realtime.max_packet_age_s"):
        h.config(FREE, {**DELAYED, "realtime.max_packet_age_s": 0.4})


def test_slave_safe_state_holds_position_damped_then_ramps_to_zero_and_disables():
    cfg = h.config({**FREE, "operator.intent": "sine", "operator.amplitude_m": 0.003,
                    "operator.frequency_hz": 1.0})
    p = h.pair(cfg)
    p.run_until(1.2)
    p.step(master_alive=False)
    while p.slave.mode == sd.RUN:
        p.step(master_alive=False)
    x_hold, t_safe = p.slave.x_hold, p.slave.t_safe
    ramp = cfg.realtime.safe_ramp_s
    currents, positions, ramps = [], [], []
    while p.slave.mode == sd.SAFE_RAMP:
        p.step(master_alive=False)
        currents.append(p.slave.current_a)
        positions.append(p.slave.device.truth()[0])
        ramps.append(p.clock.t - t_safe)
    assert p.slave.mode == sd.SAFE and not p.slave.device.enabled
    # the ramp takes safe_ramp_s (to a tick), and the current is bounded by the ramp factor
    assert ramp - p.period <= ramps[-1] <= ramp + p.period
    limit = cfg.scenario.slave.max_force_n / cfg.scenario.estimators.nominal_force_constant_n_per_a
    bound = limit * np.maximum(0.0, 1.0 - (np.array(ramps) - p.period) / ramp)
    assert np.all(np.abs(currents) <= bound + 1e-12)
    # it was moving at up to 2 pi 3 mm/s when the master went silent; the hold stops it within
    # the distance a critically damped hold at w needs: |v0| * 2/w (plus drift once the ramp fades)
    v_max = 2 * math.pi * 0.003
    w = cfg.realtime.hold_bandwidth_rad_s
    assert np.max(np.abs(np.array(positions) - x_hold)) <= 2 * v_max / w
    # after the ramp, no current at all
    p.step(5, master_alive=False)
    assert p.slave.current_a == 0.0 and p.slave.device.current_a == 0.0


def test_master_stops_driving_force_back_when_the_slave_goes_silent():
    cfg = h.config(FREE, WATCHDOG_ONLY)
    p = h.pair(cfg)
    p.run_until(1.0)
    while p.master.mode == sd.RUN:
        p.step(slave_alive=False)
    i0 = p.master.i_at_safe
    seen = []
    while p.master.mode == sd.SAFE_RAMP:
        p.step(slave_alive=False)
        seen.append(abs(p.master.current_a))
    assert p.master.entry_causes == sd.CAUSE_WATCHDOG
    assert all(b <= a + 1e-15 for a, b in zip(seen, seen[1:], strict=False))  # fades monotonically
    assert seen[0] <= abs(i0) and p.master.current_a == 0.0 and not p.master.device.enabled


def test_estop_from_the_master_stops_both_sides():
    cfg = h.config(FREE, {"realtime.estop_at_s": 1.0})
    p = h.pair(cfg)
    p.run_until(1.0 + cfg.realtime.safe_ramp_s + 0.05)
    assert p.master.entry_causes & sd.CAUSE_ESTOP_LOCAL
    assert p.slave.entry_causes & sd.CAUSE_ESTOP_REMOTE
    assert p.master.faulted and p.slave.faulted
    assert p.master.finished and p.slave.finished


def test_a_forged_estop_without_the_key_is_ignored():
    cfg = h.config(FREE)
    p = h.pair(cfg)
    p.run_until(0.5)
    buf = bytearray(packets.PACKET_SIZE)
    packets.Codec(b"not the key, but 32 bytes long!!", "master").encode_values(
        buf, packets.ESTOP, 0, h.SESSION, 99, p.clock.t, 0.0, (0.0,) * 6)
    p.wire_s.inject(bytes(buf))
    p.run_until(1.0)
    assert p.slave.mode == sd.RUN and p.slave.link.counters[C["rx_bad_mac"]] == 1


def test_soft_start_ramps_the_current_in():
    cfg = h.config(FREE, {"realtime.soft_start_s": 0.5})
    p = h.pair(cfg)
    t_first = None
    limit = cfg.scenario.master.max_force_n / cfg.scenario.estimators.nominal_force_constant_n_per_a
    for _ in range(800):
        p.step()
        s = p.slave
        if s.mode == sd.RUN:
            t_first = s.t_first_data if t_first is None else t_first
            factor = min(1.0, (p.clock.t - t_first) / 0.5)
            assert abs(s.current_a) <= factor * limit + 1e-12
    assert t_first is not None


def test_shutdown_ends_normally_on_both_sides():
    cfg = h.config({**FREE, "sim.duration_s": 1.0})
    p = h.pair(cfg)
    p.run_until(1.0 + cfg.realtime.safe_ramp_s + 0.01)
    for s in (p.master, p.slave):
        assert s.finished and not s.faulted and s.entry_causes & sd.NORMAL_END


def test_without_delay_the_pair_reproduces_the_simulator():
    # the only difference to the simulator's sample loop: the master uses the slave's
    # measurement of the previous tick (the slave ticks after it), i.e. a one-sample lag;
    # frictionless, so no stick-slip amplifies it
    cfg = h.config({**FRICTIONLESS, "sim.duration_s": 10.0}, {"realtime.soft_start_s": 0.0})
    p = h.pair(cfg)
    r = h.record(p, 9.5)
    traj = bl.simulate(cfg.scenario)
    n = r["x_s"].size
    v_max = np.abs(traj["v_s"][0]).max()
    for name in ("x_m", "x_s"):
        err = np.abs(r[name] - traj[name][0][:n]).max()
        # the lag displaces the slave data by at most v_max T; the closed loop (gain ~1 at
        # low frequency, differential-mode poles at 40 rad/s) passes at most a few times that
        assert err <= 5 * v_max * cfg.period_s, (name, err, v_max)


def test_the_slave_tracks_the_master_through_500_ms_of_jittery_delay():
    # a scripted master (moved exactly along the intent), position coupling only
    cfg = h.config({**FREE, "controller.force_gain": 0.0},
                   {**DELAYED, "realtime.operator_source": "script"})
    p = _delayed_pair(cfg)
    r = h.record(p, 3.9)
    T = cfg.period_s
    d0, dv = 0.5, 0.02
    op = cfg.scenario.operator
    times, points = np.array(op.waypoint_times_s), np.array(op.waypoint_positions_m)
    v_max = np.max(1.875 * np.abs(np.diff(points)) / np.diff(times))  # minimum-jerk peak speed
    kx = cfg.scenario.controller.decay_rate_rad_s
    # the slave follows x_m(t - d), d in [d0, d0 + dv]: its error is the critically damped
    # loop's ramp lag 2 v / K_x, plus the spread of the delay v dv, plus a sample
    lag = int(round(d0 / T))
    start = lag + int(round(1.0 / T))  # after the soft start
    err = np.abs(r["x_s"][start:] - r["x_m"][start - lag:-lag])
    bound = v_max * (2.0 / kx + dv + 2 * T)
    assert err.max() <= bound, (err.max(), bound)
    assert np.abs(r["x_m"]).max() > 0.004  # it did move


def test_the_loop_does_not_grow_memory():
    cfg = h.config({**FREE, "sim.duration_s": 10.0}, DELAYED)
    p = _delayed_pair(cfg)
    p.run_until(1.0)  # warm: compiled, emulator store in use
    tracemalloc.start()
    p.step(200)
    before = tracemalloc.take_snapshot()
    size0 = tracemalloc.get_traced_memory()[0]
    p.step(2000)
    size1 = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    del before
    # 2000 ticks (4000 side ticks): nothing retained beyond a few small objects
    assert size1 - size0 < 4096, size1 - size0


def _handshake_pair(cfg_m, cfg_s):
    wire_m, wire_s = mock_pair()
    codec_m = packets.Codec(h.KEY, "master", cfg_m.scenario.sim.axes)
    codec_s = packets.Codec(h.KEY, "slave", cfg_s.scenario.sim.axes)
    clock = MonotonicClock()
    out = {}

    def slave():
        try:
            out["slave"] = handshake.slave_handshake(wire_s, codec_s, clock, cfg_s.digest(),
                                                     cfg_s.period_s, cfg_s.realtime)
        except Exception as err:  # noqa: BLE001 - reported to the test
            out["slave"] = err

    thread = threading.Thread(target=slave)
    thread.start()
    try:
        out["master"] = handshake.master_handshake(wire_m, codec_m, clock, cfg_m.digest(),
                                                   cfg_m.period_s, cfg_m.realtime)
    except Exception as err:  # noqa: BLE001
        out["master"] = err
    thread.join(10)
    return out


def test_handshake_agrees_on_session_start_and_offset():
    cfg = h.config(FREE, {"realtime.handshake_timeout_s": 2.0})
    out = _handshake_pair(cfg, cfg)
    m, s = out["master"], out["slave"]
    assert isinstance(m, handshake.Session) and isinstance(s, handshake.Session)
    assert m.session == s.session
    # one clock: the offset is zero within half the round trip
    assert abs(m.peer_offset_s) <= m.rtt_s / 2 + 1e-6
    assert m.peer_offset_s == -s.peer_offset_s
    assert abs(m.start_local_s - s.start_local_s) <= m.rtt_s / 2 + 1e-6


@pytest.mark.parametrize("change", [{"controller.force_gain": 0.5}, {"sim.period_s": 0.002}])
def test_handshake_refuses_a_different_configuration(change):
    # (the slave waits for the right master until its timeout, then says why)
    cfg = h.config(FREE, {"realtime.handshake_timeout_s": 0.5})
    other = h.config({**FREE, **change}, {"realtime.handshake_timeout_s": 0.5})
    out = _handshake_pair(cfg, other)
    for role in ("master", "slave"):
        assert isinstance(out[role], ConfigError), out[role]
        assert "another configuration" in str(out[role])
    if "sim.period_s" in change:
        assert "period" in str(out["master"])


def test_fifo_refusal_is_reported_or_raised(monkeypatch):
    import os

    def refuse(*_args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    status = enter_realtime("auto", 80, lock_memory=False)
    assert not status.fifo and "SCHED_FIFO NOT permitted" in status.message
    with pytest.raises(ConfigError, match="realtime.scheduling"):
        enter_realtime("fifo", 80, lock_memory=False)


# every preset of a world whose two sides talk over the channels (the network world's
# controllers, the teleop world's five schemes)
CHANNEL_PRESETS = sorted(sc.name for sc in bl.list_scenarios() if sc.world in ("network", "teleop"))


def test_every_world_with_rt_sides_has_a_real_time_form():
    from bilateral.realtime.worlds import RT_WORLDS, world_sides
    from bilateral.scenarios.worlds import WORLDS

    assert set(RT_WORLDS) == {"bilateral", "network", "teleop", "multilateral", "arm"}
    for world in RT_WORLDS:
        if WORLDS[world].realtime.shaped:
            continue  # its sides follow the scenario's roster: tests/test_rt_multilateral.py
        sides = world_sides(world)
        # the peers are the roster's device names; exactly one side holds the operator
        assert set(sides) == {"master", "slave"}
        assert all(name == steps.name for name, steps in sides.items())
        assert [steps.holds_operator for steps in sides.values()].count(True) == 1
    with pytest.raises(ConfigError, match="no real-time form"):
        world_sides("grasp")
    assert WORLDS["fobs"].realtime is None


@pytest.mark.parametrize("preset", CHANNEL_PRESETS)
def test_channel_world_pair_reproduces_its_simulator_bit_for_bit(preset):
    # the emulated network uses the simulator's schedules (same seeds), a packet due at a
    # tick is used at that tick, and both sides run the simulator's kernels (network: position
    # control, network DOB, model-following compensation, force feedback, stiffness
    # adaptation; teleop: each scheme's master and slave law, waves, passivity observers and
    # controllers, actuation): with the soft start off, the two sides' trajectories ARE the
    # simulation
    seconds = min(4.0, bl.load_scenario(preset).sim.duration_s)
    cfg = h.config({"sim.duration_s": seconds}, {"realtime.soft_start_s": 0.0}, scenario=preset)
    p = _delayed_pair(cfg)
    r = h.record(p, seconds - cfg.period_s)
    traj = bl.simulate(cfg.scenario)
    n = r["x_s"].size
    for name in ("x_m", "x_s", "i_m", "i_s"):
        np.testing.assert_array_equal(r[name], traj[name][0][:n], err_msg=name)
    assert np.abs(r["x_s"]).max() > 0.002  # the slave moved


@pytest.mark.parametrize("burst_s, trips", [(0.08, False), (0.15, True)])
def test_a_loss_burst_trips_the_watchdog_only_if_longer_than_its_timeout(burst_s, trips):
    cfg = h.config(FREE, WATCHDOG_ONLY)  # watchdog 0.1 s
    p = h.pair(cfg)
    p.run_until(1.0)
    t0 = p.clock.t
    p.wire_m.outbox_hook = lambda data: [] if t0 <= p.clock.t < t0 + burst_s else [data]
    p.run_until(1.5)
    assert (p.slave.mode >= sd.SAFE_RAMP) == trips
    assert p.master.mode == sd.RUN or trips  # the master hears the slave throughout
    if trips:
        assert p.slave.entry_causes == sd.CAUSE_WATCHDOG
        assert cfg.realtime.watchdog_timeout_s < p.slave.t_safe - t0 <= burst_s


def test_an_overrun_skips_ahead_and_is_counted_never_caught_up():
    from bilateral.realtime.run import _loop

    cfg = h.config({**FREE, "sim.duration_s": 0.05}, {"realtime.safe_ramp_s": 0.02})
    p = h.pair(cfg)
    clock, T = p.clock, cfg.period_s
    seen = []

    class StallingWaiter:
        """Wakes exactly at each deadline, except once: 3.5 periods late (a stall)."""

        def wait(self, deadline):
            clock.t = max(clock.t, deadline)
            if len(seen) == 10:
                clock.t += 3.5 * T

    tick = p.master.tick

    def spy(k, now, late):
        seen.append((k, now, late))
        tick(k, now, late)

    p.master.tick = spy
    n = 200
    lateness, compute, work = np.zeros(n), np.zeros(n), np.zeros(n)
    ticks = _loop(p.master, StallingWaiter(), clock, p.start_s, T, {"shutdown": False, "estop": False},
                  lateness, compute, work)
    ks = np.array([s[0] for s in seen])
    assert ticks == len(seen) and p.master.overruns == 3
    # one jump of 4 ticks at the stall, every other step one tick: no burst of catch-up ticks
    steps = np.diff(ks)
    assert steps[9] == 4 and np.all(np.delete(steps, 9) == 1)
    wake = np.array([s[1] for s in seen])
    assert np.all(np.diff(wake) > 0.4 * T)  # never two ticks back to back
    # the tick run after the stall is half a period late against its own deadline, not 3.5
    assert seen[10][0] == 13 and abs(seen[10][2] - 0.5 * T) < 1e-9


def test_handshake_survives_a_lost_start_acknowledgement():
    cfg = h.config(FREE, {"realtime.handshake_timeout_s": 2.0})
    wire_m, wire_s = mock_pair()
    dropped = []

    def drop_first_start_ack(data):
        if data[5] == packets.START_ACK and not dropped:
            dropped.append(data)
            return []
        return [data]

    wire_s.outbox_hook = drop_first_start_ack
    clock = MonotonicClock()
    out = {}
    thread = threading.Thread(target=lambda: out.setdefault("slave", handshake.slave_handshake(
        wire_s, packets.Codec(h.KEY, "slave"), clock, cfg.digest(), cfg.period_s, cfg.realtime)))
    thread.start()
    m = handshake.master_handshake(wire_m, packets.Codec(h.KEY, "master"), clock, cfg.digest(),
                                   cfg.period_s, cfg.realtime)
    thread.join(5)
    assert dropped and out["slave"].session == m.session
