"""The fault suite: both processes on loopback behind a relay that attacks them.

Reflection, an 80 ms outage that recovers, a delay ramp, a 600 ms outage, a replayed
handshake and kill -9 of the slave; each asserts the cause named, the exit codes and a
complete, readable log. (Garbage, duplicates, reorders and replayed DATA, kill -9 of
the master, SIGTERM, SIGINT and SIGUSR1 are in ``test_rt_loopback.py``.) Times are
judged from the logs, on the clock the processes read, not from the test's wall clock.
"""

from __future__ import annotations

import heapq
import os
import signal
import socket
import threading
import time

import numpy as np
import pytest
from test_rt_loopback import (
    COMMON,
    KEY_HEX,
    STALL_S,
    _check_log_complete,
    _free_port,
    _launch,
    _longest_skip_s,
    _summary,
    _wait_running,
)

import bilateral as bl
from bilateral.realtime import packets as pk
from bilateral.realtime.log import column
from bilateral.realtime.side import SAFE_RAMP

# the watchdog (0.35 s) lies between the two outages (80 ms, 600 ms), far enough from both
# that a stall of a loaded CI machine (over 100 ms now and then) does not move an outage
# across it; stale data (one period + 0.5 s) does not name them first
#
# Each side compiles before its handshake clock starts, but on a fresh compile cache of a loaded
# machine one side may finish compiling long after the other: the handshake waits for both
# (60 s, not 10 s: seen on CI, the slave gave up while the master still compiled)
SUITE = {"realtime.operator_source": "script", "realtime.watchdog_timeout_s": 0.35,
         "realtime.stale_margin_s": 0.5, "realtime.handshake_timeout_s": 60.0}
PERIOD_S = bl.load_scenario("bilateral-free-contact").sim.period_s  # these runs' scenario
SUITE_TOLERANCE_S = 0.05  # realtime.clock_tolerance_s (its default)


@pytest.fixture(scope="module", autouse=True)
def _both_sides_compiled():
    """Compile both sides' loops into the shared cache before any side is started.

    A side compiles before its own handshake clock starts, but not before its peer's: on a
    fresh compile cache of a loaded machine the master compiled for over 10 s after the slave
    had started waiting ("no master within 10 s"; the reflection test, run on its own, 3 of
    3). Compiled here first, in this process (the cache on disk is the processes' own,
    ``NUMBA_CACHE_DIR``), both sides only load the compiled loops and reach their handshake
    together, whatever ran before.
    """
    from bilateral.cli_args import parse_set
    from bilateral.realtime.command import build_config
    from bilateral.realtime.run import warm_up

    changes = parse_set(COMMON[1::2])
    changes.update(SUITE)
    cfg = build_config("bilateral-free-contact", changes, None)
    for role in ("master", "slave"):
        warm_up(cfg, role)


class Relay(threading.Thread):
    """A UDP relay between master and slave: ``policy(t, from_master) -> [(delay_s, 'on'|'back')]``.

    ``t`` is the time since the master's first DATA packet; the policy decides for
    DATA packets only (the handshake and control packets pass). ``'back'`` returns
    a packet to its sender (reflection).
    """

    def __init__(self, slave_addr, policy) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.slave = slave_addr
        self.master = None
        self.policy = policy
        self.t0 = None
        self.stop = False
        self._heap: list = []
        self._n = 0

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.sock.getsockname()[1]}"

    def run(self) -> None:
        try:  # the relay must not be the slowest thing on a loaded machine
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(70))
        except (OSError, AttributeError):
            pass
        while not self.stop:
            self.sock.settimeout(0.0005 if self._heap else 0.02)
            try:
                data, sender = self.sock.recvfrom(2048)
            except TimeoutError:
                data = None
            now = time.monotonic()
            if data is not None:
                self._route(data, sender, now)
            while self._heap and self._heap[0][0] <= now:
                _, _, payload, dest = heapq.heappop(self._heap)
                self.sock.sendto(payload, dest)

    def _route(self, data, sender, now) -> None:
        from_master = sender != self.slave
        if from_master:
            self.master = sender
        forward = self.slave if from_master else self.master
        is_data = len(data) == pk.PACKET_SIZE and data[5] == pk.DATA
        if is_data and from_master and self.t0 is None:
            self.t0 = now
        routes = [(0.0, "on")]
        if is_data and self.t0 is not None:
            routes = self.policy(now - self.t0, from_master)
        for delay, where in routes:
            dest = forward if where == "on" else sender
            if dest is None:
                continue
            if delay <= 0.0:
                self.sock.sendto(data, dest)
            else:
                self._n += 1
                heapq.heappush(self._heap, (now + delay, self._n, data, dest))


