"""Figures of ``bilateral transparency``: Bode plots of H, Z_t for several environments, Z-width."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import _pyplot
from .units import save_figure

_LABELS = (("h11", "N s/m"), ("h12", "1"), ("h21", "1"), ("h22", "m/(N s)"))


def _phase_deg(z):
    return np.degrees(np.angle(z))


def save_hybrid_bode(rep: dict, path: Path) -> Path:
    """Magnitude and phase of the four hybrid parameters: model (line), measured (points
    shaded by coherence, darker = more coherent), ideal (dashed, where it is finite)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 4, figsize=(15, 6.5), sharex=True)
    f, h = rep["freq_hz"], rep["h"]
    meas = rep.get("measured")
    for j, (name, unit) in enumerate(_LABELS):
        r, c = divmod(j, 2)
        ideal = rep["ideal_h"][r, c] or None
        z = h[:, r, c]
        ax_m, ax_p = axes[0, j], axes[1, j]
        ax_m.loglog(f, np.abs(z), color="C0", label="model")
        ax_p.semilogx(f, _phase_deg(z), color="C0")
        if ideal is not None:
            ax_m.axhline(abs(ideal), color="k", ls="--", lw=1, label="ideal")
            ax_p.axhline(_phase_deg(ideal), color="k", ls="--", lw=1)
        else:
            ax_m.text(0.03, 0.04, "ideal: 0", transform=ax_m.transAxes, fontsize=8)
        if meas is not None:
            zm = meas["h"][:, r, c]
            coh = np.clip(meas["coherence"], 0.0, 1.0)
            colours = [(0.85, 0.33, 0.1, 0.15 + 0.85 * g) for g in coh]
            ax_m.scatter(meas["freq_hz"], np.abs(zm), s=14, c=colours, label="measured")
            ax_p.scatter(meas["freq_hz"], _phase_deg(zm), s=14, c=colours)
        ax_m.set_title(f"{name} ({unit})")
        ax_p.set_xlabel("frequency (Hz)")
        ax_p.set_ylim(-185, 185)
        ax_m.grid(True, which="both", alpha=0.3)
        ax_p.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[0, 0].set_ylabel("magnitude")
    axes[1, 0].set_ylabel("phase (deg)")
    fig.suptitle(f"{rep['scenario']}: hybrid matrix [f_h; -v_s] = H [v_m; f_e]"
                 + (" (points: measured, opacity = coherence)" if meas is not None else ""))
    fig.tight_layout()
    save_figure(fig, path, 110, rep.get("axis_kind", "linear"))
    plt.close(fig)
    return path


def save_transmitted_impedance(rep: dict, path: Path) -> Path:
    """|Z_t| and phase for each environment (solid), with |Z_e| itself (dashed: the ideal)."""
    from ..analysis.two_port import environment_z

    plt = _pyplot()
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    f = rep["freq_hz"]
    for i, (name, z) in enumerate(rep["z_t"].items()):
        kd = rep["environments"][name]
        label = name if name in ("free", "rigid") else f"{name} (k={kd[0]:g} N/m, d={kd[1]:g} N s/m)"
        ax_m.loglog(f, np.abs(z), color=f"C{i}", label=label)
        ax_p.semilogx(f, _phase_deg(z), color=f"C{i}")
        if name not in ("free", "rigid"):
            z_e = environment_z(kd, f, rep["period_s"], rep["substeps"])
            ax_m.loglog(f, np.abs(z_e), color=f"C{i}", ls="--", lw=1)
    meas = rep.get("measured")
    if meas is not None:
        ax_m.scatter(meas["freq_hz"], np.abs(meas["z_t_spring"]), s=12, color="k",
                     label="measured directly against B's wall")
    ax_m.set_ylabel("|Z_t| (N s/m)")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (Hz)")
    ax_m.legend(fontsize=8)
    ax_m.grid(True, which="both", alpha=0.3)
    ax_p.grid(True, which="both", alpha=0.3)
    ax_m.set_title(f"{rep['scenario']}: impedance felt at the handle, Z_t (dashed: Z_e, the ideal)")
    fig.tight_layout()
    save_figure(fig, path, 110, rep.get("axis_kind", "linear"))
    plt.close(fig)
    return path


