"""Errata of the thesis that the observer blocks implement (see docs/errata).

* E1 (eq 12, sign of the ΔK_n i term) is checked in tests/test_observers.py
  (test_dob_converges_to_mass_and_force_constant_mismatch);
* E2 (eq 14): acceleration control integrates the estimation error with a minus
  sign and a 1/M_n factor: ``v_res = v_ref - (1/M_n) ∫ δτ``;
* E3 (eq 15): ``τ̂_ext = Q_gr[K_n I - M_n sV - B V - G]`` — the known friction and
  gravity sit *inside* the low-pass.

Discrete forms (T = 1 ms): ``∫ δτ`` is the sum ``Σ_{j<k} T (d[j] - τ̂[j])`` on the
exact discrete plant ``M_n v[k+1] = M_n v[k] + T (K_n i[k] - d[k])``; ``s`` is the
backward difference ``(1 - z^-1)/T``, the current enters delayed by one sample
(``i[k-1]``) and ``Q_gr`` is the ZOH map ``(1 - a)/(1 - a z^-1)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.devices import Device, EstimatorParams
from bilateral.filters import lowpass_pole
from bilateral.observers import acceleration_to_current, dob_update, rfob_update

FAST = settings(max_examples=15, deadline=None, derandomize=True, database=None)
T = 1e-3


# --------------------------------------------------------------------------- E2


def _acceleration_control_exact_velocity(kn, mn, g, d, a_ref):
    """DOB acceleration control on the exact discrete nominal plant, exact velocity."""
    a = lowpass_pole(g, T)
    n = len(d)
    v = np.zeros(n + 1)
    tau = np.zeros(n)
    tau_prev, i_prev, v_prev = 0.0, 0.0, 0.0
    for k in range(n):
        tau[k] = dob_update(a, kn, mn, T, tau_prev, i_prev, v[k], v_prev)
        i = acceleration_to_current(a_ref[k], tau[k], mn, kn, 1e9)
        v[k + 1] = v[k] + T * (kn * i - d[k]) / mn
        tau_prev, i_prev, v_prev = tau[k], i, v[k]
    return v, tau


def _acceleration_control_device(kn, mn, g, d, a_ref):
    """The same loop through a Device: encoder, Tustin pseudo-derivative, DOB."""
    est = EstimatorParams(nominal_mass_kg=mn, nominal_force_constant_n_per_a=kn,
                          dob_cutoff_rad_s=g)
    dev = Device(est, 1e9, 1e-6, T)
    n = len(d)
    v = np.zeros(n + 1)
    x = 0.0
    tau = np.zeros(n)
    for k in range(n):
        _, _, tau[k], _ = dev.sense(x, v[k])
        i = dev.actuate(a_ref[k])
        v[k + 1] = v[k] + T * (kn * i - d[k]) / mn
        x += T * v[k + 1]
    return v, tau


@FAST
@given(
    d0=st.floats(0.5, 10.0) | st.floats(-10.0, -0.5),
    k0=st.integers(0, 30),
    kn=st.floats(1.0, 20.0),
    mn=st.floats(0.1, 2.0),
    g=st.floats(100.0, 2000.0),
    seed=st.integers(0, 2**16),
    loop=st.sampled_from(["exact_velocity", "device"]),
)
def test_acceleration_control_velocity_error_is_minus_integral_of_estimation_error(
        d0, k0, kn, mn, g, seed, loop):
    n = 400
    k = np.arange(n)
    rng = np.random.default_rng(seed)
    d = np.where(k >= k0, d0, 0.0) + 0.5 * np.sin(2 * np.pi * k / 97.0)
    a_ref = rng.uniform(-2.0, 2.0, n)
    run = _acceleration_control_exact_velocity if loop == "exact_velocity" else \
        _acceleration_control_device
    v_res, tau = run(kn, mn, g, d, a_ref)
    v_ref = np.concatenate([[0.0], np.cumsum(T * a_ref)])
    int_dtau = np.concatenate([[0.0], np.cumsum(T * (d - tau))])  # Σ_{j<k} T δτ[j]
    corrected = v_ref - int_dtau / mn
    assert np.max(np.abs(v_res - corrected)) <= 1e-12
    # E2: would fail on the printed form (v_res = v_ref + ∫δτ), and on the sign alone
    deviation = np.max(np.abs(v_res - v_ref))
    assert deviation > 1e-4
    assert np.max(np.abs(v_res - (v_ref + int_dtau))) > 0.5 * deviation
    assert np.max(np.abs(v_res - (v_ref + int_dtau / mn))) > 1.5 * deviation


def test_acceleration_control_position_error_is_minus_double_integral():
    # x_res = x_ref - (1/M_n) ∫∫ δτ, with the same (rectangle) integration for both
    kn, mn, g = 10.0, 0.5, 1000.0
    n = 500
    k = np.arange(n)
    d = np.where(k >= 20, 3.0, 0.0)
    a_ref = 0.5 * np.cos(k / 30.0)
    v_res, tau = _acceleration_control_exact_velocity(kn, mn, g, d, a_ref)
    v_ref = np.concatenate([[0.0], np.cumsum(T * a_ref)])
    x_res = np.concatenate([[0.0], np.cumsum(T * v_res[1:])])
    x_ref = np.concatenate([[0.0], np.cumsum(T * v_ref[1:])])
    inner = np.cumsum(T * (d - tau))                  # ∫_0^ψ δτ, at ψ = t_{m+1}
    double = np.concatenate([[0.0], np.cumsum(T * inner)])
    assert np.max(np.abs(x_res - (x_ref - double / mn))) <= 1e-13
    # E2: would fail on the printed sign (+ the double integral)
    assert np.max(np.abs(x_res - (x_ref + double / mn))) > 1.5 * np.max(np.abs(x_res - x_ref))


# --------------------------------------------------------------------------- E3


def _steady_phasor(y, k, w):
    A = np.column_stack([np.sin(w * k * T), np.cos(w * k * T)])
    (re, im), *_ = np.linalg.lstsq(A, y, rcond=None)
    return re + 1j * im


@pytest.mark.parametrize("w", [5.0, 20.0, 50.0, 100.0, 600.0])
def test_rfob_frequency_response_is_q_applied_to_the_corrected_eq15(w):
    # feed the kernel arbitrary sinusoidal I, V and a constant G: it is the linear map
    #   f_hat = Q_d [K_n z^-1 I - M_n (1 - z^-1)/T V - B V - G]
    kn, mn, viscous, gravity, g = 10.0, 0.5, 5.0, 1.3, 1000.0
    a = lowpass_pole(g, T)
    I_c, V_c = 0.3 + 0.1j, 0.02 - 0.01j
    n = 3000
    k = np.arange(n)
    i = np.imag(I_c * np.exp(1j * w * k * T))
    v = np.imag(V_c * np.exp(1j * w * k * T))
    f = np.zeros(n)
    fh = 0.0
    for j in range(1, n):
        fh = rfob_update(a, kn, mn, T, fh, i[j - 1], v[j], v[j - 1], viscous * v[j] + gravity)
        f[j] = fh
    z = np.exp(1j * w * T)
    Qd = (1 - a) / (1 - a / z)
    H_d = Qd * (kn * I_c / z - mn * (1 - 1 / z) / T * V_c - viscous * V_c)
    start = 100
    H_fit = _steady_phasor(f[start:] + gravity, k[start:], w)   # Q_d(1) = 1: the G term is -G
    assert abs(H_fit - H_d) <= 1e-10 * abs(H_d)
    # ... which is eq 15 (corrected) in continuous time, up to one sample of phase
    if w <= 100.0:
        H_c = g / (1j * w + g) * (kn * I_c - mn * 1j * w * V_c - viscous * V_c)
        scale = abs(kn * I_c) + abs(mn * w * V_c) + abs(viscous * V_c)
        assert abs(H_d - H_c) <= w * T * scale


@pytest.mark.parametrize("viscous, gravity", [(0.0, 0.0), (5.0, 1.3), (20.0, -2.0)])
def test_rfob_response_to_sinusoidal_external_force_is_q_alone(viscous, gravity):
    # exact discrete plant with friction and gravity (evaluated at v[k+1], as the RFOB
    # removes them), sinusoidal external force: f_hat = Q_d z^-1 F whatever B, G, current
    kn, mn, g, w = 10.0, 0.5, 1000.0, 300.0
    a = lowpass_pole(g, T)
    n = 3000
    k = np.arange(n)
    force = 2.0 * np.sin(w * k * T)
    current = 0.4 + 0.2 * np.sin(17.0 * k * T)
    v = np.zeros(n + 1)
    f_hat = np.zeros(n)
    tau = np.zeros(n)
    fh = th = 0.0
    for j in range(n):
        if j > 0:
            fh = rfob_update(a, kn, mn, T, fh, current[j - 1], v[j], v[j - 1],
                             viscous * v[j] + gravity)
            th = dob_update(a, kn, mn, T, th, current[j - 1], v[j], v[j - 1])
        f_hat[j], tau[j] = fh, th
        v[j + 1] = (mn * v[j] + T * (kn * current[j] - gravity - force[j])) / (mn + T * viscous)
    z = np.exp(1j * w * T)
    H = (1 - a) / (1 - a / z) / z
    expected = np.imag(2.0 * H * np.exp(1j * w * k * T))
    assert np.max(np.abs(f_hat[50:] - expected[50:])) <= 1e-11
    Q = g / (1j * w + g)
    assert abs(abs(H) / abs(Q) - 1) <= 0.01                 # magnitude: 0.36 % at 300 rad/s
    assert 0 <= np.angle(Q / H) <= w * T                    # phase: lags Q by < one sample
    if viscous > 0:
        # E3: would fail on a form that subtracts B v + G outside Q_gr (time and Laplace
        # forms mixed): d_hat - (B v + G) is not the RFOB estimate
        mixed = tau - (viscous * v[:n] + gravity)
        assert np.max(np.abs(mixed[50:] - f_hat[50:])) > 1e-3
        assert np.max(np.abs(mixed[50:] - expected[50:])) > 1e-3


def test_rfob_equals_dob_minus_low_passed_known_force():
    # E3: the known terms are filtered by the same Q_gr: RFOB = DOB - Q_gr[B V + G]
    rng = np.random.default_rng(5)
    a = lowpass_pole(700.0, T)
    kn, mn, viscous, gravity = 10.0, 0.5, 3.0, 0.7
    fh = th = y = 0.0
    v_prev = 0.0
    for _ in range(300):
        i_prev, v = rng.uniform(-1, 1), rng.uniform(-0.1, 0.1)
        known = viscous * v + gravity
        fh = rfob_update(a, kn, mn, T, fh, i_prev, v, v_prev, known)
        th = dob_update(a, kn, mn, T, th, i_prev, v, v_prev)
        y = a * y + (1 - a) * known
        assert fh == pytest.approx(th - y, abs=1e-12)
        v_prev = v
    assert math.isfinite(fh)
