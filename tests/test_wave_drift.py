"""The wave scheme's position-drift correction (``controller.wave_drift_gain_per_s`` = λ).

Plain wave variables carry velocity and force, not position: a master-slave offset is a
neutral mode that nothing restores. The correction moves the slave's reference toward the
master position received beside the wave, ``x_sd += T λ (x_m,d - x_sd)`` per sample
(``worlds/teleop.slave_step``). What it must do, derived (continuous time, one-way delay
``T_1``, wave impedance ``b``; the slave reference's wave part is
``b x'_sd = sqrt(2b) u_rx - F_s`` with ``u_rx = (b v_m + F_m)(t - T_1) / sqrt(2b)``)::

    e = x_sd - x_m(t - T_1):   e' = -λ e + (F_m(t - T_1) - F_s(t)) / b

With the master held still, the line (a pass of ``d = T_1 + 1/ω_c``: the delay and the lag of
the wave filter at cutoff ``ω_c``) returns ``F_m(t) = 2 F_s(t - d) - F_m(t - 2d)``, so slowly
``F_m ≈ F_s`` and ``F_m(t - d) - F_s(t) ≈ -d F_s'``. Two cases:

* the slave moves freely (linear devices): ``e' ≈ -λ e`` needs ``F_s = M a + B v = λ e (M λ - B)``,
  hence ``e(t) = e(0) exp(-λ (1 + c1) t)`` with ``c1 = d λ (B - M λ) / b``;
* the slave sticks (stiction): ``F_s = K_p (x_sd - x_s) + K_d v_sd``, ``F_s' ≈ K_p e'``, hence
  the reference converges at ``λ / (1 + d K_p / b)``: the line's compliance ``b`` yields to the
  slave's spring, the correction pulls against it.

Per sample the factor ``1 - λT`` adds ``λT/2`` to the rate. With λ = 0 the offset stays. The
correction is not a wave path: the passivity argument no longer covers the channel (checked: it
is not passive under delay), but the loop stays stable at the tested delay (the exact discrete
test).
"""

from __future__ import annotations

import math

import numpy as np

import bilateral as bl
from bilateral.analysis import two_port as tp
from bilateral.analysis.teleop_loop import closed_loop_matrix, loop_model, teleop_margin

# the devices' linear part: no Coulomb friction, stiction or stick band, no drive limit
LINEAR = {"coulomb_n": 0.0, "static_n": 0.0, "max_force_n": 1e6, "stick_velocity_m_s": 1e-12}
DELAY_S = 0.05


def _scenario(gain, *, linear=True, slave_start_m=0.0, duration_s=4.5, intent=None):
    delay = {"constant_s": DELAY_S, "variable": "none", "variable_s": 0.0}
    data = {"world": "teleop", "sim": {"duration_s": duration_s},
            "operator": intent or {"intent": "waypoints", "waypoint_times_s": [0.0, 0.2, 0.7, 1.2],
                                   "waypoint_positions_m": [0.0, 0.0, 0.009, 0.0]},
            "environment": {"enabled": False},
            "controller": {"scheme": "wave", "wave_drift_gain_per_s": gain},
            "control_channel": delay, "measurement_channel": delay,
            "master": dict(LINEAR) if linear else {},
            "slave": {**(LINEAR if linear else {}), "initial_position_m": slave_start_m}}
    if linear:
        data["encoder"] = {"resolution_m": 0.0}
        data["estimators"] = {"known_coulomb_n": 0.0}
    return bl.Scenario.from_dict(data)


def _pass_s(sc):
    """``d``: one pass of the line, the delay and the wave filter's lag."""
    return sc.control_channel.constant_s + 1.0 / sc.controller.wave_filter_cutoff_rad_s


def _c1(sc, gain):
    """The derived first-order change of the decay rate of a free slave (module docstring)."""
    b = sc.controller.wave_impedance_n_s_per_m
    return _pass_s(sc) * gain * (sc.slave.viscous_n_s_per_m - sc.slave.mass_kg * gain) / b


def _rate_tolerance(sc, gain):
    # twice the derived first-order term, the per-sample factor, and 0.5 % for the fit
    return 2.0 * abs(_c1(sc, gain)) + gain * sc.sim.period_s + 0.005


def test_the_correction_turns_the_neutral_mode_into_a_decay_at_its_gain_and_stays_stable():
    """The exact discrete loop (the compiled kernels' Jacobians, hand holding, 50 ms each way):
    with λ = 0 an eigenvalue sits at z = 1 (the free offset); with λ > 0 the slowest real mode
    is ``z = exp(-λ (1 + ε) T)`` with ``|ε| <= 2|c1| + λT``, and the loop is stable at the delay
    in free motion and in contact with the preset's wall."""
    sc = bl.load_scenario("teleop-wave").with_changes({"control_channel.variable": "none",
                                                       "measurement_channel.variable": "none"})
    period = sc.sim.period_s
    n = round(DELAY_S / period)
    for gain in (0.0, 1.0, 2.0):
        s = sc.with_changes({"controller.wave_drift_gain_per_s": gain})
        eig = np.linalg.eigvals(closed_loop_matrix(loop_model(s, False), n, n))
        real = eig[np.abs(eig.imag) < 1e-12].real
        slowest = real[np.argmin(np.abs(real - 1.0))]
        if gain == 0.0:
            assert abs(slowest - 1.0) < 1e-9
            continue
        rate = -math.log(slowest) / period
        assert abs(rate / gain - 1.0) <= _rate_tolerance(s, gain), (gain, rate)
        others = np.abs(eig[np.abs(eig - slowest) > 1e-12])
        assert others.max() < 1.0, gain                            # stable in free motion
        contact = teleop_margin(s, True)
        assert contact["stable_at_delay"] and contact["neutral_modes"] == 0, contact


