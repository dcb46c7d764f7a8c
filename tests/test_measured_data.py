"""Measured data in: a recorded hand force and a measured force-penetration curve.

* ``environment.model = 'table'`` (plants/environment.py): the curve's segments are kept
  as slope and intercept, ``F_c = s_j p + c_j``; a curve on the linear wall's line whose
  slopes are exactly ``k`` and intercepts exactly 0 (dyadic points) is therefore the
  linear law bit for bit, in the kernel and in a compiled batch, from CSV, NPZ and .mat
  alike; a curve written in decimals is the line to a bound derived below.
* ``operator.intent = 'force-file'`` (plants/operator.py): the hand's law with the
  equivalent set point, ``f_int + k_h (x_0 - x_m) - d_h v_m`` to rounding; the three
  formats give one trajectory bit for bit.
* every refusal is one line naming the file and the column, exit code 2; ``rt`` reads the
  same files with the same reader.

The runs share the network world's contact-model loop that tests/test_environment.py
compiles (the same preset, the same structural keys).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.io import savemat

import bilateral as bl
from bilateral.cli import main
from bilateral.plants.environment import (
    MODEL_LINEAR,
    MODEL_TABLE,
    TABLE_POINTS,
    WallParams,
    contact_force,
    environment_rows,
    table_spring,
)
from bilateral.plants.operator import OperatorParams, hand_force, intended_motion
from bilateral.realtime.devices import load_recorded_intent
from bilateral.sim._shared import W_TABLE_INTERCEPT, W_TABLE_SLOPE, W_TABLE_START

FAST = settings(max_examples=60, deadline=None, derandomize=True, database=None)
U = 2.0**-53  # unit roundoff of float64
K, D = 1000.0, 20.0  # the preset's wall (delay-force-adaptive)
# the line F = K p at dyadic penetrations (multiples of 2^-10 m): every knot, difference and
# quotient is exact, so each slope is K and each intercept 0 exactly
DYADIC_P = np.arange(5) * 2.0**-10
DECIMAL_P = np.array([0.0, 0.0003, 0.0007, 0.0012, 0.002])


def _csv(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows)
                    + "\n")
    return path


def _curve_files(folder, p, f):
    """The same curve as CSV (repr: round-trips float64), NPZ and .mat."""
    csv = _csv(folder / "wall.csv", "p [m],f [N]", np.column_stack([p, f]))
    np.savez(folder / "wall.npz", p=p, f=f, _units='{"p": "m", "f": "N"}')
    savemat(folder / "wall.mat", {"p": p[:, None], "f": f[None, :], "units": {"p": "m", "f": "N"}})
    return csv, folder / "wall.npz", folder / "wall.mat"


def _force(model, curve, pen, v):
    """The contact kernel on a wall at 0 with the preset's ``K, D`` (floats: one compile)."""
    return contact_force(0.0, K, D, model, 1.5, 0.0, 0.0, 0.0, 0.0, float(curve), float(pen),
                         float(v))


def _curve_force(path, pen):
    """``F_c(p)`` of a table wall read from ``path``, through the kernel's rows."""
    rows = np.array(environment_rows(WallParams(model="table", curve_file=str(path))))[:, None]
    return table_spring(rows, W_TABLE_START, W_TABLE_SLOPE, W_TABLE_INTERCEPT, 0, float(pen))


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("measured")


@pytest.fixture(scope="module")
def dyadic(folder):
    return _curve_files(folder, DYADIC_P, K * DYADIC_P)


@pytest.fixture(scope="module")
def pressed():
    """The network world with the slave in contact from the start (as tests/test_environment.py)."""
    return bl.load_scenario("delay-force-adaptive").with_changes({
        "sim.duration_s": 0.4, "environment.position_m": -0.0005,
        "control_channel.constant_s": 0.01, "measurement_channel.constant_s": 0.01,
        "control_channel.variable": "none", "measurement_channel.variable": "none"})


