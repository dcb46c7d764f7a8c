"""Why 4ch in compare-wall feels a fifth of the model's slow-motion stiffness (docs/transparency.md).

With C2 = C3 = 1 the 4ch laws cancel the forces statically: with the master clamped, the slave
feels ``-f_e + C3 f_h,d`` where ``f_h`` is the master's measurement of the environment force sent
back, i.e. ``f_e`` delayed by the loop lag ``T_l``. Only the two position couplings hold the
slave (``-K_p x_s`` locally, ``-K_p x_s,d`` through the master), so to first order in ``s``::

    2 K_p x_s = (K_n / K) (f_e(t - T_l) - f_e(t))   =>   h22 = -v_s / f_e = c s^2,
    c = (K_n / K) T_l / (2 K_p),   T_l = T_rt + 2 (a / (1 - a) + 1) T

(the RFOB measures in commanded force, ``K_n i``, of which the motor applies ``K / K_n``; its
discrete low-pass ``a = exp(-g T)`` lags ``a/(1-a)`` samples and it reads ``i[k-1]``, one more,
on each side). With ``h12 h21 ≈ -1`` the operator feels

    Z_t = h11 + Z_e / (1 + h22 Z_e) ≈ h11 + K_e / (s (1 + τ s)),   τ = c K_e,

the wall's stiffness behind a first-order lag: ``Re(jω Z_t) ≈ K_e / (1 + (ωτ)^2)``. In
compare-wall ``τ`` = 0.86 s (corner 0.18 Hz); its presses (0.6-1 s ramps, 1 s holds) sit at
0.3-1 Hz, where the felt stiffness is 3-0.7 kN/m, while the slow-motion fit (0.045-0.45 Hz)
averages a curve that falls from 9 to 1.5 kN/m (7.8 kN/m). The tests: the model's ``c`` is the
formula; the simulation's felt stiffness at a press frequency is the model's; the run's slope is
what the lagged feel predicts from the run's own motion.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

import bilateral as bl
from bilateral.analysis import two_port as tp
from bilateral.analysis.teleop_metrics import element_metrics
from bilateral.compare import teleop_scenario

NO_JITTER = {"control_channel.variable": "none", "measurement_channel.variable": "none"}
LINEAR = {**{f"{d}.{k}": v for d in ("master", "slave") for k, v in (
    ("coulomb_n", 0.0), ("static_n", 0.0), ("stick_velocity_m_s", 1e-12), ("max_force_n", 1e6))},
    "encoder.resolution_m": 0.0, "estimators.known_coulomb_n": 0.0}


def _fourch(changes=None):
    return teleop_scenario(bl.load_scenario("compare-wall"), "4ch", {}).with_changes(changes or {})


def _h(sc, f):
    return tp.hybrid_from_admittance(tp.admittance(tp.loop_parts(sc, "rest"), np.asarray(f, float)))


def _lag_coefficient(sc):
    """``c`` of ``h22 ≈ c s^2`` from the model at 1 mHz (where ``(ωτ)^2`` < 3e-5)."""
    f = 1e-3
    return float((_h(sc, [f])[0, 1, 1] / (2j * np.pi * f) ** 2).real)


def _felt(sc, f):
    """``jω Z_t`` against the scenario's wall: ``F/X`` at the handle."""
    f = np.asarray(f, float)
    z_e = tp.environment_z((sc.environment.stiffness_n_per_m, sc.environment.damping_n_s_per_m), f,
                           sc.sim.period_s, sc.sim.substeps)
    return 2j * np.pi * f * tp.transmitted_impedance(_h(sc, f), z_e)


def test_the_model_holds_the_slave_by_the_position_couplings_only_with_the_derived_lag():
    """``2 K_p c = (K_n / K) T_l`` (module docstring) to 1e-3, for the preset, a softer coupling,
    a longer delay and a slower RFOB: the derivation's terms, each varied."""
    period = _fourch().sim.period_s
    for changes in ({}, {"controller.position_gain_n_per_m": 400.0}, {"control_channel.constant_s": 0.1},
                    {"estimators.rfob_cutoff_rad_s": 50.0}):
        sc = _fourch({**NO_JITTER, **changes})
        a = np.exp(-sc.estimators.rfob_cutoff_rad_s * period)
        n_rt = sum(round(ch.constant_s / period) for ch in (sc.control_channel, sc.measurement_channel))
        lag = n_rt * period + 2 * (a / (1 - a) + 1) * period
        ratio = sc.estimators.nominal_force_constant_n_per_a / sc.slave.force_constant_n_per_a
        want = ratio * lag / (2 * sc.controller.position_gain_n_per_m)
        assert abs(_lag_coefficient(sc) / want - 1) < 1e-3, changes


