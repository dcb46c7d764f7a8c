"""DOB, RFOB and the Device that runs them, checked against exact discrete plants.

The "exact discrete plant" of a nominal motor is the one whose one-sample balance
is exactly what the observer inverts (errata, discrete-time recipe):

    M_n v[k+1] = M_n v[k] + T (K_n i[k] - d[k])

so that ``d_raw[k+1] = K_n i[k] - M_n (v[k+1] - v[k]) / T = d[k]`` and the observer
output is the ZOH low-pass of the disturbance, delayed by one sample. Every
"exact" assertion below is therefore limited only by rounding: 1e-12 relative.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.devices import (
    N_PARAMS,
    N_STATE,
    P_MAX_CURRENT,
    S_I_PREV,
    S_X_PREV,
    Device,
    EstimatorParams,
    device_actuate,
    device_sense,
    initial_device_state,
    pack_device,
)
from bilateral.filters import lowpass_pole
from bilateral.observers import acceleration_to_current, dob_update, rfob_update
from bilateral.observers.rfob import known_friction

FAST = settings(max_examples=20, deadline=None, derandomize=True, database=None)
T = 1e-3


def simulate_dob_on_nominal_plant(pole, kn, mn, d, a_ref, max_current=1e9):
    """Acceleration control with DOB on the exact discrete nominal plant, exact velocity.

    Returns arrays over samples k = 0..N-1: v[k], d_hat[k], i[k].
    """
    n = len(d)
    v = np.zeros(n + 1)
    tau = np.zeros(n)
    cur = np.zeros(n)
    tau_prev, i_prev, v_prev = 0.0, 0.0, 0.0
    for k in range(n):
        tau[k] = dob_update(pole, kn, mn, T, tau_prev, i_prev, v[k], v_prev)
        cur[k] = acceleration_to_current(a_ref[k], tau[k], mn, kn, max_current)
        v[k + 1] = v[k] + T * (kn * cur[k] - d[k]) / mn
        tau_prev, i_prev, v_prev = tau[k], cur[k], v[k]
    return v, tau, cur


# --------------------------------------------------------------------------- DOB


@FAST
@given(
    d0=st.floats(0.1, 20.0) | st.floats(-20.0, -0.1),
    k0=st.integers(1, 40),
    g=st.floats(50.0, 3000.0),
    mn=st.floats(0.05, 5.0),
    kn=st.floats(0.5, 50.0),
    seed=st.integers(0, 2**16),
)
def test_dob_step_response_matches_exact(d0, k0, g, mn, kn, seed):
    # d_hat[k0 + n] = d0 (1 - a^n), whatever current the controller applies
    a = lowpass_pole(g, T)
    n_total = k0 + 150
    d = np.where(np.arange(n_total) >= k0, d0, 0.0)
    a_ref = np.random.default_rng(seed).uniform(-0.5, 0.5, n_total)
    _, tau, _ = simulate_dob_on_nominal_plant(a, kn, mn, d, a_ref)
    n = np.arange(n_total) - k0
    expected = np.where(n >= 0, d0 * (1.0 - a ** np.maximum(n, 0)), 0.0)
    assert np.max(np.abs(tau - expected)) <= 1e-12 * abs(d0)


def test_dob_step_response_is_not_deadbeat_and_not_delayed_by_two():
    # pin the indexing: one sample after the step the estimate is (1 - a) d0, not d0, not 0
    a = lowpass_pole(1000.0, T)
    d = np.where(np.arange(20) >= 5, 1.0, 0.0)
    _, tau, _ = simulate_dob_on_nominal_plant(a, 10.0, 0.5, d, np.zeros(20))
    assert tau[5] == 0.0
    assert tau[6] == pytest.approx(1.0 - math.exp(-1.0), rel=1e-12)


@FAST
@given(
    mn=st.floats(0.1, 2.0),
    kn=st.floats(1.0, 20.0),
    mass_ratio=st.floats(0.7, 1.4),
    dk_ratio=st.floats(0.03, 0.3) | st.floats(-0.3, -0.03),
    i0=st.floats(0.1, 2.0) | st.floats(-2.0, -0.1),
    g=st.floats(300.0, 3000.0),
)
def test_dob_converges_to_mass_and_force_constant_mismatch(mn, kn, mass_ratio, dk_ratio, i0, g):
    # true plant M x'' = K i (no other force), constant current, exact velocity
    m_true, k_true = mn * mass_ratio, kn * (1.0 + dk_ratio)
    a_true = k_true * i0 / m_true
    dm, dk = m_true - mn, k_true - kn
    a = lowpass_pole(g, T)
    tau, v_prev = 0.0, 0.0
    for k in range(1, 400):
        v = k * T * a_true
        tau = dob_update(a, kn, mn, T, tau, i0, v, v_prev)
        v_prev = v
    corrected = dm * a_true - dk * i0   # eq 12 as derived (E1)
    printed = dm * a_true + dk * i0     # eq 12 as printed
    assert tau == pytest.approx(corrected, rel=1e-9, abs=1e-12)
    # E1: would fail on the printed form (+ΔK i): it is off by 2 |ΔK i0|
    assert abs(tau - printed) >= 1.9 * abs(dk * i0)


@FAST
@given(
    a_ref=st.floats(-1e4, 1e4),
    d_hat=st.floats(-100.0, 100.0),
    mn=st.floats(0.05, 5.0),
    kn=st.floats(0.5, 50.0),
    max_current=st.floats(0.1, 10.0),
)
def test_acceleration_to_current_saturates_and_returns_saturated_value(a_ref, d_hat, mn, kn,
                                                                      max_current):
    raw = (mn * a_ref + d_hat) / kn
    i = acceleration_to_current(a_ref, d_hat, mn, kn, max_current)
    assert -max_current <= i <= max_current
    assert i == pytest.approx(min(max(raw, -max_current), max_current), rel=1e-15, abs=0.0)
    if abs(raw) >= max_current:
        assert abs(i) == max_current and math.copysign(1.0, i) == math.copysign(1.0, raw)


# --------------------------------------------------------------------------- RFOB


def simulate_rfob_plant(kn, mn, viscous, gravity, f_ext, current, g):
    """Exact discrete plant with viscous friction and gravity, and both observers.

    ``M_n v[k+1] = M_n v[k] + T (K_n i[k] - B v[k+1] - G - f[k])``: the known force
    is evaluated at ``v[k+1]``, the sample at which the RFOB removes it, so that the
    RFOB's one-sample balance is exact. The observers start at sample 1 (sample 0
    has no previous sample: before it the motor was not known to be in equilibrium
    under G with zero current). Returns v, f_hat (RFOB), d_hat (DOB).
    """
    n = len(f_ext)
    a = lowpass_pole(g, T)
    v = np.zeros(n + 1)
    f_hat = np.zeros(n)
    tau = np.zeros(n)
    fh, th, i_prev, v_prev = 0.0, 0.0, 0.0, 0.0
    for k in range(n):
        if k > 0:
            fh = rfob_update(a, kn, mn, T, fh, i_prev, v[k], v_prev, viscous * v[k] + gravity)
            th = dob_update(a, kn, mn, T, th, i_prev, v[k], v_prev)
        f_hat[k], tau[k] = fh, th
        v[k + 1] = (mn * v[k] + T * (kn * current[k] - gravity - f_ext[k])) / (mn + T * viscous)
        i_prev, v_prev = current[k], v[k]
    return v, f_hat, tau


@FAST
@given(
    f0=st.floats(0.2, 10.0) | st.floats(-10.0, -0.2),
    k0=st.integers(1, 50),
    viscous=st.floats(0.5, 20.0),
    gravity=st.floats(-5.0, 5.0),
    g=st.floats(100.0, 3000.0),
)
def test_rfob_recovers_external_force_step_exactly_despite_friction_and_gravity(
        f0, k0, viscous, gravity, g):
    kn, mn = 10.0, 0.5
    n_total = k0 + 200
    k = np.arange(n_total)
    f_ext = np.where(k >= k0, f0, 0.0)
    current = 0.5 + 0.2 * np.sin(k / 7.0)
    v, f_hat, tau = simulate_rfob_plant(kn, mn, viscous, gravity, f_ext, current, g)
    a = lowpass_pole(g, T)
    n = k - k0
    expected = np.where(n >= 0, f0 * (1.0 - a ** np.maximum(n, 0)), 0.0)
    assert np.max(np.abs(f_hat - expected)) <= 1e-12 * max(abs(f0), abs(gravity), 1.0)
    # the DOB of the same cut-off reports the low-passed f + B v + G instead
    known = viscous * v[:n_total] + gravity
    filtered_known = np.zeros(n_total)
    y = 0.0
    for j in range(1, n_total):
        y = a * y + (1 - a) * known[j]
        filtered_known[j] = y
    assert np.max(np.abs(tau - (f_hat + filtered_known))) <= 1e-11 * max(abs(f0), abs(gravity), 1.0)
    assert np.max(np.abs(tau - expected)) > 0.05  # the DOB alone does not isolate f0


def test_dob_settles_at_external_plus_viscous_plus_gravity_while_rfob_settles_at_external():
    kn, mn, viscous, gravity, f0, i0 = 10.0, 0.5, 10.0, 1.5, 2.0, 0.8
    n_total = 3000  # velocity time constant M_n / B = 50 samples
    f_ext = np.where(np.arange(n_total) >= 10, f0, 0.0)
    v, f_hat, tau = simulate_rfob_plant(kn, mn, viscous, gravity, f_ext,
                                        np.full(n_total, i0), 1000.0)
    v_ss = (kn * i0 - gravity - f0) / viscous
    assert v[-1] == pytest.approx(v_ss, rel=1e-9)
    assert f_hat[-1] == pytest.approx(f0, rel=1e-9)
    assert tau[-1] == pytest.approx(f0 + viscous * v_ss + gravity, rel=1e-9)


def test_known_friction_is_viscous_plus_saturated_coulomb():
    assert known_friction(2.0, 0.3, 0.002, 0.1) == pytest.approx(2.0 * 0.1 + 0.3)
    assert known_friction(2.0, 0.3, 0.002, -0.1) == pytest.approx(-2.0 * 0.1 - 0.3)
    assert known_friction(2.0, 0.3, 0.002, 0.001) == pytest.approx(2.0 * 0.001 + 0.15)
    assert known_friction(2.0, 0.3, 0.002, 0.0) == 0.0


# --------------------------------------------------------------------------- Device


def test_device_quantises_to_one_micrometre():
    est = EstimatorParams()
    rng = np.random.default_rng(3)
    for x in rng.uniform(-0.05, 0.05, 200):
        dev = Device(est, 12.0, 1e-6, T)
        x_enc = dev.sense(float(x), 0.0)[0]
        steps = x_enc / 1e-6
        assert abs(steps - round(steps)) <= 1e-6
        assert abs(x_enc - x) <= 0.5e-6 * (1 + 1e-9)
    # exactly on a grid point reads itself, half a step rounds up
    dev = Device(est, 12.0, 1e-6, T)
    assert dev.sense(3e-6, 0.0)[0] == pytest.approx(3e-6, abs=1e-18)


@FAST
@given(x0=st.floats(-0.05, 0.05))
def test_device_at_rest_at_its_initial_position_reads_no_motion(x0):
    # the initial state is quantised like the encoder: no velocity kick at the first sample
    dev = Device(EstimatorParams(), 12.0, 1e-6, T, initial_position_m=x0)
    x_enc, v, d_hat, f_hat = dev.sense(x0, 0.0)
    assert dev.state[S_X_PREV, 0] == x_enc
    assert v == 0.0 and d_hat == 0.0 and f_hat == 0.0


def test_device_exact_velocity_source_passes_true_velocity():
    est = EstimatorParams(velocity_source="exact")
    dev = Device(est, 12.0, 1e-6, T)
    a = lowpass_pole(est.dob_cutoff_rad_s, T)
    tau_prev, v_prev, i_prev = 0.0, 0.0, 0.0
    for k, v_true in enumerate([0.0, 0.013, -0.2, 0.3141592653589793, 1e-7]):
        _, v, d_hat, _ = dev.sense(1e-5 * k, v_true)
        assert v == v_true
        expected = dob_update(a, est.nominal_force_constant_n_per_a, est.nominal_mass_kg, T,
                              tau_prev, i_prev, v_true, v_prev)
        assert d_hat == expected
        tau_prev, v_prev = d_hat, v_true
        i_prev = dev.actuate(0.0)


def test_device_pseudo_derivative_source_ignores_true_velocity():
    dev = Device(EstimatorParams(), 12.0, 1e-6, T)
    dev.sense(0.0, float("nan"))
    _, v, _, _ = dev.sense(1e-5, float("nan"))
    p_c = pack_device(EstimatorParams(), 12.0, 1e-6, T)
    assert math.isfinite(v)
    assert v == pytest.approx(p_c[4] * 1e-5, rel=1e-12)  # c (x[1] - x[0]) from rest


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_device_stores_saturated_current_and_dob_sees_it(sign):
    est = EstimatorParams()
    max_force = 12.0
    i_max = max_force / est.nominal_force_constant_n_per_a
    dev = Device(est, max_force, 1e-6, T)
    assert dev.params[P_MAX_CURRENT, 0] == i_max
    dev.sense(0.0, 0.0)
    current = dev.actuate(sign * 1e6)
    assert current == sign * i_max
    assert dev.state[S_I_PREV, 0] == sign * i_max
    # the next DOB update uses the saturated current (otherwise it winds up)
    tau_prev = dev.state[3, 0]
    _, v, d_hat, _ = dev.sense(0.0, 0.0)
    a = lowpass_pole(est.dob_cutoff_rad_s, T)
    expected = dob_update(a, est.nominal_force_constant_n_per_a, est.nominal_mass_kg, T,
                          tau_prev, sign * i_max, v, 0.0)
    assert d_hat == expected
    assert d_hat == pytest.approx(sign * (1 - a) * max_force, rel=1e-12)


def test_device_one_sample_at_a_time_equals_kernels_on_arrays():
    ests = [
        EstimatorParams(),
        EstimatorParams(velocity_discretisation="backward_euler", dob_cutoff_rad_s=300.0),
        EstimatorParams(velocity_source="exact", nominal_mass_kg=0.8, known_gravity_n=1.0),
    ]
    resolutions = [1e-6, 0.0, 5e-6]
    batch = len(ests)
    p0, s0 = 5, 3  # the device lives at an offset inside larger system arrays
    P = np.full((p0 + N_PARAMS + 2, batch), np.nan)
    for b, (est, res) in enumerate(zip(ests, resolutions, strict=True)):
        P[p0:p0 + N_PARAMS, b] = pack_device(est, 12.0, res, T)
    S = np.full((s0 + N_STATE + 1, batch), np.nan)
    x0 = 2.3e-6
    S[s0:s0 + N_STATE] = initial_device_state(P[p0:p0 + N_PARAMS], np.full(batch, x0))
    devices = [Device(est, 12.0, res, T, initial_position_m=x0)
               for est, res in zip(ests, resolutions, strict=True)]
    rng = np.random.default_rng(11)
    n = 300
    t = np.arange(n) * T
    x_true = x0 + 0.003 * np.sin(7.0 * t) + 1e-4 * rng.standard_normal(n)
    v_true = 0.021 * np.cos(7.0 * t)
    acc = rng.uniform(-40.0, 40.0, n)  # large enough to hit the 12 N limit at times
    saturated = 0
    for k in range(n):
        for b in range(batch):
            ref = device_sense(P, p0, S, s0, b, x_true[k], v_true[k])
            one = devices[b].sense(x_true[k], v_true[k])
            assert tuple(one) == tuple(ref)
            i_ref = device_actuate(P, p0, S, s0, b, acc[k])
            i_one = devices[b].actuate(acc[k])
            assert i_one == i_ref
            saturated += abs(i_ref) == P[p0 + P_MAX_CURRENT, b]
            np.testing.assert_array_equal(devices[b].state[:, 0], S[s0:s0 + N_STATE, b])
    assert saturated > 0
    # rows outside the device were not touched
    assert np.all(np.isnan(P[:p0])) and np.all(np.isnan(S[:s0])) and np.all(np.isnan(S[-1]))
