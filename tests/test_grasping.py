"""Closed-loop properties of the grasping force controller (thesis §2.3, Table 2.2; errata E6, E7).

Notation: delta = x_m - x_s (squeeze, one common axis: E6), x_o = (x_m + x_s)/2,
eps_f = F_ref - K_o delta - D_o delta', eps_x = C (x_o_ref - x_o) + (x_o_ref' - x_o').
Rates are fitted on the TRUE states (exact velocity in the controller unless the
test says otherwise).
"""

from __future__ import annotations

import json
import math

import linear_models as lm
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bilateral as bl
from bilateral.analysis import decay_rate
from bilateral.analysis.grasp_metrics import grasp_scenario_metrics
from bilateral.cli import main
from bilateral.controllers import grasping
from bilateral.controllers.grasping import GraspParams, GraspReferenceParams
from bilateral.layout import span
from bilateral.plants.grasped_object import object_force
from bilateral.sim.simulate import expand_batch
from bilateral.worlds import grasp as grasp_world

FAST = settings(max_examples=40, deadline=None, derandomize=True, database=None)

FRICTIONLESS = {
    "master.coulomb_n": 0.0, "master.static_n": 0.0,
    "slave.coulomb_n": 0.0, "slave.static_n": 0.0,
    "estimators.known_coulomb_n": 0.0,
}
# hold the centre still and step the force: only the differential mode moves
FORCE_STEP = {**FRICTIONLESS, "sim.duration_s": 0.6, "reference.position_amplitude_m": 0.0,
              "estimators.velocity_source": "exact"}
LIFTED = {"master.max_force_n": 1e6, "slave.max_force_n": 1e6}


@pytest.fixture(scope="module")
def step() -> bl.Scenario:
    return bl.load_scenario("grasp-step-force")


@pytest.fixture(scope="module")
def sine() -> bl.Scenario:
    return bl.load_scenario("grasp-sine-force")


def eps_f(traj, sc, b=0):
    c = sc.controller
    return (traj["f_g_ref"][b] - c.object_stiffness_n_per_m * (traj["x_m"][b] - traj["x_s"][b])
            - c.object_damping_n_s_per_m * (traj["v_m"][b] - traj["v_s"][b]))


def eps_x(traj, sc, b=0):
    v_o = 0.5 * (traj["v_m"][b] + traj["v_s"][b])
    return (sc.controller.position_weight_rad_s * (traj["x_o_ref"][b] - traj["x_o"][b])
            + (traj["v_o_ref"][b] - v_o))


def dob_lag_rate(sc) -> float:
    """The force pole under a DOB of finite bandwidth: ``K_f / (1 + 2 D_o / (M_n g))``.

    With ``tau_hat = Q_g tau`` the residual ``(1 - Q_g) F ~ (s/g) F`` of the object
    force on each device adds ``(2/(M_n g))(K_o delta' + D_o delta'')`` to the
    differential mode; the loop becomes ``(D_o s + K_o)((1 + 2D_o/(M_n g)) s + K_f)``:
    the object pole stays at ``K_o/D_o``, the force pole moves to this rate.
    """
    est = sc.estimators
    lag = 2.0 * sc.controller.object_damping_n_s_per_m / (est.nominal_mass_kg * est.dob_cutoff_rad_s)
    return sc.controller.force_decay_rate_rad_s / (1.0 + lag)


# ----------------------------------------------------------------- the object


@FAST
@given(k=st.floats(0.0, 1e5), d=st.floats(0.0, 1e3), x=st.floats(-0.01, 0.01), v=st.floats(-1.0, 1.0))
def test_object_only_pushes_and_only_when_squeezed(k, d, x, v):
    f = object_force(k, d, x, v)
    assert f >= 0.0
    if x <= 0.0:
        assert f == 0.0  # contact lost: no force, whatever the damper's rate
    elif k * x + d * v > 0.0:
        assert f == k * x + d * v  # eq 26 with the true parameters


