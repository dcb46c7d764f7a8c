"""Regenerate the functional-observer figures and numbers of docs/functional-observer.md.

    python docs/make_fobs_figures.py

Writes ``docs/figures/fig_2_16_velocity_step.png`` ... ``fig_2_19_disturbance.png`` and
prints the comparison tables (Markdown) that the page quotes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import bilateral as bl
from bilateral.analysis.fobs_metrics import ESTIMATORS, fobs_metrics
from bilateral.plot.fobs_figures import save_fobs_figure

HERE = Path(__file__).parent / "figures"

FIGURES = (
    ("fobs-velocity-step", "velocity", "fig_2_16_velocity_step.png", "Fig 2.16"),
    ("fobs-velocity-trapezoid", "velocity", "fig_2_17_velocity_trapezoid.png", "Fig 2.17"),
    ("fobs-acceleration-pulses", "acceleration", "fig_2_18_acceleration.png", "Fig 2.18"),
    ("fobs-disturbance", "disturbance", "fig_2_19_disturbance.png", "Fig 2.19"),
)


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def _fmt(value: float, scale: float = 1.0) -> str:
    return "n/a" if not np.isfinite(value) else f"{value * scale:.3g}"


def comparison_table(runs: dict) -> str:
    """One row per preset and estimator of the preset's main quantity."""
    lines = ["| preset | estimator | RMS error | best-fit delay [ms] | 90 % time [ms] (truth) |",
             "|---|---|---|---|---|"]
    for name, quantity, _, _ in FIGURES:
        traj, m = runs[name]
        truth = {"velocity": "v_true", "acceleration": "a_true", "disturbance": "d_true"}[quantity]
        unit = {"velocity": "mm/s", "acceleration": "m/s²", "disturbance": "N"}[quantity]
        scale = 1e3 if quantity == "velocity" else 1.0
        for est in ESTIMATORS[truth]:
            lines.append(
                f"| `{name}` | `{est}` | {_fmt(m[f'{est}_error_rms'][0], scale)} {unit} | "
                f"{_fmt(m[f'{est}_delay_s'][0], 1e3)} | {_fmt(m[f'{est}_rise_s'][0], 1e3)} "
                f"({_fmt(m[f'{truth}_rise_s'][0], 1e3)}) |")
    return "\n".join(lines)


