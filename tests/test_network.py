"""The network world (thesis §3.1): channels in the loop, network DOB, controller, presets.

"Ideal" below means a nominal, frictionless slave and master (M = M_n, K = K_n, no
viscous friction), exact velocities and no encoder quantisation: then the DOBs
see no disturbance and the loop is the linear model of ``analysis.stability``.

Tolerances:

* E14 (sine, amplitude A, angular frequency w, network-observer cut-off g): the
  estimate differs from the slave ``D_c`` later by the high-pass term
  ``(1 - Q)(e^{-s T_rt} - 1)`` of the observer, of size ``<= 2 w A / g``; the bound
  asserted is twice that. The printed claim (estimate = slave now) is off by
  ``2 A sin(w D_c / 2)``, asserted to exceed half of that;
* mismatch decay rate: the slave/estimator mismatch obeys
  ``s^2 + b K_D s + b K_P``; its slow rate is fitted on the envelope between
  1e-4 and 3e-6 m and must match to 5 % (the observer's high-pass part and the
  1 ms sampling perturb it by well under that);
* static ratio (ideal, constant delays): ``K_Pc / (K_Pc + K_P)`` to 1e-3.
"""

from __future__ import annotations

import numpy as np
import pytest

import bilateral as bl
from bilateral.analysis.metrics import decay_rate
from bilateral.analysis.network_metrics import network_metrics
from bilateral.controllers.network_position import NetworkPositionParams
from bilateral.network.channel import CONTROL_STREAM, MEASUREMENT_STREAM
from bilateral.network.delay import newest_by_tick, packet_schedule
from bilateral.observers.network_dob import network_dob_update

IDEAL = {
    "slave.coulomb_n": 0.0, "slave.static_n": 0.0, "slave.viscous_n_s_per_m": 0.0,
    "slave.mass_kg": 0.5, "slave.force_constant_n_per_a": 10.0,
    "master.coulomb_n": 0.0, "master.static_n": 0.0, "master.viscous_n_s_per_m": 0.0,
    "master.mass_kg": 0.5, "master.force_constant_n_per_a": 10.0,
    "estimators.velocity_source": "exact", "encoder.resolution_m": 0.0,
    "control_channel.variable": "none", "measurement_channel.variable": "none",
}


def network(changes=None) -> bl.Scenario:
    return bl.Scenario(world="network").with_changes(changes or {})


def test_presets_load_and_belong_to_the_network_world():
    for name in ("delay-step", "delay-sine", "delay-human"):
        sc = bl.load_scenario(name)
        assert sc.world == "network"
        assert not sc.environment.enabled
        assert sc.controller.position_gain_a_per_m == 980.0   # thesis §3.1.3
        assert sc.estimators.dob_cutoff_rad_s == 1000.0


def test_constant_delays_shift_the_loop_signals_by_exactly_n_samples():
    n_c, n_m = 37, 53
    sc = network({"sim.duration_s": 0.4, "control_channel.constant_s": n_c * 1e-3,
                  "control_channel.variable": "none", "measurement_channel.constant_s": n_m * 1e-3,
                  "measurement_channel.variable": "none", "operator.waypoint_times_s": [0.0, 0.05, 0.1],
                  "operator.waypoint_positions_m": [0.0, 0.0, 0.002]})
    tr = bl.simulate(sc)
    np.testing.assert_array_equal(tr["i_rx"][0, n_c:], tr["i_c"][0, :-n_c])
    assert np.all(tr["i_rx"][0, :n_c] == 0.0)
    np.testing.assert_array_equal(tr["x_d"][0, n_m:], tr["x_s_enc"][0, :-n_m])
    np.testing.assert_array_equal(tr["v_d"][0, n_m:], tr["v_s_hat"][0, :-n_m])
    np.testing.assert_allclose(tr["age_ctrl"][0, n_c:], n_c * 1e-3, rtol=1e-12)
    assert np.all(np.isnan(tr["age_ctrl"][0, :n_c]))


@pytest.mark.parametrize("delivery", ["order_preserving", "reorder"])
def test_receivers_use_exactly_the_newest_packet_of_the_schedule(delivery):
    # the in-loop ring buffer delivers what the vectorised schedule says, loss included
    chan = {"constant_s": 0.02, "variable": "uniform", "variable_s": 0.015, "delivery": delivery,
            "loss": "gilbert_elliott", "ge_good_to_bad": 0.05, "ge_loss_bad": 0.8,
            "duplicate_probability": 0.1}
    changes = {"sim.duration_s": 0.6, "sim.seed": 7, "operator.intent": "sine",
               "operator.frequency_hz": 2.0}
    changes.update({f"control_channel.{k}": v for k, v in chan.items()})
    changes.update({f"measurement_channel.{k}": v for k, v in chan.items()})
    sc = network(changes)
    tr = bl.simulate(sc)
    n = tr.t.shape[0]
    plan_c = newest_by_tick(packet_schedule(sc.control_channel, n, 1e-3, (7, CONTROL_STREAM)), n)
    plan_m = newest_by_tick(packet_schedule(sc.measurement_channel, n, 1e-3, (7, MEASUREMENT_STREAM)), n)
    ok = plan_c >= 0
    np.testing.assert_array_equal(tr["i_rx"][0, ok], tr["i_c"][0, plan_c[ok]])
    np.testing.assert_allclose(tr["age_ctrl"][0, ok], (np.arange(n) - plan_c)[ok] * 1e-3, rtol=1e-12)
    ok = plan_m >= 0
    np.testing.assert_array_equal(tr["x_d"][0, ok], tr["x_s_enc"][0, plan_m[ok]])


