"""The local force loop through the environment carries the round-trip delay (errata E20).

The delay margin of ``p0(s) + p1(s) exp(-sτ)`` is checked against a direct
simulation of the delay-differential equation it stands for
``m x'' + d_h x' + k_h x + K_e x(t - τ) + d_e x'(t - τ) = 0`` (ideal RFOB):
decaying below the margin, growing above it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.analysis.force_loop import (
    crossing_frequencies,
    delay_margin,
    force_loop,
    is_hurwitz,
)

FAST = settings(max_examples=20, deadline=None, derandomize=True, database=None)
HAND = dict(nominal_mass_kg=0.5, force_gain=1.0, hand_mass_kg=0.3, hand_stiffness_n_per_m=400.0,
            hand_damping_n_s_per_m=8.0)


def simulate_dde(mass, damping, stiffness, k_env, d_env, delay, duration=3.0, dt=1e-4):
    """Semi-implicit Euler on the delay-differential equation; returns |x| over the last second."""
    n = int(duration / dt)
    lag = int(round(delay / dt))
    x = np.zeros(n + 1)
    v = np.zeros(n + 1)
    x[0] = 1e-3
    for k in range(n):
        xd = x[k - lag] if k >= lag else 0.0       # the environment saw nothing before t = 0
        vd = v[k - lag] if k >= lag else 0.0
        acc = -(damping * v[k] + stiffness * x[k] + k_env * xd + d_env * vd) / mass
        v[k + 1] = v[k] + dt * acc
        x[k + 1] = x[k] + dt * v[k + 1]
    return np.abs(x[-int(1.0 / dt):]).max(), np.abs(x[: int(1.0 / dt)]).max()


@pytest.mark.parametrize("k_env,d_env", [(1000.0, 0.0), (500.0, 5.0), (3000.0, 0.0)])
def test_delay_margin_matches_a_direct_simulation(k_env, d_env):
    qp = force_loop(**HAND, environment_stiffness_n_per_m=k_env, environment_damping_n_s_per_m=d_env)
    tau = delay_margin(qp)
    assert 0.0 < tau < math.inf
    w = crossing_frequencies(qp)
    # at the margin a root sits on the imaginary axis
    assert min(abs(qp.__class__(qp.p0, qp.p1, tau).evaluate(1j * w))) < 1e-6 * np.abs(qp.p0).max()
    mass = HAND["nominal_mass_kg"] / HAND["force_gain"] + HAND["hand_mass_kg"]
    late_below, early_below = simulate_dde(mass, 8.0, 400.0, k_env, d_env, 0.7 * tau)
    late_above, early_above = simulate_dde(mass, 8.0, 400.0, k_env, d_env, 1.3 * tau)
    assert late_below < early_below
    assert late_above > early_above


@FAST
@given(k_env=st.floats(1.0, 150.0), delay=st.floats(0.0, 2.0))
def test_a_hand_stiffer_than_the_environment_is_stable_for_every_delay(k_env, delay):
    # |p1(jω)| < |p0(jω)| for all ω: min |m(jω)² + d jω + k| = 8 ω0 ≈ 180 N/m here
    qp = force_loop(**HAND, environment_stiffness_n_per_m=k_env, round_trip_delay_s=delay)
    assert crossing_frequencies(qp).size == 0
    assert delay_margin(qp) == math.inf


def test_closing_the_force_loop_on_the_master_does_not_guarantee_stability():
    # E20 (thesis §3.2.1: "Such a structure will guaranty stability"): with a relaxed hand and
    # a 1 kN/m environment the margin is milliseconds, far below a 2 x 500 ms round trip
    for rfob in (math.inf, 1000.0):
        qp = force_loop(**HAND, environment_stiffness_n_per_m=1000.0, round_trip_delay_s=1.0,
                        rfob_cutoff_rad_s=rfob)
        assert delay_margin(qp) < 0.02
        # and the delay-free loop is stable: the delay is what destabilises it
        assert is_hurwitz(np.polyadd(qp.p0, qp.p1))


@FAST
@given(k_hat=st.floats(0.0, 1e5), rfob=st.sampled_from([math.inf, 1000.0, 300.0]))
def test_estimated_force_removes_the_delay_from_the_loop(k_hat, rfob):
    qp = force_loop(**HAND, environment_stiffness_n_per_m=1000.0, round_trip_delay_s=1.0,
                    rfob_cutoff_rad_s=rfob, scheme="estimated", stiffness_estimate_n_per_m=k_hat)
    assert qp.delay_s == 0.0 and not np.any(qp.p1)
    assert is_hurwitz(qp.p0)
    assert delay_margin(qp) == math.inf


def test_bilateral_stability_reports_the_force_loop_of_the_force_scenarios():
    import bilateral as bl
    from bilateral.analysis.stability import stability_report

    local = {v.test: v for v in stability_report(bl.load_scenario("delay-force-local"),
                                                 ["force_loop_delayed", "force_loop_estimated"])}
    # the soft 100 N/m sponge: the delayed local loop is stable for every delay
    assert local["force_loop_delayed"].delay_independent
    adaptive = {v.test: v for v in stability_report(bl.load_scenario("delay-force-adaptive"),
                                                    ["force_loop_delayed", "force_loop_estimated"])}
    # the 1 kN/m wall: the delayed loop would be unstable, the estimated one has no delay in it
    assert adaptive["force_loop_delayed"].stable is False
    assert adaptive["force_loop_estimated"].delay_independent
    assert adaptive["force_loop_estimated"].stable
