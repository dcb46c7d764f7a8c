"""Every operator mistake gets one line naming what is wrong (exit code 2), before any compile."""

from __future__ import annotations

import os
import socket
import stat

import numpy as np
import pytest

from bilateral import cli
from bilateral.realtime import run
from bilateral.realtime.log import FIELDS, LogWriter

KEY_HEX = "5a" * 32


@pytest.fixture
def key(tmp_path):
    path = tmp_path / "key.hex"
    path.write_text(KEY_HEX + "\n")
    path.chmod(0o600)
    return path


@pytest.fixture
def no_compile(monkeypatch):
    """Fail the test if a run gets as far as the compile."""
    def refuse(*_args, **_kw):
        raise AssertionError("compiled before the mistake was reported")

    monkeypatch.setattr(run, "warm_up", refuse)


def _one_line(capsys, *needles):
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def _slave(key, *args):
    return cli.main(["rt", "slave", "bilateral-free-contact", "--key", str(key), *args])


def test_a_world_without_a_two_process_form_is_refused_before_the_compile(key, capsys, no_compile):
    code = cli.main(["rt", "slave", "grasp-step-force", "--listen", "127.0.0.1:0", "--key", str(key)])
    assert code == 2
    _one_line(capsys, "grasp", "no two-process form", "bilateral or network")


@pytest.mark.parametrize("address, needle", [
    ("256.1.1.1:9000", "256.1.1.1"),        # not an address
    ("192.0.2.1:9000", "cannot listen"),    # TEST-NET-1: not an address of this machine
    ("127.0.0.1:99999", "not HOST:PORT"),
])
def test_a_bad_listen_address_is_one_line(key, capsys, no_compile, address, needle):
    assert _slave(key, "--listen", address) == 2
    _one_line(capsys, "--listen", needle)


def test_a_busy_port_is_one_line(key, capsys, no_compile):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        assert _slave(key, "--listen", f"127.0.0.1:{port}") == 2
    _one_line(capsys, "--listen", f"127.0.0.1:{port}", "free port")


def test_an_unresolvable_peer_is_one_line_not_no_answer(key, capsys, no_compile):
    code = cli.main(["rt", "master", "bilateral-free-contact", "--peer", "nonexistent.invalid:9000",
                     "--key", str(key)])
    assert code == 2
    _one_line(capsys, "--peer", "cannot resolve host 'nonexistent.invalid'")


def test_an_unwritable_run_folder_is_refused_before_the_handshake(key, tmp_path, capsys, no_compile):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert _slave(key, "--listen", "127.0.0.1:0", "--out", str(blocker / "run")) == 2
    _one_line(capsys, "--out", "cannot write the run folder")


def test_key_file_mistakes_are_one_line(tmp_path, capsys, no_compile):
    weak = tmp_path / "weak"
    weak.write_text("password12345678")
    weak.chmod(0o600)
    assert _slave(weak, "--listen", "127.0.0.1:0") == 2
    _one_line(capsys, "--key", "not hex text")
    open_key = tmp_path / "open"
    open_key.write_text(KEY_HEX)
    open_key.chmod(0o666)
    assert _slave(open_key, "--listen", "127.0.0.1:0") == 2
    _one_line(capsys, "--key", "group or others", "chmod 600")


