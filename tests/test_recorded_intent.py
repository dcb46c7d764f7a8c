"""Measured data in: the operator's intended position from CSV, NPZ or .mat, with declared units."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import savemat

import bilateral as bl
from bilateral.cli import main
from bilateral.plants.recorded import recorded_motion, resample

BASE = "bilateral-free-contact"


def _csv(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(f"{v:.17g}" for v in r) for r in rows) + "\n")
    return path


def test_resampling_reproduces_a_piecewise_linear_recording_and_its_slope():
    # pchip keeps collinear data on its line (Fritsch-Carlson slopes of equal secants are that
    # secant), so both methods give the line and its slope exactly inside each segment
    t_rec = np.array([0.0, 0.1, 0.2, 0.3])
    x_rec = 2.0 * t_rec
    t = np.linspace(0.0, 0.3, 31)
    for method in ("pchip", "linear"):
        x, v = resample(t_rec, x_rec, t, method)
        np.testing.assert_allclose(x, 2.0 * t, rtol=0, atol=1e-15)
        np.testing.assert_allclose(v, 2.0, rtol=1e-12)


def test_pchip_does_not_overshoot_a_step_where_a_cubic_spline_would():
    t_rec = np.array([0.0, 1.0, 1.001, 2.0])
    x_rec = np.array([0.0, 0.0, 1e-3, 1e-3])
    x, _ = resample(t_rec, x_rec, np.linspace(0, 2, 2001), "pchip")
    assert x.min() >= 0.0 and x.max() <= 1e-3


def test_units_are_converted_to_si_in_every_format(tmp_path):
    t = np.linspace(0.0, 1.0, 11)
    mm = 3.0 * np.sin(t)
    want = 1e-3 * mm
    grid = np.linspace(0.0, 1.0, 1001)
    ref, _ = resample(t, want, grid, "pchip")
    csv_path = _csv(tmp_path / "hand.csv", "t [s],x [mm]", np.column_stack([t, mm]))
    np.savez(tmp_path / "hand.npz", t=1e3 * t, x=mm, _units='{"t": "ms", "x": "mm"}')
    savemat(tmp_path / "hand.mat", {"t": t[:, None], "x": (1e3 * mm)[None, :],
                                    "units": {"t": "s", "x": "um"}})
    for path in (csv_path, tmp_path / "hand.npz", tmp_path / "hand.mat"):
        x, _ = recorded_motion(path, "x", grid, "pchip", "operator.intent_file", 1.0)
        np.testing.assert_allclose(x, ref, rtol=1e-12, atol=1e-18, err_msg=path.name)


def test_a_runs_own_trajectory_drives_the_next_run(tmp_path):
    sc = bl.load_scenario(BASE).with_changes({"sim.duration_s": 1.2})
    first = bl.simulate(sc)
    first.save(tmp_path, formats=("npz",))
    again = bl.simulate(sc.with_changes({"operator.intent": "file",
                                         "operator.intent_file": str(tmp_path / "trajectory.npz")}))
    # the recording's times are the run's samples: pchip returns the recorded values there
    np.testing.assert_allclose(again["x_int"], first["x_int"], rtol=0, atol=1e-15)


def _refused(tmp_path, capsys, path, column="x", duration=0.5):
    argv = ["run", BASE, "--set", "operator.intent=file", "--set", f"operator.intent_file={path}",
            "--set", f"operator.intent_column={column}", "--set", f"sim.duration_s={duration}",
            "--out", str(tmp_path / "out"), "--quiet", "--no-figures"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("bilateral: error: operator.intent_file: ")
    return err[0]


def test_unfit_recordings_are_refused_in_one_line_naming_file_and_column(tmp_path, capsys):
    t = np.linspace(0.0, 1.0, 11)
    ok = np.column_stack([t, np.zeros_like(t)])
    line = _refused(tmp_path, capsys, _csv(tmp_path / "nounit.csv", "t [s],x", ok))
    assert "nounit.csv column 'x': declares no unit" in line
    line = _refused(tmp_path, capsys, _csv(tmp_path / "inch.csv", "t [s],x [in]", ok))
    assert "inch.csv column 'x': unit 'in' is not known" in line and "mm" in line
    back = ok.copy()
    back[5, 0] = back[4, 0]
    line = _refused(tmp_path, capsys, _csv(tmp_path / "back.csv", "t [s],x [m]", back))
    assert "back.csv column 't': does not increase strictly at sample 5" in line
    line = _refused(tmp_path, capsys, _csv(tmp_path / "short.csv", "t [s],x [m]", ok), duration=2.0)
    assert "short.csv column 't' covers 0 to 1 s, the run 0 to 2 s (too short)" in line
    far = np.column_stack([t, np.full_like(t, 2.0)])
    line = _refused(tmp_path, capsys, _csv(tmp_path / "far.csv", "t [s],x [m]", far))
    assert "far.csv column 'x': 2 m at t = 0 s is out of range" in line
    line = _refused(tmp_path, capsys, _csv(tmp_path / "far.csv", "t [s],x [m]", ok), column="y")
    assert "far.csv column 'y': is not in the file" in line
    line = _refused(tmp_path, capsys, _csv(tmp_path / "bare.csv", "0,0", ok))
    assert "bare.csv: has no header row" in line
    nan = ok.copy()
    nan[3, 1] = np.nan
    line = _refused(tmp_path, capsys, _csv(tmp_path / "nan.csv", "t [s],x [m]", nan))
    assert "nan.csv column 'x': holds a non-finite value at sample 3" in line
    line = _refused(tmp_path, capsys, tmp_path / "absent.csv")
    assert "cannot read" in line and "absent.csv" in line


def test_an_unknown_resampling_method_is_refused_by_the_field(capsys):
    assert main(["show", BASE, "--set", "operator.intent_resample=cubic"]) == 2
    err = capsys.readouterr().err
    assert "operator.intent_resample" in err and "'linear', 'pchip'" in err


def test_a_scenario_file_reads_its_recording_from_its_own_folder(tmp_path, monkeypatch):
    t = np.linspace(0.0, 1.0, 11)
    _csv(tmp_path / "hand.csv", "t [s],x [mm]", np.column_stack([t, 2.0 * t]))
    (tmp_path / "mine.toml").write_text('world = "bilateral"\n[operator]\nintent = "file"\n'
                                        'intent_file = "hand.csv"\nintent_column = "x"\n'
                                        '[sim]\nduration_s = 0.5\n')
    monkeypatch.chdir(tmp_path.parent)            # elsewhere: the file is still found
    sc = bl.load_scenario(tmp_path / "mine.toml")
    assert sc.operator.intent_file == str((tmp_path / "hand.csv").resolve())
    x, _ = recorded_motion(sc.operator.intent_file, "x", np.array([0.25]), "linear",
                           "operator.intent_file", 1.0)
    assert x[0] == pytest.approx(0.5e-3)
