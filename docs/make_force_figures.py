"""Regenerate the figures of docs/force-delay.md (run from the repository root).

    python docs/make_force_figures.py

Writes into docs/figures/: the contact runs (Figs 3.6, 3.8-3.9), the force runs
(Figs 3.11, 3.13), the complete teleoperation, the printed-vs-corrected errata
E17 and E19, and the delay margin of the local force loop (E20); prints the
numbers quoted in docs/force-delay.md.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import bilateral as bl
from bilateral.analysis.force_loop import delay_margin, force_loop
from bilateral.analysis.network_metrics import network_metrics
from bilateral.controllers.force_delay import StiffnessAdaptationParams, StiffnessEstimator
from bilateral.controllers.smc import S_DX, S_SIGMA, ModelFollowing, ModelFollowingParams
from bilateral.devices import EstimatorParams
from bilateral.plot.figures import _pyplot
from bilateral.plot.force_delay_figures import (
    save_compensation_errors,
    save_contact_figure,
    save_force_figure,
)

HERE = Path(__file__).parent / "figures"
KEYS = ("contact_deviation_rms_m", "contact_deviation_rms_1_m", "contact_deviation_rms_2_m",
        "contact_deviation_rms_3_m", "contact_peak_speed_1_m_s", "contact_peak_speed_2_m_s",
        "contact_peak_speed_3_m_s", "dob_residual_rms_n", "compensation_rms_a", "peak_contact_force_n",
        "force_lead_over_actual_s", "force_lead_over_delayed_s", "felt_force_error_rms_n",
        "stiffness_after_contact_1_n_per_m", "stiffness_after_contact_2_n_per_m",
        "stiffness_after_contact_3_n_per_m", "stiffness_final_n_per_m",
        "stiffness_final_relative_error", "tracking_error_rms_m")


def run(name: str, changes: dict | None = None):
    sc = bl.load_scenario(name)
    sc = sc.with_changes(changes) if changes else sc
    traj = bl.simulate(sc)
    m = network_metrics(traj, [sc])
    print(f"{name} {changes or ''}")
    print("   ", ", ".join(f"{k} = {m[k][0]:.4g}" for k in KEYS if k in m and np.isfinite(m[k][0])))
    return sc, traj


def contact() -> None:
    sc, off = run("delay-contact")
    save_contact_figure(off, HERE / "fig_3_6_delay_contact.png", sc,
                        "delay-contact: tracking in contact grows with speed (cf. Fig 3.6)")
    sc_on, on = run("delay-contact-smc")
    save_contact_figure(on, HERE / "fig_3_8_delay_contact_smc.png", sc_on,
                        "delay-contact-smc: with the model-following SMC (cf. Fig 3.8)")
    save_compensation_errors(on, off, HERE / "fig_3_9_delay_contact_errors.png",
                             "deviation from the ideal path, with and without compensation (cf. Fig 3.9)")
    run("delay-contact-smc", {"compensation.position_weight_1_per_s": 5.0,
                              "compensation.decay_rate_1_per_s": 10.0})
    # the lag T_c: full speed (T_c = T, E17 itself) to 10 ms
    for lag in (0.001, 0.0015, 0.002, 0.003, 0.005, 0.01):
        run("delay-contact-smc", {"compensation.equivalent_control_time_s": lag})


def force() -> None:
    sc, traj = run("delay-force-local")
    save_force_figure(traj, HERE / "fig_3_11_delay_force_local.png", sc,
                      "delay-force-local: local force control with the delayed force (cf. Fig 3.11)")
    sc, traj = run("delay-force-adaptive")
    save_force_figure(traj, HERE / "fig_3_13_delay_force_adaptive.png", sc,
                      "delay-force-adaptive: estimated force, stiffness adaptation (cf. Fig 3.13)")
    sc, traj = run("teleop-delay")
    save_force_figure(traj, HERE / "teleop_delay_force.png", sc,
                      "teleop-delay: complete teleoperation under 2 x (500 + U(0, 50)) ms")
    run("teleop-delay", {"compensation.enabled": False})


def errata() -> None:
    plt = _pyplot()
    period = 1e-3
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    # E17: the same error plant (virtual minus actual, 1 mm apart) under both recursions
    params = ModelFollowingParams(equivalent_control_time_s=period, error_velocity="exact")
    b = 20.0
    for printed, label in ((False, "corrected (E17)"), (True, "as printed (eq 75)")):
        mf = ModelFollowing(params, EstimatorParams(), period, 0.0)
        mf.state[S_SIGMA, 0] = 5e-3
        mf.state[S_DX, 0] = 1e-3
        x, v, u_prev, sig = -1e-3, 0.0, 0.0, []
        for _ in range(1500):
            u, s, _ = mf.update(x, v)
            if printed:
                u = u_prev + (10.0 * s + 0.001 * np.sign(s)) / b
            mf.commit(0.0, u)
            u_prev = u
            x, v = x + period * v + 0.5 * period**2 * b * u, v + period * b * u
            sig.append(abs(s))
        ax1.semilogy(np.arange(len(sig)) * period, sig, label=label)
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel(r"$|\sigma|$ (m/s)")
    ax1.set_title("E17: discrete SMC recursion", fontsize=10)
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    # E19: stiffness estimate, corrected vs printed sign, on repeated 3 mm presses
    t = np.arange(0, 6.0, period)
    x_e = np.maximum(0.0, 0.003 * np.sin(2 * np.pi * 0.5 * t))
    k_true, gamma = 1000.0, 1e6
    est = StiffnessEstimator(StiffnessAdaptationParams(law="gradient", gain_1_per_m2_s=gamma), period, 0.0)
    k_corr, k_print, kp = [], [], 10.0
    for e in x_e:
        k_corr.append(est.update(e, k_true * e))
        kp += period * (gamma * e * e * kp - gamma * e * k_true * e)
        k_print.append(kp)
    ax2.plot(t, k_corr, label="corrected (E19)")
    ax2.plot(t, np.clip(k_print, -5000, 5000), label="as printed (eq 83), clipped")
    ax2.axhline(k_true, color="k", lw=0.8)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel(r"$\hat K_e$ (N/m)")
    ax2.set_title(r"E19: adaptation law, $\hat K(0)$ = 10 N/m (E21)", fontsize=10)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "force_delay_errata.png", dpi=100)
    plt.close(fig)
    print(f"E19: printed estimate after 6 s = {k_print[-1]:.4g} N/m, corrected = {k_corr[-1]:.4g} N/m")

    # E20: delay margin of the local force loop vs environment stiffness
    fig, ax = plt.subplots(figsize=(7, 3.8))
    k_env = np.logspace(1, 4, 200)
    for kf, rfob, filt, label in ((1.0, math.inf, math.inf, "ideal force measurement"),
                                  (1.0, 100.0, 20.0, "RFOB 100 rad/s, 20 rad/s low-pass (presets)")):
        margins = [delay_margin(force_loop(0.5, kf, 0.3, 400.0, 8.0, k, 0.0, 1.0, rfob,
                                           mass_mismatch_kg=0.05, feedback_cutoff_rad_s=filt))
                   for k in k_env]
        shown = np.array([m if math.isfinite(m) else 10.0 for m in margins])
        ax.loglog(k_env, np.maximum(shown, 1e-4), label=label)
        first = k_env[np.flatnonzero(~np.isfinite(margins) == 0)[0]]
        print(f"E20 ({label}): stable for every delay up to K_e = {first:.4g} N/m; margin at 1 kN/m = "
              f"{margins[int(np.argmin(abs(k_env - 1000)))] * 1e3:.3g} ms")
    ax.axhline(1.0, color="k", lw=0.8, ls=":", label="round trip 2 x 500 ms")
    ax.set_xlabel("environment stiffness $K_e$ (N/m)")
    ax.set_ylabel("delay margin (s; 10 = every delay)")
    ax.set_title("E20: the local force loop through the environment (hand 0.3 kg, 400 N/m, 8 N s/m)",
                 fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(HERE / "force_loop_margin.png", dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    HERE.mkdir(parents=True, exist_ok=True)
    contact()
    force()
    errata()