def save_z_width(rep: dict, path: Path) -> Path:
    """The range of rendered impedances: |Z_t| in free space and against a rigid environment."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    f, zw = rep["freq_hz"], rep["z_width"]
    lo, hi = np.abs(zw["z_free"]), np.abs(zw["z_rigid"])
    ax.loglog(f, lo, label="free space, |h11|")
    ax.loglog(f, hi, label="rigid, |h11 - h12 h21 / h22|")
    ax.fill_between(f, np.minimum(lo, hi), np.maximum(lo, hi), alpha=0.2)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|Z_t| (N s/m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{rep['scenario']}: Z-width")
    fig.tight_layout()
    save_figure(fig, path, 110, rep.get("axis_kind", "linear"))
    plt.close(fig)
    return path


def save_transparency_figures(rep: dict, folder: str | Path) -> list[Path]:
    """All three figures into ``folder``; returns their paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return [save_hybrid_bode(rep, folder / "hybrid_bode.png"),
            save_transmitted_impedance(rep, folder / "transmitted_impedance.png"),
            save_z_width(rep, folder / "z_width.png")]


def save_compare_transparency(reports: dict, path: str | Path) -> Path:
    """One page for ``bilateral compare --transparency``: the model |h_ij| of every scheme overlaid
    (ideal dashed), the Z-width (free-space and rigid |Z_t|) and |Z_t / Z_e| against the wall."""
    from ..analysis.two_port import environment_z

    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(16, 8.5), sharex=True)
    panels = [axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]]
    for i, (scheme, rep) in enumerate(reports.items()):
        f, h, colour = rep["freq_hz"], rep["h"], f"C{i}"
        rt = f", {rep['round_trip_s'] * 1e3:g} ms" if rep["round_trip_s"] else ""
        for j, ax in enumerate(panels):
            r, c = divmod(j, 2)
            ax.loglog(f, np.abs(h[:, r, c]), color=colour, label=f"{scheme}{rt}" if j == 0 else None)
        zw = rep["z_width"]
        axes[0, 2].loglog(f, np.abs(zw["z_free"]), color=colour, label=f"{scheme} free")
        axes[0, 2].loglog(f, np.abs(zw["z_rigid"]), color=colour, ls=":", label=f"{scheme} rigid")
        kd = rep["environments"]["scenario_wall"]
        z_e = environment_z(kd, f, rep["period_s"], rep["substeps"])
        axes[1, 2].loglog(f, np.abs(rep["z_t"]["scenario_wall"] / z_e), color=colour, label=scheme)
    ideal = next(iter(reports.values()))["ideal_h"]
    for j, (ax, (name, unit)) in enumerate(zip(panels, _LABELS, strict=True)):
        r, c = divmod(j, 2)
        if ideal[r, c]:
            ax.axhline(abs(ideal[r, c]), color="k", ls="--", lw=1)
        ax.set_title(f"|{name}| ({unit}), ideal {abs(ideal[r, c]):g}")
    axes[0, 2].set_title("Z-width: |Z_t| free (solid) to rigid (dotted), N s/m")
    axes[1, 2].axhline(1.0, color="k", ls="--", lw=1)
    k_w, d_w = next(iter(reports.values()))["environments"]["scenario_wall"]
    axes[1, 2].set_title(f"|Z_t / Z_e| against the wall (k = {k_w:g} N/m, d = {d_w:g} N s/m)")
    for ax in axes.flat:
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("frequency (Hz)")
    axes[0, 0].legend(fontsize=8)
    axes[0, 2].legend(fontsize=6, ncol=2)
    fig.suptitle("Transparency of every scheme (model, linearised loop as built): "
                 "[f_h; -v_s] = H [v_m; f_e]")
    fig.tight_layout()
    path = Path(path)
    save_figure(fig, path, 100, next(iter(reports.values()), {}).get("axis_kind", "linear"))
    plt.close(fig)
    return path
