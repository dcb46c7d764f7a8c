"""Regenerate the grasping figures and numbers of docs/grasping.md (run from the repository root).

    python docs/make_grasp_figures.py

Writes docs/figures/fig_2_9 ... fig_2_12 (the two presets) and fig_grasp_mismatch.png,
and prints the tables quoted in docs/grasping.md: preset metrics, measured decay
rates, the divergence of the printed eq 37, and the model-mismatch sweep.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import bilateral as bl
from bilateral.analysis import decay_rate
from bilateral.analysis.grasp_metrics import grasp_scenario_metrics
from bilateral.controllers import grasping
from bilateral.layout import span
from bilateral.plot.figures import _pyplot
from bilateral.plot.grasp_figures import save_grasp_figures
from bilateral.sim.simulate import expand_batch
from bilateral.worlds import grasp as grasp_world

HERE = Path(__file__).parent / "figures"
FRICTIONLESS = {"master.coulomb_n": 0.0, "master.static_n": 0.0, "slave.coulomb_n": 0.0,
                "slave.static_n": 0.0, "estimators.known_coulomb_n": 0.0}
FORCE_STEP = {"sim.duration_s": 0.6, "reference.position_amplitude_m": 0.0,
              "reference.position_offset_m": 0.001, "estimators.velocity_source": "exact"}
RATIOS = [0.5, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0]


def eps_f(traj, sc):
    c = sc.controller
    return (traj["f_g_ref"][0] - c.object_stiffness_n_per_m * (traj["x_m"][0] - traj["x_s"][0])
            - c.object_damping_n_s_per_m * (traj["v_m"][0] - traj["v_s"][0]))


def eps_x(traj, sc):
    v_o = 0.5 * (traj["v_m"][0] + traj["v_s"][0])
    return (sc.controller.position_weight_rad_s * (traj["x_o_ref"][0] - traj["x_o"][0])
            + traj["v_o_ref"][0] - v_o)


def predicted_error_rms(sc, t, settle_s):
    """Force error from mismatch under ideal acceleration control (the model force follows F_ref)."""
    c, r, o = sc.controller, sc.reference, sc.object
    w = 2 * math.pi * r.force_frequency_hz
    ratio = (o.stiffness_n_per_m + 1j * w * o.damping_n_s_per_m) / (
        c.object_stiffness_n_per_m + 1j * w * c.object_damping_n_s_per_m)
    tt = t[t >= settle_s]
    e = (r.force_mean_n * (1 - o.stiffness_n_per_m / c.object_stiffness_n_per_m)
         + r.force_amplitude_n * np.imag((1 - ratio) * np.exp(1j * w * tt)))
    return float(np.sqrt(np.mean(e**2)))


def presets() -> None:
    names = {"grasp-step-force": ("fig_2_9_grasp_step_response.png", "fig_2_11_grasp_step_errors.png"),
             "grasp-sine-force": ("fig_2_10_grasp_sine_response.png", "fig_2_12_grasp_sine_errors.png")}
    print("| preset | pos. err. settled RMS / max [µm] | force err. settled RMS / max [mN] "
          "| model force err. RMS [mN] | contact | saturation |")
    print("|---|---|---|---|---|---|")
    for name, files in names.items():
        sc = bl.load_scenario(name)
        traj = bl.simulate(sc)
        for path in save_grasp_figures(traj, HERE, names=files, title=name):
            print(f"<!-- wrote {path} -->")
        m = {k: v[0] for k, v in grasp_scenario_metrics(traj, [sc]).items()}
        saturation = max(m["saturation_fraction_master"], m["saturation_fraction_slave"])
        print(f"| {name} | {m['position_error_settled_rms_m'] * 1e6:.1f} / "
              f"{m['position_error_settled_max_m'] * 1e6:.1f} | {m['force_error_settled_rms_n'] * 1e3:.1f} / "
              f"{m['force_error_settled_max_n'] * 1e3:.1f} | "
              f"{m['force_model_error_settled_rms_n'] * 1e3:.1f} "
              f"| {m['contact_fraction']:.3f} | {saturation:.3f} |")


def decay_rates() -> None:
    step = bl.load_scenario("grasp-step-force")
    print("\n| case | K_f | eps_f rate [1/s] | K_x | eps_x rate [1/s] |")
    print("|---|---|---|---|---|")
    cases = [
        ("exact velocity, T = 0.1 ms, no friction", {**FRICTIONLESS, "sim.period_s": 1e-4}, 0.0),
        ("exact velocity, T = 1 ms, no friction", FRICTIONLESS, 0.0),
        ("exact velocity, T = 1 ms, with friction", {}, 0.0),
        ("pseudo-derivative 200 rad/s, T = 1 ms, no friction",
         {**FRICTIONLESS, "estimators.velocity_source": "pseudo_derivative"}, 0.02),
    ]
    for label, extra, window in cases:
        sc = step.with_changes({**FORCE_STEP, **extra})
        traj = bl.simulate(sc)
        e_f, e_x = eps_f(traj, sc), eps_x(traj, sc)
        rf = decay_rate(traj.t, e_f, 0.05, 0.75 * abs(e_f[0]), window_s=window)
        rx = decay_rate(traj.t, e_x, 2e-3, 0.75 * abs(e_x[0]), window_s=window)
        c = sc.controller
        print(f"| {label} | {c.force_decay_rate_rad_s:g} | {rf:.1f} | {c.position_decay_rate_rad_s:g} "
              f"| {rx:.1f} |")
    est, c = step.estimators, step.controller
    lag = 2 * c.object_damping_n_s_per_m / (est.nominal_mass_kg * est.dob_cutoff_rad_s)
    print(f"\nDOB-lag prediction K_f / (1 + 2 D_o/(M_n g)) = {c.force_decay_rate_rad_s / (1 + lag):.2f} 1/s")

    sc = step.with_changes({**FRICTIONLESS, **FORCE_STEP, "sim.duration_s": 1.0,
                            "master.max_force_n": 1e6, "slave.max_force_n": 1e6})
    kf, ko, do = c.force_decay_rate_rad_s, c.object_stiffness_n_per_m, c.object_damping_n_s_per_m
    root = max(np.roots([do, kf * do + ko, -kf * ko]).real)
    a = grasp_world.assemble_grasp([sc])
    a["P"][span(grasp_world.CTRL_P), 0] = grasping._printed_eq37_pack_grasp(sc.controller)
    try:
        grasp_world.run_assembled_grasp(a, [sc])
        print("printed eq 37: did not diverge (unexpected)")
    except bl.SimulationUnstable as err:
        e = eps_f(err.trajectory, sc)
        ok = np.isfinite(e)
        growth = -decay_rate(err.trajectory.t[ok], e[ok], 3.0, 1e5)
        print(f"printed eq 37: RHP root {root:.2f} 1/s, measured growth of |eps_f| {growth:.2f} 1/s; "
              f"{err}")


def mismatch() -> None:
    sine = bl.load_scenario("grasp-sine-force").with_changes({"sim.duration_s": 4.0})
    fast = sine.with_changes({"reference.force_frequency_hz": 4.0})
    c = sine.controller
    stiffness, damping = "object.stiffness_n_per_m", "object.damping_n_s_per_m"
    sweeps = [(stiffness, c.object_stiffness_n_per_m, sine, "K_o, F_ref 2 + sin(2π·1 Hz t) N"),
              (damping, c.object_damping_n_s_per_m, sine, "D_o, F_ref 2 + sin(2π·1 Hz t) N"),
              (damping, c.object_damping_n_s_per_m, fast, "D_o, F_ref 2 + sin(2π·4 Hz t) N")]
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6), sharey=False)
    print("\n| true / assumed | " + " | ".join(s[3] + ": measured (predicted) [mN]" for s in sweeps) + " |")
    print("|---|---|---|---|")
    rows = {q: [] for q in RATIOS}
    for ax, (key, nominal, base, label) in zip(axes, sweeps, strict=True):
        scenarios = expand_batch(base, sweep={key: [q * nominal for q in RATIOS]})
        traj = bl.simulate(scenarios)
        m = grasp_scenario_metrics(traj, scenarios)
        measured = m["force_error_settled_rms_n"]
        predicted = [predicted_error_rms(s, traj.t, m["settle_time_s"][b]) for b, s in enumerate(scenarios)]
        for b, q in enumerate(RATIOS):
            rows[q].append(f"{measured[b] * 1e3:.1f} ({predicted[b] * 1e3:.1f})")
        ax.plot(RATIOS, np.array(predicted) * 1e3, "-", color="grey", label="ideal acc. control")
        ax.plot(RATIOS, measured * 1e3, "o", label="simulated")
        ax.plot(RATIOS, m["force_model_error_settled_rms_n"] * 1e3, "x", color="C3",
                label="seen by the controller")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("true / assumed")
        ax.set_xscale("log", base=2)
        ax.set_xticks(RATIOS[::2] + [2.0])
        ax.set_xticklabels([f"{q:g}" for q in RATIOS[::2] + [2.0]])
    axes[0].set_ylabel("settled RMS of $F_{ref} - F_{obj}$ [mN]")
    axes[0].legend(fontsize=8)
    fig.suptitle("Grasping force error under object-model mismatch (controller assumes "
                 f"K_o = {c.object_stiffness_n_per_m:g} N/m, D_o = {c.object_damping_n_s_per_m:g} N s/m)",
                 fontsize=10)
    fig.tight_layout()
    path = HERE / "fig_grasp_mismatch.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    for q in RATIOS:
        print(f"| {q:g} | " + " | ".join(rows[q]) + " |")
    print(f"<!-- wrote {path} -->")


def main() -> None:
    presets()
    decay_rates()
    mismatch()


if __name__ == "__main__":
    main()