@FAST
@given(pen=st.floats(-0.01, 0.01), v=st.floats(-10.0, 10.0))
def test_a_table_on_a_dyadic_line_is_the_linear_law_bit_for_bit(dyadic, pen, v):
    # inside the curve and beyond it (extrapolated along the last segment, slope K)
    assert _force(MODEL_TABLE, _curve_force(dyadic[0], pen), pen, v) == \
        _force(MODEL_LINEAR, 0.0, pen, v)


@FAST
@given(pen=st.floats(0.0, DECIMAL_P[-1]))
def test_a_decimal_line_is_the_line_to_the_derived_rounding_bound(folder, pen):
    """Points read from decimals lie within ``2u K p_n`` of the line (``p_j`` and ``f_j`` each
    rounded once, relative u); the interpolant of such points within that of the line; the
    slope's rounding (3u: two differences, one quotient) enters as ``3u K Δp``; the intercept
    ``c = f - s p_j`` and the evaluation ``s p + c`` add ``u K p_j + 2u K p``: at most ``8u K
    p_n`` over ``0 <= p <= p_n`` (first order in u)."""
    path = _csv(folder / "decimal.csv", "p [m],f [N]", np.column_stack([DECIMAL_P, K * DECIMAL_P]))
    assert abs(_curve_force(path, pen) - K * pen) <= 8 * U * K * DECIMAL_P[-1]


def test_the_curve_is_piecewise_linear_and_extrapolated_along_its_last_segment(folder):
    p = np.array([0.0, 1e-3, 2e-3, 4e-3])
    f = np.array([0.0, 5.0, 12.0, 40.0])
    path = _csv(folder / "bent.csv", "p [mm],f [N]", np.column_stack([1e3 * p, f]))
    inside = np.linspace(0.0, 4e-3, 41)
    got = np.array([_curve_force(path, x) for x in inside])
    # the same bound as above with the unit conversion's rounding (mm -> m: one more u)
    np.testing.assert_allclose(got, np.interp(inside, p, f), rtol=0, atol=10 * U * 40.0)
    beyond = 6e-3  # the last segment's slope, 14 N/mm, continued
    assert _curve_force(path, beyond) == pytest.approx(40.0 + 14e3 * (beyond - 4e-3), rel=1e-12)
    # push only: outside contact, and a damper pulling the slave back as it leaves
    assert _force(MODEL_TABLE, _curve_force(path, -1e-4), -1e-4, 0.0) == 0.0
    assert _force(MODEL_TABLE, _curve_force(path, 1e-4), 1e-4, -1.0) == 0.0


def test_a_table_wall_on_the_linear_line_runs_as_the_linear_wall_from_every_format(pressed, dyadic):
    tables = [pressed.with_changes({"environment.model": "table",
                                    "environment.curve_file": str(path)}) for path in dyadic]
    run = bl.simulate([pressed, *tables])
    assert np.all(run["f_env"][0, 10:] > 0.0)   # pressed throughout
    for name in run.names:
        for b in (1, 2, 3):
            np.testing.assert_array_equal(run[name][b], run[name][0], err_msg=f"{name} {b}")


def test_a_sweep_runs_over_measured_curves(pressed, dyadic, folder):
    stiff = _csv(folder / "stiff.csv", "p [m],f [N]", np.column_stack([DYADIC_P, 2 * K * DYADIC_P]))
    base = pressed.with_changes({"environment.model": "table",
                                 "environment.curve_file": str(dyadic[0])})
    out = bl.sweep(base, values={"environment.curve_file": [str(dyadic[0]), str(stiff)]},
                   metrics=["peak_contact_force_n"])
    assert list(out["status"].values) == [0, 0]
    soft, hard = out["peak_contact_force_n"].values
    assert hard > soft > 0.0  # the stiffer curve pushes back harder at the same press


FORCE_T = np.linspace(0.0, 0.5, 11)
FORCE_N = 1.5 * np.sin(2 * np.pi * FORCE_T) ** 2  # a hand pressing and releasing, N


