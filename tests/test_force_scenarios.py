"""Contact and force under delay in the network world (thesis §3.1.4-3.2): the shipped presets.

The expected delays come from the structure, not from the runs: the network
observer predicts the slave ``D_c`` ahead (errata E14), so a force reconstructed
from it on the master leads the actual contact force by ``D_c``, and the
measured force, which reaches the master ``D_m`` after it happens, by
``D_c + D_m``.
"""

from __future__ import annotations

import numpy as np
import pytest

import bilateral as bl
from bilateral.analysis.contact import contact_residual_estimate
from bilateral.analysis.network_metrics import network_metrics
from bilateral.cli import main


def intended_presses(sc) -> int:
    """How many times the hand's intended (waypoint) motion goes past the wall."""
    t = np.arange(0.0, sc.sim.duration_s, sc.sim.period_s)
    x = np.interp(t, sc.operator.waypoint_times_s, sc.operator.waypoint_positions_m)
    past = x > sc.environment.position_m
    return int(past[0]) + int(np.sum(past[1:] & ~past[:-1]))


def run(name: str, changes: dict | None = None):
    sc = bl.load_scenario(name)
    sc = sc.with_changes(changes) if changes else sc
    traj = bl.simulate(sc)
    return sc, traj, {k: float(v[0]) for k, v in network_metrics(traj, [sc]).items()}


@pytest.fixture(scope="module")
def contact_runs():
    return run("delay-contact")[2], run("delay-contact-smc")[2]


def test_compensation_keeps_the_slave_an_order_of_magnitude_closer_to_its_ideal_path(contact_runs):
    # Figs 3.8-3.9: deviation from the virtual (environment-free) slave while in contact
    off, on = contact_runs
    presses = intended_presses(bl.load_scenario("delay-contact"))
    assert presses == 3                                           # the preset's three presses
    assert off["contact_count"] == on["contact_count"] == presses
    assert off["contact_deviation_rms_m"] > 10e-6                 # tens of microns without it
    assert on["contact_deviation_rms_m"] <= 0.1 * off["contact_deviation_rms_m"]
    for j in (1, 2, 3):                                           # every press improves
        assert on[f"contact_deviation_rms_{j}_m"] < 0.2 * off[f"contact_deviation_rms_{j}_m"]


def test_uncompensated_contact_deviation_grows_with_the_speed_of_the_press(contact_runs):
    # Fig 3.6: the residual (s/g) Q_g f_env is a filtered derivative of the contact force
    off, _ = contact_runs
    speeds = [off[f"contact_peak_speed_{j}_m_s"] for j in (1, 2, 3)]
    devs = [off[f"contact_deviation_rms_{j}_m"] for j in (1, 2, 3)]
    assert speeds[0] < speeds[1] < speeds[2]
    assert devs[0] < devs[1] < devs[2]
    # eq 69: against a spring the residual tends to K_e v / g (times g T / (1 - a) for the
    # discrete DOB) for a press at speed v; over the contacts, holding phases included, its
    # RMS lies below that of the fastest press and above the slowest press's share of it
    sc = bl.load_scenario("delay-contact")
    g, period = sc.estimators.dob_cutoff_rad_s, sc.sim.period_s
    discrete = g * period / (1 - np.exp(-g * period))
    steady = contact_residual_estimate(sc.environment.stiffness_n_per_m, np.array(speeds), g) * discrete
    assert steady[0] / len(speeds) < off["dob_residual_rms_n"] < steady[-1]


def test_compensation_with_the_thesis_gains_helps_less_at_the_same_lag(contact_runs):
    # with T_c = 5 ms the rejection is about ω T_c/(αλ): the thesis's αλ = 50 against 500
    off, on = contact_runs
    _, _, thesis = run("delay-contact-smc", {"compensation.position_weight_1_per_s": 5.0,
                                             "compensation.decay_rate_1_per_s": 10.0})
    assert on["contact_deviation_rms_m"] < thesis["contact_deviation_rms_m"] < off["contact_deviation_rms_m"]


@pytest.mark.parametrize("d_c,d_m", [(0.3, 0.6), (0.5, 0.5)])
def test_estimated_force_leads_the_actual_force_by_dc_and_the_received_one_by_the_round_trip(d_c, d_m):
    changes = {"control_channel.constant_s": d_c, "control_channel.variable": "none",
               "measurement_channel.constant_s": d_m, "measurement_channel.variable": "none"}
    _, _, m = run("delay-force-adaptive", changes)
    assert m["force_lead_over_actual_s"] == pytest.approx(d_c, abs=0.05)
    assert m["force_lead_over_delayed_s"] == pytest.approx(d_c + d_m, abs=0.05)


