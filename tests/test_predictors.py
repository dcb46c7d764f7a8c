"""The predictors (controllers/teleop/predictors.py): Smith predictor, CDOB, model-mediated teleoperation.

Derived, not tuned: the laws against their equations on scripted inputs; the model's map
against the simulator's own sub-steps; the Smith predictor with an exact model and delay
makes the master see the delay-free loop (its trajectory is the delay-free run's to round-off);
the exact stability count (argument principle) against the closed-loop matrix's eigenvalues;
the margin against simulation on both sides of the boundary; every predictor batched with a
wrong delay estimate, jitter and loss, each element equal to its single run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import bilateral as bl
from bilateral.analysis import predictor_loop as pl
from bilateral.analysis.teleop_loop import linear_scenario
from bilateral.cli import main
from bilateral.controllers.teleop import predictors as pr
from bilateral.controllers.teleop.params import TeleopParams, pack_teleop
from bilateral.controllers.teleop.scheme import P_MMT_MU, P_MMT_POLE, P_PRED_DELAY
from bilateral.errors import ConfigError
from bilateral.plants.motor import motor_substep

PRESET = "compare-predictors"


def _channels(forward_s, back_s, jitter=False):
    out = {}
    for ch, d in (("control_channel", forward_s), ("measurement_channel", back_s)):
        out.update({f"{ch}.constant_s": d, f"{ch}.variable": "uniform" if jitter else "none",
                    f"{ch}.loss": "independent" if jitter else "none"})
    return out


def _set(changes):
    return [a for k, v in changes.items() for a in ("--set", f"{k}={v}")]


def test_model_map_is_the_simulators_substeps():
    # n sub-steps of the motor (no Coulomb friction, outside the stick band) under a held force
    # are the affine map (Φ, Γ) of model_map: equal to round-off (a few ulp of the state)
    m, b, period, n = 0.55, 2.0, 1e-3, 10
    xv, vv, gx, gv = pr.model_map(m, b, period, n)
    x, v, f = 0.003, 0.02, 1.7
    xs, vs = x, v
    for _ in range(n):
        xs, vs, _a = motor_substep(1.0 / m, 1.0, b, 0.0, 0.0, 1e-12, 0.0, f, 0.0, xs, vs, period / n)
    assert abs(x + xv * v + gx * f - xs) <= 1e-15 and abs(vv * v + gv * f - vs) <= 1e-15


def test_the_laws_are_their_equations():
    ctrl = TeleopParams(position_gain_n_per_m=800.0, velocity_gain_n_s_per_m=20.0,
                        master_damping_n_s_per_m=5.0, slave_damping_n_s_per_m=5.0)
    band = pack_teleop(ctrl, 0.5, 1e-3, round_trip_s=0.004, substeps=10, known_viscous_n_s_per_m=2.0,
                       wall_position_m=0.003, rfob_cutoff_rad_s=100.0)
    assert band[P_PRED_DELAY] == 4.0
    p = band[:, None].copy()
    s = np.zeros((pr.STATE.size, 1))
    ring = np.zeros((2, 8, 1))
    s[pr.S_X_HAT0] = s[pr.S_X_HAT] = 0.001
    s[pr.S_V_HAT] = 0.01
    x_m, v_m, x_rx, v_rx = 0.002, 0.03, 0.0015, 0.02
    xv, vv, gx, gv = pr.model_map(0.5, 2.0, 1e-3, 10)
    for k in range(6):
        x_hat, v_hat = float(s[pr.S_X_HAT, 0]), float(s[pr.S_V_HAT, 0])
        pr.predictor_step(ring, 0, k, p, 0, s, 0, 0, x_m, v_m, float(k), x_rx, v_rx, 0.0)
        assert s[pr.S_X_NOW, 0] == x_hat and s[pr.S_V_NOW, 0] == v_hat
        # x̂[k - 4], or the model's start at rest before 4 samples have passed
        assert s[pr.S_X_DEL, 0] == (0.001 if k < 4 else ring[0, k - 4, 0])
        f_hat = 800 * (x_m - x_hat) + 20 * (v_m - v_hat) - 5 * v_hat
        assert s[pr.S_X_HAT, 0] == pytest.approx(x_hat + xv * v_hat + gx * f_hat, abs=1e-15)
        assert s[pr.S_V_HAT, 0] == pytest.approx(vv * v_hat + gv * f_hat, abs=1e-15)
    args = (x_m, v_m, 0.0, x_rx, v_rx, 0.0, 0.0, 0.0, 0.0)
    f, _ = pr.smith_master(p, 0, s, 0, 0, *args)
    x_fb = s[pr.S_X_NOW, 0] + (x_rx - s[pr.S_X_DEL, 0])
    v_fb = s[pr.S_V_NOW, 0] + (v_rx - s[pr.S_V_DEL, 0])
    assert f == pytest.approx(800 * (x_fb - x_m) + 20 * (v_fb - v_m) - 5 * v_m, abs=1e-12)
    a = math.exp(-20.0 * 1e-3)
    f, _ = pr.cdob_master(p, 0, s, 0, 0, *args)
    c_x = (1 - a) * (s[pr.S_X_NOW, 0] - x_rx)
    c_v = (1 - a) * (s[pr.S_V_NOW, 0] - v_rx)
    assert s[pr.S_C_X, 0] == pytest.approx(c_x, abs=1e-15)
    assert f == pytest.approx(800 * (x_rx + c_x - x_m) + 20 * (v_rx + c_v - v_m) - 5 * v_m, abs=1e-12)
    # MMT: a frozen model (zero prior) renders K̂ (x_m - x_w) + D̂ v_m, push only, at the master
    s[pr.S_K_HAT], s[pr.S_D_HAT], s[pr.S_P11], s[pr.S_P22] = 2000.0, 10.0, 0.0, 0.0
    f, _ = pr.mmt_master(p, 0, s, 0, 0, 0.005, v_m, 0.0, 0.004, v_rx, 0.0, 2.0, 0.0, 0.0)
    assert f == pytest.approx(-(2000 * 0.002 + 10 * v_m) - 5 * v_m, abs=1e-12)
    f, _ = pr.mmt_master(p, 0, s, 0, 0, 0.002, v_m, 0.0, 0.004, v_rx, 0.0, 2.0, 0.0, 0.0)
    assert f == pytest.approx(-5 * v_m, abs=1e-12)            # outside the model's wall: no pull


def test_the_wall_model_learns_once_per_new_packet_in_contact():
    """``mmt_estimate`` (run in ``predictor_step``, before the laws): a new slave packet in
    contact is one RLS step of ``environment_estimation.rls2_step`` on the low-passed depth and
    velocity; the same packet again, or one out of contact, leaves the model as it is."""
    from bilateral.controllers.environment_estimation import rls2_step

    band = pack_teleop(TeleopParams(scheme="mmt"), 0.5, 1e-3, round_trip_s=0.004, substeps=10,
                       known_viscous_n_s_per_m=2.0, wall_position_m=0.003, rfob_cutoff_rad_s=100.0)
    p = band[:, None].copy()
    s = np.zeros((pr.STATE.size, 1))
    s[pr.S_K_HAT], s[pr.S_D_HAT], s[pr.S_P11], s[pr.S_P22] = 500.0, 5.0, 1e6, 1e2
    s[pr.S_SEQ_SEEN], s[pr.S_SEQ_NOW] = 3.0, 4.0            # packet 4 is new
    x_rx, v_rx, f_rx = 0.005, 0.01, 12.0                     # 2 mm into the wall at 3 mm
    pole = band[P_MMT_POLE]
    f_p, f_v = (1 - pole) * (x_rx - 0.003), (1 - pole) * v_rx
    want = rls2_step(500.0, 5.0, 1e6, 0.0, 1e2, f_p, f_v, f_rx, band[P_MMT_MU], True)
    pr.mmt_estimate(p, 0, s, 0, 0, x_rx, v_rx, f_rx)
    got = tuple(float(s[r, 0]) for r in (pr.S_K_HAT, pr.S_D_HAT, pr.S_P11, pr.S_P12, pr.S_P22))
    assert got == want and got[0] != 500.0
    before = s.copy()
    pr.mmt_estimate(p, 0, s, 0, 0, x_rx, v_rx, f_rx)         # packet 4 again: already used
    assert np.array_equal(s, before)
    s[pr.S_SEQ_NOW] = 5.0                                   # new, but out of contact
    pr.mmt_estimate(p, 0, s, 0, 0, 0.002, v_rx, f_rx)
    assert all(s[r, 0] == before[r, 0] for r in (pr.S_K_HAT, pr.S_D_HAT, pr.S_P11, pr.S_P12, pr.S_P22))


def _exact_model(sc):
    """The slave the master's model assumes: nominal mass and force constant true, known viscous
    friction true, no Coulomb friction, ideal sensing, no drive limit, at rest with the master."""
    return sc.with_changes({
        "slave.mass_kg": sc.estimators.nominal_mass_kg,
        "slave.force_constant_n_per_a": sc.estimators.nominal_force_constant_n_per_a,
        "slave.viscous_n_s_per_m": sc.estimators.known_viscous_n_s_per_m,
        "slave.coulomb_n": 0.0, "slave.static_n": 0.0, "slave.stick_velocity_m_s": 1e-12,
        "slave.max_force_n": 1e9, "encoder.resolution_m": 0.0,
        "estimators.velocity_source": "exact", "environment.enabled": False,
        "sim.duration_s": 2.0})


def test_smith_with_exact_model_and_delay_makes_the_master_see_the_delay_free_loop():
    # x_s[k] = x̂[k - D_f] (the model is the slave's discrete loop, driven D_f earlier), so
    # x_rx[k] = x̂[k - N̂] with N̂ = D_f + D_b and the master's feedback is x̂[k]: the delay-free
    # loop's slave. The master's trajectory is then the delay-free pp run's, to round-off: the
    # model's map and the simulator's sub-steps differ by a few ulp per sample (above), carried
    # by a stable loop over 2000 samples: far below 1e-12 m; the delayed pp and a 30 % wrong
    # estimate differ by millimetres.
    base = _exact_model(bl.load_scenario(PRESET))
    runs = [base.with_changes({"controller.scheme": "smith", **_channels(0.1, 0.12)}),
            base.with_changes({"controller.scheme": "pp", **_channels(0.0, 0.0)}),
            base.with_changes({"controller.scheme": "pp", **_channels(0.1, 0.12)}),
            base.with_changes({"controller.scheme": "smith", "controller.predictor_delay_scale": 1.3,
                               **_channels(0.1, 0.12)})]
    traj = bl.simulate(runs)
    x_m = traj["x_m"]
    assert np.abs(x_m[1]).max() > 0.002                         # the hand moved the master
    assert np.abs(x_m[0] - x_m[1]).max() < 1e-12
    assert np.abs(x_m[2] - x_m[1]).max() > 1e-4                 # without the predictor: the delay
    assert np.abs(x_m[3] - x_m[1]).max() > 1e-5                 # a wrong estimate: not delay-free


@pytest.fixture(scope="module")
def smith_free():
    sc = bl.load_scenario(PRESET).with_changes({"controller.scheme": "smith", **_channels(0.01, 0.01)})
    return sc, pl.predictor_model(sc, contact=False)


def test_the_stability_count_is_the_closed_loop_matrix_eigenvalues(smith_free):
    sc, model = smith_free
    resp = pl.LoopResponse(model, 200)
    seen = set()
    for n_f, n_b, n_line in [(5, 5, 10), (5, 5, 3), (10, 10, 20), (10, 10, 60), (20, 20, 10),
                             (20, 20, 70)]:
        rho = np.abs(np.linalg.eigvals(pl.closed_loop_matrix(model, n_f, n_b, n_line)))
        assert resp.unstable_roots(n_f, n_b, n_line) == int((rho > 1.0).sum()), (n_f, n_b, n_line)
        seen.add(bool((rho > 1.0).any()))
    assert seen == {True, False}                                # both verdicts were checked


def test_the_smith_margin_against_simulation_on_both_sides(smith_free):
    # the interval of assumed round trips that keeps the 20-sample loop stable; just inside
    # its upper edge and beyond it, the closed-loop matrix's spectral radius says how the
    # linear loop's response grows over the 3 s window, and the simulation of the linear
    # scenario (the compiled loop itself, started 1 mm off) does that
    sc, model = smith_free
    r = pl.assumed_delay_interval(sc, contact=False)
    assert r["stable"] and r["round_trip_samples"] == 20 and r["assumed_samples"] == 20
    hi = round(r["assumed_hi_s"] / sc.sim.period_s)
    assert 20 < hi < 60
    rho = {d: float(np.abs(np.linalg.eigvals(pl.closed_loop_matrix(model, 10, 10, d))).max())
           for d in (hi, hi + 1)}
    assert rho[hi] < 1.0 < rho[hi + 1]                          # the edge, to the sample
    inside, outside = hi - 10, 60        # 60: three times the true round trip, the scale's limit
    rho_in = float(np.abs(np.linalg.eigvals(pl.closed_loop_matrix(model, 10, 10, inside))).max())
    rho_out = float(np.abs(np.linalg.eigvals(pl.closed_loop_matrix(model, 10, 10, outside))).max())
    window = 3000
    assert rho_in ** window < 0.1 and rho_out ** window > 10.0  # far enough from the edge to see
    lin = linear_scenario(sc, contact=False).with_changes({"master.initial_position_m": 0.001,
                                                           "sim.duration_s": 4.0})
    runs = [lin.with_changes({"controller.predictor_delay_scale": d / 20}) for d in (inside, outside)]
    traj = bl.simulate(runs)
    x, t = np.abs(traj["x_m"]), traj["t"]
    early = x[:, (t >= 0.5) & (t < 1.0)].max(axis=1)
    late = x[:, t >= 3.5].max(axis=1)
    assert late[0] < 0.1 * early[0] and late[1] > 10.0 * early[1]


def test_cdob_and_mmt_use_no_delay_estimate():
    # neither reads the delay line: along the assumed axis the map is constant
    sc = bl.load_scenario(PRESET).with_changes(_channels(0.05, 0.05))
    for scheme in ("cdob", "mmt"):
        m = pl.delay_map(sc.with_changes({"controller.scheme": scheme}), True, [0.05, 0.1, 0.3],
                         [0.0, 0.07, 0.13, 0.4])
        assert (m["unstable_roots"] == m["unstable_roots"][0]).all(), scheme


def test_the_delay_map_command_draws_the_map_it_computes_and_refuses_what_it_cannot_map(tmp_path,
                                                                                          capsys):
    import json

    from bilateral.cli import main

    sc = bl.load_scenario(PRESET).with_changes(_channels(0.05, 0.05))
    argv = ["stability", PRESET, "--set", "controller.scheme=smith",
            "--set", "control_channel.constant_s=0.05", "--set", "measurement_channel.constant_s=0.05",
            "--delay-map", "0.05:0.2:4", "--out", str(tmp_path), "--json"]
    assert main(argv) == 0
    got = json.loads(capsys.readouterr().out)
    rt = [0.05, 0.1, 0.15, 0.2]
    want = pl.delay_map(sc.with_changes({"controller.scheme": "smith"}), True, rt, rt)
    assert got["contact"]["unstable_roots"] == want["unstable_roots"].tolist()
    assert (tmp_path / "delay_map.png").stat().st_size > 10_000
    # each refusal one line, exit 2: not a predictor; a bad range; with --map
    for extra, field in ((["--set", "controller.scheme=pp", "--delay-map", "0.05:0.2"], "--delay-map"),
                         (["--set", "controller.scheme=smith", "--delay-map", "0.2:0.05"], "--delay-map"),
                         (["--set", "controller.scheme=smith", "--delay-map", "0.05:0.06:50"],
                          "--delay-map"),
                         (["--set", "controller.scheme=smith", "--delay-map", "0.05:0.2", "--map",
                           "a=0:1", "b=0:1"], "--delay-map")):
        assert main(["stability", PRESET, *extra, "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and field in err, err


def test_a_sweep_over_the_delay_estimate_runs_each_point_as_its_own_run():
    # issue 25: every scheme runs in a sweep; a point is the run of its scenario
    sc = bl.load_scenario(PRESET).with_changes({"sim.duration_s": 0.5, "controller.scheme": "smith"})
    scales = [0.7, 1.3]
    ds = bl.sweep(sc, values={"controller.predictor_delay_scale": scales},
                  metrics=["tracking_error_rms_m"])
    for k, scale in enumerate(scales):
        one = bl.metrics(bl.simulate(sc.with_changes({"controller.predictor_delay_scale": scale})))
        assert float(ds["tracking_error_rms_m"].values[k]) == pytest.approx(
            float(np.ravel(one["tracking_error_rms_m"])[0]), rel=1e-12)


def test_every_predictor_batched_with_a_wrong_delay_jitter_and_loss_equals_its_single_runs():
    base = bl.load_scenario(PRESET).with_changes({"sim.duration_s": 1.5})
    runs = [base.with_changes({"controller.scheme": s, "controller.predictor_delay_scale": k}
                              if s == "smith" else {"controller.scheme": s})
            for s, k in (("smith", 0.7), ("smith", 1.3), ("cdob", 1.0), ("mmt", 1.0))]
    batch = bl.simulate(runs)
    assert np.isfinite(batch["x_m"]).all()
    for b in (0, 3):
        one = bl.simulate(runs[b])
        for name in ("x_m", "x_s", "f_m_cmd"):
            np.testing.assert_array_equal(batch[name][b], one[name][0], err_msg=f"{b} {name}")


def test_the_cli_compares_the_predictors_and_refuses_bad_input_in_one_line(capsys):
    argv = ["compare", PRESET, "--schemes", "pp,smith,cdob,mmt", "--json",
            "--set", "sim.duration_s=1", "--set", "controller.predictor_delay_scale=1.3",
            *_set({"control_channel.constant_s": 0.1, "measurement_channel.constant_s": 0.1})]
    assert main(argv) == 0
    assert '"smith"' in capsys.readouterr().out
    assert main(["show", PRESET, "--set", "controller.predictor_delay_scale=5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "controller.predictor_delay_scale" in err and "allowed" in err
    assert main(["stability", PRESET, "--set", "controller.scheme=cdob", *_set(_channels(0.02, 0.02))]) == 0
    assert "cdob uses no delay estimate" in capsys.readouterr().out


def test_the_predictors_are_refused_in_real_time_in_one_line():
    from bilateral.worlds.teleop import check_realtime

    for scheme in pr.NAMES:
        with pytest.raises(ConfigError, match="controller.scheme"):
            check_realtime(bl.load_scenario(PRESET).with_changes({"controller.scheme": scheme}))


# -- item 3: the coupled structure (one estimated wall in the master's force and the slave's
# compensation) against the two separate loops (MMT's master, the slave's plain pp tracking)

def _frozen(sc, scheme, k_hat):
    return sc.with_changes({"controller.scheme": scheme, "controller.mmt_initial_stiffness_n_per_m": k_hat,
                            "controller.mmt_prior_std_stiffness_n_per_m": 0.0,
                            "controller.mmt_prior_std_damping_n_s_per_m": 0.0})


def test_the_coupled_structure_is_stable_below_kp_plus_ke_for_every_delay_and_not_above():
    # the slave's loop in contact has the static stiffness K_p + K_e - K̂ (its wall K_e, the
    # compensation -K̂): a real root crosses z = 1 exactly at K̂ = K_p + K_e, at any delay (the
    # master's force does not depend on the slave's packets while K̂ is frozen)
    sc = bl.load_scenario(PRESET).with_changes(_channels(0.02, 0.02))
    bound = sc.controller.position_gain_n_per_m + sc.environment.stiffness_n_per_m
    for k_hat, want in ((0.95 * bound, 0), (1.05 * bound, 1)):
        resp = pl.LoopResponse(pl.predictor_model(_frozen(sc, "coupled", k_hat), contact=True), 400)
        for n_f, n_b in ((1, 1), (20, 20), (150, 150)):
            assert min(resp.unstable_roots(n_f, n_b, 0), 1) == want, (k_hat, n_f)


def test_coupled_against_separate_loops_in_steady_contact():
    # the hand holds the master into the model's wall (compare-predictors, 3.3-4.3 s: the hand's
    # 400 N/m against the model's 2000 N/m leave about 1 mm of the intended 6 mm); at
    # rest the slave's forces balance, K_p (x_m - x_s) + K̂ p_s = K_e p_s with p_s = x_s - x_w:
    # coupled (K̂ = K_e): x_s = x_m, the wall pushes K_e (x_m - x_w), what the master renders;
    # separate (no compensation): p_s = K_p (x_m - x_w) / (K_p + K_e), the wall pushes less
    # than the operator feels. Within 3 % of the depth: what is left after 1 s of the
    # slowest mode and the velocity filter (the two predictions differ by 70 %)
    base = _exact_model(bl.load_scenario(PRESET)).with_changes({
        "environment.enabled": True, "sim.duration_s": 4.3, **_channels(0.15, 0.15)})
    k_e, k_p, x_w = base.environment.stiffness_n_per_m, base.controller.position_gain_n_per_m, \
        base.environment.position_m
    traj = bl.simulate([_frozen(base, "coupled", k_e), _frozen(base, "mmt", k_e)])
    x_m, x_s = traj["x_m"][:, -1], traj["x_s"][:, -1]
    depth = x_m - x_w
    assert depth.min() > 0.0005
    assert abs(x_s[0] - x_m[0]) < 0.03 * depth[0], (x_s, x_m, x_w)
    assert abs((x_s[1] - x_w) - k_p * depth[1] / (k_p + k_e)) < 0.03 * depth[1], (x_s, x_m, x_w)
