"""``bilateral rt`` master and slave as processes on loopback, on emulated hardware.

The Dynamixel emulators run in the test process on pseudo-terminals (wall clock: the plants
move in real time); the processes open them with the official SDK exactly as they would open
a U2D2. The CAN slave's MIT emulator runs inside the slave process (``emulate=1``). Judged by
the summaries, logs and the one line each process prints.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from hw_helpers import fast_thread_switching
from rt_helpers import config
from test_rt_loopback import COMMON, KEY_HEX, _free_port

import bilateral
from bilateral.hardware import dxl_protocol as dp
from bilateral.hardware.emulators.dynamixel_pty import DynamixelEmulator, velocity_lsb
from bilateral.hardware.emulators.plant import PlantAxis
from bilateral.hardware.spec import count_size, parse_device_spec
from bilateral.realtime.log import column, read_log
from bilateral.realtime.side import RUN

SRC = str(Path(bilateral.__file__).resolve().parents[1])
SECONDS = 1.5
CHANGES = {"environment.enabled": False, "sim.duration_s": SECONDS}
# The emulators answer from threads of this process; the processes run on a wall clock. A
# loaded 2-core CI machine stalls every process at once for over 100 ms now and then (seen on CI:
# 131 overruns in 332 ticks, then the slave's data stale). COMMON's stale-data margin and
# watchdog (0.5 s) are above such stalls; here a status packet is waited for 2 x 100 ms + its
# bytes and a CAN feedback frame 200 ms (a fault needs 3 such ticks in a row)
QUERY = "ids=1&axis_kind=linear&latency_timer_ms=100&max_speed=2"
# the silent-servo test: the servo's silence is named after 3 x 20.5 ms, well before the
# master's 0.5 s would call the slave's data stale
QUERY_SILENT = "ids=1&axis_kind=linear&latency_timer_ms=10&max_speed=2"
# the normal run's slave is a CAN MIT motor emulated inside the slave process (its own virtual
# bus)
CAN_SLAVE = ("can:slave?interface=virtual&emulate=1&ids=1&axis_kind=linear&p_max=0.5&t_max=12"
             "&max_speed=2&frame_timeout_ms=200")


def _emulator(role):
    cfg = config(CHANGES)
    _, params = parse_device_spec(f"dynamixel:pty?{QUERY}")
    size = count_size(params, cfg.scenario)
    return DynamixelEmulator({1: PlantAxis(cfg, role, "wall")}, size, params.current_unit_a,
                             velocity_lsb(params, size)).start()


def _launch(role, addr, out, key, port, query=QUERY, device=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    where = ["--listen", addr] if role == "slave" else ["--peer", addr]
    sets = [a for k, v in CHANGES.items() for a in ("--set", f"{k}={str(v).lower()}")]
    cmd = [sys.executable, "-m", "bilateral", "rt", role, "bilateral-free-contact", *where,
           "--key", str(key), "--out", str(out), *COMMON, *sets,
           "--device", device or f"dynamixel:{port}?{query}"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _run(tmp_path, fault=None, query=QUERY, slave_device=None):
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    addr = f"127.0.0.1:{_free_port()}"
    out = tmp_path / "run"
    with fast_thread_switching():
        emu_m, emu_s = _emulator("master"), _emulator("slave")
        try:
            if fault is not None:
                emu_s.at(*fault)
            slave = _launch("slave", addr, out, key, emu_s.port, query, slave_device)
            master = _launch("master", addr, out, key, emu_m.port, query)
            _, m_err = master.communicate(timeout=120)
            _, s_err = slave.communicate(timeout=120)
        finally:
            emu_m.close()
            emu_s.close()
    return master.returncode, slave.returncode, out, m_err, s_err, emu_m, emu_s


def _disturbed_by_load(out, m_err, s_err) -> str:
    """Why a run says nothing about the code (the loaded machine), or '' (then it is judged).

    The emulators answer from this process's threads: under load a ping at the start may get
    no status packet in time (exit 2), a stall of the machine skips ticks, and the bus time
    measured includes the emulator's wait for a core.
    """
    err = m_err + s_err
    if "ping" in err or "did not answer" in err:
        return "a setup ping got no answer in time"
    skip = 0
    for role in ("master", "slave"):
        if not (out / f"{role}.log").exists():
            return f"the {role} did not run"
        header, rec = read_log(out / f"{role}.log")
        k = column(header, rec, "k")
        skip = max(skip, int(np.max(np.diff(k), initial=1)) - 1)
    for role in ("master", "slave"):
        s = _summary(out, role) if (out / f"{role}.summary.json").exists() else None
        if s and s.get("device") and not s["device"]["bus_time"]["p50_us"] < 1e3:
            # (the stall is measured and said: a median above the period on an idle machine
            # would fail the second run too)
            return (f"the {role}'s median bus time was {s['device']['bus_time']['p50_us']:.0f} µs,"
                    f" with up to {skip} ticks skipped at once")
    return ""


def _run_robust(tmp_path, *args, **kw):
    """:func:`_run`, repeated once when the machine's load disturbed it (the reason is said)."""
    for attempt in (1, 2):
        where = tmp_path / f"attempt{attempt}"
        where.mkdir()
        result = _run(where, *args, **kw)
        why = _disturbed_by_load(result[2], result[3], result[4])
        if not why:
            return result
        print(f"attempt {attempt} disturbed by load: {why}")
    raise AssertionError(f"both runs disturbed by the machine's load: {why}")


def _summary(out, role):
    return json.loads((out / f"{role}.summary.json").read_text())


