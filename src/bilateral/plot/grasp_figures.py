"""Figures of a grasping run, equivalent to the thesis's Figs 2.9-2.12 (responses and errors)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..sim.trajectory import Trajectory
from .figures import _pyplot
from .units import axis_kind_of, save_figure


def rfob_grasp_force(traj: Trajectory) -> np.ndarray:
    """Grasp force from the two RFOBs, ``(f_m_hat - f_s_hat)/2``, shape (B, T).

    The object pushes the master towards -x (its RFOB reads ``+F``) and the slave
    towards +x (``-F``); the RFOBs read ``K_n i`` where the motors make ``K i``, so
    at rest this is ``F K_n / K``.
    """
    return 0.5 * (traj["f_m_hat"] - traj["f_s_hat"])


def save_grasp_figures(traj: Trajectory, folder: str | Path, b: int = 0, names=("grasp_response.png",
                       "grasp_errors.png"), title: str = "") -> list[Path]:
    """Write the response figure (cf. Fig 2.9/2.10) and the error figure (cf. Fig 2.11/2.12).

    Response: centre position ``x_o`` against ``x_o_ref`` (with the contact points
    ``x_m``, ``x_s``), and the true object force against the reference, the
    controller's model ``K_o delta + D_o delta'`` and the RFOB estimate. Errors:
    ``x_o_ref - x_o`` and ``F_ref - F_obj`` (true) and ``F_ref - F_hat`` (model).
    """
    plt = _pyplot()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t = traj.t
    mm = 1e3
    suffix = f" — {title}" if title else ""

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax1.plot(t, traj["x_o_ref"][b] * mm, color="k", lw=1, label=r"reference $x_o^{ref}$")
    ax1.plot(t, traj["x_o"][b] * mm, "--", color="C0", label=r"centre $x_o = (x_m + x_s)/2$")
    ax1.plot(t, traj["x_m"][b] * mm, lw=0.8, color="C1", alpha=0.7, label=r"master contact $x_m$")
    ax1.plot(t, traj["x_s"][b] * mm, lw=0.8, color="C2", alpha=0.7, label=r"slave contact $x_s$")
    ax1.set_ylabel("position [mm]")
    ax1.legend(loc="upper right", fontsize=8, ncol=2)
    ax1.set_title("Grasping: position and force response (cf. thesis Figs 2.9, 2.10)" + suffix,
                  fontsize=10)
    ax2.plot(t, traj["f_g_ref"][b], color="k", lw=1, label=r"reference $F_g^{ref}$")
    ax2.plot(t, traj["f_obj"][b], color="C0", label=r"true object force $F_{obj}$")
    ax2.plot(t, traj["f_g_hat"][b], "--", color="C3", lw=1,
             label=r"model $\hat K_o \delta + \hat D_o \dot\delta$")
    ax2.plot(t, rfob_grasp_force(traj)[b], ":", color="C4", lw=1,
             label=r"RFOB $(\hat f_m - \hat f_s)/2$")
    ax2.set_ylabel("grasp force [N]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="lower right", fontsize=8, ncol=2)
    fig.tight_layout()
    p1 = folder / names[0]
    save_figure(fig, p1, 100, axis_kind_of(traj))
    plt.close(fig)

    e_x = (traj["x_o_ref"][b] - traj["x_o"][b]) * 1e6
    e_f = traj["f_g_ref"][b] - traj["f_obj"][b]
    e_model = traj["f_g_ref"][b] - traj["f_g_hat"][b]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax1.plot(t, e_x)
    ax1.set_ylabel(r"$x_o^{ref} - x_o$ [µm]")
    ax1.set_title("Grasping: position and force errors (cf. thesis Figs 2.11, 2.12)" + suffix,
                  fontsize=10)
    ax2.plot(t, e_f, label=r"$F_g^{ref} - F_{obj}$ (true)")
    ax2.plot(t, e_model, "--", lw=1, label=r"$F_g^{ref} - \hat F_g$ (controller's model)")
    ax2.set_ylabel("force error [N]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper right", fontsize=8)
    # the start-up step (F_ref jumps from 0 at t = 0) would hide the steady error
    late = t >= 0.1 * t[-1]
    for ax, errors in ((ax1, (e_x,)), (ax2, (e_f, e_model))):
        values = np.concatenate([e[late] for e in errors])
        values = values[np.isfinite(values)]
        if values.size:
            span = 1.3 * max(float(np.abs(values).max()), 1e-12)
            ax.set_ylim(-span, span)
            ax.text(0.01, 0.95, "y-axis zoomed past the start-up transient", transform=ax.transAxes,
                    fontsize=7, va="top", color="grey")
    for ax in (ax1, ax2):
        ax.axhline(0.0, color="k", lw=0.5)
    fig.tight_layout()
    p2 = folder / names[1]
    save_figure(fig, p2, 100, axis_kind_of(traj))
    plt.close(fig)
    return [p1, p2]


def grasp_scenario_figures(traj: Trajectory, folder: str | Path, scenario) -> list[Path]:
    """The ``grasp`` world's ``figures`` entry (response and errors) for batch element 0."""
    return save_grasp_figures(traj, folder, title=scenario.name)