# ----------------------------------------------------------------- the law


def test_table_2_2_gains_factor_into_the_designed_modes():
    p = GraspParams(position_decay_rate_rad_s=30.0, position_weight_rad_s=50.0,
                    force_decay_rate_rad_s=70.0, object_stiffness_n_per_m=2000.0,
                    object_damping_n_s_per_m=25.0)
    k1, k2, k3, k4, k5, k6 = p.table_2_2()
    assert (k1, k2) == pytest.approx((80.0, 1500.0))
    assert (k3, k4, k5, k6) == pytest.approx((1 / 25.0, 70 / 25.0, 70 + 80.0, 70 * 80.0))
    # common mode s^2 + K1 s + K2 = (s + K_x)(s + C)  (eqs 32-34)
    assert np.sort(np.roots([1.0, k1, k2]).real) == pytest.approx([-50.0, -30.0])
    # differential mode s^2 + K5 s + K6 = (s + K_f)(s + K_o/D_o)  (corrected eq 37, eq 38)
    assert np.sort(np.roots([1.0, k5, k6]).real) == pytest.approx([-80.0, -70.0])


def test_kernel_imposes_the_error_dynamics_exactly():
    """With ideal acceleration tracking, eps_f' = -K_f eps_f and eps_x' = -K_x eps_x hold pointwise."""
    p = GraspParams()
    ref = GraspReferenceParams(force_amplitude_n=1.0, force_frequency_hz=2.0)
    P = grasping.pack_grasp(p)[:, None]
    rng = np.random.default_rng(1)
    times = rng.uniform(0.0, 2.0, size=20)
    refs = grasping.grasp_reference_signals(ref, times)
    ko, do = p.object_stiffness_n_per_m, p.object_damping_n_s_per_m
    for n in range(times.size):
        x_m, v_m, x_s, v_s = rng.normal(size=4) * (1e-3, 1e-2, 1e-3, 1e-2)
        x_r, v_r, a_r, f_r, df_r = refs[:, n]
        a_m, a_s = grasping.grasp_accelerations(P, 0, 0, x_m, v_m, x_s, v_s, x_r, v_r, a_r, f_r, df_r)
        e_f = f_r - ko * (x_m - x_s) - do * (v_m - v_s)
        de_f = df_r - ko * (v_m - v_s) - do * (a_m - a_s)
        assert de_f == pytest.approx(-p.force_decay_rate_rad_s * e_f, rel=1e-9, abs=1e-9)
        c = p.position_weight_rad_s
        e_x = c * (x_r - 0.5 * (x_m + x_s)) + (v_r - 0.5 * (v_m + v_s))
        de_x = c * (v_r - 0.5 * (v_m + v_s)) + (a_r - 0.5 * (a_m + a_s))
        assert de_x == pytest.approx(-p.position_decay_rate_rad_s * e_x, rel=1e-9, abs=1e-9)


def test_references_have_analytic_derivatives():
    ref = GraspReferenceParams(position_offset_m=0.001, position_amplitude_m=0.004,
                               position_frequency_hz=1.3, force_mean_n=2.0, force_amplitude_n=0.7,
                               force_frequency_hz=2.1)
    h = 1e-6
    for t in (0.0, 0.37, 1.9):
        here, up, down = grasping.grasp_reference_signals(ref, np.array([t, t + h, t - h])).T
        assert here[1] == pytest.approx((up[0] - down[0]) / (2 * h), rel=1e-6)
        assert here[2] == pytest.approx((up[1] - down[1]) / (2 * h), rel=1e-6)
        assert here[4] == pytest.approx((up[3] - down[3]) / (2 * h), rel=1e-6)


# ----------------------------------------------------------------- E7: printed eq 37