def acceleration_phases(traj) -> str:
    """RMS acceleration error while the current drives the motor and while only friction does."""
    i = traj["i"][0]
    v = traj["v_true"][0]
    a_true = traj["a_true"][0]
    previous_current = np.concatenate([[0.0], i[:-1]])     # a_true[k] is the interval ending at t_k
    driven = previous_current != 0.0
    coasting = (previous_current == 0.0) & (np.abs(v) > 1e-4)
    rows = ["| phase | samples | `a_fobs` | `a_dd` | `a_offline` |", "|---|---|---|---|---|"]
    for label, mask in (("current pulses (current-driven)", driven),
                        ("coasting on friction (disturbance-driven)", coasting)):
        cells = [f"{_rms(traj[e][0][mask] - a_true[mask]):.3g}" for e in ("a_fobs", "a_dd", "a_offline")]
        rows.append(f"| {label} | {int(mask.sum())} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n\n(RMS error, m/s²)"


def disturbance_driven_acceleration() -> str:
    """The pulses of fobs-acceleration-pulses applied as an external force (2 N) instead of a current."""
    sc = bl.load_scenario("fobs-acceleration-pulses").with_changes({
        "drive.current_times_s": [0.0], "drive.current_values_a": [0.0],
        "disturbance.times_s": [0.0, 0.1, 0.15, 0.5, 0.55],
        "disturbance.values_n": [0.0, 2.0, 0.0, -2.0, 0.0]})
    traj = bl.simulate(sc)
    a_true = traj["a_true"][0]
    cells = [f"{_rms(traj[e][0] - a_true):.3g}" for e in ("a_fobs", "a_dd", "a_offline")]
    gap = float(np.abs(traj["a_fobs"] - traj["a_dd"]).max())
    return ("| run | `a_fobs` | `a_dd` | `a_offline` |\n|---|---|---|---|\n"
            f"| force pulses, no current | {' | '.join(cells)} |\n\n"
            f"(RMS error, m/s²; max |a_fobs - a_dd| = {gap:.2g} m/s²)")


def velocity_noise(traj) -> str:
    """Standard deviation of the velocity errors at constant speed (0.5-0.8 s of fobs-velocity-step)."""
    steady = (traj.t > 0.5) & (traj.t < 0.8)
    noise = [float(np.std((traj[e][0] - traj["v_true"][0])[steady])) * 1e3 for e in ("v_fobs", "v_pd")]
    return f"velocity error std at 50 mm/s: v_fobs {noise[0]:.3g} mm/s, v_pd {noise[1]:.3g} mm/s"


def disturbance_variants() -> str:
    """Speed and noise of the two disturbance estimates: the preset and variants of it."""
    base = bl.load_scenario("fobs-disturbance")
    variants = (
        ("preset (1 µm encoder, DOB fed by the 200 rad/s filtered derivative)", {}),
        ("DOB fed by a 1000 rad/s filtered derivative", {"estimators.velocity_cutoff_rad_s": 1000.0}),
        ("ideal encoder (no quantisation)", {"encoder.resolution_m": 0.0}),
        ("ideal encoder, DOB velocity filter 1000 rad/s",
         {"encoder.resolution_m": 0.0, "estimators.velocity_cutoff_rad_s": 1000.0}),
    )
    rows = ["| variant | `d_fobs` 90 % time [ms] | `d_dob` 90 % time [ms] | `d_fobs` RMS [N] | "
            "`d_dob` RMS [N] | `d_fobs` noise [N] | `d_dob` noise [N] |",
            "|---|---|---|---|---|---|---|"]
    for label, changes in variants:
        sc = base.with_changes(changes)
        traj = bl.simulate(sc)
        m = fobs_metrics(traj, [sc])
        steady = (traj.t > 0.5) & (traj.t < 0.7)      # constant external force, constant speed
        noise = [float(np.std(traj[e][0][steady] - traj["d_true"][0][steady])) for e in ("d_fobs", "d_dob")]
        rows.append(f"| {label} | {_fmt(m['d_fobs_rise_s'][0], 1e3)} | {_fmt(m['d_dob_rise_s'][0], 1e3)} | "
                    f"{m['d_fobs_error_rms'][0]:.3g} | {m['d_dob_error_rms'][0]:.3g} | "
                    f"{noise[0]:.3g} | {noise[1]:.3g} |")
    return "\n".join(rows)


# both devices free and frictionless, no hand, slave 1 mm behind: only the differential mode moves
# (the FREE_OFFSET variant of tests/conftest.py)
FREE_OFFSET = {
    "master.coulomb_n": 0.0, "master.static_n": 0.0, "slave.coulomb_n": 0.0, "slave.static_n": 0.0,
    "estimators.known_coulomb_n": 0.0, "environment.enabled": False, "operator.hand_mass_kg": 0.0,
    "operator.hand_stiffness_n_per_m": 0.0, "operator.hand_damping_n_s_per_m": 0.0,
    "operator.intent": "hold", "slave.initial_position_m": 0.001, "sim.duration_s": 0.5,
}


def device_table() -> str:
    """bilateral-free-contact with each velocity and disturbance source of the devices."""
    from bilateral.analysis import decay_rate

    base = bl.load_scenario("bilateral-free-contact")
    rows = ["| velocity_source | disturbance_source | decay rate of ε (K_x = 40) [1/s] | "
            "position error RMS [µm] | force sum in contact RMS [N] |", "|---|---|---|---|---|"]
    for velocity in ("exact", "pseudo_derivative", "functional_observer"):
        for disturbance in ("dob", "functional_observer"):
            sources = {"estimators.velocity_source": velocity, "estimators.disturbance_source": disturbance}
            sc = base.with_changes({**FREE_OFFSET, **sources})
            traj = bl.simulate(sc)
            c = sc.controller
            eps = (c.velocity_weight_s * (traj["v_m"][0] - traj["v_s"][0])
                   + c.position_weight * (traj["x_m"][0] - traj["x_s"][0]))
            rate = decay_rate(traj.t, eps, 2e-3, 0.03, window_s=0.02)
            full = base.with_changes(sources)
            m = full.spec.entry("metrics")(bl.simulate(full), [full])
            rows.append(f"| `{velocity}` | `{disturbance}` | {rate:.1f} | "
                        f"{m['position_error_rms_m'][0] * 1e6:.1f} | {m['force_sum_contact_rms_n'][0]:.3f} |")
    return "\n".join(rows)


def main() -> None:
    runs = {}
    for name, quantity, filename, fig in FIGURES:
        sc = bl.load_scenario(name)
        traj = bl.simulate(sc)
        runs[name] = (traj, fobs_metrics(traj, [sc]))
        title = f"{quantity.capitalize()} estimation, preset {name} (cf. thesis {fig})"
        print(save_fobs_figure(traj, HERE / filename, quantity, title))
    print()
    print(comparison_table(runs))
    print()
    print(acceleration_phases(runs["fobs-acceleration-pulses"][0]))
    print()
    print(disturbance_driven_acceleration())
    print()
    print(velocity_noise(runs["fobs-velocity-step"][0]))
    print()
    print(disturbance_variants())
    print()
    print(device_table())


if __name__ == "__main__":
    main()
