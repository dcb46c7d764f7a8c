"""Figures of the arm's task-space analysis: the hybrid matrix per axis, maps over the workspace."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import _pyplot

_LABELS = (("h11", "N s/m"), ("h12", "1"), ("h21", "1"), ("h22", "m/(N s)"))
_MAP_LABELS = {"force_gain_margin": "force-gain margin K_f* (1)",
               "reproducibility": "|n·Z_t n − Z_e| / |Z_e| at 1 Hz (0 ideal)",
               "coupling": "axis coupling of H at 1 Hz (0: independent axes)"}


def save_arm_hybrid_bode(rep: dict, path: str | Path) -> Path:
    """|h_ij| per task-space axis (x solid, y dashed), the ideal (dotted) and the coupling."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 5, figsize=(19, 4.2))
    f = rep["freq_hz"]
    for j, (name, unit) in enumerate(_LABELS):
        r, c = divmod(j, 2)
        ax = axes[j]
        for axis, style in zip(rep["axes"], ("-", "--"), strict=True):
            a = rep["axes"][axis]
            ax.loglog(f, np.abs(a["h"][:, r, c]), ls=style, label=f"axis {axis}")
            ideal = abs(a["ideal"][r, c])
            if ideal:
                ax.axhline(ideal, color="k", ls=":", lw=1)
        ax.set_title(f"|{name}| ({unit})")
        ax.set_xlabel("frequency (Hz)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend()
    axes[4].loglog(f, np.maximum(rep["coupling"], 1e-16), color="C3")
    axes[4].set_title("axis coupling of H")
    axes[4].set_xlabel("frequency (Hz)")
    axes[4].grid(True, which="both", alpha=0.3)
    q0 = ", ".join(f"{a:.3g}" for a in rep["at_rad"])
    fig.suptitle(f"{rep['scenario']}: task-space hybrid matrix at the slave's q0 = ({q0}) rad")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def save_arm_workspace_map(scenario, q1, q2, maps: dict, path: str | Path) -> Path:
    """Each map of ``maps`` (``[i_q2][i_q1]``) over the slave's first two joints, the scenario's
    own configuration marked; a grey cell: refused (a joint limit) or no finite value."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(maps), figsize=(6.5 * len(maps), 5), squeeze=False)
    for ax, (key, grid) in zip(axes[0], maps.items(), strict=True):
        grid = np.asarray(grid, dtype=float)
        ax.set_facecolor("0.85")
        mesh = ax.pcolormesh(q1, q2, np.ma.masked_invalid(grid), shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax).set_label(_MAP_LABELS.get(key, key))
        q = scenario.slave.initial_angles_rad
        ax.plot(q[0], q[1], "r*", ms=12, label="the scenario's q0")
        ax.set_xlabel("slave joint 0 (rad)")
        ax.set_ylabel("slave joint 1 (rad)")
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{scenario.name}: over the slave's workspace")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
