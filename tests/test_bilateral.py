"""Closed-loop properties of the delay-free bilateral controller (thesis §2.2, Table 2.1)."""

from __future__ import annotations

import linear_models as lm
import numpy as np
import pytest
from conftest import FREE_OFFSET, FRICTIONLESS

import bilateral as bl
from bilateral.analysis import decay_rate
from bilateral.controllers import BilateralParams


def _eps(traj, sc):
    c = sc.controller
    v_dif = traj["v_m"][0] - c.position_scale * traj["v_s"][0]
    x_dif = traj["x_m"][0] - c.position_scale * traj["x_s"][0]
    return c.velocity_weight_s * v_dif + c.position_weight * x_dif


@pytest.mark.parametrize("decay", [25.0, 40.0, 80.0])
def test_differential_error_decays_at_rate_kx_with_exact_velocity(base, decay):
    sc = base.with_changes({**FREE_OFFSET, "estimators.velocity_source": "exact",
                            "controller.decay_rate_rad_s": decay})
    traj = bl.simulate(sc)
    eps = _eps(traj, sc)
    # band: from 3/4 of the start down to 50x the 1 µm quantisation floor C2 * 1 µm
    noise_floor = sc.controller.position_weight * 1e-6
    rate = decay_rate(traj.t, eps, 50 * noise_floor, 0.75 * abs(eps[0]))
    assert rate == pytest.approx(decay, rel=0.10)


def test_pseudo_derivative_velocity_slows_the_decay(base):
    """With the 200 rad/s pseudo-derivative the envelope of eps decays at about 0.75 K_x.

    Reported in the docs; the lag of the velocity filter costs decay rate and
    adds an oscillation, it does not destabilise. The rate expected is that of the
    linear replica of the loop (``tests/linear_models.py``: Tustin velocity, DOB with
    its one-sample current, true masses, sub-stepped physics), measured over the
    same band: 30.1 rad/s. 5 %: the encoder's 1 µm count is 1/50 of the band's
    lower end (C2 * 1 µm against 2e-3), which the replica leaves out.
    """
    sc = base.with_changes({**FREE_OFFSET, "estimators.velocity_source": "pseudo_derivative"})
    traj = bl.simulate(sc)
    rate = decay_rate(traj.t, _eps(traj, sc), 2e-3, 0.03, window_s=0.02)
    exact = bl.simulate(sc.with_changes({"estimators.velocity_source": "exact"}))
    rate_exact = decay_rate(exact.t, _eps(exact, sc), 2e-3, 0.03, window_s=0.02)
    A = lm.bilateral_sample_map(sc)
    z = np.zeros(A.shape[0])
    z[lm.N_DEV + lm.X] = z[lm.N_DEV + lm.XP] = sc.slave.initial_position_m   # at rest, encoder read
    eps = np.empty(len(traj.t))
    c = sc.controller
    for k in range(len(eps)):
        eps[k] = (c.velocity_weight_s * (z[lm.V] - z[lm.N_DEV + lm.V])
                  + c.position_weight * (z[lm.X] - z[lm.N_DEV + lm.X]))
        z = A @ z
    predicted = decay_rate(traj.t, eps, 2e-3, 0.03, window_s=0.02)
    assert rate == pytest.approx(predicted, rel=0.05)
    assert rate < rate_exact


def test_table_2_1_gains():
    p = BilateralParams(decay_rate_rad_s=30.0, velocity_weight_s=2.0, position_weight=50.0,
                        force_gain=1.5)
    k1, k2, k3 = p.table_2_1(0.5)
    assert k1 == pytest.approx(-30.0 * 50.0 / 2.0)
    assert k2 == pytest.approx(-(30.0 * 2.0 + 50.0) / 2.0)
    assert k3 == pytest.approx(-1.5 / 0.5)
    # the differential mode s^2 - K2 s - K1 factors as (s + K_x)(s + C2/C1) (eq 17-18)
    roots = np.sort(np.roots([1.0, -k2, -k1]).real)
    assert roots == pytest.approx(np.sort([-30.0, -25.0]))


def _steady_contact(base, extra=None):
    # a hand pushing into the wall and holding still: intent 5 mm behind the wall
    sc = base.with_changes({
        **FRICTIONLESS, "sim.duration_s": 4.0, "operator.intent": "waypoints",
        "operator.waypoint_times_s": [0.0, 1.5], "operator.waypoint_positions_m": [0.0, 0.012],
        **(extra or {})})
    return sc, bl.simulate(sc)