def _run_relayed(tmp_path, policy, changes, kill=None):
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    port = _free_port()
    relay = Relay(("127.0.0.1", port), policy)
    relay.start()
    out = tmp_path / "run"
    try:
        slave = _launch("slave", f"127.0.0.1:{port}", out, key, changes)
        master = _launch("master", relay.address, out, key, changes)
        if kill is not None:
            victim = master if kill == "master" else slave
            _wait_running(victim)
            time.sleep(1.0)
            victim.send_signal(signal.SIGKILL)
        _, m_err = master.communicate(timeout=60)
        _, s_err = slave.communicate(timeout=60)
    finally:
        relay.stop = True
        relay.join(2)
    return master.returncode, slave.returncode, out, m_err + s_err


def _report(what, header, rec, j):
    """Print the detection as the log has it (``pytest -s``: docs/realtime.md's fault table)."""
    t = column(header, rec, "t")
    print(f"DETECT {what}: safe at t = {t[j]:.4f} s, {column(header, rec, 'gap_s')[j] * 1e3:.1f} ms "
          f"after the last new data, data age {column(header, rec, 'remote_age_s')[j] * 1e3:.1f} ms, "
          f"causes {int(column(header, rec, 'causes')[j])}")


def _safe_entry(header, rec):
    """Index of the record where the safe state was entered."""
    mode = column(header, rec, "mode")
    assert np.any(mode >= SAFE_RAMP)
    return int(np.argmax(mode >= SAFE_RAMP))


def test_reflection_makes_both_sides_go_safe_naming_the_cause(tmp_path):
    # from 1 s on, every DATA packet goes back to the side that sent it
    policy = lambda t, _m: [(0.0, "back" if t >= 1.0 else "on")]  # noqa: E731
    rc_m, rc_s, out, err = _run_relayed(tmp_path, policy, {**SUITE, "sim.duration_s": 3.0})
    assert (rc_m, rc_s) == (4, 4), err
    watchdog = SUITE["realtime.watchdog_timeout_s"]
    for role in ("master", "slave"):
        s = _summary(out, role)
        assert s["entry_causes"] == ["reflected"], (role, s["entry_causes"])
        header, rec = _check_log_complete(out, role, s)
        j = _safe_entry(header, rec)
        reflected = column(header, rec, "rx_reflected")
        # named on the tick the first reflected packet was drained, within the watchdog time
        assert reflected[j] > 0 and reflected[j - 1] == 0
        assert column(header, rec, "gap_s")[j] <= watchdog
        assert s["packets"]["rx_reflected"] > 0
        _report(f"reflection, {role}", header, rec, j)