@pytest.fixture(scope="module")
def force_files(folder):
    csv = _csv(folder / "push.csv", "t [s],f_int [N]", np.column_stack([FORCE_T, FORCE_N]))
    np.savez(folder / "push.npz", t=FORCE_T, f_int=FORCE_N, _units='{"t": "s", "f_int": "N"}')
    savemat(folder / "push.mat", {"t": FORCE_T[:, None], "f_int": FORCE_N[None, :],
                                  "units": {"t": "s", "f_int": "N"}})
    return csv, folder / "push.npz", folder / "push.mat"


def _pushing(pressed, path):
    return pressed.with_changes({"operator.intent": "force-file", "operator.intent_file": str(path),
                                 "operator.intent_column": "f_int"})


def test_a_recorded_hand_force_round_trips_every_format_bit_for_bit(pressed, force_files):
    run = bl.simulate([_pushing(pressed, path) for path in force_files])
    for name in run.names:
        for b in (1, 2):
            np.testing.assert_array_equal(run[name][b], run[name][0], err_msg=f"{name} {b}")
    op = _pushing(pressed, force_files[0]).operator
    # the hand's set point: the rest posture plus f_int / k_h, held over the sample
    t = run["t"]
    want = op.offset_m + np.interp(t, FORCE_T, FORCE_N) / op.hand_stiffness_n_per_m
    np.testing.assert_allclose(run["x_int"][0], want, rtol=0, atol=4 * U * 1.5 / 400.0)


@FAST
@given(f=st.floats(-50.0, 50.0), x=st.floats(-0.05, 0.05), v=st.floats(-1.0, 1.0),
       stiff=st.booleans())
def test_the_force_intent_adds_the_recorded_force_to_the_hands_impedance(force_files, f, x, v,
                                                                         stiff):
    """``k_h (x_int - x) + d_h (v_int - v) = f + k_h (x_0 - x) - d_h v`` with the set point of
    ``force_intent``: each of its few operations rounds once (u relative), so the two sides
    differ by at most ``6u`` times the sum of the terms' sizes."""
    k_h, d_h, x0 = (400.0, 8.0, 0.002) if stiff else (0.0, 8.0, 0.002)
    op = OperatorParams(intent="force-file", intent_file=str(force_files[0]), intent_column="f_int",
                        hand_stiffness_n_per_m=k_h, hand_damping_n_s_per_m=d_h, offset_m=x0)
    t = np.array([0.25])
    x_int, v_int = intended_motion(op, t, 0)
    f_int = np.interp(0.25, FORCE_T, FORCE_N)
    law = f_int + k_h * (x0 - x) - d_h * v
    scale = abs(f_int) + k_h * (abs(x0) + abs(x)) + d_h * abs(v) + abs(f_int)
    assert abs(hand_force(k_h, d_h, x_int[0], v_int[0], x, v) - law) <= 6 * U * scale + 1e-300


