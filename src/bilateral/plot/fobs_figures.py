"""Figures of the ``fobs`` world, equivalent to the thesis's Figs 2.16-2.19."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..sim.trajectory import Trajectory
from .figures import _pyplot
from .units import axis_kind_of, save_figure

# which quantity a preset's figure shows, by the thesis figure named in the scenario
_PANELS = {
    "velocity": ("v_true", (("v_fobs", "functional observer"), ("v_pd", "filtered derivative (classical)")),
                 "velocity [m/s]"),
    "acceleration": ("a_true", (("a_fobs", "functional observer"), ("a_dd", "double-filtered derivative"),
                                ("a_offline", "offline 5-sample window")), r"acceleration [m/s$^2$]"),
    "disturbance": ("d_true", (("d_fobs", "functional observer"), ("d_dob", "classical DOB")),
                    "disturbance [N]"),
}


def save_fobs_figure(traj: Trajectory, path: str | Path, quantity: str, title: str,
                     b: int = 0, window_s: tuple[float, float] | None = None) -> Path:
    """Truth and estimators of one quantity (top) and their errors (bottom), batch element ``b``.

    Parameters
    ----------
    quantity : {"velocity", "acceleration", "disturbance"}
    window_s : (t0, t1), optional
        Time range shown (default: the whole run).
    """
    plt = _pyplot()
    truth_name, estimators, label = _PANELS[quantity]
    t = traj.t
    keep = np.ones_like(t, dtype=bool) if window_s is None else (t >= window_s[0]) & (t <= window_s[1])
    truth = traj[truth_name][b]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True,
                                   gridspec_kw={"height_ratios": [3, 2]})
    styles = ("-", "--", "-.")
    for (name, text), style in zip(estimators, styles, strict=False):
        ax1.plot(t[keep], traj[name][b][keep], style, lw=1.0, alpha=0.85, label=text)
        ax2.plot(t[keep], (traj[name][b] - truth)[keep], style, lw=1.0, alpha=0.85, label=text)
    # the truth last, thin and black, so that it stays visible over noisy estimates
    ax1.plot(t[keep], truth[keep], color="k", lw=0.9, label="truth (simulation)")
    ax1.set_ylabel(label)
    ax1.set_title(title)
    ax1.legend(loc="best", fontsize=8)
    ax2.axhline(0.0, color="k", lw=0.5)
    ax2.set_ylabel("estimate - truth")
    ax2.set_xlabel("time [s]")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, 100, axis_kind_of(traj))
    plt.close(fig)
    return path


def figure_quantity(scenario) -> str:
    """The quantity a ``fobs`` scenario illustrates, from its ``figure`` key (default: velocity)."""
    fig = scenario.figure
    if "2.18" in fig:
        return "acceleration"
    if "2.19" in fig:
        return "disturbance"
    return "velocity"


def fobs_scenario_figures(traj: Trajectory, folder: str | Path, scenario) -> list[Path]:
    """The ``fobs`` world's figure for batch element 0: the scenario's quantity, plus the others.

    ``fobs_<quantity>.png`` for the quantity of its thesis figure (Fig 2.16/2.17:
    velocity, 2.18: acceleration, 2.19: disturbance); every run records all three,
    so the other two are written as well.
    """
    folder = Path(folder)
    main = figure_quantity(scenario)
    paths = []
    for quantity in (main, *(q for q in _PANELS if q != main)):
        title = f"{quantity.capitalize()} estimation"
        if quantity == main and scenario.figure:
            title += f" (cf. thesis {scenario.figure.split(' (')[0]})"
        paths.append(save_fobs_figure(traj, folder / f"fobs_{quantity}.png", quantity, title))
    return paths