def test_keygen_creates_the_file_0600_atomically_and_refuses_to_overwrite(tmp_path, capsys):
    path = tmp_path / "k.hex"
    old_umask = os.umask(0)  # even with a permissive umask the key is never group-readable
    try:
        assert cli.main(["rt", "keygen", str(path)]) == 0
    finally:
        os.umask(old_umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    first = path.read_text()
    assert len(bytes.fromhex(first.strip())) == 32
    capsys.readouterr()
    assert cli.main(["rt", "keygen", str(path)]) == 2
    _one_line(capsys, "exists", "--force")
    assert path.read_text() == first
    assert cli.main(["rt", "keygen", str(path), "--force"]) == 0
    assert path.read_text() != first and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.hex"]  # no temporary left


def test_the_hold_bandwidth_is_bounded_by_the_sampled_loop(capsys):
    from bilateral.realtime.config import max_hold_bandwidth_rad_s
    from bilateral.scenarios import load_scenario

    sc = load_scenario("bilateral-free-contact")
    w_max = max_hold_bandwidth_rad_s(sc.estimators, sc.sim.period_s, 1.0)
    # the default (20 rad/s) is inside; the old upper limit (1e4) is far outside
    assert 20.0 < w_max < 1e3
    assert cli.main(["rt", "show", "bilateral-free-contact", "--set",
                     "realtime.hold_bandwidth_rad_s=1e4"]) == 2
    _one_line(capsys, "realtime.hold_bandwidth_rad_s", f"0 to {w_max:.4g} rad/s")
    assert cli.main(["rt", "show", "bilateral-free-contact", "--set",
                     f"realtime.hold_bandwidth_rad_s={0.99 * w_max}"]) == 0


def test_the_hold_at_its_bound_does_not_ring_and_beyond_it_diverges():
    # the derivation's model (double integrator, zero-order hold, pseudo-derivative
    # velocity), simulated: at the bound the step response of the hold never alternates
    # sample to sample; at 1e4 rad/s it grows without bound
    from bilateral.filters import pseudo_derivative_coefficients
    from bilateral.realtime.config import max_hold_bandwidth_rad_s
    from bilateral.scenarios import load_scenario

    est = load_scenario("bilateral-free-contact").estimators
    T = 1e-3
    p, c = pseudo_derivative_coefficients(est.velocity_cutoff_rad_s, T, est.velocity_discretisation)

    def run_hold(w, n=3000):
        x, v, vh, xp = 1e-3, 0.0, 0.0, 1e-3
        a_out = np.empty(n)
        for k in range(n):
            vh = p * vh + c * (x - xp)
            a = -w * w * x - 2 * w * vh
            xp = x
            x, v = x + T * v + 0.5 * T * T * a, v + T * a
            a_out[k] = a
        return a_out

    w_max = max_hold_bandwidth_rad_s(est, T, 1.0)
    a = run_hold(w_max)
    flips = np.sum(np.sign(a[1:]) != np.sign(a[:-1]))
    assert flips <= 4 and abs(a[-1]) < 1e-3 * abs(a).max()
    diverging = np.abs(run_hold(1e4, 30))
    assert diverging[-1] > 1e6 * diverging[0]


def _write_log(folder, role, session, config_hash, config="", x=0.0):
    head = {"role": role, "period_s": 1e-3, "config": config, "scenario": "", "session": session,
            "config_hash": config_hash}
    log = LogWriter(folder / f"{role}.log", head, 10, fsync=False)
    for k in range(20):
        row = log.row()
        row[:] = 0.0
        row[FIELDS.index("k")] = k
        row[FIELDS.index("x_true")] = x
        log.commit()
    log.close()


@pytest.mark.parametrize("slave_session, slave_hash, needle", [
    (2, "aa", "different runs"), (1, "bb", "different configurations")])
def test_plot_refuses_logs_of_different_runs(tmp_path, capsys, slave_session, slave_hash, needle):
    _write_log(tmp_path, "master", 1, "aa")
    _write_log(tmp_path, "slave", slave_session, slave_hash)
    assert cli.main(["plot", str(tmp_path)]) == 2
    _one_line(capsys, needle)


def _run_pair(folder, session):
    """The two logs of one run (the slave 1 mm away from the master: not a perfect run)."""
    folder.mkdir()
    _write_log(folder, "master", session, "aa", x=0.0)
    _write_log(folder, "slave", session, "aa", x=1e-3)
    return folder


@pytest.mark.parametrize("copy, target, needles", [
    # master.log is the run's own slave log: same session and hash, so joined as a perfect run
    # (x_m == x_s) before issue 28
    (("run", "slave.log"), "master.log", ("master.log is a slave log", "not the master's")),
    (("run", "master.log"), "slave.log", ("slave.log is a master log", "not the slave's")),
    # another run's master log copied in: a different session
    (("other", "master.log"), "master.log", ("different runs", "session 7 and 1")),
    # another run's slave log as master.log: its role is named first
    (("other", "slave.log"), "master.log", ("master.log is a slave log",)),
])
def test_plot_refuses_a_run_folder_holding_a_copied_log(tmp_path, capsys, copy, target, needles):
    import shutil

    runs = {"run": _run_pair(tmp_path / "run", 1), "other": _run_pair(tmp_path / "other", 7)}
    shutil.copyfile(runs[copy[0]] / copy[1], runs["run"] / target)
    assert cli.main(["plot", str(runs["run"])]) == 2
    line = _one_line(capsys, *needles)
    assert "Traceback" not in line
    assert not (runs["run"] / "trajectory.npz").exists()  # nothing plotted


def test_plot_of_one_log_refuses_a_partner_of_the_same_role(tmp_path, capsys):
    import shutil

    run_dir = _run_pair(tmp_path / "run", 1)
    shutil.copyfile(run_dir / "master.log", run_dir / "slave.log")
    # before issue 28 the partner replaced the log asked for: a master "joined" with itself
    assert cli.main(["plot", str(run_dir / "master.log")]) == 2
    _one_line(capsys, "both master logs")


def test_plot_refuses_logs_whose_configuration_differs_under_one_hash(tmp_path, capsys):
    # an edited copy: the session and the hash agree, the configuration text does not
    _write_log(tmp_path, "master", 1, "aa", config="[realtime]\nperiod_s = 0.001\n")
    _write_log(tmp_path, "slave", 1, "aa", config="[realtime]\nperiod_s = 0.002\n")
    assert cli.main(["plot", str(tmp_path)]) == 2
    _one_line(capsys, "differ in config", "configuration hash is the same")


def test_plot_refuses_a_log_that_names_no_role(tmp_path, capsys):
    _write_log(tmp_path, "master", 1, "aa")
    _write_log(tmp_path, "slave", 1, "aa")
    log = LogWriter(tmp_path / "x.log", {"role": "operator", "period_s": 1e-3}, 10, fsync=False)
    log.close()
    (tmp_path / "x.log").replace(tmp_path / "master.log")
    assert cli.main(["plot", str(tmp_path)]) == 2
    _one_line(capsys, "names no role", "'operator'")
