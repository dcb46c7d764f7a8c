"""The functional observer of thesis §2.4 (Fig 2.15, Table 2.3): properties from its derivation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

import bilateral as bl
from bilateral.errors import ConfigError
from bilateral.observers import functional as fo
from bilateral.scenarios import Scenario

T = 1e-3
KN, MN = 10.0, 0.5
B = KN / MN

# the true plant equals the nominal one, no friction, ideal encoder: every error is the observer's
IDEAL = {
    "motor": {"mass_kg": MN, "force_constant_n_per_a": KN, "viscous_n_s_per_m": 0.0,
              "coulomb_n": 0.0, "static_n": 0.0, "max_force_n": 1e3},
    "encoder": {"resolution_m": 0.0},
}


def ideal(duration_s=0.6, drive=None, disturbance=None, **sections) -> Scenario:
    data = {"world": "fobs", "sim": {"duration_s": duration_s}, **IDEAL,
            "drive": drive or {"mode": "current"}, **sections}
    if disturbance is not None:
        data["disturbance"] = disturbance
    return Scenario.from_dict(data)


RANDOM_CURRENT = {"mode": "current", "current_times_s": [0.0, 0.05, 0.12, 0.2, 0.31, 0.4, 0.47],
                  "current_values_a": [0.3, -0.5, 0.8, 0.0, -0.2, 0.6, -0.4]}
OTHER_CURRENT = {"mode": "current", "current_times_s": [0.0, 0.1, 0.3],
                 "current_values_a": [0.0, -0.7, 0.4], "current_interpolation": "linear"}
VELOCITY_LOOP = {"mode": "velocity", "velocity_times_s": [0.0, 0.1, 0.35],
                 "velocity_values_m_s": [0.0, 0.08, -0.05]}
STEPS = {"times_s": [0.0, 0.15, 0.3, 0.45], "values_n": [0.0, 1.5, -0.8, 0.4]}


def errors(traj, b=0):
    return {"v": traj["v_fobs"][b] - traj["v_true"][b], "a": traj["a_fobs"][b] - traj["a_true"][b],
            "d": traj["d_fobs"][b] - traj["d_true"][b]}


# --- the estimation error depends on the disturbance only (eq 45) -------------------------


def test_estimation_error_does_not_depend_on_the_current():
    drives = (RANDOM_CURRENT, OTHER_CURRENT, VELOCITY_LOOP, {"mode": "current"})
    runs = [bl.simulate(ideal(drive=d, disturbance=STEPS)) for d in drives]
    # the currents really differ, and move the motor a lot compared with the disturbance alone
    assert np.ptp(runs[0]["i"][0]) > 1.0 and np.abs(runs[0]["v_true"][0]).max() > 0.1
    ref = errors(runs[3])        # disturbance alone, no current
    tolerance = {"v": 1e-9, "a": 1e-7, "d": 1e-6}
    for run in runs[:3]:
        for key, err in errors(run).items():
            np.testing.assert_allclose(err, ref[key], rtol=0, atol=tolerance[key], err_msg=key)
    # and without a disturbance the estimates are exact, whatever the current
    exact = errors(bl.simulate(ideal(drive=RANDOM_CURRENT)))
    for key, err in exact.items():
        assert np.abs(err).max() < tolerance[key], key


def test_velocity_error_after_a_disturbance_step_follows_the_closed_form():
    force, k0 = 1.5, 100
    traj = bl.simulate(ideal(drive=RANDOM_CURRENT, disturbance={"times_s": [0.0, k0 * T],
                                                                "values_n": [0.0, force]}))
    g = traj_g = 200.0
    tau = -force                 # M_n x'' = K_n i - tau_dis: a push in +x is a negative disturbance
    p, _ = fo.tustin_lowpass_coefficients(g, T)
    n = np.arange(traj.t.size - k0)
    # sampled form of (tau / M_n) t exp(-g t): (tau/M_n) 4T/(2+gT)^2 n p^(n-1)
    expected = tau / MN * 4 * T / (2 + traj_g * T) ** 2 * n * p ** np.maximum(n - 1, 0)
    err = traj["v_fobs"][0] - traj["v_true"][0]
    assert np.abs(err[:k0]).max() < 1e-12
    peak = np.abs(expected).max()
    np.testing.assert_allclose(err[k0:], expected, rtol=0, atol=1e-9 * peak)
    # E9: estimate - truth = +H_d T_dis, so the error has the sign of tau_dis (the printed
    # Z - Z_hat = H_d T_dis would give the opposite sign)
    assert np.sign(err[k0 + int(round(1 / (g * T)))]) == np.sign(tau)
    # and it is the continuous t exp(-g t) to within 1.5 % of its peak
    t = n * T
    continuous = tau / MN * t * np.exp(-g * t)
    assert np.abs(err[k0:] - continuous).max() < 0.015 * peak
    assert peak == pytest.approx(abs(tau) / (MN * g * np.e), rel=0.01)


def test_constant_disturbance_leaves_no_steady_error():
    # a constant disturbance from 0.1 s on, with the motor driven hard meanwhile
    traj = bl.simulate(ideal(duration_s=0.6, drive=RANDOM_CURRENT,
                             disturbance={"times_s": [0.0, 0.1], "values_n": [0.0, 2.0]}))
    late = traj.t > 0.35     # 50 time constants of the slowest (200 rad/s) configuration
    for key, err in errors(traj).items():
        assert np.abs(err[:][late]).max() < {"v": 1e-10, "a": 1e-8, "d": 1e-7}[key], key
        assert np.abs(err).max() > {"v": 1e-3, "a": 0.5, "d": 0.5}[key], key  # the transient was there


def test_disturbance_configuration_delivers_q_squared_of_the_disturbance():
    force, k0 = 2.0, 80
    traj = bl.simulate(ideal(drive=OTHER_CURRENT, disturbance={"times_s": [0.0, k0 * T],
                                                               "values_n": [0.0, force]}))
    p, c = fo.tustin_lowpass_coefficients(1000.0, T)
    step = np.where(np.arange(traj.t.size) >= k0, -force, 0.0)
    # sampled Q^2: 2c^2 (z^-1 + z^-2) / (1 - p z^-1)^2 on the held disturbance (E11: output Q_g^2 tau)
    expected = lfilter([0.0, 2 * c * c, 2 * c * c], [1.0, -2 * p, p * p], step)
    np.testing.assert_allclose(traj["d_fobs"][0], expected, rtol=0, atol=1e-7)
    # two filters are slower than the DOB's one at equal g (thesis §2.4.3): below 1 - a^n throughout
    a = np.exp(-1000.0 * T)
    n = np.arange(1, 8)
    assert np.all(np.abs(traj["d_fobs"][0][k0 + n]) < force * (1 - a**n))


# --- discretisation: the discrete observer against the continuous transfer functions -----

NYQUIST_FRACTION = 0.1       # up to 314 rad/s at 1 kHz
TOLERANCE = 0.02             # relative error of the frequency response
CASES = (("velocity", 200.0), ("acceleration", 200.0), ("disturbance", 1000.0))


def _omega():
    return np.linspace(1.0, NYQUIST_FRACTION * np.pi / T, 400)


@pytest.mark.parametrize(("configuration", "g"), CASES)
def test_position_path_matches_the_continuous_h2(configuration, g):
    coeffs = fo.pack_functional_observer(configuration, g, KN, MN, T)
    h2_d, _ = fo.discrete_responses(coeffs, _omega(), T)
    h2_c, _ = fo.continuous_responses(configuration, g, KN, MN, _omega())
    assert np.max(np.abs(h2_d - h2_c) / np.abs(h2_c)) < TOLERANCE


@pytest.mark.parametrize(("configuration", "g"), CASES)
def test_current_path_matches_the_continuous_h1_on_the_held_current(configuration, g):
    coeffs = fo.pack_functional_observer(configuration, g, KN, MN, T)
    _, h1_d = fo.discrete_responses(coeffs, _omega(), T)
    h1_held = fo.held_current_response(configuration, g, KN, MN, _omega(), T)
    assert np.max(np.abs(h1_d - h1_held) / np.abs(h1_held)) < TOLERANCE


def test_matched_pole_lowpass_fails_the_frequency_response_test():
    # y[k] = a y[k-1] + (1-a) u[k] in place of Tustin: ~10 % velocity gain error at g = 200 (errata)
    g = 200.0
    coeffs = fo.pack_functional_observer("velocity", g, KN, MN, T)
    z = np.exp(1j * _omega() * T)
    a = np.exp(-g * T)
    q = (1 - a) / (1 - a / z)
    h2_matched = coeffs[fo.C_OUT_X] + q * (coeffs[fo.C_F2_X] + q * coeffs[fo.C_F1_X])
    h2_c, _ = fo.continuous_responses("velocity", g, KN, MN, _omega())
    gain = np.abs(h2_matched) / np.abs(h2_c)
    assert np.max(np.abs(h2_matched - h2_c) / np.abs(h2_c)) > 5 * TOLERANCE
    assert gain.min() < 0.9


@pytest.mark.parametrize(("configuration", "g"), CASES)
def test_sampled_observer_error_is_independent_of_the_current_exactly(configuration, g):
    # sampled nominal plant with the current held: X/I = b T^2 (z+1) / (2 (z-1)^2)
    coeffs = fo.pack_functional_observer(configuration, g, KN, MN, T)
    w = np.linspace(1.0, 0.95 * np.pi / T, 500)
    z = np.exp(1j * w * T)
    h2_d, h1_d = fo.discrete_responses(coeffs, w, T)
    x_per_i = B * T**2 * (z + 1) / (2 * (z - 1) ** 2)
    truth_per_i = {"velocity": B * T / (z - 1), "acceleration": B / z, "disturbance": 0 * z}[configuration]
    scale = np.abs(B * T / (z - 1)) * {"velocity": 1, "acceleration": g, "disturbance": MN * g}[configuration]
    assert np.max(np.abs(h1_d + h2_d * x_per_i - truth_per_i) / scale) < 1e-9


# --- Table 2.3 and erratum E10 ------------------------------------------------------------


@pytest.mark.parametrize(("configuration", "alpha", "beta"),
                         (("velocity", 0.0, 1.0), ("acceleration", 1.0, 0.0)))
def test_table_2_3_realises_the_corrected_eq_53(configuration, alpha, beta):
    g = 300.0
    s = 1j * _omega()
    h2_c, h1_c = fo.continuous_responses(configuration, g, KN, MN, _omega())
    h1_corrected = KN * (alpha * s**2 + (beta + 2 * g * alpha) * s) / (MN * (s + g) ** 2)
    h2_eq53 = g * s * ((g * alpha + 2 * beta) * s + g * beta) / (s + g) ** 2
    np.testing.assert_allclose(h1_c, h1_corrected, rtol=1e-9)
    np.testing.assert_allclose(h2_c, h2_eq53, rtol=1e-9)
    # eq 53 as printed (K_n on the alpha s^2 term only) is not what Table 2.3 realises
    h1_printed = (KN * alpha * s**2 + (beta + 2 * g * alpha) * s) / (MN * (s + g) ** 2)
    assert np.max(np.abs(h1_printed - h1_c) / np.abs(h1_c)) > 0.5


def _replay(traj, configuration, g, sigma=None):
    """Run the observer kernel offline over a logged encoder and current record."""
    coeffs = fo.pack_functional_observer(configuration, g, KN, MN, T, sigma=sigma)
    x, i = traj["x_enc"][0], traj["i"][0]
    y1, y2 = fo.initial_filter_state(coeffs, x[0])
    z_hat = np.zeros_like(x)
    x_prev, i_prev = x[0], 0.0
    for k in range(x.size):
        z_hat[k], y1, y2 = fo.functional_observer_step(coeffs, y1, y2, x[k], x_prev, i_prev)
        x_prev, i_prev = x[k], i[k]
    return z_hat


@pytest.mark.parametrize("configuration", ("velocity", "acceleration"))
def test_printed_h1_makes_the_error_depend_on_the_current(configuration):
    traj = bl.simulate(ideal(duration_s=0.4, drive=RANDOM_CURRENT))   # no disturbance at all
    truth = traj["v_true" if configuration == "velocity" else "a_true"][0]
    g = 200.0
    corrected = _replay(traj, configuration, g)
    np.testing.assert_array_equal(corrected, traj["v_fobs" if configuration == "velocity" else "a_fobs"][0])
    printed = _replay(traj, configuration, g, sigma=fo.printed_sigma(configuration, g, KN, MN))
    scale = np.abs(truth).max()
    assert np.abs(corrected - truth).max() < 1e-9 * scale
    assert np.abs(printed - truth).max() > 0.02 * scale    # 5 % (velocity), 140 % (acceleration) of the peak


def test_unknown_configuration_is_a_config_error():
    with pytest.raises(ConfigError, match="configuration"):
        fo.table_2_3("jerk", 200.0, KN, MN)
    with pytest.raises(ConfigError, match="velocity_cutoff_rad_s"):
        fo.FunctionalObserverParams(velocity_cutoff_rad_s=0.0)


def test_without_current_the_acceleration_configuration_is_the_double_filtered_derivative():
    # H2 of the acceleration configuration is g^2 s^2/(s+g)^2 = (s g/(s+g))^2: with no current
    # the functional observer has nothing to add, so a disturbance-driven acceleration is
    # estimated exactly as well (and as late) as by the double-filtered derivative
    sc = bl.load_scenario("fobs-acceleration-pulses").with_changes({
        "drive.current_times_s": [0.0], "drive.current_values_a": [0.0],
        "disturbance.times_s": [0.0, 0.1, 0.15, 0.5, 0.55],
        "disturbance.values_n": [0.0, 2.0, 0.0, -2.0, 0.0]})
    traj = bl.simulate(sc)
    assert np.all(traj["i"] == 0.0) and np.abs(traj["a_true"]).max() > 2.0
    np.testing.assert_allclose(traj["a_fobs"], traj["a_dd"], rtol=0, atol=1e-9)
