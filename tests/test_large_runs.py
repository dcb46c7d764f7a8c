"""Large runs: memory estimated before allocating, --signals, --formats, progress bars."""

from __future__ import annotations

import importlib
import json
import os
import pty
import sys
import tracemalloc

import numpy as np
import pytest

import bilateral as bl
from bilateral import cli, progress
from bilateral.analysis.metric_needs import NEEDS, derive_needs, partial_metrics
from bilateral.errors import ConfigError
from bilateral.sim import loop, recording, records
from bilateral.sim.recording import MemoryLimitExceeded, RunEstimate, parse_size

bilateral_world = importlib.import_module("bilateral.worlds.bilateral")
fobs_world = importlib.import_module("bilateral.worlds.fobs")
grasp_world = importlib.import_module("bilateral.worlds.grasp")
network_world = importlib.import_module("bilateral.worlds.network")

SHORT = {"sim.duration_s": 0.6}
# one preset per world, and a subset of its signals with a sub-step mean among them
SUBSETS = {
    "bilateral-free-contact": ["x_s", "f_m_hat", "f_env"],
    "grasp-sine-force": ["x_o", "f_obj"],
    "fobs-acceleration-pulses": ["a_offline", "v_fobs"],
    "teleop-delay": ["x_hat", "k_hat", "f_op"],
}


def _forbid_allocation(monkeypatch):
    """Make every world's assembly and record allocation fail the test if reached."""
    def forbidden(*_a, **_k):
        raise AssertionError("allocated after the memory check refused the run")

    monkeypatch.setattr(bilateral_world, "assemble", forbidden)
    monkeypatch.setattr(loop, "allocate_record", forbidden)
    monkeypatch.setattr(grasp_world, "assemble_grasp", forbidden)
    monkeypatch.setattr(network_world, "assemble_network", forbidden)
    monkeypatch.setattr(fobs_world, "_initial_state", forbidden)


# -- 1: memory ---------------------------------------------------------------------------------

def test_estimate_is_signals_times_samples_times_elements_times_8_bytes():
    est = RunEstimate(19, 10001, 20000)
    assert est.record_bytes == 19 * 10001 * 20000 * 8
    assert "30.4 GB (19 signals × 10001 samples × 20000 elements" in est.describe()


def test_run_above_the_limit_is_refused_with_one_line_exit_2_nothing_allocated(
        tmp_path, capsys, monkeypatch):
    monkeypatch.setenv(recording.LIMIT_ENV, "20MB")
    _forbid_allocation(monkeypatch)
    out = tmp_path / "run"
    tracemalloc.start()
    code = cli.main(["run", "bilateral-free-contact", "--batch", "50", "--out", str(out)])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "this run would record 76 MB (19 signals × 10001 samples × 50 elements" in err
    assert "20 MB" in err and recording.LIMIT_ENV in err
    for way in ("sim.record_every", "--signals", "--batch"):
        assert way in err
    assert not out.exists()
    # the 76 MB record was never allocated: the whole command peaked far below it
    assert peak < 76e6 / 10


@pytest.mark.parametrize("name", list(SUBSETS))
def test_every_world_checks_before_assembling(name, monkeypatch):
    monkeypatch.setenv(recording.LIMIT_ENV, "1kB")
    _forbid_allocation(monkeypatch)
    with pytest.raises(MemoryLimitExceeded, match="this run would record"):
        bl.simulate(bl.load_scenario(name), batch=3)


def test_fewer_signals_lower_the_estimate_in_proportion(capsys, monkeypatch):
    monkeypatch.setenv(recording.LIMIT_ENV, "1MB")
    _forbid_allocation(monkeypatch)
    assert cli.main(["run", "bilateral-free-contact", "--batch", "20000",
                     "--signals", "x_m,x_s"]) == 2
    err = capsys.readouterr().err
    # 2/19 of the full 30.4 GB record
    assert "3.2 GB (2 signals × 10001 samples × 20000 elements" in err


def test_default_limit_is_a_fraction_of_available_memory_and_the_variable_overrides(monkeypatch):
    monkeypatch.delenv(recording.LIMIT_ENV, raising=False)
    monkeypatch.setattr(recording, "available_bytes", lambda: 8_000_000_000)
    records.release()  # records kept by earlier runs in this process count as available
    limit, source = recording.memory_limit()
    assert limit == int(recording.DEFAULT_FRACTION * 8e9) and "available" in source
    recording.check_memory(RunEstimate(1, 1000, 10))  # small: passes
    with pytest.raises(MemoryLimitExceeded):
        recording.check_memory(RunEstimate(19, 10001, 20000))
    monkeypatch.setenv(recording.LIMIT_ENV, "off")
    recording.check_memory(RunEstimate(19, 10001, 20000))