def test_network_dob_sees_no_disturbance_when_the_measurement_matches_the_model():
    # v_d[k] - v_d[k-1] = T b u[k-1]: the delayed slave moved exactly as the model
    kn, mn, period = 10.0, 0.5, 1e-3
    tau = dv = dx = 0.0
    rng = np.random.default_rng(0)
    v_prev = 0.0
    for u in rng.normal(size=200):
        v = v_prev + period * kn / mn * u
        tau, dv, dx = network_dob_update(np.exp(-1.0), kn, mn, period, tau, dv, dx, u, v, v_prev)
        v_prev = v
        assert abs(tau) < 1e-12 and abs(dv) < 1e-15


def test_network_dob_step_response_and_integrals():
    # no measurement motion, constant model current u0: tau[n] = K_n u0 (1 - a^n) (exact ZOH),
    # dv = (T/M_n) sum tau (eq 57 integrates the *estimated* disturbance, E12), dx trapezoidal
    kn, mn, period, a, u0 = 10.0, 0.5, 1e-3, np.exp(-0.3), 0.2
    tau = dv = dx = 0.0
    taus, dvs, dxs = [], [], []
    for _ in range(50):
        dv_old = dv
        tau, dv, dx = network_dob_update(a, kn, mn, period, tau, dv, dx, u0, 0.0, 0.0)
        taus.append(tau)
        dvs.append(dv)
        dxs.append(dx - 0.0)
        assert dx == pytest.approx(dxs[-2] + 0.5 * period * (dv + dv_old) if len(dxs) > 1
                                   else 0.5 * period * dv, abs=1e-18)
    n = np.arange(1, 51)
    np.testing.assert_allclose(taus, kn * u0 * (1 - a**n), rtol=1e-12)
    np.testing.assert_allclose(dvs, np.cumsum(taus) * period / mn, rtol=1e-12)


def test_estimate_predicts_the_delay_free_response_e14():
    amp, freq, g = 0.003, 0.5, 1000.0
    d_c, d_m = 0.2, 0.2
    sc = network({**IDEAL, "sim.duration_s": 3.0, "operator.intent": "sine", "operator.amplitude_m": amp,
                  "operator.frequency_hz": freq, "control_channel.constant_s": d_c,
                  "measurement_channel.constant_s": d_m, "controller.network_observer_cutoff_rad_s": g})
    tr = bl.simulate(sc)
    n_c = int(round(d_c / 1e-3))
    x_hat, x_s = tr["x_hat"][0], tr["x_s"][0]
    window = slice(1500, x_s.shape[0] - n_c)          # after the start-up transient
    ahead = x_hat[window] - x_s[1500 + n_c:]            # x_hat(t) - x_s(t + D_c): corrected claim
    now = x_hat[window] - x_s[window]                   # x_hat(t) - x_s(t): the printed claim
    w = 2 * np.pi * freq
    assert np.abs(ahead).max() < 2 * (2 * w * amp / g)
    assert np.abs(now).max() > 0.5 * 2 * amp * np.sin(w * d_c / 2)
    # literally the delay-free response: the same run with both delays zero
    free = bl.simulate(sc.with_changes({"control_channel.constant_s": 0.0,
                                        "measurement_channel.constant_s": 0.0}))
    assert np.abs(x_hat[1500:] - free["x_s"][0][1500:]).max() < 2 * w * amp / g
    # the velocity estimate is a velocity: v_hat(t) ~ v_s(t + D_c) (E13; x(t - D_m) + dv would not be)
    v_err = tr["v_hat"][0][window] - tr["v_s"][0][1500 + n_c:]
    assert np.abs(v_err).max() < 0.05 * w * amp
    dv = tr["v_hat"][0] - tr["v_d"][0]
    printed = (tr["x_d"][0] + dv)[window] - tr["v_s"][0][1500 + n_c:]     # eq 58 as printed
    assert np.abs(printed).max() > 0.05 * w * amp