def test_an_80_ms_outage_is_recorded_and_a_delay_ramp_is_stale_data(tmp_path):
    # master -> slave: nothing for 80 ms at 1 s (recovers: below the 0.35 s watchdog),
    # then from 2 s on a delay growing by 1 s per second (every packet still new)
    def policy(t, from_master):
        if not from_master:
            return [(0.0, "on")]
        if 1.0 <= t < 1.08:
            return []
        return [(max(0.0, t - 2.0), "on")]

    # a stall of the whole machine during the outage lengthens it as the slave sees it
    # (measured under 150 ms hogs: 146 ms): such a run, measured by its logs, is repeated once
    for attempt in (1, 2):
        where = tmp_path / f"attempt{attempt}"
        where.mkdir()
        rc_m, rc_s, out, err = _run_relayed(where, policy, {**SUITE, "sim.duration_s": 4.0})
        stall_s = _longest_skip_s(out, PERIOD_S)
        if stall_s <= STALL_S:
            break
    assert stall_s <= STALL_S, (f"the machine stalled both runs: {stall_s * 1e3:.0f} ms of "
                                "ticks skipped at once; the outage's length needs a run without")
    assert (rc_m, rc_s) == (4, 4), err
    s = _summary(out, "slave")
    assert s["entry_causes"] == ["stale_data"], s["entry_causes"]
    assert _summary(out, "master")["entry_causes"] == ["peer_safe"]
    header, rec = _check_log_complete(out, "slave", s)
    _check_log_complete(out, "master", _summary(out, "master"))
    # the outage: recovered, in the summary and in the log
    # (the relay's clock starts at the master's first packet, tick 0: the outage began at
    # about 1 s of run time; a stall of the loaded machine elsewhere may add others). The
    # slave sees the gap between the ticks that read the last packet before and the first
    # after: 80 ms give or take a period at each end (seen on CI: 79.99 ms), so 2 ms less
    long = [o for o in s["outages"]
            if o["length_s"] >= 0.08 - 0.002 and 0.9 <= o["start_s"] <= 1.1]
    assert len(long) == 1 and long[0]["recovered"], s["outages"]
    assert long[0]["length_s"] < 0.08 + 0.05 and long[0]["missed"] >= 70
    # the log's gap (time since the last new data, at each tick) grew to the outage, less
    # the tick on which the next data came
    gap = column(header, rec, "gap_s")
    assert 0.08 - 0.002 <= np.nanmax(gap[column(header, rec, "t") < 2.0]) < SUITE[
        "realtime.watchdog_timeout_s"]
    assert column(header, rec, "outages")[-1] == s["outages_total"]
    # stale data: named on the first tick its age exceeded the derived threshold
    j = _safe_entry(header, rec)
    age = column(header, rec, "remote_age_s")
    assert age[j] > s["stale_after_s"] >= age[j - 1]
    assert s["stale_after_s"] == 0.001 + SUITE["realtime.stale_margin_s"]
    _report("delay ramp, slave", header, rec, j)
    print(f"DETECT 80 ms outage, slave: recorded {long[0]['length_s'] * 1e3:.1f} ms, "
          f"{long[0]['missed']} missed, recovered")


def test_a_600_ms_outage_trips_the_watchdog_and_is_recorded_unrecovered(tmp_path):
    policy = lambda t, m: [] if m and 1.0 <= t < 1.6 else [(0.0, "on")]  # noqa: E731
    rc_m, rc_s, out, err = _run_relayed(tmp_path, policy, {**SUITE, "sim.duration_s": 3.0})
    assert (rc_m, rc_s) == (4, 4), err
    s = _summary(out, "slave")
    assert s["entry_causes"] == ["watchdog"], s["entry_causes"]
    assert _summary(out, "master")["entry_causes"] == ["peer_safe"]
    header, rec = _check_log_complete(out, "slave", s)
    _check_log_complete(out, "master", _summary(out, "master"))
    j = _safe_entry(header, rec)
    gap = column(header, rec, "gap_s")
    timeout = SUITE["realtime.watchdog_timeout_s"]
    assert gap[j] > timeout >= gap[j - 1]
    last = s["outages"][-1]
    assert not last["recovered"] and last["length_s"] > timeout
    _report("600 ms outage, slave", header, rec, j)


def _record_a_handshake(changes) -> list[bytes]:
    """An authentic handshake of the same configuration (an earlier run), as sent by its master."""
    from bilateral.cli_args import parse_set
    from bilateral.realtime import handshake
    from bilateral.realtime.command import build_config
    from bilateral.realtime.timing import MonotonicClock
    from bilateral.realtime.transport import UdpTransport

    sets = [v for k, v in zip(COMMON[::2], COMMON[1::2], strict=True)] + [
        f"{k}={v}" for k, v in changes.items()]
    cfg = build_config("bilateral-free-contact", parse_set(sets), None)
    key = bytes.fromhex(KEY_HEX)
    s_end = UdpTransport(("127.0.0.1", 0))
    m_end = UdpTransport(("127.0.0.1", 0), s_end.address)
    sent = []
    send = m_end.send
    m_end.send = lambda data: (sent.append(bytes(data)), send(data))
    args = (MonotonicClock(), cfg.digest(), cfg.period_s, cfg.realtime)
    thread = threading.Thread(target=handshake.slave_handshake,
                              args=(s_end, pk.Codec(key, "slave"), *args))
    thread.start()
    handshake.master_handshake(m_end, pk.Codec(key, "master"), *args)
    thread.join(5)
    s_end.close()
    m_end.close()
    return sent


