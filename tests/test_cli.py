"""The command line, run in-process and headless."""

from __future__ import annotations

import json

import numpy as np
from scipy.io import loadmat

import bilateral as bl
from bilateral.cli import main


def test_list_shows_name_figure_summary(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "bilateral-free-contact" in out and "Fig 2.5" in out


def test_show_prints_resolved_toml_that_loads_back(capsys):
    assert main(["show", "bilateral-free-contact", "--set", "controller.force_gain=2"]) == 0
    text = capsys.readouterr().out
    assert bl.Scenario.from_toml(text).controller.force_gain == 2.0


def test_run_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", "bilateral-free-contact", "--set", "sim.duration_s=1.5",
                 "--set", "operator.intent=sine", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "position_error_rms_m" in printed
    for name in ("trajectory.npz", "trajectory.csv", "trajectory.mat", "metrics.json",
                 "scenario.toml", "fig_2_5_tracking.png", "fig_2_6_errors.png"):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "bilateral-free-contact"
    assert metrics["metrics"]["position_error_rms_m"] > 0
    # scenario.toml reruns the run exactly
    again = bl.simulate(bl.load_scenario(out / "scenario.toml"))
    saved = bl.Trajectory.load(out)
    np.testing.assert_array_equal(again["x_s"], saved["x_s"])
    mat = loadmat(out / "trajectory.mat")
    np.testing.assert_allclose(mat["x_s"], saved["x_s"])
    header = (out / "trajectory.csv").read_text().splitlines()[0]
    assert header.startswith("t,") and "x_s [m]" in header


def test_bad_set_gives_one_line_and_exit_2(capsys):
    assert main(["run", "bilateral-free-contact", "--set", "controller.force_gain=-3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "controller.force_gain" in err and "allowed" in err
    assert main(["run", "bilateral-free-contact", "--set", "nonsense"]) == 2
    assert main(["run", "no-such-scenario"]) == 2


def test_unstable_run_exits_3_and_says_where(tmp_path, capsys):
    code = main(["run", "bilateral-free-contact", "--out", str(tmp_path),
                 "--set", "controller.force_gain=30", "--set", "master.max_force_n=1e6",
                 "--set", "slave.max_force_n=1e6"])
    assert code == 3
    err = capsys.readouterr().err
    assert "unstable" in err and " at t = " in err
    assert (tmp_path / "trajectory.npz").is_file()


def test_batch_run_reports_spread(tmp_path, capsys):
    assert main(["run", "bilateral-free-contact", "--batch", "3", "--no-figures",
                 "--set", "sim.duration_s=0.5", "--set", "operator.intent=random",
                 "--out", str(tmp_path)]) == 0
    assert "min" in capsys.readouterr().out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert len(metrics["metrics"]["position_error_rms_m"]) == 3
