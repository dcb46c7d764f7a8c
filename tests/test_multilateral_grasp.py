"""One master, two slaves holding one object (``devices.held_object``; docs/multilateral.md, "Grasping").

Derived, not tuned:

* the grasp modes against their definition: ``Q`` and its closed-form inverse (exact), the
  law with a force reference ``a = Q^-1 F(Q x, Q v, Q f - F_ref)`` (to rounding);
* with ideal estimators (devices as exact double integrators ``x'' = a_ref``, exact
  reaction forces) the grasp mode ``x_g = (x_s1 - x_s2)/2`` obeys the sampled recurrence of
  ``x_g'' = K3 (K_o x_g + D_o x_g' - F_ref)`` exactly, whatever the master's hand and the
  object's mass do, and the position mode stays zero from rest; the recurrence's decay rate
  is the designed ``K_f D_o / (2 M_n)`` to first order in ``omega T``;
* in the world (its linear part), the object relative to the slaves' mean is the physics'
  overdamped filter of the common acceleration, bounded by its DC gain ``m_o / (2 K_o)``;
  the grasping force reaches ``F_ref`` at its rate;
* a held object with one slave, a grasp mode without an object and real time: refused in
  one line (the command line with code 2).

Compile cost: the held shape's single-run path once (a module fixture); runs are short.
"""

from __future__ import annotations

import numpy as np
import pytest

import bilateral
from bilateral.analysis.multilateral_metrics import docs_for
from bilateral.analysis.multilateral_parts import linear_scenario
from bilateral.cli import main
from bilateral.controllers.multilateral import (
    MultilateralParams,
    grasp_matrix,
    modal_acceleration_referenced,
    mode_functions,
    mode_references,
    pack_multilateral,
)
from bilateral.errors import ConfigError
from bilateral.scenarios.schema import Scenario

M_N = 0.5            # nominal mass, kg (the estimators' default)
K_O, D_O = 1000.0, 20.0  # each contact, the preset's (N/m, N s/m)
F_REF = 2.0          # N


def _law(params, view: np.ndarray) -> np.ndarray:
    """The compiled referenced law for the three devices of one view ``(9,)``."""
    packed = np.concatenate([pack_multilateral(params, 1, 2, M_N), mode_references(params, 3)])
    p = np.ascontiguousarray(packed.reshape(-1, 1))
    s = np.ascontiguousarray(view.reshape(-1, 1))
    ref0 = packed.size - 3
    return np.array([modal_acceleration_referenced(p, 0, s, 0, 3, d, 0, ref0) for d in range(3)])


def test_the_grasp_modes_and_their_inverse():
    q = grasp_matrix(1, 2)
    assert q.tolist() == [[1.0, 1.0, 1.0], [1.0, -0.5, -0.5], [0.0, 0.5, -0.5]]
    # columns: the common motion, the master against the slaves, the squeeze (docs)
    inverse = np.array([[1 / 3, 2 / 3, 0.0], [1 / 3, -1 / 3, 1.0], [1 / 3, -1 / 3, -1.0]])
    np.testing.assert_allclose(q @ inverse, np.eye(3), rtol=0, atol=1e-15)
    assert mode_functions(MultilateralParams(mode_set="grasp"), 3) == ("force", "position", "grasp")


def test_the_referenced_law_is_q_inverse_of_the_mode_functions():
    rng = np.random.default_rng(3)
    params = MultilateralParams(mode_set="grasp", grasp_force_n=F_REF)
    k1, k2, k3 = params.table_2_1(M_N)
    q = grasp_matrix(1, 2)
    for _ in range(20):
        x, v, f = rng.normal(size=(3, 3)) * np.array([[1e-2], [1e-1], [1.0]])
        modes = np.array([k3 * (q[0] @ f), k1 * (q[1] @ x) + k2 * (q[1] @ v), k3 * (q[2] @ f - F_REF)])
        want = np.linalg.solve(q, modes)
        got = _law(params, np.concatenate([x, v, f]))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max() * np.linalg.cond(q))


