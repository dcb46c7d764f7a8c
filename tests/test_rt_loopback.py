"""Both processes on loopback: emulated 500 ms delay, injected faults, the master killed mid-run.

Each test runs ``bilateral rt slave`` and ``bilateral rt master`` as subprocesses
for a few seconds at 1 kHz (normal scheduling: CI has no root) and judges them by
their logs and summaries only.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import bilateral
from bilateral.controllers.teleop.params import SCHEMES
from bilateral.controllers.teleop.predictors import NAMES as PREDICTORS
from bilateral.realtime import packets as pk
from bilateral.realtime.log import column, read_log
from bilateral.realtime.side import SAFE, SAFE_RAMP
from bilateral.realtime.trajectory import logs_to_trajectory

KEY_HEX = "5a" * 32
SRC = str(Path(bilateral.__file__).resolve().parents[1])
# SCHED_FIFO where permitted (as root), else normal scheduling: other load on the machine is
# not to decide a test. A loaded 2-core CI machine stalls every process at once for over 100 ms
# now and then (seen on CI: the peer's data stale after a 0.1 s margin; reproduced with 150 ms
# FIFO-90 hogs on both cores, which failed four tests of this file). Such a stall is a fault the
# sides rightly name; these tests are of processes that run, so the stale-data margin and the
# watchdog (10 ms and 0.1 s by default) are 0.5 s here, above the stalls, and so is a side's own
# stall limit (realtime.stall_timeout_s, 0.1 s by default). test_rt_faults.py and the watchdog
# test below test staleness and the watchdog themselves, test_rt_faults_lockstep.py the stall
# The handshake waits 90 s, not 10: each side compiles (or loads) its loop before its own
# handshake clock starts, not before its peer's, and on a fresh compile cache of a loaded
# machine one side finished compiling over 10 s after the other had started waiting (seen with
# two test workers at load 11: "no master within 10 s" on both sides). A test of the timeout
# itself sets its own (a later --set wins).
COMMON = ["--set", "environment.enabled=false", "--set", "realtime.scheduling=auto",
          "--set", "realtime.log_fsync=false", "--set", "realtime.stale_margin_s=0.5",
          "--set", "realtime.watchdog_timeout_s=0.5", "--set", "realtime.stall_timeout_s=0.5",
          "--set", "realtime.handshake_timeout_s=90"]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sets(changes: dict) -> list[str]:
    out = []
    for k, v in changes.items():
        out += ["--set", f"{k}={v}"]
    return out


def _launch(role, addr, out, key, changes, scenario="bilateral-free-contact"):
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    where = ["--listen", addr] if role == "slave" else ["--peer", addr]
    cmd = [sys.executable, "-m", "bilateral", "rt", role, scenario, *where,
           "--key", str(key), "--out", str(out), *COMMON, *_sets(changes)]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _run_pair(tmp_path, changes, slave_addr=None, master_peer=None, kill_master_after_s=None,
              scenario="bilateral-free-contact"):
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    port = _free_port()
    slave_addr = slave_addr or f"127.0.0.1:{port}"
    out = tmp_path / "run"
    slave = _launch("slave", slave_addr, out, key, changes, scenario)
    master = _launch("master", master_peer or slave_addr, out, key, changes, scenario)
    if kill_master_after_s is not None:
        # wait for the loops to run (the master says so on stderr), then kill it without warning
        line = ""
        while "running" not in line:
            line = master.stderr.readline()
            assert line, "master ended before running"
        time.sleep(kill_master_after_s)
        master.send_signal(signal.SIGKILL)
    m_out, m_err = master.communicate(timeout=60)
    s_out, s_err = slave.communicate(timeout=60)
    return master.returncode, slave.returncode, out, m_err, s_err


def _summary(out, role):
    return json.loads((out / f"{role}.summary.json").read_text())


def _check_log_complete(out, role, summary):
    header, rec = read_log(out / f"{role}.log")
    k = column(header, rec, "k")
    assert rec.shape[0] == summary["ticks"] == summary["log_records"]
    assert np.all(np.diff(k) >= 1)  # one record per tick run, in order; skips are overruns
    # ticks 0..k_last were each run or skipped as an overrun (a late first tick included)
    assert int(k[-1]) + 1 == rec.shape[0] + summary["overruns"]
    return header, rec


def _longest_skip_s(out, period_s: float) -> float:
    """The longest run of ticks skipped at once by either process (a stall of the machine), s."""
    longest = 0
    for role in ("master", "slave"):
        header, rec = read_log(out / f"{role}.log")
        k = column(header, rec, "k")
        longest = max(longest, int(np.max(np.diff(k), initial=1)) - 1)
    return longest * period_s


# a held current of 20 ms barely moves the slow mismatch mode (3.2 rad/s): the checks of the
# 500 ms run below hold through shorter stalls (40 % of the ticks skipped singly: measured)
STALL_S = 0.02


def test_loopback_500_ms_delay_slave_tracks_and_log_is_complete(tmp_path):
    # the network world's position controller over 500 ms + U(0, 20 ms) both ways (thesis
    # §3.1.3, Fig 3.3): the master follows a 3 mm step, the slave follows the master
    changes = {"sim.duration_s": 2.0}
    # A stall of the whole machine (over 100 ms on CI now and then) holds a current for its
    # length and kicks the slow mode: the run is then not the scenario's, and the tracking
    # checks cannot hold (measured: one 150 ms stall moved the static ratio from 0.975 to
    # 0.51-1.34). Such a run, measured by its logs, is repeated once; two are a failure.
    for attempt in (1, 2):
        where = tmp_path / f"attempt{attempt}"
        where.mkdir()
        rc_m, rc_s, out, m_err, s_err = _run_pair(where, changes, scenario="delay-step")
        assert (rc_m, rc_s) == (0, 0), m_err + s_err
        stall_s = _longest_skip_s(out, bilateral.load_scenario("delay-step").sim.period_s)
        if stall_s <= STALL_S:
            break
    assert stall_s <= STALL_S, (f"the machine stalled both runs: {stall_s * 1e3:.0f} ms of "
                                "ticks skipped at once; the tracking checks need a run without")
    for role in ("master", "slave"):
        s = _summary(out, role)
        assert s["packets"]["rx_bad_mac"] == 0 and s["packets"]["rx_wrong_session"] == 0
        assert s["entry_causes"] in (["shutdown"], ["shutdown", "peer_shutdown"])
        # an order-preserving channel never delivers a packet late; its jitter bunches them
        assert s["packets"]["rx_late"] == 0 and s["packets"]["rx_superseded"] > 0
        _check_log_complete(out, role, s)
    traj, _ = logs_to_trajectory(out)
    age = traj["data_age_s"][0]
    used = np.isfinite(age)
    # the slave's data is 500-520 ms old (plus scheduling lateness on a loaded machine)
    assert 0.5 - 1e-3 <= np.median(age[used]) <= 0.52 + 5e-3
    # the slave tracks: it settles where the structure says, x_s / x_m = K_Pc / (K_Pc + K_P)
    # = 0.975. Where no tick was skipped the band excludes 1, the ratio of a loop without
    # the convergence term K_P: half the distance to it (the simulation of the same run
    # settles within 1e-4 of 0.975). A skipped tick holds a current for two periods and
    # kicks the slow mismatch mode (3.2 rad/s), so on a loaded machine that skips ticks
    # the run has not settled by 2 s (measured: 1.006 with 40 % of the ticks skipped);
    # then only the old 4 % band (e^-3.2 of the transient) is asserted, which cannot tell
    # 0.975 from 1, and the tracking error below is the check.
    sc = bilateral.load_scenario("delay-step").with_changes({"sim.duration_s": 2.0})
    # the run proper: the shutdown ramp after 2 s (master unpowered, slave holding) is not
    # part of the scenario
    run = traj.t <= 2.0 - 1e-3
    traj = bilateral.Trajectory(traj.t[run], {k: v[:, run] for k, v in traj.signals.items()},
                                traj.scenario_toml)
    got = sc.spec.entry("metrics")(traj, [sc])
    design = sc.controller.static_position_ratio()
    skipped = sum(_summary(out, role)["overruns"] for role in ("master", "slave"))
    band = 0.5 * (1.0 - design) if skipped == 0 else 0.04
    assert abs(got["static_position_ratio"][0] - design) < band
    # and, where neither process skipped a tick, the processes reproduce the simulation of
    # the same scenario (same kernels, same delay schedule) up to packets used a tick late by
    # a late wake-up: each tick of difference shifts the slave by at most v_max T. (A skipped
    # tick holds a current for two periods mid-step, which the simulation knows nothing of.)
    sim = bilateral.simulate(sc)
    if skipped == 0:
        x_s_sim = np.interp(traj.t, sim.t, sim["x_s"][0])
        v_max = np.abs(sim["v_s"][0]).max()
        assert np.max(np.abs(traj["x_s"][0] - x_s_sim)) <= 3 * sc.sim.period_s * v_max
    else:
        # The bound comes from the ticks this run actually skipped (seen on CI with a few
        # skipped: 281 µm against twice the simulation's 91 µm). Derivation, in the model of
        # the skip-free branch above (a packet used a tick late shifts a side by at most
        # v_max T; up to 3 such ticks on an unskipped run):
        #  - a skipped tick holds the last current for two periods: that side's plant gets
        #    the command of tick k one period late, i.e. one more tick of shift, at most
        #    v_max T off the simulated path; its peer, whose data then arrive a tick late,
        #    is shifted the same way. The slow mode (3.2 rad/s) keeps such a shift, it does
        #    not grow it, for the rest of the 2 s run, so the shifts add up:
        #    |x - x_sim| <= (3 + skipped) T v_max on each side.
        #  - the tracking error e = x_s(t) - x_m(t - D_f) is linear in both positions, so
        #    |e - e_sim| <= (3 + skipped) T (v_m,max + v_s,max), and by the triangle
        #    inequality of the RMS norm rms(e) <= rms(e_sim) + max|e - e_sim|.
        # (skipped sums both sides' overruns: each side's skipped tick counts once.)
        want = sc.spec.entry("metrics")(sim.select(0), [sc])
        v_sum = np.abs(sim["v_m"][0]).max() + np.abs(sim["v_s"][0]).max()
        bound = want["tracking_error_rms_m"][0] + (3 + skipped) * sc.sim.period_s * v_sum
        assert got["tracking_error_rms_m"][0] <= bound, (got["tracking_error_rms_m"][0], bound,
                                                         skipped)


def _ticks_skipped(out, n_ticks: int) -> np.ndarray:
    """The ticks ``0 .. n_ticks - 1`` that either process skipped (an overrun)."""
    ran = np.ones(n_ticks, dtype=bool)
    for role in ("master", "slave"):
        header, rec = read_log(out / f"{role}.log")
        ran &= np.isin(np.arange(n_ticks), column(header, rec, "k").astype(np.int64))
    return np.nonzero(~ran)[0]


# the field's schemes, each with its preset (the predictors have none: compare-predictors)
@pytest.mark.parametrize("scheme", [s for s in SCHEMES if s not in PREDICTORS])
def test_loopback_teleop_scheme_tracks_like_its_simulation(tmp_path, scheme):
    # each of the field's five schemes as two processes over its preset's channels, 50 ms +
    # U(0, 10 ms) each way, emulated with the simulator's own delay draws: the hand moves the
    # master 9 mm out and back in free motion (COMMON: no wall; the lockstep test of
    # test_rt_side.py covers the presets with their wall, bit for bit)
    name = f"teleop-{scheme}"
    changes = {"sim.duration_s": 1.5}
    rc_m, rc_s, out, m_err, s_err = _run_pair(tmp_path, changes, scenario=name)
    assert (rc_m, rc_s) == (0, 0), m_err + s_err
    for role in ("master", "slave"):
        s = _summary(out, role)
        assert s["packets"]["rx_bad_mac"] == 0 and s["packets"]["rx_wrong_session"] == 0
        assert s["entry_causes"] in (["shutdown"], ["shutdown", "peer_shutdown"])
        _check_log_complete(out, role, s)
    sc = bilateral.load_scenario(name).with_changes({**changes, "environment.enabled": False})
    sim = bilateral.simulate(sc)
    # on the simulation's grid of ticks 0, 1, ...: a first tick run late is skipped as an
    # overrun (seen on CI: the master's log began at tick 1), and the default grid, the ticks
    # both logs cover, would then start a tick after the simulation's
    traj, _ = logs_to_trajectory(out, sim.t.size)
    # the world's own signals of both sides are in the trajectory, as its simulator names them
    for world_signal in ("f_m_cmd", "f_s_cmd", "x_s_rx", "x_m_rx", "wave_v_s", "po_slave_j",
                         "age_meas"):
        assert world_signal in traj.names, world_signal
    period = sc.sim.period_s
    run = traj.t <= sc.sim.duration_s - period / 2  # the shutdown ramp is not the scenario's
    n = int(run.sum())
    np.testing.assert_allclose(traj.t[:n], sim.t[:n])
    # everything a side does is keyed on the tick index (the plant's advance, the channel's
    # delivery plan, the intent), not on the time it woke: a late tick is the same tick. A run
    # differs from the simulation only where a tick was skipped, or where a packet arrived on
    # the wire after the tick the plan gives it (then it is used on arrival), once the loop
    # moves; both are counted from the logs
    moving = np.zeros(n, dtype=bool)
    for name_ in ("x_m", "x_s", "i_m", "i_s"):
        moving |= sim[name_][0][:n] != sim[name_][0][0]
    k_move = int(np.argmax(moving)) - 1
    skipped = int(np.sum(_ticks_skipped(out, n) >= k_move))
    extra_delay_s, off_plan = 0.0, 0
    for role, age in (("master", "age_meas"), ("slave", "age_ctrl")):
        header, rec = read_log(out / f"{role}.log")
        k = column(header, rec, "k").astype(np.int64)
        use = (k >= k_move) & (k < n)
        k = k[use]
        planned = np.where(np.isfinite(sim[age][0][k]), k - np.round(sim[age][0][k] / period), -1)
        behind = planned - column(header, rec, "remote_seq")[use]
        off_plan += int(np.sum(behind != 0))
        extra_delay_s = max(extra_delay_s, float(np.max(behind, initial=0)) * period)
    if skipped == 0 and off_plan == 0:
        for name_ in ("x_m", "x_s", "i_m", "i_s"):
            np.testing.assert_array_equal(traj[name_][0][:n], sim[name_][0][:n], err_msg=name_)
    else:
        # a skipped tick holds both currents a period longer, a packet behind its plan is
        # older by that much: the tracking error may grow by the motion over that time
        cut = bilateral.Trajectory(traj.t[:n], {k: v[:, :n] for k, v in traj.signals.items()},
                                   traj.scenario_toml)
        got = sc.spec.entry("metrics")(cut, [sc])["tracking_error_rms_m"][0]
        want = sc.spec.entry("metrics")(sim, [sc])["tracking_error_rms_m"][0]
        v_max = np.abs(sim["v_m"][0]).max()
        allowance = v_max * (skipped * period + extra_delay_s)
        assert got <= 2 * want + allowance, (got, want, skipped, off_plan, extra_delay_s)
    assert np.abs(traj["x_s"][0][:n]).max() > 0.005  # the slave followed the hand out


class FaultProxy(threading.Thread):
    """A UDP relay between master and slave that injects faults into the master → slave stream.

    The faults follow the count of the master's DATA packets (one per tick it ran: 100 are
    100 ms at 1 kHz), not the relay's clock, so that a stall of the machine, which stops the
    packets, cannot skip a fault; they start after ``faults_after`` packets.
    """

    def __init__(self, slave_addr, key: bytes, faults_after=800):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.slave = slave_addr
        self.master = None
        self.key = key
        self.faults_after = faults_after
        self.stop = False
        self.injected = {"garbage": 0, "truncated": 0, "bad_version": 0, "bad_mac": 0,
                         "wrong_session": 0, "duplicated": 0, "replayed": 0, "reordered": 0,
                         "dropped": 0}
        self.captured: list[bytes] = []

    @property
    def address(self):
        return f"127.0.0.1:{self.sock.getsockname()[1]}"

    def run(self):
        held, n_held = None, 0
        n_data = 0
        while not self.stop:
            try:
                data, sender = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            if sender == self.slave:
                if self.master is not None:
                    self.sock.sendto(data, self.master)
                continue
            self.master = sender
            is_data = len(data) == pk.PACKET_SIZE and data[5] == pk.DATA
            if not is_data:
                self.sock.sendto(data, self.slave)
                continue
            n_data += 1
            if n_data <= self.faults_after:
                if n_data % 50 == 0:
                    self.captured.append(data)
                self.sock.sendto(data, self.slave)
                continue
            n = n_data - self.faults_after - 1
            phase = n // 100  # a new fault every 100 packets
            if phase == 0:  # a loss burst of 60 packets (60 ms; below the 0.5 s watchdog)
                if n < 60:
                    self.injected["dropped"] += 1
                    continue
            elif phase == 1:  # every packet twice
                self.sock.sendto(data, self.slave)
                self.injected["duplicated"] += 1
            elif phase == 2:  # reorder: hold one packet back behind the next ten
                if held is None:
                    held, n_held = data, 0
                    continue
                n_held += 1
                if n_held == 10:
                    self.sock.sendto(data, self.slave)
                    data, held = held, None
                    self.injected["reordered"] += 1
            elif phase == 3 and n_data % 5 == 0:  # garbage of every kind
                self._attack(data)
            elif phase == 4 and self.captured:  # replay captured packets
                self.sock.sendto(self.captured.pop(), self.slave)
                self.injected["replayed"] += 1
            self.sock.sendto(data, self.slave)

    def _attack(self, data: bytes):
        send = lambda d: self.sock.sendto(d, self.slave)  # noqa: E731
        send(os.urandom(pk.PACKET_SIZE))
        self.injected["garbage"] += 1
        send(data[:40])
        self.injected["truncated"] += 1
        v = bytearray(data)
        v[4] = pk.VERSION + 1
        send(bytes(v))
        self.injected["bad_version"] += 1
        f = bytearray(data)
        f[30] ^= 0xFF  # tampered timestamp
        send(bytes(f))
        self.injected["bad_mac"] += 1
        wrong = bytearray(pk.PACKET_SIZE)
        pk.Codec(b"W" * 32, "master").encode_values(wrong, pk.DATA, 0, 1, 10**6, 0.0, 0.0, (0.0,) * 6)
        send(bytes(wrong))
        self.injected["bad_mac"] += 1
        # a correctly signed packet of another session (an earlier run)
        other = bytearray(pk.PACKET_SIZE)
        kind, flags, session, seq, t_send, t_echo = pk.header(data)
        pk.Codec(self.key, "master").encode_values(other, pk.DATA, 0, session ^ 1, seq + 1, t_send, t_echo,
                                         (1.0,) * 6)
        send(bytes(other))
        self.injected["wrong_session"] += 1


def test_loopback_fault_injection_drops_and_counts_everything(tmp_path):
    port = _free_port()
    slave_addr = ("127.0.0.1", port)
    proxy = FaultProxy(slave_addr, bytes.fromhex(KEY_HEX))
    proxy.start()
    # the 60 ms loss burst is not to stop the run: below COMMON's 0.5 s watchdog and margin
    # even with a stall of the machine on top
    changes = {"sim.duration_s": 2.0, "realtime.operator_source": "script",
               "controller.force_gain": 0.0}
    try:
        rc_m, rc_s, out, m_err, s_err = _run_pair(tmp_path, changes, slave_addr=f"127.0.0.1:{port}",
                                                  master_peer=proxy.address)
    finally:
        proxy.stop = True
        proxy.join(2)
    assert (rc_m, rc_s) == (0, 0), m_err + s_err
    inj = proxy.injected
    assert all(inj[k] > 0 for k in inj), inj
    p = _summary(out, "slave")["packets"]
    assert p["rx_garbage"] + p["rx_truncated"] + p["rx_bad_version"] >= 1
    # each kind of bad datagram is recognised as what it is (random bytes are garbage
    # unless they happen to start with the magic)
    assert p["rx_truncated"] == inj["truncated"]
    assert p["rx_bad_version"] == inj["bad_version"]
    assert p["rx_bad_mac"] == inj["bad_mac"]
    assert p["rx_garbage"] == inj["garbage"]
    assert p["rx_wrong_session"] == inj["wrong_session"]
    # duplicates and replays are recognised by sequence number (a replay more than
    # sequence_window packets or max_packet_age_s old falls outside the window instead);
    # a packet held back behind ten newer ones is late (unless the slave stalled for ten
    # ticks and got them all at once: then it is superseded)
    assert p["rx_repeated"] + p["rx_outside_window"] == inj["duplicated"] + inj["replayed"]
    assert p["rx_repeated"] >= inj["duplicated"]
    assert 0.8 * inj["reordered"] <= p["rx_late"] <= inj["reordered"]
    header, rec = _check_log_complete(out, "slave", _summary(out, "slave"))
    # the slave ran through it all: never safe before the end of the run
    t = column(header, rec, "t")
    mode = column(header, rec, "mode")
    assert np.all(mode[t < 2.0 - 0.01] < SAFE_RAMP)


def test_master_killed_slave_goes_safe_within_the_watchdog_time(tmp_path):
    timeout = 0.2
    # the watchdog's test: stale_data (one period + margin) must not name it first
    changes = {"sim.duration_s": 6.0, "realtime.watchdog_timeout_s": timeout,
               "realtime.operator_source": "script", "realtime.stale_margin_s": 0.5}
    rc_m, rc_s, out, _m_err, s_err = _run_pair(tmp_path, changes, kill_master_after_s=1.0)
    assert rc_m == -signal.SIGKILL
    assert rc_s == 4, s_err  # stopped in the safe state, not a normal end
    s = _summary(out, "slave")
    assert s["entry_causes"] == ["watchdog"]
    header, rec = _check_log_complete(out, "slave", s)
    t = column(header, rec, "t")
    mode = column(header, rec, "mode")
    seq = column(header, rec, "remote_seq")
    lateness = column(header, rec, "lateness_s")
    j_safe = int(np.argmax(mode >= SAFE_RAMP))
    j_last_new = int(np.flatnonzero(np.diff(seq) > 0)[-1]) + 1
    # the watchdog fired on the first tick run after `timeout` of silence (t is each tick's
    # wake-up time, the clock the watchdog reads): not one tick earlier, not one tick later
    assert t[j_safe - 1] - t[j_last_new] <= timeout + 1e-9 < t[j_safe] - t[j_last_new]
    print(f"DETECT master killed, slave: safe {(t[j_safe] - t[j_last_new]) * 1e3:.1f} ms after "
          "the last new data (watchdog)")
    # and the tick after the previous one, unless the loop skipped ticks in between
    assert t[j_safe] - t[j_safe - 1] <= 1e-3 + lateness[j_safe] + 1e-9 or int(
        column(header, rec, "k")[j_safe] - column(header, rec, "k")[j_safe - 1]) > 1
    assert mode[-1] == SAFE and column(header, rec, "i_cmd")[-1] == 0.0
    # the ramp to zero took safe_ramp_s = 0.2 s, to the first tick after it
    assert t[-2] - t[j_safe] < 0.2 <= t[-1] - t[j_safe] + 1e-9
    # the killed master's log is intact up to its last fraction of a second
    mh, mrec = read_log(out / "master.log")
    mk = column(mh, mrec, "k")
    assert np.all(np.diff(mk) >= 1)
    assert mk[-1] >= seq.max() - 2 * 100 - 50  # at most ~two 100 ms blocks lost


def _start_pair(tmp_path, changes_m, changes_s=None):
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    addr = f"127.0.0.1:{_free_port()}"
    out = tmp_path / "run"
    slave = _launch("slave", addr, out, key, changes_s if changes_s is not None else changes_m)
    master = _launch("master", addr, out, key, changes_m)
    return master, slave, out


def _wait_running(proc):
    line = ""
    while "running" not in line:
        line = proc.stderr.readline()
        assert line, "ended before running"


@pytest.mark.parametrize("sig, target", [(signal.SIGTERM, "master"), (signal.SIGINT, "slave"),
                                         (signal.SIGUSR1, "slave")])
def test_sigterm_shuts_down_cleanly_and_sigusr1_is_an_estop(tmp_path, sig, target):
    master, slave, out = _start_pair(tmp_path, {"sim.duration_s": 8.0})
    proc = master if target == "master" else slave
    _wait_running(proc)
    time.sleep(0.5)
    proc.send_signal(sig)
    master.communicate(timeout=30)
    slave.communicate(timeout=30)
    sm, ss = _summary(out, "master"), _summary(out, "slave")
    for s, role in ((sm, "master"), (ss, "slave")):
        header, rec = _check_log_complete(out, role, s)
        # ended in the safe state with the device at zero current, well before the 8 s run end
        assert column(header, rec, "mode")[-1] == SAFE
        assert column(header, rec, "i_cmd")[-1] == 0.0
        assert column(header, rec, "t")[-1] < 4.0
    if sig in (signal.SIGTERM, signal.SIGINT):
        # a requested stop: the side asked ramps down and says goodbye, the other follows
        assert (master.returncode, slave.returncode) == (0, 0)
        asked, other = (sm, ss) if target == "master" else (ss, sm)
        assert asked["entry_causes"] == ["shutdown"]
        assert other["entry_causes"] == ["peer_shutdown"]
    else:
        assert (master.returncode, slave.returncode) == (4, 4)
        assert ss["entry_causes"] == ["estop_local"]
        assert "estop_remote" in sm["entry_causes"]


def test_processes_refuse_a_different_configuration(tmp_path):
    # the slave refuses the master, and goes on waiting for the right one until its timeout
    hs = {"sim.duration_s": 2.0, "realtime.handshake_timeout_s": 2.0}
    master, slave, out = _start_pair(tmp_path, hs, {**hs, "controller.force_gain": 0.5})
    _, m_err = master.communicate(timeout=30)
    _, s_err = slave.communicate(timeout=30)
    assert (master.returncode, slave.returncode) == (2, 2)
    for err in (m_err, s_err):
        assert "the peer runs another configuration" in err
    assert not (out / "slave.log").exists()