def test_a_replayed_handshake_is_ignored_by_the_waiting_slave(tmp_path):
    changes = {**SUITE, "sim.duration_s": 1.0}
    recorded = _record_a_handshake(changes)
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    port = _free_port()
    out = tmp_path / "run"
    slave = _launch("slave", f"127.0.0.1:{port}", out, key, changes)
    line = ""
    while "handshake" not in line:
        line = slave.stderr.readline()
        assert line, "slave ended before its handshake"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
        for data in recorded:
            attacker.sendto(data, ("127.0.0.1", port))
    time.sleep(0.2)
    master = _launch("master", f"127.0.0.1:{port}", out, key, changes)
    _, m_err = master.communicate(timeout=60)
    _, s_err = slave.communicate(timeout=60)
    assert (master.returncode, slave.returncode) == (0, 0), m_err + s_err
    s = _summary(out, "slave")
    assert s["entry_causes"] in (["shutdown"], ["shutdown", "peer_shutdown"])
    ignored = s["handshake_ignored"]
    assert ignored["hello_stale"] >= 7 and ignored["start_rejected"] >= 1, ignored
    assert "ignored while waiting for the peer" in s_err
    for role in ("master", "slave"):
        _check_log_complete(out, role, _summary(out, role))


def test_slave_killed_master_names_stale_data_within_milliseconds(tmp_path):
    # the watchdog (0.5 s) would take long; the data's age names it one margin after
    changes = {"realtime.operator_source": "script", "realtime.watchdog_timeout_s": 0.5,
               "realtime.stale_margin_s": 0.1, "sim.duration_s": 6.0}
    rc_m, rc_s, out, err = _run_relayed(tmp_path, lambda t, m: [(0.0, "on")], changes,
                                        kill="slave")
    assert rc_s == -signal.SIGKILL
    assert rc_m == 4, err
    s = _summary(out, "master")
    assert s["entry_causes"] == ["stale_data"], s["entry_causes"]
    header, rec = _check_log_complete(out, "master", s)
    j = _safe_entry(header, rec)
    age = column(header, rec, "remote_age_s")
    assert age[j] > s["stale_after_s"] >= age[j - 1]
    assert column(header, rec, "i_cmd")[-1] == 0.0
    _report("slave killed, master", header, rec, j)
    # the killed slave's log is readable up to its last fraction of a second
    from bilateral.realtime.log import read_log

    sh, srec = read_log(out / "slave.log")
    sk = column(sh, srec, "k")
    assert np.all(np.diff(sk) >= 1) and sk[-1] >= column(header, rec, "remote_seq").max() - 250


def test_a_master_started_before_the_slave_gets_the_quiet_handshakes_clock_offset(tmp_path):
    # the master greets for a second and a half before the slave listens, and the slave's
    # socket queues greetings while it compiles: the offset must not carry that queueing.
    # Both processes read the same monotonic clock on loopback: the true offset is 0, and a
    # quiet handshake's error is below half its shortest round trip (well under 1 ms here)
    changes = {**SUITE, "sim.duration_s": 1.0}
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    addr = f"127.0.0.1:{_free_port()}"
    out = tmp_path / "run"
    master = _launch("master", addr, out, key, changes)
    line = ""
    while "handshake" not in line:
        line = master.stderr.readline()
        assert line, "master ended before its handshake"
    time.sleep(1.5)
    slave = _launch("slave", addr, out, key, changes)
    _, m_err = master.communicate(timeout=90)
    _, s_err = slave.communicate(timeout=90)
    assert (master.returncode, slave.returncode) == (0, 0), m_err + s_err
    for role in ("master", "slave"):
        s = _summary(out, role)
        # a machine stall during the chosen probe would show as its round trip: bounded by it
        bound = max(2e-3, s["handshake_rtt_s"])
        assert abs(s["peer_offset_s"]) <= bound, (role, s["peer_offset_s"], s["handshake_rtt_s"])
        assert s["handshake_rtt_s"] < 0.5 * SUITE_TOLERANCE_S, s["handshake_rtt_s"]
        _check_log_complete(out, role, s)


def _start(tmp_path, changes, out):
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    addr = f"127.0.0.1:{_free_port()}"
    slave = _launch("slave", addr, out, key, changes)
    master = _launch("master", addr, out, key, changes)
    return master, slave


