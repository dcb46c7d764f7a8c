"""Force control under delay (thesis §3.2, eqs 77-83; errata E18, E19, E21).

For a linear spring ``F_s = K_e x_e`` the corrected adaptation gives
``K̃[j] = K̃[j-1] (1 - T γ_eff x_e[j]²)`` exactly, and in the continuous limit
``K̃(t) = K̃(0) exp(-γ ∫ x_e² dt)``; the printed eq 83 gives the same with a plus
sign, i.e. divergence.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.controllers.force_delay import (
    ForceFeedbackParams,
    StiffnessAdaptationParams,
    StiffnessEstimator,
    master_force_acceleration,
    pack_force_feedback,
)
from bilateral.errors import ConfigError

FAST = settings(max_examples=15, deadline=None, derandomize=True, database=None)
T = 1e-3


def presses(n_contacts: int, depth_m: float, seed: int, period_s: float = T):
    """Slave positions of repeated presses into a wall at 0: smooth bumps of random depth."""
    rng = np.random.default_rng(seed)
    pieces = []
    for _ in range(n_contacts):
        width = rng.uniform(0.3, 0.8)
        gap = rng.uniform(0.2, 0.6)
        tt = np.arange(0.0, width, period_s)
        depth = depth_m * rng.uniform(0.5, 1.0)
        pieces.append(-0.001 + (depth + 0.001) * np.sin(np.pi * tt / width) ** 2)
        pieces.append(np.full(int(gap / period_s), -0.001))
    return np.concatenate(pieces)


@FAST
@given(k_true=st.floats(100.0, 20000.0), gamma=st.floats(1e4, 1e6),
       law=st.sampled_from(["normalised", "gradient"]), seed=st.integers(0, 2**16))
def test_stiffness_error_is_the_product_and_the_exponential_of_integrated_squared_deformation(
        k_true, gamma, law, seed):
    params = StiffnessAdaptationParams(gain_1_per_m2_s=gamma, law=law, normalisation_1_per_m2=1e4)
    est = StiffnessEstimator(params, T, wall_position_m=0.0)
    x_s = presses(3, 0.003, seed)
    x_e = np.maximum(0.0, x_s)
    k_hat = np.array([est.update(x, k_true * e) for x, e in zip(x_s, x_e, strict=True)])
    err = k_true - k_hat                                    # K̃ = K_e - K̂ (E18)
    step = T * gamma * x_e**2
    if law == "normalised":
        step = step / (1.0 + 1e4 * x_e**2)
    step = np.minimum(step, 1.0)
    exact = (k_true - 10.0) * np.cumprod(1.0 - step)
    np.testing.assert_allclose(err, exact, rtol=1e-9, atol=1e-9 * k_true)
    # continuous limit K̃(0) exp(-∫ γ_eff x_e² dt): the per-step difference is O(step²)
    cont = (k_true - 10.0) * np.exp(-np.cumsum(step))
    bound = np.cumsum(step**2)                              # |log(1 - s) + s| <= s² for s <= 1/2
    assert np.all(np.abs(np.log(np.abs(err) / np.abs(cont))) <= bound + 1e-12)


def test_estimate_converges_to_true_stiffness_over_contacts_and_holds_in_free_motion():
    params = StiffnessAdaptationParams()                    # K̂(0) = 10 N/m (E21), γ = 1e6
    est = StiffnessEstimator(params, T, wall_position_m=0.0)
    assert est.stiffness == 10.0
    k_true = 2000.0
    x_s = presses(8, 0.003, seed=1)
    errors_after_contact = []
    in_contact = False
    for x in x_s:
        est.update(x, k_true * max(0.0, x))
        if x > 0:
            in_contact = True
        elif in_contact:
            in_contact = False
            errors_after_contact.append(abs(k_true - est.stiffness))
            k_before = est.stiffness
            est.update(-0.001, 0.0)                          # free motion: no change
            assert est.stiffness == k_before
    errors = np.array(errors_after_contact)
    assert len(errors) == 8
    assert np.all(np.diff(errors) < 0)                      # every contact improves it
    assert errors[0] > 0.05 * (k_true - 10.0)               # the first contact is not enough (Fig 3.13)
    assert errors[-1] < 0.01 * k_true                       # converged after a few
    # E18: the printed error K_o - K̂ does not vanish, it tends to K_o - K_e
    assert abs((10.0 - est.stiffness) - (10.0 - k_true)) < 0.01 * k_true


def test_printed_eq_83_diverges():
    # K̂ = K_o + ∫(α x_e² K̂ - α x_e F): K̃' = +α x_e² K̃ (E19)
    alpha, k_true = 1e6, 2000.0
    x_e = np.maximum(0.0, presses(4, 0.003, seed=2))
    k_printed = 10.0
    k_corrected = StiffnessEstimator(StiffnessAdaptationParams(law="gradient", gain_1_per_m2_s=alpha),
                                     T, 0.0)
    for e in x_e:
        k_printed += T * (alpha * e * e * k_printed - alpha * e * k_true * e)
        k_corrected.update(e, k_true * e)
    grow = np.exp(alpha * T * np.sum(x_e**2))
    assert grow > 10
    assert abs(k_true - k_printed) > 0.5 * grow * (k_true - 10.0)
    # the corrected law contracts by the same factor: K̃ <= K̃(0) exp(-γ ∫ x_e² dt)
    assert abs(k_true - k_corrected.stiffness) <= (k_true - 10.0) / grow


def test_pairs_from_the_same_slave_instant_are_unbiased_and_shifted_pairs_are_not():
    # the pair (x_e[j], F_s[j]) must be taken at one slave instant; pairing the delayed force
    # with a later deformation (500 samples apart) converges to a wrong value
    k_true = 2000.0
    x_e = np.maximum(0.0, presses(8, 0.003, seed=3))
    f_s = k_true * x_e
    same = StiffnessEstimator(StiffnessAdaptationParams(), T, 0.0)
    shifted = StiffnessEstimator(StiffnessAdaptationParams(), T, 0.0)
    lag = 500
    for j in range(len(x_e)):
        same.update(x_e[j], f_s[j])
        shifted.update(x_e[j], f_s[j - lag] if j >= lag else 0.0)
    assert abs(same.stiffness - k_true) < 0.01 * k_true
    assert abs(shifted.stiffness - k_true) > 0.2 * k_true


def test_an_old_pair_is_never_used_twice_and_frozen_keeps_k_o():
    est = StiffnessEstimator(StiffnessAdaptationParams(), T, 0.0)
    k1 = est.update(0.002, 4.0)
    assert k1 > 10.0
    assert est.update(0.002, 4.0, is_new=False) == k1
    frozen = StiffnessEstimator(StiffnessAdaptationParams(law="frozen"), T, 0.0)
    assert frozen.update(0.002, 4.0) == 10.0


def test_gradient_step_is_bounded_where_the_plain_law_would_diverge():
    # T γ x_e² = 3 > 2: the plain recursion K̃ <- (1 - 3) K̃ diverges; the bounded step is deadbeat
    gamma = 3.0 / (T * 0.002**2)
    est = StiffnessEstimator(StiffnessAdaptationParams(law="gradient", gain_1_per_m2_s=gamma), T, 0.0)
    k_true = 1000.0
    plain = 10.0
    for _ in range(20):
        est.update(0.002, k_true * 0.002)
        plain += T * gamma * 0.002 * (k_true * 0.002 - plain * 0.002)
    assert est.stiffness == pytest.approx(k_true, rel=1e-12)
    assert abs(plain - k_true) > 1e6


def test_normalised_law_refuses_a_gain_that_can_diverge():
    with pytest.raises(ConfigError, match="gain_1_per_m2_s"):
        StiffnessEstimator(StiffnessAdaptationParams(gain_1_per_m2_s=3e7, normalisation_1_per_m2=1e4),
                           T, 0.0)
    with pytest.raises(ConfigError, match="initial_stiffness_n_per_m"):
        StiffnessAdaptationParams(initial_stiffness_n_per_m=1e7, max_stiffness_n_per_m=1e6)


def test_estimate_is_projected_onto_non_negative_stiffness():
    est = StiffnessEstimator(StiffnessAdaptationParams(law="gradient", gain_1_per_m2_s=1e8), T, 0.0)
    est.update(0.003, -50.0)                                  # a spurious pulling force
    assert est.stiffness == 0.0


@pytest.mark.parametrize("mode", ["none", "delayed", "estimated"])
def test_master_force_loop_uses_the_chosen_slave_force(mode):
    # a_m = -(K_f/M_n)(F̂_m + F_s): eq 78 with the delayed force, eq 79 with K̂ max(0, x̂_s - x_w)
    params = ForceFeedbackParams(feedback=mode, force_gain=2.0)
    P = pack_force_feedback(params, nominal_mass_kg=0.5, wall_position_m=0.01, period_s=T)[:, None]
    S = np.zeros((1, 1))
    f_m_hat, f_s_delayed, x_s_hat, k_hat = -1.0, 3.0, 0.012, 1500.0
    for _ in range(2000):                       # the received force is low-passed (ZOH pole)
        a, used = master_force_acceleration(P, 0, S, 0, 0, f_m_hat, f_s_delayed, x_s_hat, k_hat)
    expected_used = {"none": 0.0, "delayed": 3.0, "estimated": 1500.0 * 0.002}[mode]
    assert used == pytest.approx(expected_used, rel=1e-12)
    assert a == pytest.approx(-(2.0 / 0.5) * (f_m_hat + expected_used), rel=1e-12)
    if mode == "estimated":
        # before the (known) wall the estimate is zero whatever K̂
        _, before = master_force_acceleration(P, 0, S, 0, 0, 0.0, 0.0, 0.009, k_hat)
        assert before == 0.0


def test_delayed_force_is_low_passed_with_the_exact_zoh_step():
    params = ForceFeedbackParams(feedback="delayed", delayed_force_cutoff_rad_s=20.0)
    P = pack_force_feedback(params, 0.5, 0.0, T)[:, None]
    S = np.zeros((1, 1))
    used = [master_force_acceleration(P, 0, S, 0, 0, 0.0, 1.0, 0.0, 0.0)[1] for _ in range(100)]
    n = np.arange(1, 101)
    np.testing.assert_allclose(used, 1.0 - np.exp(-20.0 * T) ** n, rtol=1e-12)


def test_wall_location_error_shifts_the_estimate():
    params = ForceFeedbackParams(feedback="estimated", wall_position_error_m=0.001)
    P = pack_force_feedback(params, 0.5, 0.01, T)[:, None]
    _, used = master_force_acceleration(P, 0, np.zeros((1, 1)), 0, 0, 0.0, 0.0, 0.012, 1000.0)
    assert used == pytest.approx(1000.0 * 0.001, rel=1e-12)
    assert math.isfinite(used)