def test_initial_mismatch_decays_at_the_convergence_rate():
    sc = network({**IDEAL, "sim.duration_s": 4.0, "operator.intent": "hold",
                  "slave.initial_position_m": 0.001, "control_channel.constant_s": 0.1,
                  "measurement_channel.constant_s": 0.1})
    tr = bl.simulate(sc)
    n_c = 100
    mismatch = tr["x_s"][0][n_c:] - tr["x_hat"][0][:-n_c]    # x_s(t + D_c) - x_hat(t)
    t = tr.t[:-n_c]
    c = sc.controller
    b = sc.estimators.nominal_force_constant_n_per_a / sc.estimators.nominal_mass_kg
    slow, _fast = c.convergence_rates(b)
    fitted = decay_rate(t, mismatch, 3e-6, 1e-4)
    assert fitted == pytest.approx(slow, rel=0.05)
    # the printed gains (without b) would give s^2 + K_D s + K_P: rate K_D/2 = 4 1/s, not this
    assert abs(fitted - c.convergence_velocity_gain_a_s_per_m / 2) > 0.1 * slow
    assert abs(mismatch[-1]) < 1e-3 * 1e-3 * 10


def test_static_position_ratio_is_below_one_by_design():
    sc = network({**IDEAL, "sim.duration_s": 4.0, "control_channel.constant_s": 0.1,
                  "measurement_channel.constant_s": 0.1, "operator.waypoint_times_s": [0.0, 0.2, 0.3],
                  "operator.waypoint_positions_m": [0.0, 0.0, 0.002]})
    tr = bl.simulate(sc)
    m = network_metrics(tr, [sc])
    design = sc.controller.static_position_ratio()
    assert design == pytest.approx(980 / 1005)
    assert m["static_position_ratio"][0] == pytest.approx(design, abs=1e-3)
    assert m["static_position_ratio"][0] < 0.99


def test_table_3_1_form_gives_the_same_gains():
    # K_x and C1/C2 are the two rates of s^2 + b K_D s + b K_P
    thesis = NetworkPositionParams()
    b = 20.0
    slow, fast = thesis.convergence_rates(b)
    again = NetworkPositionParams.from_table_3_1(decay_rate_rad_s=fast, position_weight=slow,
                                                 velocity_weight_s=1.0, nominal_mass_kg=0.5,
                                                 nominal_force_constant_n_per_a=10.0)
    assert again.convergence_position_gain_a_per_m == pytest.approx(25.0)
    assert again.convergence_velocity_gain_a_s_per_m == pytest.approx(8.0)


def test_delay_step_is_stable_and_settles_with_jitter_friction_and_mismatch():
    # the preset: 500 ms + 20 ms uniform jitter (FIFO), Coulomb and static friction,
    # slave 10 % heavier and 5 % weaker than nominal
    sc = bl.load_scenario("delay-step")
    assert sc.slave.coulomb_n > 0 and sc.slave.mass_kg != sc.estimators.nominal_mass_kg
    assert sc.control_channel.variable_s > 0
    tr = bl.simulate(sc)
    m = network_metrics(tr, [sc])
    assert m["first_settling_time_s"][0] < 0.5
    # every round trip an echo of the slave/model mismatch returns, each one smaller
    t, x_s = tr.t, tr["x_s"][0]
    final = sc.controller.static_position_ratio() * 0.003
    rt = m["mean_age_measurement_s"][0] + m["mean_age_control_s"][0]
    onset = 0.5 + m["mean_age_control_s"][0]
    peaks = [np.abs(x_s[(t >= onset + j * rt) & (t < onset + (j + 1) * rt)] - final)[50:].max()
             for j in (1, 2)]
    assert peaks[1] < peaks[0] < 0.5 * 0.003


def test_thesis_velocity_filter_destabilises_the_slave_loop_at_1khz():
    # a nominal frictionless slave on its own (no PD over the network) with the thesis's
    # DOB 1000 rad/s, convergence K_D = 8 (b K_D = 160 1/s) and pseudo-derivative velocity
    base = {**IDEAL, "estimators.velocity_source": "pseudo_derivative", "sim.duration_s": 1.5,
            "operator.intent": "hold", "slave.initial_position_m": 0.001,
            "controller.position_gain_a_per_m": 0.0, "controller.velocity_gain_a_s_per_m": 0.0}
    late = {}
    for cutoff in (200.0, 500.0):
        tr = bl.simulate(network({**base, "estimators.velocity_cutoff_rad_s": cutoff}))
        late[cutoff] = np.abs(tr["i_s"][0, -300:]).max()
    i_max = 12.0 / 10.0
    assert late[200.0] > 0.5 * i_max        # a limit cycle at the current limit
    assert late[500.0] < 1e-3 * i_max       # the presets' 500 rad/s: decays


