"""Figures of the network world, equivalent to the thesis's Figs 3.3-3.5."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..sim.trajectory import Trajectory
from .figures import _pyplot
from .units import axis_kind_of, save_figure


def _shift(x: np.ndarray, n: int) -> np.ndarray:
    out = np.full_like(x, np.nan)
    if n < x.shape[0]:
        out[n:] = x[: x.shape[0] - n]
    return out


def save_network_figures(traj: Trajectory, folder: str | Path, control_delay_s: float,
                         name: str = "network_positions.png", title: str = "", b: int = 0) -> list[Path]:
    """Positions (master, slave, master delayed by D_c, estimate), errors and data ages.

    Parameters
    ----------
    traj : Trajectory
        A network-world run.
    folder : path
    control_delay_s : float
        ``D_c`` used for the delayed master position and the errors (mean delay).
    name, title : str
        File name and figure title.
    b : int
        Batch element.
    """
    plt = _pyplot()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t = traj.t
    period = t[1] - t[0]
    n_c = int(round(control_delay_s / period))
    mm = 1e3
    x_m, x_s, x_hat = traj["x_m"][b], traj["x_s"][b], traj["x_hat"][b]
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True,
                                        gridspec_kw={"height_ratios": [3, 2, 1.2]})
    ax1.plot(t, x_m * mm, label="master $x_m$")
    ax1.plot(t, _shift(x_m, n_c) * mm, ":", color="0.4",
             label=f"master delayed by $D_c$ = {control_delay_s:g} s")
    ax1.plot(t, x_s * mm, label="slave $x_s$")
    ax1.plot(t, x_hat * mm, "--", label=r"estimate $\hat x_s$ (leads $x_s$ by $D_c$)")
    ax1.set_ylabel("position (mm)")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    if title:
        ax1.set_title(title, fontsize=10)
    ax2.plot(t, (x_s - _shift(x_m, n_c)) * mm, label=r"tracking $x_s(t) - x_m(t - D_c)$")
    ax2.plot(t, (x_s - _shift(x_hat, n_c)) * mm, label=r"prediction $x_s(t) - \hat x_s(t - D_c)$")
    ax2.set_ylabel("error (mm)")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(alpha=0.3)
    ax3.plot(t, traj["age_meas"][b] * 1e3, label="measurement data age")
    ax3.plot(t, traj["age_ctrl"][b] * 1e3, label="control data age")
    ax3.set_ylabel("age (ms)")
    ax3.set_xlabel("time (s)")
    ax3.legend(loc="best", fontsize=8)
    ax3.grid(alpha=0.3)
    fig.tight_layout()
    path = folder / name
    save_figure(fig, path, 100, axis_kind_of(traj))
    plt.close(fig)
    return [path]


def network_scenario_figures(traj: Trajectory, folder: str | Path, scenario) -> list[Path]:
    """The ``network`` world's figure for batch element 0."""
    from ..analysis.network_metrics import effective_control_delay_s

    title = f"{scenario.name}: {scenario.figure}" if scenario.figure else scenario.name
    d_c = round(effective_control_delay_s(traj, 0, scenario), 3)
    paths = save_network_figures(traj, folder, d_c, title=title)
    # contact and force under delay (thesis §3.1.4-3.2), where they apply
    from .force_delay_figures import force_delay_figures

    return paths + force_delay_figures(traj, folder, scenario)