def test_ideal_estimators_give_the_grasp_mode_its_designed_dynamics():
    # devices x'' = a_ref held over the sample (exact), the object a mass between two
    # Kelvin-Voigt contacts (exact RFOB: f_s1 = F_1, f_s2 = -F_2 against +x), the master
    # pushed by a random hand force (f_m = -f_hand); the object a fine Euler integration
    rng = np.random.default_rng(11)
    params = MultilateralParams(mode_set="grasp", grasp_force_n=F_REF)
    k3 = params.table_2_1(M_N)[2]
    T, m_o, fine = 1e-3, 0.05, 20
    # a slight squeeze at the start (0.2 N): both contacts press from the first sample
    x, v = np.array([0.0, 1e-4, -1e-4]), np.zeros(3)
    x_o = v_o = 0.0
    # the grasp mode's sampled recurrence: (x_g, v_g)+ = A (x_g, v_g) + b
    c1, c2 = k3 * K_O, k3 * D_O
    A = np.array([[1 + 0.5 * T * T * c1, T + 0.5 * T * T * c2], [T * c1, 1 + T * c2]])
    b = np.array([0.5 * T * T, T]) * (-k3 * F_REF)
    for _k in range(1000):
        f_1 = K_O * (x[1] - x_o) + D_O * (v[1] - v_o)
        f_2 = K_O * (x_o - x[2]) + D_O * (v_o - v[2])
        assert f_1 > 0 and f_2 > 0, "both contacts press (the recurrence holds while they do)"
        f = np.array([-rng.normal(), f_1, -f_2])
        a = _law(params, np.concatenate([x, v, f]))
        g = np.array([0.5 * (x[1] - x[2]), 0.5 * (v[1] - v[2])])
        x_new, v_new = x + T * v + 0.5 * T * T * a, v + T * a
        g_new = np.array([0.5 * (x_new[1] - x_new[2]), 0.5 * (v_new[1] - v_new[2])])
        np.testing.assert_allclose(g_new, A @ g + b, rtol=0, atol=1e-15)
        # the position mode (master against the slaves' mean) stays zero from rest
        assert abs(x_new[0] - 0.5 * (x_new[1] + x_new[2])) <= 1e-15
        # the object between the contacts over the sample (slaves moving at their mean velocity)
        for j in range(fine):
            tau = (j + 0.5) * T / fine
            xs = x + tau * v + 0.5 * tau * tau * a
            vs = v + tau * a
            f_1 = K_O * (xs[1] - x_o) + D_O * (vs[1] - v_o)
            f_2 = K_O * (x_o - xs[2]) + D_O * (v_o - vs[2])
            v_o += (f_1 - f_2) / m_o * (T / fine)
            x_o += v_o * (T / fine)
        x, v = x_new, v_new
    # converged: the mean contact force is F_ref (K_o x_g = F_ref at rest); after 1 s at
    # 20 1/s, e^-20 of the 1.8 N step is left
    assert abs(K_O * 0.5 * (x[1] - x[2]) - F_REF) <= 1e-6 * F_REF
    # the recurrence's rate against the design: s^2 + (K_f D_o/M_n) s + K_f K_o/M_n, decay
    # K_f D_o/(2 M_n) = 20 1/s; sampling shifts it by O(omega T), omega^2 = K_f K_o / M_n
    rate = -np.log(np.abs(np.linalg.eigvals(A)).max()) / T
    designed = params.force_gain * D_O / (2 * M_N)
    omega = np.sqrt(params.force_gain * K_O / M_N)
    assert abs(rate - designed) <= omega * T * designed


@pytest.fixture(scope="module")
def grasp_run():
    # the preset's linear part (no Coulomb or static friction, no quantisation), a short
    # carry: 1.2 s, the master's hand moves 4 mm within [0.3, 0.8] s
    sc = bilateral.load_scenario("multilateral-1m2s-grasp")
    sc = linear_scenario(sc).with_changes({
        "sim.duration_s": 1.2, "operator.1.waypoint_times_s": [0.0, 0.3, 0.8, 1.2],
        "operator.1.waypoint_positions_m": [0.0, 0.0, 0.004, 0.004]})
    return sc, bilateral.simulate(sc)