def test_velocity_filter_300_is_unstable_over_a_round_trip_and_500_is_not():
    # the presets' plant without its nonlinear parts, constant 0.5 s delays: with 300 rad/s a
    # ~400 rad/s oscillation grows (discrete loop gain 1.43 there), with 500 rad/s it does not
    sc = bl.load_scenario("delay-step").with_changes({
        "sim.duration_s": 8.0, "control_channel.variable": "none", "measurement_channel.variable": "none",
        "slave.coulomb_n": 0.0, "slave.static_n": 0.0, "master.coulomb_n": 0.0, "master.static_n": 0.0,
        "encoder.resolution_m": 0.0})
    growth = {}
    for cutoff in (300.0, 500.0):
        tr = bl.simulate(sc.with_changes({"estimators.velocity_cutoff_rad_s": cutoff}))
        i_s, t = tr["i_s"][0], tr.t
        ripple = i_s - np.convolve(i_s, np.ones(15) / 15, "same")   # the fast part only
        growth[cutoff] = (np.abs(ripple[(t > 7.0) & (t < 7.9)]).max()
                          / np.abs(ripple[(t > 3.0) & (t < 3.9)]).max())
    assert growth[300.0] > 2.0
    assert growth[500.0] < 1.0


def test_hand_mode_master_is_unpowered_and_moved_by_the_hand():
    sc = bl.load_scenario("delay-human").with_changes({"sim.duration_s": 2.0})
    tr = bl.simulate(sc)
    assert np.all(tr["i_m"][0] == 0.0)
    assert np.abs(tr["x_m"][0]).max() > 0.5e-3
    # with no current the true hand force is all that moves the master: while it slides,
    # M x'' = f_op - B v - F_c sgn v (the motor's own mass: f_op already has the hand's
    # inertia taken out). 1 % of F_c: the central-difference acceleration of the record and
    # the sample means of f_op leave about 0.7 mN RMS; a wrong f_op leaves tenths of a newton
    m = sc.master
    v = tr["v_m"][0]
    sliding = np.abs(v) > 10 * m.stick_velocity_m_s
    assert sliding.sum() > 300
    newton = (tr["f_op"][0] - m.mass_kg * np.gradient(v, tr.t) - m.viscous_n_s_per_m * v
              - m.coulomb_n * np.sign(v))
    assert np.sqrt(np.mean(newton[sliding] ** 2)) < 0.01 * m.coulomb_n


def test_batch_equals_single_runs_bit_for_bit():
    sc = network({"sim.duration_s": 0.8, "control_channel.constant_s": 0.05,
                  "measurement_channel.constant_s": 0.05})
    gains = [500.0, 980.0, 1500.0]
    batch = bl.simulate(sc, sweep={"controller.position_gain_a_per_m": gains})
    for b, kpc in enumerate(gains):
        single = bl.simulate(sc.with_changes({"controller.position_gain_a_per_m": kpc, "sim.seed": b}))
        for name in single.names:
            np.testing.assert_array_equal(batch[name][b], single[name][0], err_msg=name)


def test_an_unstable_gain_stops_with_simulation_unstable():
    # g = 60 rad/s is below (K_P + K_Pc)/(K_D + K_Dc) = 99.5: p0 is not Hurwitz and the
    # delay margin is a few ms, far below the default 1 s round trip
    sc = network({**IDEAL, "sim.duration_s": 5.0, "controller.network_observer_cutoff_rad_s": 60.0,
                  "slave.initial_position_m": 0.001, "operator.intent": "hold",
                  "sim.runaway_position_m": 0.05})
    with pytest.raises(bl.SimulationUnstable) as err:
        bl.simulate(sc)
    assert err.value.signal in ("x_hat", "v_hat", "x_s", "v_s", "tau_nw_hat")
    assert err.value.trajectory is not None


def test_network_sections_are_validated():
    with pytest.raises(bl.ConfigError) as err:
        network({"control_channel.constant_s": -1.0})
    assert err.value.key == "control_channel.constant_s"
    with pytest.raises(bl.ConfigError) as err:
        network({"master_drive.mode": "robot"})
    assert err.value.key == "master_drive.mode"


def test_step_metrics_are_not_made_up_for_a_motion_that_returns():
    # repeated presses end where they started: a static ratio or settling time would be noise
    from bilateral.analysis.network_metrics import step_response_metrics

    t = np.arange(0.0, 4.0, 1e-3)
    press = 0.003 * np.sin(np.pi * t / 4.0) ** 2  # out and back
    assert np.isnan(step_response_metrics(t, press, 0.97 * press, 0.5, 1.0)).all()
    step = np.where(t > 0.5, 0.003, 0.0)
    settling, first, ratio = step_response_metrics(t, step, 0.97 * step, 0.0, 1.0)
    assert ratio == pytest.approx(0.97) and settling == pytest.approx(0.0, abs=2e-3)
