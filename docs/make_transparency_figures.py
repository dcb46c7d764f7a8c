"""Regenerate the figures and tables of docs/transparency.md (run from the repository root).

    python docs/make_transparency_figures.py

For each covered preset: the model H (and, where a hand moves the master, the measured
H), Z_t and the Z-width as figures in docs/figures/transparency_*.png, and the numbers
of the tables (printed as Markdown). Then the delay study: the same schemes with
constant one-way delays of 0, 10, 100 and 500 ms; then the comparison preset
(`bilateral compare compare-wall --transparency`): every scheme's model on one page and
its perceived stiffness, model and measured in the run. `python docs/make_transparency_figures.py
fourch` prints only the tables of why 4ch's run feels less than its slow-motion fit.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import bilateral as bl
from bilateral.analysis import two_port as tp
from bilateral.analysis.transparency import transparency_report
from bilateral.plot.transparency_figures import save_hybrid_bode, save_transmitted_impedance, save_z_width

HERE = Path(__file__).parent / "figures"
PRESETS = ("bilateral-free-contact", "delay-human", "delay-force-local", "delay-force-adaptive",
           "teleop-delay", "delay-step", "teleop-pp", "teleop-pf", "teleop-4ch", "teleop-wave",
           "teleop-tdpa")
TELEOP_STUDY = ("teleop-pp", "teleop-pf", "teleop-4ch", "teleop-wave")
DELAYS_S = (0.0, 0.01, 0.1, 0.5)
WALL = (100.0, 0.0)   # the study's wall: soft enough for the delayed force loop (E20)
# the attribution runs of the teleop schemes: the linear plant and the mean delay only
LINEAR_NO_JITTER = {**{f"{d}.{k}": v for d in ("master", "slave") for k, v in (
    ("coulomb_n", 0.0), ("static_n", 0.0), ("stick_velocity_m_s", 1e-12))},
    "encoder.resolution_m": 0.0, "estimators.known_coulomb_n": 0.0,
    "control_channel.variable": "none", "measurement_channel.variable": "none"}
# the figures docs/transparency.md shows
FIGURES = {("bilateral-free-contact", "bode"), ("bilateral-free-contact", "zt"),
           ("bilateral-free-contact", "zwidth"), ("delay-force-local", "bode"),
           ("teleop-delay_contact", "zt"), ("teleop-4ch", "bode"), ("teleop-wave", "bode")}


def _at(rep, f_hz):
    i = int(np.argmin(np.abs(rep["freq_hz"] - f_hz)))
    return rep["h"][i], rep["z_width"]["z_width_db"][i]


def presets() -> None:
    print("| preset | world, scheme | measured in | coherent lines | median dev h11 / h12 / h21 / h22 |"
          " wall k (N/m) | perceived k (N/m) | perceived d (N s/m) | |h12| at 1 Hz | |h21| at 1 Hz |"
          " Z-width at 1 Hz (dB) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    runs = [(n, "rest", {}) for n in PRESETS] + [("teleop-delay", "contact", {})]
    runs += [(n, "rest", LINEAR_NO_JITTER) for n in PRESETS
             if n.startswith("teleop-") and n != "teleop-delay"]
    for name, point, changes in runs:
        sc = bl.load_scenario(name).with_changes(changes)
        hand = (sc.world != "network" or sc.master_drive.mode == "hand") and point == "rest"
        started = time.perf_counter()
        rep = transparency_report(sc, measure=hand, operating_point=point)
        wall_s = time.perf_counter() - started
        tag0 = f"{name}_contact" if point == "contact" else name
        for save, tag in ((save_hybrid_bode, "bode"), (save_transmitted_impedance, "zt"),
                          (save_z_width, "zwidth")):
            if (tag0, tag) in FIGURES and not changes:
                print(save(rep, HERE / f"transparency_{tag0}_{tag}.png"))
        scheme = ("Table 2.1, 4-channel DOB" if sc.world == "bilateral" else
                  f"{sc.controller.scheme}" + (" (model: its base, controller off)"
                                               if sc.controller.scheme == "tdpa" else "")
                  if sc.world == "teleop" else
                  f"network DOB, master {sc.master_drive.mode}, force {sc.force.feedback}")
        h1, zw1 = _at(rep, 1.0)
        k_w = rep["environments"]["scenario_wall"][0]
        p = rep["perceived"]["scenario_wall"]
        meas = rep.get("measured")
        if meas is not None and meas["median_deviation_coherent"]:
            med = meas["median_deviation_coherent"]
            dev = " / ".join(f"{med[e]:.2g}" for e in ("h11", "h12", "h21", "h22"))
            cells = f"{wall_s:.1f} s | {meas['coherent_lines']} of {len(meas['freq_hz'])} | {dev}"
        else:
            cells = f"model only ({wall_s:.1f} s) | - | -"
        label = f"{name} (in contact)" if point == "contact" else name
        label += " (no jitter, friction, quantisation)" if changes else ""
        print(f"| {label} | {sc.world}, {scheme} | {cells} | {k_w:g} | {p['stiffness_n_per_m']:.4g} | "
              f"{p['damping_n_s_per_m']:.3g} | {abs(h1[0, 1]):.3g} | {abs(h1[1, 0]):.3g} | {zw1:.1f} |")


def delay_study() -> None:
    print("\n| scheme | one-way delay (ms) | perceived k against 100 N/m (N/m) | perceived d (N s/m) |"
          " perceived m (kg) | free-space m (kg) | |h21 + 1| at 0.1 Hz | |h12 - 1| at 0.1 Hz |")
    print("|---|---|---|---|---|---|---|---|")
    rows = [("bilateral-free-contact", 0.0, "rest")] + [
        (n, d, op) for n, op in (("delay-human", "rest"), ("delay-force-local", "rest"),
                                 ("teleop-delay", "rest"), ("teleop-delay", "contact"),
                                 *((t, "rest") for t in TELEOP_STUDY)) for d in DELAYS_S]
    for name, delay, point in rows:
        sc = bl.load_scenario(name)
        if sc.world in ("network", "teleop"):
            sc = sc.with_changes({f"{ch}.{k}": v for ch in ("control_channel", "measurement_channel")
                                  for k, v in (("constant_s", delay), ("variable", "none"))})
        sc = sc.with_changes({"environment.enabled": True, "environment.stiffness_n_per_m": WALL[0],
                              "environment.damping_n_s_per_m": WALL[1]})
        rep = transparency_report(sc, tp.default_grid(sc.sim.period_s, 200, 0.01), operating_point=point)
        h, _ = _at(rep, 0.1)
        p, q = rep["perceived"]["scenario_wall"], rep["perceived"]["free"]
        label = f"{name} (in contact)" if point == "contact" else name
        print(f"| {label} | {delay * 1e3:g} | {p['stiffness_n_per_m']:.4g} | {p['damping_n_s_per_m']:.3g} | "
              f"{p['mass_kg']:.3g} | {q['mass_kg']:.3g} | {abs(h[1, 0] + 1):.3g} | {abs(h[0, 1] - 1):.3g} |")


def comparison() -> None:
    """`bilateral compare compare-wall --transparency`: the figure and the stiffness table."""
    from bilateral.analysis.transparency import compare_transparency
    from bilateral.compare import ALL_SCHEMES, run_compare
    from bilateral.plot.transparency_figures import save_compare_transparency

    scen, _trajs, metrics = run_compare("compare-wall", list(ALL_SCHEMES), {})
    reports = compare_transparency(scen, metrics)
    print(save_compare_transparency(reports, HERE / "transparency_compare-wall.png"))
    print("\n| scheme | wall k (N/m) | perceived k, model (N/m) | perceived k, measured in the run (N/m) |"
          " Z-width at 1 Hz (dB) | |h12| at 1 Hz | |h21| at 1 Hz | stable |")
    print("|---|---|---|---|---|---|---|---|")
    for s, m in metrics.items():
        h1, _ = _at(reports[s], 1.0)
        print(f"| {s} | {m['wall_stiffness_n_per_m']:g} | "
              f"{m['perceived_stiffness_model_n_per_m']:.4g} | "
              f"{m['perceived_stiffness_n_per_m']:.4g} | {m['z_width_db_at_1hz']:.1f} | "
              f"{abs(h1[0, 1]):.3g} | "
              f"{abs(h1[1, 0]):.3g} | {'yes' if m['stable'] else 'NO'} |")


def fourch_feel() -> None:
    """compare-wall's 4ch: the felt stiffness of a sinusoidal press (model and measured) and the
    run's slope against the lagged feel ``K_e / (1 + tau s)`` fed the run's own motion."""
    from scipy.signal import lfilter

    from bilateral.analysis.teleop_metrics import element_metrics
    from bilateral.compare import teleop_scenario

    base = teleop_scenario(bl.load_scenario("compare-wall"), "4ch", {})
    k_e, period = base.environment.stiffness_n_per_m, base.sim.period_s
    cases = {"preset": {}, "linear, no jitter": LINEAR_NO_JITTER}

    def h_at(sc, f):
        return tp.hybrid_from_admittance(tp.admittance(tp.loop_parts(sc, "rest"), np.asarray(f, float)))

    def tau(sc):    # h22 = c s^2 at low frequency, tau = c K_e (docs/transparency.md)
        return float((h_at(sc, [1e-3])[0, 1, 1] / (2j * np.pi * 1e-3) ** 2).real) * k_e

    freqs = (0.1, 0.25, 0.5, 1.0)
    print("\n| devices, delay | tau (s) | " + " | ".join(f"{f:g} Hz: model / measured" for f in freqs) + " |")
    print("|---|---|" + "---|" * len(freqs))
    for label, ch in cases.items():
        press = base.with_changes({**ch, "sim.duration_s": 26.0, "operator.intent": "sine",
                                   "operator.offset_m": 0.009, "operator.amplitude_m": 0.002})
        scs = [press.with_changes({"operator.frequency_hz": f}) for f in freqs]
        traj = bl.simulate(scs)
        z_e = tp.environment_z((k_e, base.environment.damping_n_s_per_m), freqs, period, base.sim.substeps)
        model = 2j * np.pi * np.array(freqs) * tp.transmitted_impedance(h_at(press, freqs), z_e)
        cells = []
        for b, f in enumerate(freqs):
            n = (round(20.0 / period) // round(1 / (f * period))) * round(1 / (f * period))
            e = np.exp(-2j * np.pi * f * np.arange(n) * period)
            felt = np.sum(np.asarray(traj["f_op"][b])[-n:] * e) / np.sum(np.asarray(traj["x_m"][b])[-n:] * e)
            cells.append(f"{model[b].real:.0f} / {felt.real:.0f}")
        print(f"| {label} | {tau(press):.3f} | " + " | ".join(cells) + " |")
    print("\n| devices, delay | slope in the run (N/m) | lagged feel of the run's motion (N/m) |")
    print("|---|---|---|")
    scs = [base.with_changes(ch) for ch in cases.values()]
    traj = bl.simulate(scs)
    for b, (label, sc) in enumerate(zip(cases, scs, strict=True)):
        sig = {n: np.asarray(traj[n][b]) for n in ("x_m", "x_s", "v_m", "v_s", "i_m", "i_s", "f_op", "f_env")}
        pole = np.exp(-period / tau(sc))
        y = lfilter([1 - pole], [1, -pole],
                    np.where(sig["f_env"] > 0, sig["x_m"] - sc.environment.position_m, 0.0))
        lagged = {**sig, "f_op": k_e * y + h_at(sc, [1e-3])[0, 0, 0].real * np.gradient(sig["x_m"], period)}
        slope, pred = (element_metrics(g, sc, period)["perceived_stiffness_n_per_m"] for g in (sig, lagged))
        print(f"| {label} | {slope:.0f} | {pred:.0f} |")


if __name__ == "__main__":
    if sys.argv[1:] == ["fourch"]:
        fourch_feel()
        sys.exit(0)
    presets()
    delay_study()
    comparison()