def test_stiffness_converges_over_the_contacts_from_k_o():
    sc, traj, m = run("delay-force-adaptive")
    assert traj["k_hat"][0][0] == sc.adaptation.initial_stiffness_n_per_m == 10.0     # E21
    k_true = sc.environment.stiffness_n_per_m
    after = [m[f"stiffness_after_contact_{j}_n_per_m"] for j in (1, 2, 3)]
    assert after[0] > 0.5 * k_true                       # the first contact teaches most
    assert after[0] < after[1] < after[2] <= m["stiffness_final_n_per_m"] * 1.001
    assert abs(m["stiffness_final_relative_error"]) < 0.1
    # before the first contact the operator felt nothing from the 10 N/m guess
    first = np.flatnonzero(traj["f_env"][0] > 0.05)[0]
    assert np.max(traj["f_s_used"][0][:first]) < 0.05


def test_local_force_control_feels_the_force_one_measurement_delay_late():
    sc, _, m = run("delay-force-local")
    d_m = sc.measurement_channel.constant_s
    assert m["force_lead_over_delayed_s"] == pytest.approx(0.0, abs=0.03)     # the 20 rad/s filter
    assert -m["force_lead_over_actual_s"] == pytest.approx(d_m + 0.5 * sc.measurement_channel.variable_s,
                                                           abs=0.1)


def test_demo_runs_the_teleoperation_and_summarises_position_and_force(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "teleop-delay" in out and "position:" in out and "force:" in out and "stiffness:" in out
    assert (tmp_path / "fig_3_13_adaptive_force.png").is_file()
    assert (tmp_path / "fig_3_9_errors.png").is_file()


def test_blocks_that_are_off_do_not_touch_the_run():
    # compensation disabled and no force feedback: their gains cannot change the trajectory
    sc = bl.load_scenario("delay-contact").with_changes({"sim.duration_s": 3.0})
    ref = bl.simulate(sc)
    other = bl.simulate(sc.with_changes({"compensation.decay_rate_1_per_s": 77.0,
                                         "adaptation.gain_1_per_m2_s": 5.0,
                                         "force.force_gain": 3.0}))
    for name in ("x_m", "x_s", "i_s", "i_m"):
        np.testing.assert_array_equal(ref[name], other[name])
    assert not np.any(ref["u_smc"])


def test_a_batch_with_every_block_on_is_bit_for_bit_the_single_runs():
    common = {"sim.duration_s": 4.0}
    scs = [bl.load_scenario("teleop-delay").with_changes(common),
           bl.load_scenario("delay-force-adaptive").with_changes(common),
           bl.load_scenario("delay-force-local").with_changes(common)]
    batch = bl.simulate(scs)
    for b, sc in enumerate(scs):
        single = bl.simulate(sc)
        for name in ("x_s", "x_m", "k_hat", "u_smc", "f_s_used"):
            np.testing.assert_array_equal(batch[name][b], single[name][0])


def test_the_e17_recursion_at_full_speed_limit_cycles_through_the_slave_dob(contact_runs):
    # T_c = T: a 1/T velocity loop through the DOB-compensated slave (velocity filter below the
    # DOB cut-off): the slave rattles at its current limit and ends far from its ideal path
    # DOB-compensated slave (smc.py: a resonance near sqrt(g g_v) that the 1/T loop
    # destabilises). Linearly unstable, it cannot settle: once the current first reaches its
    # limit, it returns there within every 50 ms (a sustained limit cycle, not a transient),
    # to the end of the run; with T_c = 5 ms the current never reaches it
    off, on = contact_runs
    sc, traj, fast = run("delay-contact-smc", {"compensation.equivalent_control_time_s": 0.001})
    i_max = sc.slave.max_force_n / sc.estimators.nominal_force_constant_n_per_a
    at_limit = np.abs(traj["i_s"][0]) >= i_max * (1 - 1e-12)
    assert at_limit.any() and on["saturation_fraction_slave"] == 0.0
    window = int(round(0.05 / sc.sim.period_s))
    onset = int(np.argmax(at_limit))
    assert all(at_limit[k:k + window].any() for k in range(onset, len(at_limit) - window, window))
    assert fast["saturation_fraction_slave"] == pytest.approx(at_limit.mean())
    assert fast["contact_deviation_rms_m"] > off["contact_deviation_rms_m"]


def test_force_feedback_needs_the_hand_on_the_handle():
    sc = bl.load_scenario("delay-step").with_changes({"force.feedback": "delayed"})
    with pytest.raises(bl.ConfigError, match="force.feedback"):
        bl.simulate(sc)
