"""The ``fobs`` world: scenarios, the sample loop, metrics, figures and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

import bilateral as bl
from bilateral.analysis.fobs_metrics import best_delay, rise_time
from bilateral.cli import main
from bilateral.errors import ConfigError
from bilateral.observers.comparison import offline_second_derivative
from bilateral.scenarios import Scenario
from bilateral.worlds import fobs as fobs_world

PRESETS = ("fobs-velocity-step", "fobs-velocity-trapezoid", "fobs-acceleration-pulses", "fobs-disturbance")


def test_presets_load_name_their_figure_and_run():
    for name in PRESETS:
        sc = bl.load_scenario(name)
        assert sc.world == "fobs" and sc.figure.startswith("Fig 2.1") and sc.rationale
        traj = bl.simulate(sc.with_changes({"sim.duration_s": 0.3}))
        for signal in fobs_world.SIGNALS:
            assert np.isfinite(traj[signal]).all(), (name, signal)
        assert np.isfinite(traj["a_offline"][0, 2:-2]).all()


def test_batch_equals_single_runs_bit_for_bit():
    sc = bl.load_scenario("fobs-velocity-step").with_changes({"sim.duration_s": 0.5})
    sweep = {"observer.velocity_cutoff_rad_s": [100.0, 200.0, 400.0],
             "drive.mode": ["velocity", "current", "velocity"]}
    batch = bl.simulate(sc, sweep=sweep)
    for b in range(3):
        single = bl.simulate(sc.with_changes({k: v[b] for k, v in sweep.items()} | {"sim.seed": b}))
        for name in single.names:
            np.testing.assert_array_equal(batch[name][b], single[name][0], err_msg=name)


def test_segments_and_record_every_do_not_change_the_run():
    sc = bl.load_scenario("fobs-velocity-trapezoid").with_changes({"sim.duration_s": 2.2})
    full = bl.simulate(sc)
    assert full.t.size > 2000          # more than one 1 s segment
    again = bl.simulate(sc, progress=True)
    np.testing.assert_array_equal(full["v_fobs"], again["v_fobs"])
    decimated = bl.simulate(sc.with_changes({"sim.record_every": 4}))
    np.testing.assert_array_equal(decimated["v_fobs"][0], full["v_fobs"][0, ::4])


def test_functional_observer_velocity_beats_the_filtered_derivative_on_fig_2_16():
    # current-driven motion reaches the functional observer without lag (the error sees only
    # the disturbance); the filtered derivative lags every motion by about 1/g
    traj = bl.simulate(bl.load_scenario("fobs-velocity-step"))
    err_fobs = np.sqrt(np.mean((traj["v_fobs"] - traj["v_true"]) ** 2))
    err_pd = np.sqrt(np.mean((traj["v_pd"] - traj["v_true"]) ** 2))
    assert err_fobs < 0.2 * err_pd
    assert best_delay(traj["v_pd"], traj["v_true"], 1e-3)[0] == pytest.approx(1 / 200, abs=1.5e-3)
    assert best_delay(traj["v_fobs"], traj["v_true"], 1e-3)[0] == 0.0


def test_offline_second_derivative_is_exact_on_quadratics_and_centred():
    t = np.arange(40) * 1e-3
    x = 0.3 + 0.2 * t - 1.7 * t**2
    a = offline_second_derivative(np.stack([x, 2 * x]), 1e-3, 5)
    assert np.isnan(a[:, :2]).all() and np.isnan(a[:, -2:]).all()
    np.testing.assert_allclose(a[:, 2:-2], np.broadcast_to([[-3.4], [-6.8]], (2, 36)), rtol=1e-6)
    # centred: on a cubic it is exact at the centre sample (no lag), x''(t) = 6 c t
    cubic = offline_second_derivative(t**3, 1e-3, 5)
    np.testing.assert_allclose(cubic[2:-2], 6 * t[2:-2], rtol=1e-6, atol=1e-9)
    # window 7 is also exact on quadratics
    np.testing.assert_allclose(offline_second_derivative(x, 1e-3, 7)[3:-3], -3.4, rtol=1e-6)


def test_metric_helpers_measure_known_delay_and_rise():
    t = np.arange(1000) * 1e-3
    truth = np.sin(2 * np.pi * 3 * t)[None]
    delayed = np.sin(2 * np.pi * 3 * (t - 0.007))[None]
    assert best_delay(delayed, truth, 1e-3)[0] == pytest.approx(0.007)
    step = np.where(t >= 0.2, 1.0, 0.0)[None]
    first_order = np.where(t >= 0.2, 1 - np.exp(-(t - 0.2) / 0.01), 0.0)[None]
    # 90 % of a first-order step after ln(10) time constants, within the 5-sample smoothing
    assert rise_time(t, first_order, step, 0.2, 0.5)[0] == pytest.approx(0.023, abs=0.0025)


@pytest.mark.parametrize(("key", "value"), [
    ("observer.velocity_cutoff_rad_s", 0.0),
    ("observer.disturbance_cutoff_rad_s", -5.0),
    ("drive.mode", "torque"),
    ("drive.feedback", "psychic"),
    ("drive.current_times_s", [0.0, 0.2, 0.1]),
    ("drive.current_times_s", [0.1, 0.2]),
    ("drive.velocity_values_m_s", [0.0, 1.0]),
    ("disturbance.values_n", [0.0, 1.0]),
    ("disturbance.interpolation", "cubic"),
    ("comparison.offline_window_samples", 4),
    ("comparison.offline_window_samples", 1),
    ("motor.viscous_n_s_per_m", 5000.0),
    ("controller.force_gain", 1.0),
])
def test_bad_configuration_is_a_config_error_naming_the_key(key, value):
    sc = bl.load_scenario("fobs-disturbance")
    with pytest.raises(ConfigError) as info:
        sc.with_changes({key: value})
    section = key.split(".")[0]
    assert info.value.key.startswith(section) and info.value.allowed


def test_fobs_sections_are_refused_in_the_bilateral_world():
    with pytest.raises(ConfigError, match="drive"):
        Scenario.from_dict({"world": "bilateral", "drive": {"mode": "current"}})


def test_runaway_stops_with_simulation_unstable():
    sc = bl.load_scenario("fobs-acceleration-pulses").with_changes({"sim.runaway_velocity_m_s": 0.05})
    with pytest.raises(bl.SimulationUnstable) as info:
        bl.simulate(sc)
    assert info.value.signal == "v_true"
    assert 0.1 < info.value.time_s < 0.16       # during the first current pulse
    assert np.isnan(info.value.trajectory["v_true"][0, -1])


def test_cli_runs_fobs_velocity_step(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "fobs-velocity-step", "--set", "sim.duration_s=0.6", "--out", str(out)]) == 0
    payload = json.loads((out / "metrics.json").read_text())
    assert payload["world"] == "fobs"
    metrics = payload["metrics"]
    for name in ("v_fobs", "v_pd", "a_fobs", "a_dd", "a_offline", "d_fobs", "d_dob"):
        assert metrics[f"{name}_error_rms"] > 0 and metrics[f"{name}_delay_s"] is not None
    assert metrics["v_fobs_error_rms"] < metrics["v_pd_error_rms"]
    assert (out / "fobs_velocity.png").stat().st_size > 10_000
    assert "v_fobs_error_rms" in capsys.readouterr().out


@pytest.mark.parametrize("feedback", ["pseudo_derivative", "functional_observer", "exact"])
def test_velocity_loop_reaches_each_reference_with_any_feedback(feedback):
    # DOB acceleration control cancels friction and the mass mismatch, so the proportional
    # loop has no steady error; each reference level is held for 0.6 s (30 loop time constants)
    sc = bl.load_scenario("fobs-velocity-step").with_changes({"drive.feedback": feedback})
    traj = bl.simulate(sc)
    d = sc.drive
    for t_start, t_end, level in zip(d.velocity_times_s, (*d.velocity_times_s[1:], sc.sim.duration_s),
                                     d.velocity_values_m_s, strict=True):
        late = (traj.t > t_end - 0.1) & (traj.t < t_end)
        assert np.mean(traj["v_true"][0, late]) == pytest.approx(level, abs=1e-3), (t_start, level)


def test_without_dob_compensation_friction_leaves_a_steady_velocity_error():
    sc = bl.load_scenario("fobs-velocity-step").with_changes({"drive.dob_compensation": False})
    traj = bl.simulate(sc)
    late = (traj.t > 0.7) & (traj.t < 0.8)       # reference 50 mm/s
    # P loop alone: in steady motion K i = F_c + B v with i = M_n K_v (v_ref - v) / K_n, so the
    # speed falls short by (F_c + B v) K_n / (K M_n K_v), about 16 mm/s here
    m, est = sc.motor, sc.estimators
    v = np.mean(traj["v_true"][0, late])
    expected = ((m.coulomb_n + m.viscous_n_s_per_m * v) * est.nominal_force_constant_n_per_a
                / (m.force_constant_n_per_a * est.nominal_mass_kg * sc.drive.velocity_gain_rad_s))
    assert 0.05 - v == pytest.approx(expected, rel=0.02)
