"""End to end: the observers see what the plant really got, and the operator feels the environment.

Two kinds of check, both on whole runs with friction and a moving hand:

* **the observers' recursions, replayed from the recorded signals.** The DOB and
  the RFOB (thesis eqs 13, 15) are driven by ``d_raw[k] = K_n i[k-1] - M_n (v[k] - v[k-1])/T``
  with the *saturated* current ``i`` that was applied and the velocity ``v``
  they used; their outputs are the exact ZOH low-passes with poles
  ``exp(-g T)`` of *their own* cut-offs, the RFOB's input less the known
  friction ``B v + F_c sat(v/v_c)``. Replaying them from the recorded
  ``i, v̂`` must reproduce the recorded ``d̂, f̂`` to rounding;
* **transparency on the true forces** ``f_op`` (hand on master) and ``f_env``
  (wall on slave), not on the observers' own estimates.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import bilateral as bl

# float64 recursions over 10^4 samples of values of order 1-10 N: 1e-9 N is far
# above rounding (~1e-12) and far below any physical effect (the 1 µm encoder
# count alone moves d_raw by ~0.1 N)
REPLAY_ATOL_N = 1e-9


def _d_raw(traj, sc, side):
    """``K_n i[k-1] - M_n (v[k] - v[k-1]) / T`` for k >= 1 from the recorded signals."""
    est, period = sc.estimators, sc.sim.period_s
    i, v = traj[f"i_{side}"][0], traj[f"v_{side}_hat"][0]
    return est.nominal_force_constant_n_per_a * i[:-1] - est.nominal_mass_kg * np.diff(v) / period


def _known_friction(sc, v):
    est = sc.estimators
    coulomb = est.known_coulomb_n * np.clip(v / est.coulomb_velocity_m_s, -1, 1)
    return est.known_viscous_n_s_per_m * v + coulomb + est.known_gravity_n


def _replay(pole, first, u):
    """``y[k] = a y[k-1] + (1 - a) u[k]`` from ``y[0] = first``."""
    y = np.empty(len(u) + 1)
    y[0] = first
    for k, uk in enumerate(u):
        y[k + 1] = pole * y[k] + (1.0 - pole) * uk
    return y


def _check_observers(traj, sc, side):
    est, period = sc.estimators, sc.sim.period_s
    d_raw = _d_raw(traj, sc, side)
    dob = _replay(math.exp(-est.dob_cutoff_rad_s * period), traj[f"d_{side}_hat"][0, 0], d_raw)
    np.testing.assert_allclose(traj[f"d_{side}_hat"][0], dob, rtol=0, atol=REPLAY_ATOL_N,
                               err_msg=f"DOB of the {side}")
    v = traj[f"v_{side}_hat"][0]
    rfob = _replay(math.exp(-est.rfob_cutoff_rad_s * period), traj[f"f_{side}_hat"][0, 0],
                   d_raw - _known_friction(sc, v[1:]))
    np.testing.assert_allclose(traj[f"f_{side}_hat"][0], rfob, rtol=0, atol=REPLAY_ATOL_N,
                               err_msg=f"RFOB of the {side}")


@pytest.fixture(scope="module")
def free_contact(base):
    return base, bl.simulate(base)


@pytest.fixture(scope="module")
def saturated(base):
    # 0.6 N of drive: the slave's current sits at its limit through much of the motion
    sc = base.with_changes({"master.max_force_n": 0.6, "slave.max_force_n": 0.6})
    return sc, bl.simulate(sc)


@pytest.fixture(scope="module")
def teleop():
    # the preset with rfob_cutoff_rad_s = 100 (DOB: 1000): the free motion and the first press
    sc = bl.load_scenario("teleop-delay").with_changes({"sim.duration_s": 6.0})
    return sc, bl.simulate(sc)


def test_saturated_run_observers_see_the_applied_current(saturated):
    # item 1 of issue 15: the current fed back is the clipped one that the motor got
    sc, traj = saturated
    i_max = sc.slave.max_force_n / sc.estimators.nominal_force_constant_n_per_a
    at_limit = np.abs(traj["i_s"][0]) >= i_max * (1 - 1e-12)
    assert at_limit.any()
    _check_observers(traj, sc, "s")
    _check_observers(traj, sc, "m")


def test_saturated_run_dob_stays_within_the_physical_disturbance(saturated):
    """A DOB fed the applied current estimates ``tau_dis = dM x'' - dK i + friction + f_env`` (eq 12, E1).

    Its output is a low-pass (a convex combination) of ``d_raw``, so it is
    bounded by what ``tau_dis`` can reach plus the encoder's contribution:
    ``|dM| max|a| + |dK| i_max + F_s + B max|v| + max f_env + M_n c q / T``, with
    ``c q`` the pseudo-derivative's velocity step for one count ``q``. Fed the
    unclipped command instead, it winds up far beyond (thousands of newtons).
    """
    sc, traj = saturated
    est, slave, period = sc.estimators, sc.slave, sc.sim.period_s
    i_max = slave.max_force_n / est.nominal_force_constant_n_per_a
    a_s = np.diff(traj["v_s"][0]) / period
    g = est.velocity_cutoff_rad_s
    count_velocity = 2 * g / (2 + g * period) * sc.encoder.resolution_m          # Tustin gain c
    bound = (abs(slave.mass_kg - est.nominal_mass_kg) * np.abs(a_s).max()
             + abs(slave.force_constant_n_per_a - est.nominal_force_constant_n_per_a) * i_max
             + slave.static_n + slave.viscous_n_s_per_m * np.abs(traj["v_s"][0]).max()
             + traj["f_env"][0].max() + est.nominal_mass_kg * count_velocity / period)
    assert np.abs(traj["d_s_hat"][0]).max() < bound


def test_rfob_cutoff_is_the_one_configured_end_to_end(teleop):
    # item 3: the RFOB pole comes from rfob_cutoff_rad_s (100 rad/s here), not the DOB's 1000
    sc, traj = teleop
    assert sc.estimators.rfob_cutoff_rad_s != sc.estimators.dob_cutoff_rad_s
    _check_observers(traj, sc, "m")
    _check_observers(traj, sc, "s")


def test_free_contact_observers_replay_with_friction(free_contact):
    sc, traj = free_contact
    assert sc.slave.coulomb_n > 0 and sc.estimators.known_coulomb_n > 0
    _check_observers(traj, sc, "m")
    _check_observers(traj, sc, "s")


def test_operator_feels_only_the_nominal_inertia_in_free_motion(free_contact):
    """Item 2: transparency judged on the true hand force ``f_op``.

    With the DOBs and the common-mode law, ``F_m + F_s = -(M_n/K_f) (x_m'' + x_s'')`` (E4);
    with the slave free (``f_env = 0``) and the differential mode holding ``x_s ≈ x_m``,
    the hand feels ``f_op ≈ (2 M_n / K_f) x_m''``, and the RFOBs remove the known
    friction of both devices. A missing friction term would add ``2 F_c`` (both
    devices' Coulomb friction, 0.6 N) to what the hand pushes while moving; the
    residual must stay below half of *one* device's Coulomb level.
    """
    sc, traj = free_contact
    est = sc.estimators
    v_m = traj["v_m"][0]
    a_m = np.gradient(v_m, traj.t)
    moving = ((traj["f_env"][0] == 0.0) & (np.abs(v_m) > 2 * est.coulomb_velocity_m_s)
              & (np.abs(traj["v_s"][0]) > 2 * est.coulomb_velocity_m_s))
    assert moving.sum() > 1000            # about 1.4 s of the 10 s run
    felt = traj["f_op"][0] - (2 * est.nominal_mass_kg / sc.controller.force_gain) * a_m
    assert np.sqrt(np.mean(felt[moving] ** 2)) < 0.5 * sc.slave.coulomb_n


def test_operator_feels_the_wall_in_contact(free_contact):
    """In contact the hand force minus the felt inertia is the wall's force.

    ``f_op - (2 M_n/K_f) x_m'' = f_env`` up to the unremoved stiction
    (``F_s - F_c`` per device while sticking) and the mismatch ``K/K_n`` of the
    force constants (5 % of f_env): the residual must stay below ``2 (F_s - F_c) + 5 % f_env``
    in RMS. Without the RFOB's friction term the residual grows by ``2 F_c`` while moving.
    """
    sc, traj = free_contact
    est = sc.estimators
    f_env = traj["f_env"][0]
    contact = f_env > 0.5
    assert contact.sum() > 2000
    a_m = np.gradient(traj["v_m"][0], traj.t)
    felt = traj["f_op"][0] - (2 * est.nominal_mass_kg / sc.controller.force_gain) * a_m
    mismatch = abs(1 - sc.slave.force_constant_n_per_a / est.nominal_force_constant_n_per_a)
    bound = 2 * (sc.slave.static_n - sc.slave.coulomb_n) + mismatch * np.sqrt(np.mean(f_env[contact] ** 2))
    assert np.sqrt(np.mean((felt - f_env)[contact] ** 2)) < bound


def test_true_hand_force_is_what_moves_the_master_with_its_drive(free_contact):
    """Newton's law on the recorded signals: ``M (v[k+1] - v[k])/T = K i[k] + f_op[k] - B v̄ - F_c sgn v``.

    ``f_op`` is the sample mean of the hand's force on the master (its inertia taken
    out, so ``M`` is the motor's own mass) and ``i[k]`` the current held over the
    sample; while the master slides the only approximation is the viscous term on
    the end-point mean ``v̄`` of the sub-step velocities, ``B |Δv|/2`` at most. A hand
    force with its inertia of the wrong sign leaves ``2 m_h x''`` (0.13 N RMS here).
    """
    sc, traj = free_contact
    m, period = sc.master, sc.sim.period_s
    v = traj["v_m"][0]
    v_mean = 0.5 * (v[1:] + v[:-1])
    sliding = ((np.abs(v[1:]) > 10 * m.stick_velocity_m_s) & (np.abs(v[:-1]) > 10 * m.stick_velocity_m_s)
               & (np.sign(v[1:]) == np.sign(v[:-1])))
    assert sliding.sum() > 1000
    newton = (m.mass_kg * np.diff(v) / period
              - (m.force_constant_n_per_a * traj["i_m"][0, :-1] + traj["f_op"][0, :-1]
                 - m.viscous_n_s_per_m * v_mean - m.coulomb_n * np.sign(v_mean)))
    bound = 0.5 * m.viscous_n_s_per_m * np.abs(np.diff(v)[sliding]).max()
    assert np.sqrt(np.mean(newton[sliding] ** 2)) < bound