def test_the_object_sits_between_the_slaves_by_its_physics(grasp_run):
    sc, tr = grasp_run
    # u = x_o - X_s (X_s the slaves' mean): m_o u'' + 2 D_o u' + 2 K_o u = -m_o X_s'' while
    # both contacts press. zeta = 2 D_o / (2 sqrt(2 K_o m_o)) = 2 >= 1: the impulse response is
    # non-negative, so |u| <= (m_o / (2 K_o)) max |X_s''| (its DC gain); 5 % for the finite
    # differences of the recorded samples
    obj = sc.sections["object"]
    T = sc.sim.period_s
    x_s = 0.5 * (tr["x_s1"][0] + tr["x_s2"][0])
    acc = np.abs(np.diff(x_s, 2)).max() / T**2
    u = tr["x_o"][0] - x_s
    assert np.abs(tr["x_m1"][0]).max() > 0.002, "the grasp must be carried"
    assert (tr["f_env_s1"][0, 1:] > 0).all() and (tr["f_env_s2"][0, 1:] < 0).all(), "held throughout"
    assert np.abs(u).max() <= 1.05 * obj.mass_kg / (2 * obj.stiffness_n_per_m) * acc


def test_the_grasping_force_reaches_its_reference(grasp_run):
    sc, tr = grasp_run
    # at rest the RFOB reads K_n i where the true force is K i (K = 9.5 N/A, K_n = 10 N/A),
    # so the law's F_hat_g = F_ref holds the true grasp at (K / K_n) F_ref. From first contact
    # the grasp mode decays at K_f D_o / (2 M_n) = 20 1/s (above; the DOB and RFOB at
    # 1000 rad/s change it by about 20/1000): by 0.3 s, before the carry, e^(-20 * 0.3) =
    # 2.5e-3 of the 2 N step is left; allow twice that
    f_g = 0.5 * (tr["f_env_s1"][0] - tr["f_env_s2"][0])
    held = sc.sections["slave.1"].force_constant_n_per_a / sc.estimators.nominal_force_constant_n_per_a
    k = int(round(0.3 / sc.sim.period_s))
    assert f_g.max() > 1.05 * F_REF, "the underdamped grasp overshoots (zeta = 0.45)"
    assert abs(f_g[k] - held * F_REF) <= 2 * np.exp(-20 * 0.3) * F_REF


def test_the_metrics_know_the_object(grasp_run):
    sc, tr = grasp_run
    m = sc.spec.metrics(tr, [sc])
    assert set(m) == set(docs_for(sc)[0])
    f_g = 0.5 * (tr["f_env_s1"][0] - tr["f_env_s2"][0])
    np.testing.assert_allclose(m["grasp_force_error_rms_n"], np.sqrt(np.mean((f_g - F_REF) ** 2)))
    np.testing.assert_allclose(m["object_tracking_max_m"], np.abs(tr["x_o"][0] - tr["x_m1"][0]).max())
    assert m["contact_fraction"][0] > 0.99


@pytest.mark.parametrize("changes,key,text", [
    ({"devices.held_object": True}, "devices.held_object", "devices.slaves = 2"),
    ({"devices.slaves": 2, "controller.mode_set": "grasp"}, "controller.mode_functions",
     "devices.held_object = true"),
    ({"devices.masters": 1, "controller.mode_set": "grasp"}, "controller.mode_set", "two slaves"),
])
def test_a_bad_grasp_is_refused_in_one_line(changes, key, text):
    with pytest.raises(ConfigError) as err:
        Scenario(world="multilateral").with_changes(changes)
    assert err.value.key == key
    assert text in str(err.value) and "\n" not in str(err.value)


def test_real_time_refuses_the_held_object_in_one_line(capsys):
    # the loop analysis takes it (tests/test_multilateral_held_loop.py); real time does not
    from bilateral.worlds.multilateral_rt import rt_sides

    sc = bilateral.load_scenario("multilateral-1m2s-grasp")
    with pytest.raises(ConfigError) as err:
        rt_sides(sc)
    assert err.value.key == "devices.held_object" and "\n" not in str(err.value)
    assert main(["show", "multilateral-1m2s-grasp", "--set", "devices.slaves=3"]) == 2
    assert "devices.held_object" in capsys.readouterr().err


def test_the_grasp_modes_metric_is_its_error(grasp_run):
    # mode 2's RMS is that of Q_2 f_hat - F_ref (the law's own error), not of Q_2 f_hat
    sc, tr = grasp_run
    m = sc.spec.metrics(tr, [sc])
    f_g_hat = 0.5 * (tr["f_s1_hat"][0] - tr["f_s2_hat"][0])
    np.testing.assert_allclose(m["mode2_force_rms_n"], np.sqrt(np.mean((f_g_hat - F_REF) ** 2)),
                               rtol=1e-12)