def test_printed_eq37_has_a_right_half_plane_root_and_diverges_in_simulation(step):
    """The printed ``- K_f K_o (x_m - x_s)`` inside the subtracted braces of eq 37 diverges (E7).

    Its polynomial ``D_o s^2 + (K_f D_o + K_o) s - K_f K_o`` has a positive root r; in
    the simulator |eps_f| grows at r, while the implemented law holds the grasp.
    """
    sc = step.with_changes({**FORCE_STEP, **LIFTED, "sim.duration_s": 1.0})
    c = sc.controller
    kf, ko, do = c.force_decay_rate_rad_s, c.object_stiffness_n_per_m, c.object_damping_n_s_per_m
    root = max(np.roots([do, kf * do + ko, -kf * ko]).real)
    assert root > 0.0
    a = grasp_world.assemble_grasp([sc])
    rows = span(grasp_world.CTRL_P)
    a["P"][rows, 0] = grasping._printed_eq37_pack_grasp(c)
    with pytest.raises(bl.SimulationUnstable) as info:
        grasp_world.run_assembled_grasp(a, [sc])
    traj = info.value.trajectory
    e = eps_f(traj, sc)
    ok = np.isfinite(e)
    growth = -decay_rate(traj.t[ok], e[ok], 3.0, 1e5)
    assert growth == pytest.approx(root, rel=0.05)
    # the implemented (corrected) law on the same scenario is stable and converges
    good = bl.simulate(sc)
    assert abs(eps_f(good, sc)[-1]) < 1e-3 * sc.reference.force_mean_n


# ----------------------------------------------------------------- decay rates


@pytest.mark.parametrize("kf, damping, cutoff", [(20.0, 20.0, 1000.0), (40.0, 20.0, 1000.0),
                                                 (80.0, 20.0, 1000.0), (40.0, 5.0, 5000.0)])
def test_force_error_decays_at_kf_slowed_only_by_the_dob_bandwidth(step, kf, damping, cutoff):
    """T = 0.1 ms, exact velocity: eps_f decays at K_f / (1 + 2 D_o/(M_n g)) within 3 %.

    The DOB's finite bandwidth makes the object damper look like an extra mass
    D_o/g on each device (see ``dob_lag_rate``); as D_o/g -> 0 the rate is K_f.
    """
    sc = step.with_changes({**FORCE_STEP, "sim.period_s": 1e-4, "controller.force_decay_rate_rad_s": kf,
                            "object.damping_n_s_per_m": damping,
                            "controller.object_damping_n_s_per_m": damping,
                            "object.stiffness_n_per_m": 50.0 * damping,
                            "controller.object_stiffness_n_per_m": 50.0 * damping,
                            "estimators.dob_cutoff_rad_s": cutoff})
    traj = bl.simulate(sc)
    e = eps_f(traj, sc)
    # band: from 3/4 of the 2 N step down to 50x the 1 µm quantisation floor K_o * 1 µm
    floor = sc.controller.object_stiffness_n_per_m * sc.encoder.resolution_m
    rate = decay_rate(traj.t, e, 50 * floor, 0.75 * abs(e[0]))
    assert rate == pytest.approx(dob_lag_rate(sc), rel=0.03)
    assert dob_lag_rate(sc) > 0.9 * kf


def test_force_error_decay_at_the_thesis_sample_rate(step):
    """T = 1 ms (the thesis's 1 kHz): the sampled DOB lags a little more; within 10 % of the lag model."""
    sc = step.with_changes(FORCE_STEP)
    traj = bl.simulate(sc)
    e = eps_f(traj, sc)
    rate = decay_rate(traj.t, e, 50 * 1000.0 * 1e-6, 0.75 * abs(e[0]))
    assert rate == pytest.approx(dob_lag_rate(sc), rel=0.10)
    assert rate < sc.controller.force_decay_rate_rad_s