def test_limit_sizes_parse_and_bad_ones_name_the_variable():
    assert parse_size("2GB") == 2_000_000_000
    assert parse_size("1.5 GiB") == int(1.5 * 2**30)
    assert parse_size("123456") == 123456
    assert parse_size("off") is None
    with pytest.raises(ConfigError, match=recording.LIMIT_ENV):
        parse_size("lots")


# -- 2: --signals ------------------------------------------------------------------------------

@pytest.mark.parametrize("batch", [None, 21])
@pytest.mark.parametrize("name", list(SUBSETS))
def test_signals_records_just_those_with_the_values_of_a_full_run(name, batch):
    sc = bl.load_scenario(name).with_changes(SHORT)
    full = bl.simulate(sc, batch=batch)
    part = bl.simulate(sc, batch=batch, signals=",".join(SUBSETS[name]))
    wanted = set(SUBSETS[name]) | ({"x_enc"} if "a_offline" in SUBSETS[name] else set())
    assert set(part.names) == wanted
    np.testing.assert_array_equal(part.t, full.t)
    for signal in part.names:
        assert part[signal].tobytes() == full[signal].tobytes(), signal


def test_bad_signal_name_gives_one_line_naming_the_allowed_ones(capsys):
    assert cli.main(["run", "bilateral-free-contact", "--signals", "x_m,x_q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "x_q" in err and "allowed: t, x_m, x_s" in err and "f_env" in err
    with pytest.raises(ConfigError, match="signals"):
        bl.simulate(bl.load_scenario("bilateral-free-contact"), signals="t")


def test_partial_metrics_equal_the_full_runs_or_say_what_they_lack():
    sc = bl.load_scenario("bilateral-free-contact").with_changes({"sim.duration_s": 3.0})
    fn = sc.spec.entry("metrics")
    full, lacking_full = partial_metrics(fn, sc.world, bl.simulate(sc), [sc])
    part, lacking = partial_metrics(fn, sc.world, bl.simulate(sc, signals=["x_m", "x_s"]), [sc])
    assert lacking_full == {}
    assert part["position_error_rms_m"] == full["position_error_rms_m"]
    assert np.isnan(part["contact_fraction"]) and lacking["contact_fraction"] == ("f_env",)
    for metric, values in part.items():
        if metric in lacking:
            assert np.isnan(values).all(), metric
        else:  # computed from recorded signals only: exactly the full run's figure
            np.testing.assert_array_equal(values, full[metric], err_msg=metric)


@pytest.mark.parametrize("name", ["bilateral-free-contact", "grasp-sine-force",
                                  "fobs-acceleration-pulses", "teleop-delay"])
def test_needs_table_covers_what_each_metric_reads(name):
    sc = bl.load_scenario(name)
    derived = derive_needs(sc.spec.entry("metrics"), bl.simulate(sc), [sc])
    table = NEEDS[sc.world]
    for metric, signals in derived.items():
        assert metric in table, metric
        assert signals <= set(table[metric]), (metric, signals - set(table[metric]))


# -- 3: --formats ------------------------------------------------------------------------------

def _trajectory_files(folder):
    return sorted(p.name for p in folder.glob("trajectory.*"))


def test_formats_writes_exactly_the_chosen_files(tmp_path, capsys):
    base = ["run", "bilateral-free-contact", "--set", "sim.duration_s=0.5", "--no-figures"]
    assert cli.main(base + ["--out", str(tmp_path / "a"), "--formats", "csv,mat"]) == 0
    assert _trajectory_files(tmp_path / "a") == ["trajectory.csv", "trajectory.mat"]
    assert cli.main(base + ["--out", str(tmp_path / "b")]) == 0
    assert _trajectory_files(tmp_path / "b") == ["trajectory.csv", "trajectory.mat",
                                                 "trajectory.npz"]
    capsys.readouterr()
    assert cli.main(base + ["--out", str(tmp_path / "c"), "--batch", "3"]) == 0
    assert _trajectory_files(tmp_path / "c") == ["trajectory.npz"]
    said = capsys.readouterr().out
    assert "not written: trajectory.csv, trajectory.mat" in said
    assert "--formats npz,csv,mat" in said
    assert cli.main(base + ["--out", str(tmp_path / "d"), "--batch", "3",
                            "--formats", "npz,csv"]) == 0
    assert _trajectory_files(tmp_path / "d") == ["trajectory.csv", "trajectory.npz"]


def test_bad_format_gives_one_line_naming_the_allowed_ones(capsys):
    assert cli.main(["run", "bilateral-free-contact", "--formats", "npz,xlsx"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "xlsx" in err and "npz, csv, mat" in err


def test_signals_and_metrics_json_say_what_was_not_computed(tmp_path, capsys):
    out = tmp_path / "s"
    assert cli.main(["run", "bilateral-free-contact", "--set", "sim.duration_s=0.5",
                     "--signals", "x_m,x_s", "--out", str(out), "--formats", "npz"]) == 0
    said = capsys.readouterr().out
    assert "needs f_env" in said and "--signals" in said
    assert "figures not drawn" in said
    payload = json.loads((out / "metrics.json").read_text())
    assert payload["not_computed"]["contact_fraction"] == ["f_env"]
    assert sorted(np.load(out / "trajectory.npz").files) == ["_scenario", "_units", "t",
                                                             "x_m", "x_s"]


# -- 4: progress -------------------------------------------------------------------------------

def _captured(monkeypatch, stream_kind, argv, after_s="0"):
    """stderr of ``cli.main(argv)`` written to a pseudo-terminal or a pipe."""
    monkeypatch.setenv(progress.AFTER_ENV, after_s)
    if stream_kind == "pty":
        reader, writer = pty.openpty()
    else:
        reader, writer = os.pipe()
    stream = os.fdopen(writer, "w", encoding="utf-8")
    monkeypatch.setattr(sys, "stderr", stream)
    try:
        code = cli.main(argv)
    finally:
        stream.flush()
        monkeypatch.setattr(sys, "stderr", sys.__stderr__)
        stream.close()
    os.set_blocking(reader, False)
    chunks = []
    while True:
        try:
            data = os.read(reader, 65536)
        except (BlockingIOError, OSError):
            break
        if not data:
            break
        chunks.append(data)
    os.close(reader)
    assert code == 0
    return b"".join(chunks).decode("utf-8", "replace")


RUN = ["run", "bilateral-free-contact", "--set", "sim.duration_s=3", "--batch", "2",
       "--no-figures"]


def test_progress_bar_appears_on_a_terminal(tmp_path, monkeypatch):
    text = _captured(monkeypatch, "pty", RUN + ["--out", str(tmp_path)])
    assert "s simulated × 2 elements" in text and "element-seconds/s" in text and "%" in text


def test_progress_bar_stays_off_a_pipe_and_with_quiet(tmp_path, monkeypatch):
    assert _captured(monkeypatch, "pipe", RUN + ["--out", str(tmp_path / "p")]) == ""
    assert _captured(monkeypatch, "pty", RUN + ["--out", str(tmp_path / "q"), "--quiet"]) == ""


def test_no_bar_for_work_expected_shorter_than_the_threshold(tmp_path, monkeypatch):
    # the default ~2 s threshold: a 3 s simulation of two elements takes milliseconds
    assert _captured(monkeypatch, "pty", RUN + ["--out", str(tmp_path)],
                     after_s=str(progress.DEFAULT_AFTER_S)) == ""


def test_report_shows_its_bar_on_a_terminal_only(tmp_path, monkeypatch):
    argv = ["report", "--only", "bilateral-free-contact", "--only", "grasp-sine-force",
            "--set", "sim.duration_s=0.5", "--link-figures", "--out"]
    assert "1/2 scenarios" in _captured(monkeypatch, "pty", argv + [str(tmp_path / "a")])
    assert _captured(monkeypatch, "pipe", argv + [str(tmp_path / "b")]) == ""


# -- 5: README ---------------------------------------------------------------------------------

def _readme_commands():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "README.md").read_text(encoding="utf-8")
    quick = text.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    blocks = [b.split("\n", 1)[1] for b in quick.split("```")[1::2]]
    return root, [b.strip() for b in blocks]


def test_quickstart_is_two_one_line_commands_in_a_virtual_environment():
    _root, blocks = _readme_commands()
    assert len(blocks) == 2
    for command in blocks:
        assert "\n" not in command
        assert command.startswith("python3 -m venv .venv && .venv/bin/python -m pip install ")
    assert blocks[0].endswith(".venv/bin/python -m bilateral demo")
    assert blocks[1].endswith('.venv/bin/python -m pytest -n 2 -m "not wall_clock" '
                              "&& .venv/bin/python -m pytest -m wall_clock")


def test_ci_runs_the_readmes_test_line():
    root, blocks = _readme_commands()
    lines = (root / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert blocks[1] in lines