def test_force_sum_vanishes_in_steady_contact_and_true_forces_agree(base):
    # ideal encoder: with 1 µm quantisation the RFOB sees velocity steps of
    # c * 1 µm and the force sum has a small limit cycle (next test)
    sc, traj = _steady_contact(base, {"encoder.resolution_m": 0.0})
    tail = traj.t > 3.5
    f_env = traj["f_env"][0, tail]
    assert f_env.min() > 1.0  # really pressing the wall
    force_sum = traj["f_m_hat"][0, tail] + traj["f_s_hat"][0, tail]
    assert np.abs(force_sum).max() < 1e-3 * f_env.mean()
    # the operator feels what the environment pushes (eq 2), measured on the true forces
    assert traj["f_op"][0, tail] == pytest.approx(f_env, rel=2e-3)
    # the RFOB reads K_n i where the motor makes K i: at rest the estimates are the
    # true forces times K_n / K (eq 15 assumes dK = 0); master: reaction, opposite sign
    gain = sc.estimators.nominal_force_constant_n_per_a / sc.slave.force_constant_n_per_a
    assert traj["f_s_hat"][0, tail] == pytest.approx(gain * f_env, rel=2e-3)
    gain_m = sc.estimators.nominal_force_constant_n_per_a / sc.master.force_constant_n_per_a
    assert -traj["f_m_hat"][0, tail] == pytest.approx(gain_m * traj["f_op"][0, tail], rel=2e-3)


def test_quantised_encoder_leaves_a_small_force_sum_limit_cycle(base):
    sc, traj = _steady_contact(base)
    tail = traj.t > 3.5
    force_sum = traj["f_m_hat"][0, tail] + traj["f_s_hat"][0, tail]
    assert np.sqrt(np.mean(force_sum**2)) < 0.05
    assert traj["f_op"][0, tail].mean() == pytest.approx(traj["f_env"][0, tail].mean(), rel=0.01)


def test_force_scaling_beta_scales_the_reflected_force(base):
    sc, traj = _steady_contact(base, {"controller.force_scale": 2.0, "encoder.resolution_m": 0.0})
    tail = traj.t > 3.5
    assert traj["f_op"][0, tail] == pytest.approx(2.0 * traj["f_env"][0, tail], rel=5e-3)


def test_position_scaling_alpha_scales_the_slave_motion(base):
    sc = base.with_changes({**FRICTIONLESS, "environment.enabled": False,
                            "controller.position_scale": 2.0, "sim.duration_s": 3.0})
    traj = bl.simulate(sc)
    settled = (traj.t > 2.2) & (traj.t < 2.9)  # holding at 5 mm: x_m = 2 x_s
    assert traj["x_m"][0, settled] == pytest.approx(2.0 * traj["x_s"][0, settled], abs=5e-6)


@pytest.mark.parametrize("force_gain", [0.5, 2.0])
def test_common_mode_follows_e4_not_printed_eq_19(base, force_gain):
    """E4: with a DOB, F_m + F_s = -(M_n/K_f) x_com''.

    The printed F = M_n x'' (eqs 19-20) has the wrong sign. The slope of the
    force sum against x_com'' is checked, with K_f != 1 so that a missing or
    doubled 1/K_f shows (a factor 2 or 4 here). 2 %: the RFOB's lag at 2 Hz
    (ω/g = 0.013 rad) and the central-difference acceleration change the slope by
    well under 0.1 %; the start of the sine adds the rest (0.6 % measured).
    """
    sc = base.with_changes({**FRICTIONLESS, "environment.enabled": False, "sim.duration_s": 3.0,
                            "estimators.velocity_source": "exact", "operator.intent": "sine",
                            "operator.amplitude_m": 0.005, "operator.frequency_hz": 2.0,
                            "controller.force_gain": force_gain})
    traj = bl.simulate(sc)
    v_com = traj["v_m"][0] + traj["v_s"][0]
    a_com = np.gradient(v_com, traj.t)
    force_sum = traj["f_m_hat"][0] + traj["f_s_hat"][0]
    mn, kf = sc.estimators.nominal_mass_kg, sc.controller.force_gain
    predicted = -(mn / kf) * a_com
    moving = np.abs(predicted) > 0.05
    assert moving.sum() > 200
    slope = np.polyfit(a_com[moving], force_sum[moving], 1)[0]
    assert slope == pytest.approx(-mn / kf, rel=0.02)
    # the printed form (F = +M_n x'') would be anti-correlated
    assert np.corrcoef(force_sum[moving], mn * a_com[moving])[0, 1] < -0.9