@pytest.mark.parametrize("kx", [20.0, 40.0])
def test_position_error_decays_at_kx(step, kx):
    """A 1 mm step of x_o_ref at a constant grasp: eps_x decays at K_x within 5 % (exact velocity)."""
    sc = step.with_changes({**FORCE_STEP, "reference.position_offset_m": 0.001,
                            "controller.position_decay_rate_rad_s": kx})
    traj = bl.simulate(sc)
    e = eps_x(traj, sc)
    floor = sc.controller.position_weight_rad_s * sc.encoder.resolution_m
    rate = decay_rate(traj.t, e, 50 * floor, 0.75 * abs(e[0]))
    assert rate == pytest.approx(kx, rel=0.05)


def test_pseudo_derivative_velocity_slows_both_decays(step):
    """With the 200 rad/s pseudo-derivative both errors decay at about 0.65-0.7 of the design (docs)."""
    sc = step.with_changes({**FORCE_STEP, "reference.position_offset_m": 0.001,
                            "estimators.velocity_source": "pseudo_derivative"})
    traj = bl.simulate(sc)
    rate_f = decay_rate(traj.t, eps_f(traj, sc), 0.05, 1.5, window_s=0.02)
    rate_x = decay_rate(traj.t, eps_x(traj, sc), 2e-3, 0.03, window_s=0.02)
    exact = bl.simulate(sc.with_changes({"estimators.velocity_source": "exact"}))
    for rate, exact_rate in ((rate_f, decay_rate(exact.t, eps_f(exact, sc), 0.05, 1.5, window_s=0.02)),
                             (rate_x, decay_rate(exact.t, eps_x(exact, sc), 2e-3, 0.03, window_s=0.02))):
        assert 0.5 * 40.0 < rate < exact_rate


FORCE_GAIN = ("controller.force_decay_rate_rad_s",)
POSITION_GAINS = ("controller.position_decay_rate_rad_s", "controller.position_weight_rad_s")


@pytest.mark.parametrize("keys", [FORCE_GAIN, POSITION_GAINS], ids=["force", "position"])
def test_gain_margins_match_the_preset_rationale(sine, keys):
    # the margins the preset's rationale quotes (about 4 on K_f, 1.5-2 on K_x = C), from the
    # linear replica of the loop in contact (tests/linear_models.py: Table 2.2 from its
    # equations, velocity filters, DOBs, sub-stepped physics; 169 and 65.7 rad/s). The
    # simulator of the same linear plant (no friction, ideal encoder, no drive limit) must
    # be stable 10 % below the critical gain and diverge within 2 s 10 % above it (closer
    # to the boundary the growth is too slow to reach the runaway limit in 2 s). Friction
    # damps: with it the preset measured 150 / 200 and 60 / 80.
    critical = lm.critical_gain(lm.grasp_sample_map, sine, keys, 10.0, 2000.0)
    assert critical > 1.5 * getattr(sine.controller, keys[0].split(".")[1])
    sc = sine.with_changes({**LIFTED, **FRICTIONLESS, "encoder.resolution_m": 0.0, "sim.duration_s": 2.0})
    bl.simulate(sc.with_changes({key: 0.9 * critical for key in keys}))
    with pytest.raises(bl.SimulationUnstable):
        bl.simulate(sc.with_changes({key: 1.1 * critical for key in keys}))


# ----------------------------------------------------------------- presets


@pytest.mark.parametrize("name", ["grasp-step-force", "grasp-sine-force"])
def test_presets_track_position_and_force(name):
    sc = bl.load_scenario(name).with_changes({"sim.duration_s": 3.0})
    scenarios = [sc]
    traj = bl.simulate(scenarios)
    m = grasp_scenario_metrics(traj, scenarios)
    assert m["position_error_settled_max_m"][0] < 0.01 * sc.reference.position_amplitude_m
    assert m["force_error_settled_rms_n"][0] < 0.01 * sc.reference.force_mean_n
    assert m["contact_fraction"][0] > 0.99
    assert m["saturation_fraction_master"][0] == 0.0 and m["saturation_fraction_slave"][0] == 0.0