def _refused(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def _show_table(path, column="p"):
    return ["show", "delay-force-adaptive", "--set", "environment.model=table",
            "--set", f"environment.curve_file={path}",
            "--set", f"environment.curve_penetration_column={column}"]


def test_unfit_curves_are_refused_in_one_line_naming_file_and_column(folder, capsys):
    p = DYADIC_P
    cases = [
        ("nounit.csv", "p,f [N]", np.column_stack([p, K * p]), "nounit.csv column 'p': declares no unit"),
        ("back.csv", "p [m],f [N]", np.column_stack([p[[0, 2, 1, 3]], K * p[:4]]),
         "back.csv column 'p': does not increase strictly at sample 2"),
        ("late.csv", "p [m],f [N]", np.column_stack([p[1:], K * p[1:]]),
         "late.csv column 'p': starts at 0.000976562 m"),
        ("falls.csv", "p [m],f [N]", np.column_stack([p, [0.0, 2.0, 1.0, 3.0, 4.0]]),
         "falls.csv column 'f': decreases at point 2"),
        ("pulls.csv", "p [m],f [N]", np.column_stack([p, -K * p]),
         "pulls.csv column 'f': -3.90625 N at 0.00390625 m is out of range"),
        ("nan.csv", "p [m],f [N]", np.column_stack([p, [0.0, 1.0, np.nan, 3.0, 4.0]]),
         "nan.csv column 'f': holds a non-finite value at sample 2"),
        ("one.csv", "p [m],f [N]", np.array([[0.0, 0.0]]), "one.csv column 'p': 1 sample(s)"),
        ("long.csv", "p [m],f [N]", np.column_stack([np.arange(TABLE_POINTS + 1) * 1e-4,
                                                     np.arange(TABLE_POINTS + 1) * 0.1]),
         f"long.csv column 'p': {TABLE_POINTS + 1} points"),
    ]
    for name, header, rows, want in cases:
        line = _refused(capsys, _show_table(_csv(folder / name, header, rows)))
        assert line.startswith("bilateral: error: environment.curve_file: ") and want in line, line
    line = _refused(capsys, _show_table(folder / "nounit.csv", column="q"))
    assert "nounit.csv column 'q': is not in the file" in line
    line = _refused(capsys, ["show", "delay-force-adaptive", "--set", "environment.model=table"])
    assert "environment.curve_file: empty" in line


def test_unfit_force_recordings_are_refused_in_one_line(pressed, folder, capsys):
    run = ["run", "delay-force-adaptive", "--set", "operator.intent=force-file",
           "--set", "operator.intent_column=f", "--set", "sim.duration_s=0.5",
           "--out", str(folder / "out"), "--quiet", "--no-figures"]
    t = np.linspace(0.0, 1.0, 5)
    for name, header, f, want in [
        ("metres.csv", "t [s],f [m]", np.zeros(5), "metres.csv column 'f': unit 'm' is not known"),
        ("hard.csv", "t [s],f [N]", np.full(5, 2000.0), "hard.csv column 'f': 2000 N at t = 0 s "
                                                          "is out of range"),
    ]:
        path = _csv(folder / name, header, np.column_stack([t, f]))
        line = _refused(capsys, [*run, "--set", f"operator.intent_file={path}"])
        assert line.startswith("bilateral: error: operator.intent_file: ") and want in line, line
    short = _csv(folder / "short.csv", "t [s],f [N]", np.column_stack([t * 0.2, t]))
    line = _refused(capsys, [*run, "--set", f"operator.intent_file={short}"])
    assert "short.csv column 't' covers 0 to 0.2 s, the run 0 to 0.5 s (too short)" in line
    # a hand without stiffness or damping cannot push
    with pytest.raises(bl.ConfigError, match="operator.hand_stiffness_n_per_m"):
        intended_motion(OperatorParams(intent="force-file", intent_file=str(short), intent_column="f",
                                       hand_stiffness_n_per_m=0.0, hand_damping_n_s_per_m=0.0),
                        t, 0)


def test_the_measured_hybrid_matrix_refuses_a_table_wall_in_one_line(dyadic, capsys):
    # the linear analyses take the curve's local slope (tests/test_plugin_analysis.py); the
    # identified matrix presses the nonlinear wall, whose one stiffness a curve does not have
    line = _refused(capsys, ["transparency", "delay-force-adaptive", "--measure", "--set",
                             "environment.model=table", "--set", f"environment.curve_file={dyadic[0]}",
                             "--out", str(dyadic[0].parent / "tr")])
    assert "environment.model: 'table'" in line and "'linear'" in line
    # the multilateral world's one loop leaves the curves' body out (its compile time)
    line = _refused(capsys, ["run", "multilateral-2m1s", "--set", "environment.1.model=table",
                             "--set", f"environment.1.curve_file={dyadic[0]}", "--quiet",
                             "--no-figures", "--out", str(dyadic[0].parent / "multi")])
    assert "environment.1.model: 'table' is not available in world 'multilateral'" in line


def test_rt_reads_the_simulators_files_with_the_simulators_reader(tmp_path, force_files):
    """``rt``'s recorded intent is the simulator's ``intent = 'file'`` of the same file, bit for
    bit, in each format; and a scenario's force intent reaches rt's simulated hand."""
    import rt_helpers as h

    from bilateral.realtime.devices import SimulatedDevice

    x_mm = 4.0 * FORCE_T
    files = (_csv(tmp_path / "hand.csv", "t [s],x_int [mm]", np.column_stack([FORCE_T, x_mm])),)
    np.savez(tmp_path / "hand.npz", t=FORCE_T, x_int=x_mm, _units='{"t": "s", "x_int": "mm"}')
    savemat(tmp_path / "hand.mat", {"t": FORCE_T, "x_int": x_mm, "units": {"t": "s", "x_int": "mm"}})
    files += (tmp_path / "hand.npz", tmp_path / "hand.mat")
    t = np.arange(503) * 1e-3
    sim = OperatorParams(intent="file", intent_file=str(files[0]))
    want, _ = intended_motion(sim, t[:501], 0)
    for path in files:
        x, v = load_recorded_intent(path, t, until_s=0.5)
        np.testing.assert_array_equal(x[:501], want, err_msg=path.name)
        assert x[-1] == x[500] and v[-1] == 0.0  # past the run: held at rest
    cfg = h.config({"sim.duration_s": 0.5, "operator.intent": "force-file",
                    "operator.intent_file": str(force_files[1]), "operator.intent_column": "f_int"})
    dev = SimulatedDevice(cfg, "master")
    ticks = np.arange(dev.intent_x.shape[1]) * cfg.period_s
    x_set, _ = intended_motion(cfg.scenario.operator, ticks[:501], 0)
    np.testing.assert_array_equal(dev.intent_x[0, :501], x_set)
    assert np.all(dev.intent_x[0, 501:] == x_set[-1])


def test_the_example_reads_its_data_from_its_own_folder(monkeypatch, tmp_path):
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "data" / "foam-press.toml"
    monkeypatch.chdir(tmp_path)  # elsewhere: the files are still found
    sc = bl.load_scenario(example)
    assert sc.environment.curve_file == str(example.parent / "foam-curve.csv")
    assert sc.operator.intent_file == str(example.parent / "hand-force.csv")
    t = np.array([0.0, 2.0, 12.0])
    x_int, _ = intended_motion(sc.operator, t, 0)
    assert x_int[0] == 0.0 and x_int[1] > 0.0   # the recorded push, through the hand's set point


def test_rts_simulated_slave_presses_a_table_wall_as_the_linear_one(dyadic):
    """The real-time slave steps the world's own contact kernel (with the curves): a table on
    the linear line gives its external force and motion bit for bit, a stiffer one pushes
    back harder."""
    import rt_helpers as h

    from bilateral.realtime.devices import SimulatedDevice

    wall = {"sim.duration_s": 0.2, "environment.position_m": 0.0, "environment.stiffness_n_per_m": K,
            "environment.damping_n_s_per_m": D}
    table = {**wall, "environment.model": "table", "environment.curve_file": str(dyadic[2])}
    doubled = dyadic[0].parent / "doubled.csv"
    _csv(doubled, "p [m],f [N]", np.column_stack([DYADIC_P, 2 * K * DYADIC_P]))
    out = []
    for changes in (wall, table, {**table, "environment.curve_file": str(doubled)}):
        dev = SimulatedDevice(h.config(changes), "slave")
        dev.enable()
        dev.write_current(np.array([0.2]))  # about 2 N into the wall at x = 0
        forces = []
        for k in range(1, 150):
            dev.read(k)
            forces.append(dev.truth()[2][0])
        out.append((np.array(forces), dev.truth()[0][0]))
    assert np.all(out[0][0][50:] > 0.0)            # pressed
    np.testing.assert_array_equal(out[1][0], out[0][0])
    assert out[1][1] == out[0][1]
    assert 0.0 < out[2][1] < out[0][1]             # the stiffer curve: a shallower press