def _log_complete(out, role, s):
    header, rec = read_log(out / f"{role}.log")
    k = column(header, rec, "k")
    assert rec.shape[0] == s["ticks"] == s["log_records"]
    assert int(k[-1]) + 1 == rec.shape[0] + s["overruns"]
    return header, rec


def test_emulated_dynamixel_master_and_can_slave_run_to_the_end_and_track(tmp_path):
    rc_m, rc_s, out, m_err, s_err, emu_m, emu_s = _run_robust(tmp_path, slave_device=CAN_SLAVE)
    assert (rc_m, rc_s) == (0, 0), m_err + s_err
    xs = {}
    for role, kind in (("master", "dynamixel"), ("slave", "can")):
        s = _summary(out, role)
        assert set(s["entry_causes"]) <= {"shutdown", "peer_shutdown"}, s["entry_causes"]
        dev = s["device"]
        assert dev["kind"] == kind and dev["causes"] == [] and dev["torque_off_acknowledged"]
        # every tick's bus time was measured; the median is below the period (a 1 kHz loop ran)
        assert dev["bus_transactions"] >= s["ticks"]
        assert 0.0 < dev["bus_time"]["p50_us"] < 1e3
        bus = np.load(out / f"{role}.device.npz")["bus_s"]
        assert bus.shape[0] == dev["bus_transactions"] and np.all(bus > 0)
        header, rec = _log_complete(out, role, s)
        run = column(header, rec, "mode") == RUN
        xs[role] = dict(zip(column(header, rec, "k")[run].astype(int), column(header, rec, "x_enc")[run],
                            strict=True))
        assert f"device {kind} [1]: bus time" in (m_err if role == "master" else s_err)
    assert emu_m.servos[1].table[64] == 0  # torque off at the end, through the protocol
    # the hand moved the master by millimetres within 1.5 s and the slave followed it: at the
    # last tick both ran, the encoders agree within 0.5 mm, a sixth of the travel (measured:
    # 4-9 µm). This is the "it works" check of processes on a wall clock; the trajectory match
    # with a derived bound is test_hw_emulated.py's lockstep test)
    k_end = max(set(xs["master"]) & set(xs["slave"]))
    assert k_end > 0.9 * SECONDS / 1e-3
    assert max(abs(x) for x in xs["master"].values()) > 1e-3
    assert abs(xs["master"][k_end] - xs["slave"][k_end]) < 5e-4


def test_a_servo_that_stops_answering_mid_run_is_named_and_both_sides_stop(tmp_path):
    silent = (700, lambda e: setattr(e.servos[1], "silent", True))  # 0.7 s into the run
    rc_m, rc_s, out, m_err, s_err, emu_m, emu_s = _run_robust(tmp_path, silent, QUERY_SILENT)
    assert (rc_m, rc_s) == (4, 4), m_err + s_err
    s = _summary(out, "slave")
    assert s["entry_causes"] == ["device"], (s, _summary(out, "master"), s_err, m_err)
    assert s["device"]["causes"] == ["no_status"] and "servo 1" in s["device"]["fault"]
    assert s["device"]["torque_off_acknowledged"] is False  # said, not hidden
    line = [ln for ln in s_err.splitlines() if "ended" in ln]
    assert len(line) == 1 and "device: no_status" in line[0], s_err
    m = _summary(out, "master")
    assert "peer_safe" in m["entry_causes"] and m["device"]["torque_off_acknowledged"]
    assert emu_m.servos[1].table[64] == 0
    for role, summ in (("master", m), ("slave", s)):
        _log_complete(out, role, summ)


def test_kill_9_of_the_slave_lets_the_servos_bus_watchdog_cut_the_current(tmp_path):
    # the servo's own Bus Watchdog (address 98) is set at the start: when the killed process
    # stops writing, the servo stops itself (the emulator does as the e-manual says)
    import signal
    import time

    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    addr = f"127.0.0.1:{_free_port()}"
    out = tmp_path / "run"
    with fast_thread_switching():
        emu_m, emu_s = _emulator("master"), _emulator("slave")
        try:
            slave = _launch("slave", addr, out, key, emu_s.port)
            master = _launch("master", addr, out, key, emu_m.port)
            line = ""
            while "running" not in line:
                line = slave.stderr.readline()
                assert line, "slave ended before running"
            time.sleep(0.5)
            servo = emu_s.servos[1]
            plant = servo.plant
            # read while the slave runs: read after the kill, a loaded machine's late wait()
            # could find it already tripped (0xFF; seen with two test workers at load 11)
            armed = servo.table[dp.BUS_WATCHDOG]
            slave.send_signal(signal.SIGKILL)
            t_kill = time.monotonic()
            slave.wait(10)
            # (the slave's current may be below one 2.69 mA step: the trip itself is judged)
            while servo.table[dp.BUS_WATCHDOG] != 0xFF and time.monotonic() - t_kill < 5.0:
                time.sleep(0.005)
            cut_s = time.monotonic() - t_kill
            master.communicate(timeout=60)
        finally:
            emu_m.close()
            emu_s.close()
    # armed at the side's stall limit (COMMON: 0.5 s, 25 x 20 ms), then tripped: -1, goal 0
    assert armed == 25, armed
    assert servo.table[dp.BUS_WATCHDOG] == 0xFF, f"no trip {cut_s:.1f} s after kill -9"
    assert plant.current_a == 0.0 and servo.table[dp.GOAL_CURRENT:dp.GOAL_CURRENT + 2] == b"\0\0"
    # not before its time (the last write came before the kill, and the emulator polls every
    # 20 ms); how late is the machine's load (the emulator's thread is this process's), so the
    # upper bound is only the 5 s the loop above waits
    assert cut_s >= 0.5 - 0.02 - 1e-3, cut_s