# ----------------------------------------------------------------- model mismatch


def _predicted_force_error_rms(sc, t: np.ndarray, settle_s: float) -> float:
    """Ideal acceleration control makes the MODEL force follow F_ref; the true force is then
    ``F_ref (K_o + jw D_o)/(K_o_hat + jw D_o_hat)`` at each frequency of F_ref. RMS of
    ``F_ref - F_true`` over the same settled samples as the metric."""
    c, r, o = sc.controller, sc.reference, sc.object
    w = 2 * math.pi * r.force_frequency_hz
    ratio = (o.stiffness_n_per_m + 1j * w * o.damping_n_s_per_m) / (
        c.object_stiffness_n_per_m + 1j * w * c.object_damping_n_s_per_m)
    tt = t[t >= settle_s]
    error = (r.force_mean_n * (1 - o.stiffness_n_per_m / c.object_stiffness_n_per_m)
             + r.force_amplitude_n * np.imag((1 - ratio) * np.exp(1j * w * tt)))
    return float(np.sqrt(np.mean(error**2)))


def test_stiffness_mismatch_degrades_force_tracking_as_predicted(sine):
    sc = sine.with_changes({"sim.duration_s": 2.5})
    ratios = [0.5, 0.75, 1.0, 1.5, 2.0]
    scenarios = expand_batch(sc, sweep={"object.stiffness_n_per_m": [q * 1000.0 for q in ratios]})
    traj = bl.simulate(scenarios)
    m = grasp_scenario_metrics(traj, scenarios)
    err = m["force_error_settled_rms_n"]
    matched = err[ratios.index(1.0)]
    for b, q in enumerate(ratios):
        if q != 1.0:
            assert err[b] > 10 * matched
            assert err[b] == pytest.approx(
                _predicted_force_error_rms(scenarios[b], traj.t, m["settle_time_s"][b]), rel=0.03)
        # what the controller sees stays small: it cannot detect the mismatch
        assert m["force_model_error_settled_rms_n"][b] < 0.02 * sc.reference.force_mean_n
        # the common mode does not depend on the object
        assert m["position_error_settled_rms_m"][b] == pytest.approx(
            m["position_error_settled_rms_m"][ratios.index(1.0)], rel=0.02)


def test_damping_mismatch_only_matters_while_the_force_changes(step):
    fast = step.with_changes({"sim.duration_s": 2.5, "reference.force_amplitude_n": 1.0,
                              "reference.force_frequency_hz": 4.0})
    constant = step.with_changes({"sim.duration_s": 2.5})
    for sc, dynamic in ((fast, True), (constant, False)):
        scenarios = expand_batch(sc, sweep={"object.damping_n_s_per_m": [10.0, 20.0, 40.0]})
        traj = bl.simulate(scenarios)
        m = grasp_scenario_metrics(traj, scenarios)
        err = m["force_error_settled_rms_n"]
        if dynamic:
            matched = err[1]
            for b in (0, 2):
                assert err[b] > 2 * matched
                # the mismatch error adds to the matched run's own tracking error, so by
                # Minkowski's inequality the RMS lies within that error of the prediction
                predicted = _predicted_force_error_rms(scenarios[b], traj.t, m["settle_time_s"][b])
                assert abs(err[b] - predicted) <= 1.05 * matched
        else:
            # a constant force needs no squeeze rate: the damper is irrelevant once settled
            assert np.ptp(err) < 0.01 * sc.reference.force_mean_n


# ----------------------------------------------------------------- contact loss