def test_force_gain_margin_is_the_linear_loops(base):
    """The preset rationale's force-gain margin, from the linear replica of the loop.

    ``linear_models.critical_force_gain``: the K_f at which the one-sample map of the
    loop (hand, both devices, velocity filters, DOBs, RFOBs) leaves the unit circle,
    3.18 for the preset. The simulator, with its drive limits lifted, must be stable 5 %
    below it and diverge 10 % above it (friction and quantisation shift the boundary
    a little), and the preset's K_f = 1 must keep the gain margin of 3 it claims.
    """
    critical = lm.critical_force_gain(base)
    assert critical > 3.0 * base.controller.force_gain
    lifted = {"master.max_force_n": 1e6, "slave.max_force_n": 1e6}
    bl.simulate(base.with_changes({**lifted, "controller.force_gain": 0.95 * critical}))
    with pytest.raises(bl.SimulationUnstable):
        bl.simulate(base.with_changes({**lifted, "controller.force_gain": 1.10 * critical}))


def test_default_scenario_tracks_and_reflects(base):
    """Position tracking and contact of the preset, against what the physics predicts.

    Tracking: the linear replica of the loop (``linear_models.bilateral_sample_maps``:
    devices, filters, DOBs, RFOBs, Table 2.1, hand detached), driven by the *true*
    forces the run recorded (``f_op`` on the master, ``-f_env`` on the slave), predicts
    ``e_x = x_m - x_s`` sample by sample. What the replica leaves out is friction and
    the encoder. The DOB rejects a constant force completely (the replica's step
    response returns to 0), so a friction force matters only where it jumps: at most
    ``F_s + F_c`` at a breakaway or reversal, on both devices at once, each moving
    ``e_x`` by at most the peak ``s_max`` of the step response of ``e_x`` to a force
    (the same for either device: the loop is symmetric); plus a count of the encoder
    per device. Hence ``max |e_x - e_lin| <= sum over devices (F_s + F_c) s_max + 2 q``
    (70 µm for the preset; measured 24 µm, with max |e_x| 65 µm).

    Contact (wall force > 0.5 N): the hand is a spring ``k_h`` to the intent, so there
    is contact wherever the intent is beyond the wall by more than (0.5 N + both
    devices' static friction) / k_h, and none where the intent is outside the wall.
    """
    traj = bl.simulate(base)
    e_x = traj["x_m"][0] - traj["x_s"][0]
    detached = base.with_changes({"operator.hand_mass_kg": 0.0, "operator.hand_stiffness_n_per_m": 0.0,
                                  "operator.hand_damping_n_s_per_m": 0.0})
    A, B = lm.bilateral_sample_maps(detached)
    z = np.zeros(A.shape[0])
    forces = np.stack([traj["f_op"][0], -traj["f_env"][0]], axis=1)
    e_lin = np.empty(len(forces))
    for k, u in enumerate(forces):
        e_lin[k] = z[lm.X] - z[lm.N_DEV + lm.X]
        z = A @ z + B @ u
    # the step response of e_x to a unit force on the slave, to its peak and back to 0
    z, step = np.zeros(A.shape[0]), []
    for _ in range(3000):
        z = A @ z + B[:, 1]
        step.append(z[lm.X] - z[lm.N_DEV + lm.X])
    assert abs(step[-1]) < 1e-3 * np.abs(step).max()
    jumps_n = sum(motor.static_n + motor.coulomb_n for motor in (base.master, base.slave))
    allowed = jumps_n * np.abs(step).max() + 2 * base.encoder.resolution_m
    assert np.abs(e_x - e_lin).max() <= allowed
    assert np.abs(e_lin).max() > 0.5 * np.abs(e_x).max()  # the forces, not friction, set the error
    contact = traj["f_env"][0] > 0.5
    x_int, wall = traj["x_int"][0], base.environment.position_m
    pushing = (0.5 + base.master.static_n + base.slave.static_n) / base.operator.hand_stiffness_n_per_m
    assert np.mean(x_int > wall + pushing) <= contact.mean() <= np.mean(x_int > wall)
    assert np.sqrt(np.mean((traj["f_m_hat"][0] + traj["f_s_hat"][0])[contact] ** 2)) < 0.2
