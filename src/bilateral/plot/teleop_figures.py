"""Figures of the teleop world and of ``bilateral compare`` (overlays of every scheme)."""

from __future__ import annotations

from pathlib import Path

from .figures import _pyplot
from .units import axis_kind_of, save_figure


def _save(fig, folder: Path, name: str, axis_kind: str = "linear") -> Path:
    fig.tight_layout()
    return save_figure(fig, folder / name, 100, axis_kind)


def compare_figures(runs: dict, folder: str | Path, wall_position_m: float | None,
                    title: str = "") -> list[Path]:
    """Overlay figures of several schemes, element 0 of each trajectory.

    ``runs`` maps a scheme name to its Trajectory (NaN after an instability).
    Writes ``compare_positions.png`` (master and slave), ``compare_forces.png``
    (operator force and contact force) and ``compare_perceived_force.png`` (the
    operator's force against the master's penetration into the wall).
    """
    plt = _pyplot()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mm = 1e3
    colours = {name: f"C{j}" for j, name in enumerate(runs)}
    kind = axis_kind_of(next(iter(runs.values()))) if runs else "linear"
    paths = []
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for name, traj in runs.items():
        c = colours[name]
        ax1.plot(traj.t, traj["x_m"][0] * mm, color=c, label=f"{name}: master")
        ax2.plot(traj.t, traj["x_s"][0] * mm, color=c, label=f"{name}: slave")
    for ax, what in ((ax1, "master $x_m$"), (ax2, "slave $x_s$")):
        if wall_position_m is not None:
            ax.axhline(wall_position_m * mm, color="k", lw=0.8, ls=":", label="wall")
        ax.set_ylabel(f"{what} (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3, loc="best")
    ax2.set_xlabel("time (s)")
    if title:
        ax1.set_title(title, fontsize=10)
    paths.append(_save(fig, folder, "compare_positions.png", kind))
    plt.close(fig)

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for name, traj in runs.items():
        ax1.plot(traj.t, traj["f_op"][0], color=colours[name], label=name)
        ax2.plot(traj.t, traj["f_env"][0], color=colours[name], label=name)
    ax1.set_ylabel("operator force $f_{op}$ (N)")
    ax2.set_ylabel("contact force $f_{env}$ (N)")
    ax2.set_xlabel("time (s)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3, loc="best")
    if title:
        ax1.set_title(title, fontsize=10)
    paths.append(_save(fig, folder, "compare_forces.png", kind))
    plt.close(fig)

    if wall_position_m is not None:
        fig, ax = plt.subplots(figsize=(6.5, 5))
        for name, traj in runs.items():
            pen = (traj["x_m"][0] - wall_position_m) * mm
            ax.plot(pen, traj["f_op"][0], color=colours[name], lw=0.8, label=name)
        ax.set_xlabel("master penetration $x_m - x_w$ (mm)")
        ax.set_ylabel("operator force $f_{op}$ (N)")
        ax.axvline(0.0, color="k", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("perceived force against penetration" + (f"\n{title}" if title else ""),
                     fontsize=10)
        paths.append(_save(fig, folder, "compare_perceived_force.png", kind))
        plt.close(fig)
    return paths


def teleop_scenario_figures(traj, folder: str | Path, scenario) -> list[Path]:
    """The teleop world's figures for batch element 0 (the overlays with one scheme)."""
    env = scenario.environment
    title = f"{scenario.name}: {scenario.controller.scheme}"
    wall = env.position_m if env.enabled else None
    return compare_figures({scenario.controller.scheme: traj.select(0)}, folder, wall, title)