def _communicate_both(master, slave, timeout_s):
    """Both sides' stderr once they ended; a side still running after ``timeout_s`` is killed."""
    try:
        _, m_err = master.communicate(timeout=timeout_s)
        _, s_err = slave.communicate(timeout=timeout_s)
    finally:
        for proc in (master, slave):
            if proc.poll() is None:
                proc.kill()
    return m_err, s_err


def test_sigstop_of_the_master_for_300_ms_is_its_own_stall_and_a_safe_state(tmp_path):
    # the reproduction: watchdog and stale limits raised to 1 s, so that only the
    # master's own stall (a tick over stall_timeout_s after the one before) can name it;
    # before issue 28 it resumed driving with no cause and exit 0. The stall limit is 0.2 s
    # (COMMON's 0.5 s would hide the 300 ms stop; the default 0.1 s is within reach of a
    # loaded CI machine's own stalls, which on the slave first would make it peer_safe here)
    changes = {**SUITE, "sim.duration_s": 4.0, "realtime.watchdog_timeout_s": 1.0,
               "realtime.stale_margin_s": 1.0, "realtime.stall_timeout_s": 0.2}
    out = tmp_path / "run"
    master, slave = _start(tmp_path, changes, out)
    try:
        _wait_running(master)
        time.sleep(1.0)
        master.send_signal(signal.SIGSTOP)
        time.sleep(0.3)
        master.send_signal(signal.SIGCONT)
    finally:
        m_err, s_err = _communicate_both(master, slave, 60)
    assert (master.returncode, slave.returncode) == (4, 4), m_err + s_err
    assert "Traceback" not in m_err + s_err
    sm = _summary(out, "master")
    # (a stall of the loaded machine over 0.1 s before the SIGSTOP names the same cause)
    assert sm["entry_causes"] == ["stall"], sm["entry_causes"]
    header, rec = _check_log_complete(out, "master", sm)
    t, mode = column(header, rec, "t"), column(header, rec, "mode")
    # the first tick after the longest gap (the SIGSTOP, at least 0.3 s less the scheduler's
    # slack) is already in the safe state: the master never drove on after it
    r = int(np.argmax(np.diff(t))) + 1
    assert t[r] - t[r - 1] >= 0.25, t[r] - t[r - 1]
    assert mode[r] >= SAFE_RAMP and np.all(mode[r:] >= SAFE_RAMP)
    i = np.abs(column(header, rec, "i_cmd"))
    assert i[-1] == 0.0 and np.all(i[r + 1:] <= i[r] + 1e-12)  # ramped down, never up
    ss = _summary(out, "slave")
    assert ss["mode"] == "safe" and set(ss["entry_causes"]) <= {"peer_safe", "stall"}, ss
    _check_log_complete(out, "slave", ss)


def _tiny_tmpfs(folder, size):
    """A tmpfs of ``size`` mounted on ``folder``, or the reason it cannot be (pytest.skip)."""
    import shutil
    import subprocess

    folder.mkdir()
    mount = shutil.which("mount")
    if mount is None or os.geteuid() != 0:
        pytest.skip("a full file system needs a tmpfs mount: not root, or no mount(8)")
    done = subprocess.run([mount, "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    return folder


def test_out_on_a_full_file_system_is_a_named_log_cause_and_a_safe_state(tmp_path):
    import subprocess

    # 256 KiB: room for config.toml and both logs' headers, full within a second of records
    disk = _tiny_tmpfs(tmp_path / "disk", "256k")
    try:
        out = disk / "run"
        master, slave = _start(tmp_path, {**SUITE, "sim.duration_s": 5.0}, out)
        m_err, s_err = _communicate_both(master, slave, 90)
        err = m_err + s_err
        assert "Traceback" not in err, err
        assert (master.returncode, slave.returncode) == (4, 4), err
        # each side's end is said on stderr (its summary.json may not fit either)
        for role, text in (("master", m_err), ("slave", s_err)):
            ended = [line for line in text.splitlines() if line.strip().startswith("ended")]
            assert ended and ended[-1].split(":")[0].strip() == "ended safe", (role, text)
        # the first side whose write failed names the log; the other its peer's safe state
        causes = " ".join(m_err.splitlines()[-40:] + s_err.splitlines()[-40:])
        assert "ended safe: log" in causes or ", log" in causes, err
        assert "No space left" in err, err
    finally:
        subprocess.run(["umount", "-l", str(tmp_path / "disk")], capture_output=True)
