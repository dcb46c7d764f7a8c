"""The DOB residual of eq 69, δτ = (s/g) Q_g τ_dis, against the DOB kernel itself."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.analysis.contact import contact_residual_estimate, dob_residual, dob_residual_response
from bilateral.filters import lowpass_pole
from bilateral.observers import acceleration_to_current, dob_update

FAST = settings(max_examples=15, deadline=None, derandomize=True, database=None)
T = 1e-3


def dob_on_exact_plant(d, g, kn=10.0, mn=0.5):
    """DOB acceleration control on the exact discrete nominal plant (see tests/test_observers.py)."""
    a = lowpass_pole(g, T)
    v = np.zeros(len(d) + 1)
    tau = np.zeros(len(d))
    tau_prev, i_prev, v_prev = 0.0, 0.0, 0.0
    for k in range(len(d)):
        tau[k] = dob_update(a, kn, mn, T, tau_prev, i_prev, v[k], v_prev)
        i = acceleration_to_current(0.0, tau[k], mn, kn, 1e9)
        v[k + 1] = v[k] + T * (kn * i - d[k]) / mn
        tau_prev, i_prev, v_prev = tau[k], i, v[k]
    return tau


@FAST
@given(g=st.floats(100.0, 3000.0), seed=st.integers(0, 2**16))
def test_residual_equals_what_the_dob_kernel_leaves(g, seed):
    rng = np.random.default_rng(seed)
    d = np.cumsum(rng.normal(0.0, 0.1, 300))                  # any disturbance history
    d_hat = dob_on_exact_plant(d, g)
    np.testing.assert_allclose(dob_residual(d, g, T), d - d_hat, rtol=0, atol=1e-10)


@FAST
@given(g=st.floats(200.0, 3000.0), rate=st.floats(1.0, 1e3))
def test_ramp_residual_is_rate_over_g_proportional_to_speed(g, rate):
    # a contact ramp K_e v t: δτ -> r T/(1 - a) = r/g + r T/2 + O(T²), i.e. K_e v / g
    n = int(12 / (g * T)) + 50
    d = rate * T * np.arange(n)
    res = dob_residual(d, g, T)
    a = lowpass_pole(g, T)
    assert res[-1] == pytest.approx(rate * T / (1 - a), rel=1e-9)
    assert res[-1] == pytest.approx(rate / g + rate * T / 2, rel=(g * T) ** 2 / 6 + 1e-9)
    # the same through contact_residual_estimate for a spring approached at speed v
    k_env, v = 2000.0, rate / 2000.0
    assert contact_residual_estimate(k_env, v, g) == pytest.approx(rate / g)


def test_continuous_residual_is_s_over_g_times_q():
    w = np.logspace(0, 4, 50)
    g = 1000.0
    s = 1j * w
    np.testing.assert_allclose(dob_residual_response(w, g), 1 - g / (s + g), rtol=1e-12)
    # small at low frequency (≈ s/g: a derivative), complete above the cut-off
    assert abs(dob_residual_response(np.array([10.0]), g)[0]) == pytest.approx(0.01, rel=1e-3)
