"""Model-following SMC (thesis §3.1.4, eqs 70-76, errata E17).

The error plant of the compensation is the double integrator
``Δv' = δτ/M_n - b u`` (virtual minus actual, ``b = K_n/M_n``), updated exactly
(ZOH) below. On it the corrected recursion imposes eq 72, ``σ' = -λσ - μ sgnσ``,
whose exact solution from ``σ0 > 0`` is ``σ(t) = (σ0 + μ/λ) exp(-λt) - μ/λ`` until
it reaches 0; on the manifold the position error then decays at ``α/β``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.controllers.smc import (
    S_DX,
    S_SIGMA,
    ModelFollowing,
    ModelFollowingParams,
)
from bilateral.devices import Device, EstimatorParams
from bilateral.errors import ConfigError

FAST = settings(max_examples=8, deadline=None, derandomize=True, database=None)
T = 1e-3


def run_error_plant(params: ModelFollowingParams, est: EstimatorParams, offset_m: float, n: int,
                    printed: bool = False):
    """Actual nominal plant starting ``offset_m`` behind the virtual one, reference 0.

    ``printed=True`` replaces the compensation by the thesis's printed eq 75,
    ``u[k] = u[k-1] + (λσ + μ sgnσ)/(GB)`` (no ``(σ[k] - σ[k-1])/T`` term).
    """
    mf = ModelFollowing(params, est, T, 0.0)
    b = est.nominal_force_constant_n_per_a / est.nominal_mass_kg
    gb = params.velocity_weight * b
    # start in a consistent state (no artificial kick from σ[-1] or Δx[-1])
    mf.state[S_SIGMA, 0] = params.position_weight_1_per_s * offset_m
    mf.state[S_DX, 0] = offset_m
    x, v, u_prev = -offset_m, 0.0, 0.0
    sigma = np.zeros(n)
    dx = np.zeros(n)
    for k in range(n):
        u, sigma[k], dx[k] = mf.update(x, v)
        if printed:
            s = sigma[k]
            u = u_prev + (params.decay_rate_1_per_s * s
                          + params.switching_gain_m_s2 * np.sign(s)) / gb
        mf.commit(0.0, u)
        u_prev = u
        a = b * u
        x, v = x + T * v + 0.5 * T * T * a, v + T * a
        if not math.isfinite(x) or abs(x) > 1e3:
            return sigma[: k + 1], dx[: k + 1]
    return sigma, dx


def e17(**changes) -> ModelFollowingParams:
    """The E17 recursion itself: no equivalent-control lag (T_c = T)."""
    return ModelFollowingParams(equivalent_control_time_s=T, **changes)


@FAST
@given(lam=st.floats(3.0, 40.0), alpha=st.floats(1.0, 20.0), beta=st.floats(0.5, 2.0),
       velocity=st.sampled_from(["exact", "difference"]))
def test_sigma_follows_eq_72_exactly_decaying_at_lambda(lam, alpha, beta, velocity):
    params = e17(decay_rate_1_per_s=lam, position_weight_1_per_s=alpha, velocity_weight=beta,
                 error_velocity=velocity)
    est = EstimatorParams()
    mu = params.switching_gain_m_s2
    offset = 1e-3
    sigma, _ = run_error_plant(params, est, offset, int(2.0 / lam / T))
    t = np.arange(len(sigma)) * T
    s0 = alpha * offset
    expected = (s0 + mu / lam) * np.exp(-lam * t) - mu / lam
    band = expected > 0.05 * s0      # the reaching phase, before the sign term takes over
    # the discrete recursion reproduces eq 72 to first order in λT (the plain difference
    # lags half a sample more)
    slack = 0.01 if velocity == "exact" else 0.02
    assert np.max(np.abs(sigma[band] - expected[band])) <= (0.5 * lam * T + slack) * s0
    rate = -np.polyfit(t[band], np.log(sigma[band] + mu / lam), 1)[0]
    assert rate == pytest.approx(lam, rel=0.03)


def test_position_error_decays_at_alpha_over_beta_on_the_manifold():
    params = e17(error_velocity="exact")                  # α = 5, β = 1, λ = 10, μ = 0.001
    sigma, dx = run_error_plant(params, EstimatorParams(), 1e-3, 2500)
    t = np.arange(len(dx)) * T
    lam, mu = params.decay_rate_1_per_s, params.switching_gain_m_s2
    t_reach = math.log((5e-3 + mu / lam) / (mu / lam)) / lam     # σ reaches 0 (finite time)
    sliding = t > t_reach + 0.05
    assert np.max(np.abs(sigma[sliding])) < 1e-3 * 5e-3        # stays on σ = 0
    rate = -np.polyfit(t[sliding], np.log(dx[sliding]), 1)[0]
    assert rate == pytest.approx(params.position_weight_1_per_s / params.velocity_weight, rel=0.02)


def test_printed_recursion_eq_75_is_unstable():
    # E17: without (σ[k] - σ[k-1])/T, u integrates σ: s³ + (λ/T) s + λα/(βT) has RHP roots
    params = e17(error_velocity="exact")
    est = EstimatorParams()
    sigma_ok, _ = run_error_plant(params, est, 1e-3, 1500)
    sigma_bad, _ = run_error_plant(params, est, 1e-3, 3000, printed=True)
    assert np.max(np.abs(sigma_ok[-200:])) < 1e-3 * 5e-3
    lam, alpha, beta = 10.0, 5.0, 1.0
    roots = np.roots([1.0, 0.0, lam / T, lam * alpha / (beta * T)])
    growth = max(roots.real)
    assert growth > 0
    # the envelope grows at the right-half-plane root's rate
    t = np.arange(len(sigma_bad)) * T
    env = np.array([np.max(np.abs(sigma_bad[i:i + 100])) for i in range(1000, 2900, 100)])
    rate = np.polyfit(t[1000:2900:100], np.log(env), 1)[0]
    assert rate == pytest.approx(growth, rel=0.15)
    assert np.max(np.abs(sigma_bad)) > 100 * 5e-3


@pytest.mark.parametrize("lag_s", [0.005, 0.01, 0.02])
def test_equivalent_control_lag_gives_the_predicted_error_dynamics(lag_s):
    # β T_c s³ + β s² + (α + βλ) s + αλ = 0: the slowest root sets the late decay of Δx
    params = ModelFollowingParams(equivalent_control_time_s=lag_s, error_velocity="exact",
                                  switching_gain_m_s2=0.0)
    _, dx = run_error_plant(params, EstimatorParams(), 1e-3, 3000)
    alpha, beta, lam = 5.0, 1.0, 10.0
    roots = np.roots([beta * lag_s, beta, alpha + beta * lam, alpha * lam])
    slowest = -max(roots.real)
    t = np.arange(len(dx)) * T
    late = (t > 1.0) & (t < 2.5)
    rate = -np.polyfit(t[late], np.log(np.abs(dx[late])), 1)[0]
    assert rate == pytest.approx(slowest, rel=0.03)
    assert slowest == pytest.approx(alpha / beta, rel=0.1)      # the design survives the lag


def run_contact(smc: bool | None, frequency_hz: float, stiffness: float = 2000.0, duration: float = 2.0,
                params: ModelFollowingParams | None = None):
    """A DOB-controlled slave (encoder, pseudo-derivative, mass and force-constant mismatch)
    tracks a sine that presses ``2 mm`` into a spring at 0, with the slave law of the network
    world (``b K_P = 500 1/s²``, ``b K_D = 160 1/s``, velocity filter 500 rad/s: delay-step).

    ``smc=None`` runs without the spring. Returns ``(t, x, Δx)``, ``Δx = x_v - x`` the
    deviation from the virtual (ideal, environment-free) slave.
    """
    est = EstimatorParams(velocity_cutoff_rad_s=500.0)
    dev = Device(est, 1e9, 1e-6, T, initial_position_m=-0.002)
    params = params or ModelFollowingParams()
    mf = ModelFollowing(params.replace(enabled=bool(smc)), est, T, -0.002)
    m_true, k_true = 0.55, 9.5
    kn, mn = est.nominal_force_constant_n_per_a, est.nominal_mass_kg
    kp, kd = 500.0, 160.0
    n = int(duration / T)
    t = np.arange(n) * T
    w = 2 * math.pi * frequency_hz
    x_ref = -0.002 + 0.004 * (1 - np.cos(w * t)) / 2      # -2 mm .. +2 mm: 2 mm into the spring
    v_ref = 0.004 * w * np.sin(w * t) / 2
    a_ff = 0.004 * w * w * np.cos(w * t) / 2
    x, v = -0.002, 0.0
    out = np.zeros(n)
    dev_x = np.zeros(n)
    sub = 10
    dt = T / sub
    k_env = 0.0 if smc is None else stiffness
    for k in range(n):
        x_enc, v_hat, d_hat, _ = dev.sense(x, v)
        u, _, dev_x[k] = mf.update(x_enc, v_hat)
        a_ref = a_ff[k] + kp * (x_ref[k] - x_enc) + kd * (v_ref[k] - v_hat)
        i = dev.actuate(a_ref + kn / mn * u)          # the DOB sees the total current
        x_v, v_v = mf.virtual_state                   # the same law on the virtual slave
        mf.commit(a_ff[k] + kp * (x_ref[k] - x_v) + kd * (v_ref[k] - v_v),
                  i - (mn * a_ref + d_hat) / kn)
        out[k] = x
        for _ in range(sub):
            f_env = k_env * max(0.0, x)
            acc = (k_true * i - f_env) / m_true
            v += acc * dt
            x += v * dt
    return t, out, dev_x


def contact_deviation(params: ModelFollowingParams, smc: bool) -> float:
    t, x, dx = run_contact(smc, 1.0, params=params)
    contact = (x > 0.0) & (t > 0.5)
    return float(np.sqrt(np.mean(dx[contact] ** 2)))


def test_compensation_reduces_the_contact_deviation_and_more_with_a_stiffer_error_loop():
    # Fig 3.8-3.9 at block level: deviation from the virtual (environment-free) slave in
    # contact. A slowly varying residual d leaves |Δx/d| ≈ ω T_c/(αλ) under the compensation
    # (integral action through λ), so raising αλ/T_c must help; the scenario
    # delay-contact-smc checks the order of magnitude in the full network world.
    thesis = ModelFollowingParams()                                   # α = 5, λ = 10, T_c = 10 ms
    stiff = ModelFollowingParams(position_weight_1_per_s=10.0, decay_rate_1_per_s=50.0,
                                 equivalent_control_time_s=0.005)      # the presets' gains
    uncompensated = contact_deviation(thesis, False)
    # eq 69 without compensation: the DOB leaves δτ ≈ K_e v / g while pressing at speed v,
    # an acceleration δτ/M_n that the slave's PD loop turns into Δx = H(jω) δτ/M_n,
    # H = 1/(b K_P - ω² + j ω b K_D), at the 1 Hz of the press: 32 µm RMS over the contact.
    # Within a factor 2: the contact is a half-wave, not one sine, and the mass mismatch adds
    t, x, _ = run_contact(False, 1.0, params=thesis)
    w = 2 * math.pi * 1.0
    v = 0.004 * w * np.sin(w * t) / 2
    h = 1 / abs(500.0 - w * w + 160.0j * w)
    est = EstimatorParams()
    residual = 2000.0 * v / est.dob_cutoff_rad_s / est.nominal_mass_kg * h
    contact = (x > 0.0) & (t > 0.5)
    predicted = np.sqrt(np.mean(residual[contact] ** 2))
    assert 0.5 * predicted < uncompensated < 2.0 * predicted
    ratio_thesis = uncompensated / contact_deviation(thesis, True)
    ratio_stiff = uncompensated / contact_deviation(stiff, True)
    # with the compensation the error Δ = x_v - x obeys Δ'' = -b K_D Δ' - b K_P Δ + d - b u and
    # b u = (σ + λ ∫σ)/(β T_c), so Δ/d = β T_c s / [β T_c s (s² + b K_D s + b K_P) + (s + λ)(α + β s)]
    # against H without: the rejection ratio at the press's 1 Hz is 1.9 with the thesis gains,
    # 17 with the presets'. The stiff one is measured lower (10): its 4 µm RMS deviation is a
    # few encoder counts, which the continuous model knows nothing of: at least half of it
    def rejection(p):
        s = 1j * w
        beta, t_c = p.velocity_weight, p.equivalent_control_time_s
        with_smc = beta * t_c * s / (beta * t_c * s * (s * s + 160.0 * s + 500.0)
                                     + (s + p.decay_rate_1_per_s) * (p.position_weight_1_per_s + beta * s))
        return h / abs(with_smc)

    assert ratio_thesis == pytest.approx(rejection(thesis), rel=0.15)
    assert 0.5 * rejection(stiff) < ratio_stiff
    assert ratio_stiff > 2.0 * ratio_thesis


def test_disabled_compensation_applies_nothing_but_tracks_sigma():
    mf = ModelFollowing(ModelFollowingParams(enabled=False, error_velocity="exact"),
                        EstimatorParams(), T, 0.0)
    u, sigma, dx = mf.update(-0.001, 0.0)
    assert u == 0.0
    assert sigma == pytest.approx(5.0 * 0.001) and dx == pytest.approx(0.001)


@pytest.mark.parametrize("field,value", [("decay_rate_1_per_s", 0.0), ("velocity_weight", -1.0),
                                         ("switching_gain_m_s2", -0.1)])
def test_bad_parameters_name_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        ModelFollowingParams(**{field: value})


@pytest.mark.parametrize("acceleration", [3.0, -0.7])
def test_virtual_plant_is_the_exact_zoh_nominal_plant_under_acceleration(acceleration):
    # issue 15 item 4: driven with a constant a from rest, the ZOH double integrator gives
    # x_v[k] = a (kT)^2 / 2 and v_v[k] = a k T exactly (dropping the T^2/2 a term of the
    # update would give a T^2 k (k - 1) / 2, off by 1/k)
    mf = ModelFollowing(ModelFollowingParams(error_velocity="exact"), EstimatorParams(), T, 0.0)
    n = 40
    x_v, v_v = np.zeros(n), np.zeros(n)
    for k in range(n):
        mf.update(0.0, 0.0)
        x_v[k], v_v[k] = mf.virtual_state
        mf.commit(acceleration, 0.0)
    k = np.arange(n)
    np.testing.assert_allclose(x_v, acceleration * (k * T) ** 2 / 2, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(v_v, acceleration * k * T, rtol=1e-12, atol=1e-18)
