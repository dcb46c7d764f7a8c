"""Regenerate the figures of docs/delay.md (run from the repository root).

    python docs/make_delay_figures.py

Writes into docs/figures/: the three §3.1.3 runs (Figs 3.3-3.5), two stability maps
and the loop gains that explain the velocity-filter choice, and prints the numbers
quoted in docs/delay.md.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import bilateral as bl
from bilateral.analysis import discrete_loop, stability
from bilateral.analysis.network_metrics import effective_control_delay_s, network_metrics
from bilateral.analysis.stability_map import stability_map
from bilateral.plot.figures import _pyplot
from bilateral.plot.network_figures import save_network_figures
from bilateral.plot.stability_figures import save_stability_map

HERE = Path(__file__).parent / "figures"
RUNS = (("delay-step", "fig_3_3_delay_step.png"), ("delay-sine", "fig_3_4_delay_sine.png"),
        ("delay-human", "fig_3_5_delay_human.png"))


def runs() -> None:
    for name, file in RUNS:
        sc = bl.load_scenario(name)
        traj = bl.simulate(sc)
        d_c = round(effective_control_delay_s(traj, 0, sc), 3)
        print(save_network_figures(traj, HERE, d_c, name=file, title=f"{name}: {sc.figure}")[0])
        metrics = network_metrics(traj, [sc])
        print("   ", ", ".join(f"{k} = {v[0]:.4g}" for k, v in metrics.items() if np.isfinite(v[0])))


def maps() -> None:
    sc = bl.load_scenario("delay-step")
    res = stability_map(sc, "controller.network_observer_cutoff_rad_s", (50.0, 5000.0),
                                  "controller.position_gain_a_per_m", (100.0, 5000.0), n=61)
    point = (sc.controller.network_observer_cutoff_rad_s, sc.controller.position_gain_a_per_m)
    print(save_stability_map(res, HERE / "stability_map_built_loop.png", point))
    res = stability_map(sc, "control_channel.constant_s", (0.0, 0.6),
                                  "controller.position_gain_a_per_m", (1.0, 2000.0), n=61,
                                  model="thesis_exact")
    print(save_stability_map(res, HERE / "stability_map_eq66.png",
                             (sc.control_channel.constant_s, sc.controller.position_gain_a_per_m),
                             title="eq 66 model (gains with b), delay D_c: grey = any delay, "
                                   "red = margin equals D_c + 20 ms"))


def loop_gains() -> None:
    plt = _pyplot()
    sc = bl.load_scenario("delay-step")
    theta = np.linspace(1e-4, np.pi, 6000)
    w = theta / sc.sim.period_s
    fig, ax = plt.subplots(figsize=(7, 4))
    for cutoff in (200.0, 300.0, 500.0, 1000.0):
        variant = sc.with_changes({"estimators.velocity_cutoff_rad_s": cutoff})
        gain = np.abs(discrete_loop.loop_gain(discrete_loop.side_models(variant), theta))
        r = discrete_loop.discrete_margin(variant)
        note = "slave alone unstable" if not r["slave_schur"] else (
            "stable for every delay" if r["delay_independent"] else
            f"margin {r['margin_samples']:.2g} samples")
        ax.semilogy(w, gain, label=f"velocity filter {cutoff:g} rad/s ({note})")
    g = stability.gains_of(sc)
    p0, p1 = stability.real_loop_quasipolynomial(g["kpc"], g["kdc"], g["kp"], g["kd"], g["b"], g["g"])
    ax.semilogy(w, np.abs(np.polyval(p1, 1j * w) / np.polyval(p0, 1j * w)), "k--",
                label="continuous model |p1/p0| (ideal DOB, exact velocity)")
    ax.axhline(1.0, color="r", lw=1)
    ax.set_xscale("log")
    ax.set_xlim(1, math.pi / sc.sim.period_s)
    ax.set_ylim(1e-4, 1e3)
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel("round-trip loop gain")
    ax.set_title("delay-step at 1 kHz: loop gain of the running loop vs the continuous model", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    path = HERE / "loop_gain_velocity_filter.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    print(path)


def verdicts() -> None:
    sc = bl.load_scenario("delay-step")
    for v in stability.stability_report(sc):
        d = v.to_json()
        print(f"{d['test']}: stable={d['stable']} delay_independent={d['delay_independent']} "
              f"margin_s={d['delay_margin_s']} at delay_s={d['delay_s']}")


def main() -> None:
    HERE.mkdir(parents=True, exist_ok=True)
    runs()
    maps()
    loop_gains()
    verdicts()


if __name__ == "__main__":
    main()