def test_contact_is_lost_and_regained_and_the_object_never_pulls(sine):
    # F_ref = 0.5 + 1.5 sin(2 pi t) asks for a negative (pulling) force part of the time
    sc = sine.with_changes({"sim.duration_s": 3.0, "reference.force_mean_n": 0.5,
                            "reference.force_amplitude_n": 1.5})
    traj = bl.simulate(sc)
    f = traj["f_obj"][0]
    squeeze = traj["x_m"][0] - traj["x_s"][0]
    assert f.min() >= 0.0
    m = grasp_scenario_metrics(traj, [sc])
    assert 0.3 < m["contact_fraction"][0] < 0.9
    # the actuators really separate (squeeze < 0) while F_ref < 0, and then the force is 0
    apart = squeeze < -1e-4
    assert apart.any() and np.all(f[apart] == 0.0)
    # where the reference asks for a clear push after contact is regained, it is tracked
    pushing = (traj["f_g_ref"][0] > 1.0) & (traj.t > 0.5)
    assert np.abs(traj["f_g_ref"][0][pushing] - f[pushing]).max() < 0.2


# ----------------------------------------------------------------- config and engine


@pytest.mark.parametrize("key, value, allowed", [
    ("controller.object_damping_n_s_per_m", 0.0, "(0, 1e+06] N s/m"),
    ("controller.force_decay_rate_rad_s", -1.0, "(0, 10000] 1/s"),
    ("object.stiffness_n_per_m", -5.0, "[0, 1e+08] N/m"),
    ("object.stiffness_n_per_m", 5e6, "sim.substeps = 10"),
    ("object.damping_n_s_per_m", 5e3, "sim.substeps = 10"),
    ("reference.force_frequency_hz", -1.0, "[0, 1000] Hz"),
    ("reference.position_amplitude_m", "big", "[0, 1] m"),
])
def test_bad_config_names_the_key_and_the_allowed_range(step, key, value, allowed):
    with pytest.raises(bl.ConfigError) as info:
        step.with_changes({key: value})
    assert info.value.key == key
    assert allowed in str(info.value)


def test_sections_of_the_bilateral_world_are_refused(step):
    data = step.to_dict()
    data["environment"] = {}
    with pytest.raises(bl.ConfigError) as info:
        bl.Scenario.from_dict(data)
    assert info.value.key == "environment" and "object" in info.value.allowed


def test_stiff_object_needs_the_substeps_its_frequency_asks_for_and_then_squeezes(step):
    # symplectic Euler on the relative motion (reduced mass m_red) needs dt sqrt(K_o/m_red)
    # <= 0.2: for 5 MN/m that is n >= T / (0.2 sqrt(m_red / K_o)) sub-steps per sample
    k_o = 5e6
    m_red = step.master.mass_kg * step.slave.mass_kg / (step.master.mass_kg + step.slave.mass_kg)
    n_min = math.ceil(step.sim.period_s / (0.2 * math.sqrt(m_red / k_o)))
    with pytest.raises(bl.ConfigError) as info:
        step.with_changes({"object.stiffness_n_per_m": k_o, "sim.substeps": n_min - 1})
    assert info.value.key == "object.stiffness_n_per_m" and "sim.substeps" in str(info.value)
    sc = step.with_changes({"object.stiffness_n_per_m": k_o, "sim.substeps": n_min,
                            "sim.duration_s": 0.6})
    traj = bl.simulate(sc)
    # and the run integrates it. The force loop does not track against so stiff an object:
    # both drives end at their current limit, and the object then carries exactly what a
    # saturated drive makes, K i_max, less at most the static friction (a bounded balance
    # that a blown-up integration would not reach)
    late = traj.t > 0.5
    i_max = sc.master.max_force_n / sc.estimators.nominal_force_constant_n_per_a
    assert np.all(np.abs(traj["i_m"][0, late]) == pytest.approx(i_max))
    drive = sc.master.force_constant_n_per_a * i_max
    f_obj = traj["f_obj"][0, late]
    assert np.all((f_obj <= drive) & (f_obj >= drive - sc.master.static_n))