def test_plain_waves_keep_an_offset_through_a_motion_and_the_correction_removes_it_at_its_rate():
    """Linear devices (no friction, no quantisation, no drive limit), constant 50 ms each way: the
    slave starts 2 mm off the master, the hand moves the master 9 mm and back (0.2-1.2 s), then
    holds. With λ = 0 the offset ``x_s - x_m(t - T_1)`` after the motion is the initial one (the
    motion is carried as velocity; what the motion leaves decays with the loop's slowest other
    mode, 1.9 /s: a few µm at 4.5 s, nanometres at 8 s); with λ = 0.25 and 0.5 /s it
    decays at ``λ (1 + c1)`` within the derived tolerance (log-linear fit over 4.5-8 s)."""
    gains = (0.0, 0.25, 0.5)
    scs = [_scenario(g, slave_start_m=0.002, duration_s=8.0) for g in gains]
    traj = bl.simulate(scs)
    period = scs[0].sim.period_s
    n = round(DELAY_S / period)
    t = traj.t[n:]
    hold = t >= 4.5
    for b, gain in enumerate(gains):
        x_m, x_s = np.asarray(traj["x_m"][b]), np.asarray(traj["x_s"][b])
        offset = x_s[n:] - x_m[:-n]
        if gain == 0.0:
            # the neutral mode: back to the same 2 mm, to 0.25 % over the hold, 1e-7 m at the end
            assert np.all(np.abs(offset[hold] - 0.002) < 5e-6), offset[hold][[0, -1]]
            assert abs(offset[-1] - 0.002) < 1e-7
            continue
        assert np.all(np.abs(offset[hold]) > 5e-6)
        rate = -np.polyfit(t[hold], np.log(np.abs(offset[hold])), 1)[0]
        assert abs(rate / gain - 1.0) <= _rate_tolerance(scs[b], gain), (gain, rate)


def test_with_friction_the_correction_pulls_the_stuck_slaves_reference_at_the_derived_rate():
    """The presets' devices (Coulomb 0.3 N, stiction 0.5 N, 1 µm encoder): a 10 mm move in free
    space, then the hand holds and both devices stick. Plain waves leave the slave's reference
    off the master and it stays (neutral: no change over the hold). With λ = 1 and 2 /s the
    reference converges at ``λ / (1 + d K_p / b)`` (module docstring; 0.29 λ here: the line
    yields to the stuck slave's spring), within 5 % (the neglected ``K_d v_sd'`` and the
    second-order terms of the line), and the slave stays within ``F_static / K_p`` of its
    reference (its PD force cannot exceed the stiction while it sticks) + 2 encoder counts."""
    intent = {"intent": "waypoints", "waypoint_times_s": [0.0, 0.2, 0.5],
              "waypoint_positions_m": [0.0, 0.0, 0.01]}
    gains = (0.0, 1.0, 2.0)
    scs = [_scenario(g, linear=False, duration_s=6.0, intent=intent) for g in gains]
    traj = bl.simulate(scs)
    n = round(DELAY_S / scs[0].sim.period_s)
    t = traj.t[n:]
    hold = t >= 2.0
    for b, gain in enumerate(gains):
        sc = scs[b]
        assert np.all(np.asarray(traj["v_s"][b])[n:][hold] == 0.0)          # stuck
        ref = (np.asarray(traj["x_sd"][b])[n:] - np.asarray(traj["x_m"][b])[:-n])[hold]
        if gain == 0.0:
            assert np.abs(ref).min() > 1e-4 and np.ptp(ref) < 1e-3 * np.abs(ref).min()
            continue
        rate = -np.polyfit(t[hold], np.log(np.abs(ref)), 1)[0]
        c = sc.controller
        want = gain / (1.0 + _pass_s(sc) * c.position_gain_n_per_m / c.wave_impedance_n_s_per_m)
        assert abs(rate / want - 1.0) < 0.05, (gain, rate, want)
        band = sc.slave.static_n / c.position_gain_n_per_m + 2 * sc.encoder.resolution_m
        x_s, x_sd = np.asarray(traj["x_s"][b]), np.asarray(traj["x_sd"][b])
        assert np.abs(x_s - x_sd)[n:][hold].max() <= band


def test_the_correction_is_not_a_wave_path_the_channel_is_no_longer_passive_under_delay():
    """Plain waves: ``H + H^H >= 0`` on 0.1-10 Hz (tests/test_hybrid_teleop.py); with the
    correction the received position drives the slave reference through the delay, as pp's
    coupling does, and the two-port is active there; the loop is still stable (test above)."""
    f = np.logspace(-1, 1, 30)
    wave = bl.load_scenario("teleop-wave").with_changes({
        "control_channel.variable": "none", "measurement_channel.variable": "none"})

    def min_eig(gain):
        h = tp.hybrid_model(wave.with_changes({"controller.wave_drift_gain_per_s": gain}), f)
        return np.linalg.eigvalsh(h + np.conj(np.swapaxes(h, 1, 2)))[:, 0].min()

    assert min_eig(0.0) >= 0.0
    assert min_eig(2.0) < 0.0
