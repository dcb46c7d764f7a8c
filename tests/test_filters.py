"""Discrete filters against the continuous-time transfer functions they stand for.

* the pseudo-derivative ``s g / (s + g)`` (velocity from encoder positions),
  discretised by Tustin or backward Euler;
* the low-pass ``Q_g = g / (s + g)`` of the DOB/RFOB, discretised by the exact
  zero-order-hold map ``y[k] = a y[k-1] + (1 - a) u[k]``, ``a = exp(-gT)``.

Tolerances (thesis values g = 200 rad/s for velocity, g = 1000 rad/s for the DOB,
T = 1 ms; measured worst case in brackets):

=============  ======  ===================  ===================
method         g       band (x pi/T)        bound |mag| / phase
=============  ======  ===================  ===================
Tustin         200     0.3                  0.5 % / 1 deg  (0.31 %, 0.88 deg)
Tustin         1000    0.1                  1 %   / 0.5 deg (0.76 %, 0.14 deg)
backward Euler 200     0.02                 1 %   / 2 deg  (0.90 %, 1.63 deg)
backward Euler 200     0.05                 4 %   / 3 deg  (3.7 %, 2.74 deg)
backward Euler 1000    0.02                 1 %   / 2 deg  (0.21 %, 1.79 deg)
=============  ======  ===================  ===================

Backward Euler carries the half-sample lag ``wT/2`` of any one-sided difference,
so its phase error is already ~0.9 deg at 0.01 pi/T, and it fails the Tustin
bound of 1 % / 2 deg at 0.05 pi/T (asserted below).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.errors import ConfigError
from bilateral.filters import (
    lowpass_pole,
    lowpass_step,
    pseudo_derivative_coefficients,
    pseudo_derivative_continuous,
    pseudo_derivative_response,
    pseudo_derivative_step,
)

FAST = settings(max_examples=25, deadline=None, derandomize=True, database=None)
T_THESIS = 1e-3


def _errors(method, g, T, frac, n=4000):
    """Worst relative magnitude error and phase error (deg) of discrete vs continuous."""
    w = np.linspace(1e-3, frac * math.pi / T, n)
    d = pseudo_derivative_response(w, g, T, method)
    c = pseudo_derivative_continuous(w, g)
    ratio = d / c
    return np.max(np.abs(np.abs(ratio) - 1.0)), np.max(np.abs(np.degrees(np.angle(ratio))))


# --------------------------------------------------------------------------- Tustin warping


@FAST
@given(
    g=st.floats(10.0, 5000.0),
    T=st.sampled_from([1e-4, 5e-4, 1e-3, 2e-3]),
    frac=st.floats(1e-4, 0.95),
)
def test_tustin_pseudo_derivative_is_continuous_response_at_warped_frequency(g, T, frac):
    # Tustin substitutes s = (2/T)(1 - z^-1)/(1 + z^-1); on z = exp(jwT) that is
    # s = j (2/T) tan(wT/2), so the discrete response is the continuous one at the
    # warped frequency, exactly (only rounding left).
    w = frac * math.pi / T
    warped = (2.0 / T) * math.tan(w * T / 2.0)
    d = pseudo_derivative_response(np.array([w]), g, T, "tustin")[0]
    c = pseudo_derivative_continuous(np.array([warped]), g)[0]
    assert abs(d - c) <= 1e-12 * abs(c)


def test_backward_euler_is_not_exact_at_the_warped_frequency():
    # guards the previous test against being vacuous: only Tustin has this property
    g, T = 200.0, T_THESIS
    w = 0.2 * math.pi / T
    warped = (2.0 / T) * math.tan(w * T / 2.0)
    d = pseudo_derivative_response(np.array([w]), g, T, "backward_euler")[0]
    c = pseudo_derivative_continuous(np.array([warped]), g)[0]
    assert abs(d - c) > 1e-2 * abs(c)


def test_pseudo_derivative_coefficients_match_the_stated_maps():
    g, T = 200.0, T_THESIS
    gT = g * T
    assert pseudo_derivative_coefficients(g, T, "tustin") == pytest.approx(
        ((2 - gT) / (2 + gT), 2 * g / (2 + gT)), rel=1e-15)
    assert pseudo_derivative_coefficients(g, T, "backward_euler") == pytest.approx(
        (1 / (1 + gT), g / (1 + gT)), rel=1e-15)
    # both have unit DC gain from velocity: c / (1 - p) * (1 - z^-1) -> derivative
    for method in ("tustin", "backward_euler"):
        p, c = pseudo_derivative_coefficients(g, T, method)
        assert c * T / (1 - p) == pytest.approx(1.0, rel=1e-12)


def test_unknown_pseudo_derivative_method_is_a_config_error():
    with pytest.raises(ConfigError) as err:
        pseudo_derivative_coefficients(200.0, T_THESIS, "forward_euler")
    assert err.value.key == "velocity_discretisation"


# --------------------------------------------------------------------------- bands


@pytest.mark.parametrize(
    "method, g, frac, mag_tol, phase_tol_deg",
    [
        ("tustin", 200.0, 0.05, 0.01, 2.0),      # the brief's example bound
        ("tustin", 200.0, 0.3, 0.005, 1.0),
        ("tustin", 1000.0, 0.1, 0.01, 0.5),
        ("backward_euler", 200.0, 0.02, 0.01, 2.0),
        ("backward_euler", 200.0, 0.05, 0.04, 3.0),
        ("backward_euler", 1000.0, 0.02, 0.01, 2.0),
    ],
)
def test_pseudo_derivative_matches_continuous_within_stated_band(method, g, frac, mag_tol,
                                                                 phase_tol_deg):
    mag, phase = _errors(method, g, T_THESIS, frac)
    assert mag <= mag_tol
    assert phase <= phase_tol_deg


def test_backward_euler_fails_the_tustin_bound_at_five_percent_of_nyquist():
    # g = 200, T = 1 ms, up to 0.05 pi/T: Tustin is within 1 % / 2 deg, backward Euler is not
    mag_t, phase_t = _errors("tustin", 200.0, T_THESIS, 0.05)
    mag_b, phase_b = _errors("backward_euler", 200.0, T_THESIS, 0.05)
    assert mag_t <= 0.01 and phase_t <= 2.0
    assert mag_b > 0.01 and phase_b > 2.0
    assert mag_b > 10 * mag_t and phase_b > 10 * phase_t


# --------------------------------------------------------------------------- time domain


def _steady_state_phasor(y, k, w, T):
    """Least-squares fit ``y[k] = Im(H exp(j w k T))`` and return the complex H."""
    A = np.column_stack([np.sin(w * k * T), np.cos(w * k * T)])
    (re, im), *_ = np.linalg.lstsq(A, y, rcond=None)
    return re + 1j * im


@pytest.mark.parametrize("method", ["tustin", "backward_euler"])
@pytest.mark.parametrize("w", [5.0, 60.0, 200.0, 900.0])
def test_pseudo_derivative_step_sine_steady_state_matches_response(method, w):
    g, T = 200.0, T_THESIS
    p, c = pseudo_derivative_coefficients(g, T, method)
    n = 3000
    k = np.arange(n)
    x = np.sin(w * k * T)
    v = np.zeros(n)
    v_prev, x_prev = 0.0, x[0]
    for j in range(n):
        v_prev = pseudo_derivative_step(p, c, v_prev, x[j], x_prev)
        x_prev = x[j]
        v[j] = v_prev
    start = 1000  # transient p**1000 < 1e-80
    H_fit = _steady_state_phasor(v[start:], k[start:], w, T)
    H = pseudo_derivative_response(np.array([w]), g, T, method)[0]
    assert abs(H_fit - H) <= 1e-9 * abs(H)
    # and sample by sample, not only in the least-squares sense
    assert np.max(np.abs(v[start:] - np.imag(H * np.exp(1j * w * k[start:] * T)))) <= 1e-9 * abs(H)


# --------------------------------------------------------------------------- ZOH low-pass


@FAST
@given(g=st.floats(1.0, 5000.0), T=st.sampled_from([1e-4, 1e-3, 2e-3]), u=st.floats(-100, 100))
def test_lowpass_step_response_is_one_minus_a_to_the_n(g, T, u):
    a = lowpass_pole(g, T)
    assert a == math.exp(-g * T)
    y = 0.0
    for n in range(1, 200):
        y = lowpass_step(a, y, u)
        assert abs(y - u * (1.0 - a**n)) <= 1e-12 * max(1.0, abs(u))


def test_lowpass_is_not_deadbeat_at_gT_equal_one():
    # Forward Euler y[k] = (1 - gT) y[k-1] + gT u[k-1] at gT = 1 reaches the input in one
    # sample (deadbeat) and stays there: it would give y[n] = 1 for all n >= 1.
    # The ZOH map must not: y[n] = 1 - e^-n.
    g, T = 1000.0, 1e-3
    a = lowpass_pole(g, T)
    assert a == pytest.approx(math.exp(-1.0), rel=1e-15)
    assert abs(a - (1.0 - g * T)) > 0.3
    y, out = 0.0, []
    for _ in range(5):
        y = lowpass_step(a, y, 1.0)
        out.append(y)
    expected = [1.0 - math.exp(-n) for n in range(1, 6)]
    assert out == pytest.approx(expected, rel=1e-14)
    assert out[0] < 0.64  # forward Euler would give 1.0 here
    assert all(v < 1.0 for v in out)


@pytest.mark.parametrize("w", [10.0, 300.0, 1000.0, 2500.0])
def test_lowpass_sine_response_matches_its_discrete_transfer_function(w):
    # The ZOH map y[k] = a y[k-1] + (1-a) u[k] has H(z) = (1-a)/(1 - a z^-1); driven by a sine
    # its steady state is that phasor. At low frequency it approaches g/(s+g).
    g, T = 1000.0, 1e-3
    a = lowpass_pole(g, T)
    n = 4000
    k = np.arange(n)
    u = np.sin(w * k * T)
    y = np.zeros(n)
    yy = 0.0
    for j in range(n):
        yy = lowpass_step(a, yy, u[j])
        y[j] = yy
    H = (1 - a) / (1 - a * np.exp(-1j * w * T))
    H_fit = _steady_state_phasor(y[200:], k[200:], w, T)
    assert abs(H_fit - H) <= 1e-10
    Q = g / (1j * w + g)
    # unit DC gain, and the discrete magnitude is close to the continuous one at low w
    if w <= 300.0:
        assert abs(abs(H) / abs(Q) - 1) <= 0.05