def test_batch_of_b_equals_b_single_runs_bit_for_bit(sine):
    sc = sine.with_changes({"sim.duration_s": 1.0})
    gains = [20.0, 40.0, 60.0]
    batch = bl.simulate(sc, sweep={"controller.force_decay_rate_rad_s": gains})
    assert batch.batch_size == 3
    for b, kf in enumerate(gains):
        single = bl.simulate(sc.with_changes({"controller.force_decay_rate_rad_s": kf,
                                              "sim.seed": sc.sim.seed + b}))
        for name in single.names:
            np.testing.assert_array_equal(batch[name][b], single[name][0], err_msg=name)


@pytest.mark.parametrize("extra", [2, 5])
def test_batch_across_a_chunk_boundary_and_segments_equal_singles(sine, extra):
    """A full vector chunk plus a remainder run one lane at a time (2) or as a padded chunk (5)."""
    sc = sine.with_changes({"sim.duration_s": 0.05})
    n = grasp_world.LANES + extra
    stiffness = np.linspace(500.0, 1500.0, n)
    batch = bl.simulate(sc, sweep={"object.stiffness_n_per_m": stiffness})
    for b in (0, grasp_world.LANES - 1, grasp_world.LANES, n - 1):
        single = bl.simulate(sc.with_changes({"object.stiffness_n_per_m": float(stiffness[b]),
                                              "sim.seed": b}))
        for name in ("f_obj", "x_s", "i_m", "f_g_hat"):
            np.testing.assert_array_equal(batch[name][b], single[name][0], err_msg=name)
    long = sine.with_changes({"sim.duration_s": 2.5})
    np.testing.assert_array_equal(bl.simulate(long, progress=True)["x_s"], bl.simulate(long)["x_s"])


def test_an_unstable_element_stops_alone_and_leaves_nan_after_it(step):
    """In a batch, the diverging element is reported; the others are kept up to where the run stopped."""
    sc = step.with_changes({**LIFTED, "sim.duration_s": 1.0})
    with pytest.raises(bl.SimulationUnstable) as info:
        bl.simulate(sc, sweep={"controller.force_decay_rate_rad_s": [40.0, 400.0]})
    err = info.value
    assert err.batch_index == 1
    traj = err.trajectory
    assert np.isfinite(traj["x_m"][0][traj.t < 0.9 * err.time_s]).all()
    assert np.isnan(traj["x_m"][1][traj.t > err.time_s + 0.01]).all()


def test_saturation_is_applied_and_fed_back_to_the_dob(step):
    sc = step.with_changes({"master.max_force_n": 2.5, "slave.max_force_n": 2.5, "sim.duration_s": 1.0})
    traj = bl.simulate(sc)
    i_max = 2.5 / sc.estimators.nominal_force_constant_n_per_a
    assert np.abs(traj["i_m"]).max() <= i_max + 1e-15
    m = grasp_scenario_metrics(traj, [sc])
    assert m["saturation_fraction_master"][0] > 0.0
    # the DOB saw the clipped current, so it does not wind up: the grasp still settles
    assert abs(traj["f_g_ref"][0, -1] - traj["f_obj"][0, -1]) < 0.05


def test_runaway_stops_with_the_signal_and_time(step):
    sc = step.with_changes({"sim.runaway_position_m": 0.001})
    with pytest.raises(bl.SimulationUnstable) as info:
        bl.simulate(sc)
    assert info.value.signal in ("x_m", "x_s")
    assert 0.0 < info.value.time_s < 1.0


def test_cli_runs_a_grasp_preset_through_the_world_registry(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "grasp-step-force", "--set", "sim.duration_s=0.5", "--out", str(out)]) == 0
    assert "force_error_settled_rms_n" in capsys.readouterr().out
    for name in ("trajectory.npz", "metrics.json", "scenario.toml", "grasp_response.png",
                 "grasp_errors.png"):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["world"] == "grasp" and metrics["metrics"]["contact_fraction"] > 0.9
    again = bl.simulate(bl.load_scenario(out / "scenario.toml"))
    np.testing.assert_array_equal(again["f_obj"], bl.Trajectory.load(out)["f_obj"])