def test_the_felt_stiffness_of_a_press_is_the_models_at_its_frequency():
    """The hand presses the wall with a sinusoid about 9 mm (2 mm amplitude, always in contact),
    linear devices, constant delay: the felt ``F/X`` (lock-in of f_op against x_m over whole
    periods after 6 s) equals the model's ``jω Z_t`` within 1 %: the slowest mode, ``τ`` = 0.8 s,
    leaves ``e^{-6/0.8}`` = 5e-4 of the start transient (at most 4.5 amplitudes: the 9 mm
    offset), 2.5e-3 per signal, twice for the ratio; the forces within a sample ``(ωT)^2/12`` <
    1e-5. The felt stiffness falls five-fold from 0.1 to 0.5 Hz, as ``K_e / (1 + (ωτ)^2)``."""
    freqs = (0.1, 0.5)
    base = _fourch({**NO_JITTER, **LINEAR, "sim.duration_s": 26.0, "operator.intent": "sine",
                    "operator.offset_m": 0.009, "operator.amplitude_m": 0.002})
    scs = [base.with_changes({"operator.frequency_hz": f}) for f in freqs]
    traj = bl.simulate(scs)
    period = base.sim.period_s
    felt = []
    for b, f in enumerate(freqs):
        n_per = round(1 / (f * period))
        keep = (round(20.0 / period) // n_per) * n_per
        assert np.asarray(traj["f_env"][b])[round(6.0 / period):].min() > 0.5      # in contact
        e = np.exp(-2j * np.pi * f * np.arange(keep) * period)
        x, force = np.asarray(traj["x_m"][b])[-keep:], np.asarray(traj["f_op"][b])[-keep:]
        felt.append(np.sum(force * e) / np.sum(x * e))
    model = _felt(base, freqs)
    assert np.all(np.abs(np.array(felt) / model - 1) < 0.01), (felt, model)
    tau = _lag_coefficient(base) * base.environment.stiffness_n_per_m
    first_order = base.environment.stiffness_n_per_m / (1 + (2 * np.pi * np.array(freqs) * tau) ** 2)
    assert felt[1].real < 0.25 * felt[0].real
    assert abs(felt[0].real / first_order[0] - 1) < 0.05          # (ωτ)^2 = 0.25: first order holds


def test_the_compare_wall_slope_is_the_lagged_feel_of_the_runs_own_motion():
    """compare-wall's 4ch run, steady-contact slope of f_op against x_m (the comparison's
    ``perceived_stiffness_n_per_m``), against the slope of ``h11 v_m + K_e y`` with
    ``τ y' + y = x_m - x_w`` over each contact (the first-order feel fed the run's master motion):
    they agree within the first-order feel's own error against the exact model on 0.05-0.5 Hz,
    where the presses have their energy. Preset and linear devices without jitter; neither
    friction nor jitter is the cause (the slope moves 20 % with them, the model's fit is 4x)."""
    cases = [_fourch(), _fourch({**NO_JITTER, **LINEAR})]
    traj = bl.simulate(cases)
    period = cases[0].sim.period_s
    k_e = cases[0].environment.stiffness_n_per_m
    for b, sc in enumerate(cases):
        sig = {n: np.asarray(traj[n][b]) for n in ("x_m", "x_s", "v_m", "v_s", "i_m", "i_s", "f_op", "f_env")}
        tau = _lag_coefficient(sc) * k_e
        pole = np.exp(-period / tau)
        y = lfilter([1 - pole], [1, -pole],
                    np.where(sig["f_env"] > 0, sig["x_m"] - sc.environment.position_m, 0.0))
        h11 = _h(sc, [1e-3])[0, 0, 0].real
        lagged = {**sig, "f_op": k_e * y + h11 * np.gradient(sig["x_m"], period)}
        measured, predicted = (element_metrics(g, sc, period)["perceived_stiffness_n_per_m"]
                               for g in (sig, lagged))
        band = np.linspace(0.05, 0.5, 46)
        bound = np.max(np.abs(k_e / (1 + (2 * np.pi * band * tau) ** 2) / _felt(sc, band).real - 1))
        assert abs(predicted / measured - 1) <= bound, (b, measured, predicted, bound)
        assert measured < 0.35 * k_e
