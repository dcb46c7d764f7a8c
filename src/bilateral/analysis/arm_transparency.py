"""What ``bilateral transparency ARM [--at q0] [--map N]`` reports: the task-space hybrid matrix.

The model is :mod:`bilateral.analysis.arm_two_port` (the arm's 4-port linearised at ``q0``);
per task-space axis the two-port of that axis with the other left free, the coupling of
the full 2x2 blocks, what the operator feels in free motion (``h11``) and against the
scenario's wall along its normal (``n^T Z_t n``), and, with ``--map``, the figures of merit
over the workspace (:func:`merit_map`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError
from . import two_port as tp
from .arm_two_port import AXES, arm_parts_at, coupling, ideal_axis, wall_transmitted
from .transparency import TABLE_HZ, fit_note, low_band_hz


def _wall_kd(scenario) -> tuple[float, float]:
    """``(k, d)`` of the scenario's wall: the built-in's, or a plug-in law's local slopes."""
    from ..plugins.law_slopes import wall_coefficients

    return wall_coefficients(scenario)


def arm_transparency_report(scenario, at: Sequence[float] | None = None, freq_hz=None,
                            table_hz=TABLE_HZ) -> dict:
    """The task-space hybrid matrix at ``at`` on a grid, per axis and in 2x2 blocks.

    Returns
    -------
    dict
        ``freq_hz``, ``h`` (F, 4, 4: ``[f_h; -v_s] = H [v_m; f_e]``, x then y in each),
        ``axes`` {x, y: ``h`` (F, 2, 2) of the axis's two-port, ``ideal``, ``table`` (H at
        ``table_hz``), ``perceived_free``, ``perceived_wall`` (against the wall's k, d on
        that axis)}, ``coupling`` (F,), ``wall_normal`` {``z_t``, ``perceived``}, ``at_rad``,
        ``master_rad``, ``low_band_hz``.
    """
    period = scenario.sim.period_s
    parts = arm_parts_at(scenario, at)
    f = tp.check_frequencies(tp.default_grid(period) if freq_hz is None else freq_hz, period)
    low = low_band_hz(scenario)
    tab = np.array([x for x in table_hz if 0 < x < 0.5 / period], dtype=float)
    grids = {"grid": f, "low": low, "table": tab}
    nports = {k: tp.port_admittance(parts, g) for k, g in grids.items() if g.size}
    env = scenario.environment
    kd = _wall_kd(scenario)
    mass = max(max(scenario.master.link_masses_kg), max(scenario.slave.link_masses_kg))
    axes = {}
    for c, name in enumerate(AXES):
        pair = {k: n.select(f"master.{name}", f"slave.{name}").hybrid() for k, n in nports.items()}
        z_wall = tp.environment_z(kd, low, period, scenario.sim.substeps)
        axes[name] = {
            "h": pair["grid"], "ideal": ideal_axis(scenario, c),
            "table": pair["table"] if tab.size else np.zeros((0, 2, 2), dtype=complex),
            "perceived_free": tp.perceived_parameters(low, pair["low"][:, 0, 0], mass),
            "perceived_wall": tp.perceived_parameters(
                low, tp.transmitted_impedance(pair["low"], z_wall), mass)}
    h4_low = nports["low"].hybrid()
    z_n = wall_transmitted(h4_low, tp.environment_z(kd, low, period, scenario.sim.substeps), env.normal)
    h4 = nports["grid"].hybrid()
    q0 = parts.blocks[0]
    return {"scenario": scenario.name, "world": scenario.world, "period_s": period,
            "at_rad": list(scenario.slave.initial_angles_rad if at is None else at),
            "master_rad": list(scenario.master.initial_angles_rad), "model_notes": list(parts.notes),
            "ports": [f"{p.device} ({p.kind}: {p.force} -> {p.velocity})" for p in parts.ports],
            "state_size": int(q0.a.shape[0]), "freq_hz": f, "table_hz": tab, "h": h4,
            "coupling": coupling(h4), "axes": axes, "low_band_hz": [float(low[0]), float(low[-1])],
            "wall": {"normal": env.normal, "stiffness_n_per_m": kd[0], "damping_n_s_per_m": kd[1],
                     "perceived_along_normal": tp.perceived_parameters(low, z_n, mass)}}


def _cell(z: complex) -> str:
    return f"{abs(z):9.3g} {math.degrees(np.angle(z)):5.0f}°"


def format_arm_report(rep: dict) -> str:
    """The printed tables (per axis) and the summary lines."""
    q0 = ", ".join(f"{a:.4g}" for a in rep["at_rad"])
    qm = ", ".join(f"{a:.4g}" for a in rep["master_rad"])
    lines = [f"{rep['scenario']} (arm world): task-space hybrid matrix [f_h; -v_s] = H [v_m; f_e] "
             f"per axis, linearised at the slave's q0 = ({q0}) rad, the master at ({qm}) rad; "
             "the other axis free"]
    for name, ax in rep["axes"].items():
        ideal = ax["ideal"]
        lines.append(f"axis {name}: ideal [[0, {ideal[0, 1]:g}], [{ideal[1, 0]:g}, 0]]")
        lines.append(f"  {'f Hz':>7} {'|h11| N s/m':>15} {'|h12|':>15} {'|h21|':>15} {'|h22| m/N s':>15}")
        for i, f in enumerate(rep["table_hz"]):
            lines.append(f"  {f:7.3g} " + " ".join(_cell(ax["table"][i].flat[j]) for j in range(4)))
        p, q = ax["perceived_free"], ax["perceived_wall"]
        lines.append(f"  free motion: mass {p['mass_kg']:.4g} kg, damping {p['damping_n_s_per_m']:.4g} "
                     "N s/m" + fit_note(p))
        lines.append(f"  against the wall's k, d on this axis: stiffness {q['stiffness_n_per_m']:.4g} N/m, "
                     f"damping {q['damping_n_s_per_m']:.4g} N s/m" + fit_note(q))
    lo, hi = rep["low_band_hz"]
    w = rep["wall"]
    p = w["perceived_along_normal"]
    lines.append(f"low band {lo:.3g}-{hi:.3g} Hz; along the wall's normal ({w['normal'][0]:.3g}, "
                 f"{w['normal'][1]:.3g}) (k = {w['stiffness_n_per_m']:g} N/m): felt stiffness "
                 f"{p['stiffness_n_per_m']:.4g} N/m, damping {p['damping_n_s_per_m']:.4g} N s/m"
                 + fit_note(p))
    f = rep["freq_hz"]
    i1 = int(np.argmin(np.abs(f - 1.0)))
    lines.append(f"axis coupling (largest |off-diagonal| / |diagonal| of H's 2x2 blocks): "
                 f"{rep['coupling'][i1]:.3g} at {f[i1]:.3g} Hz, {rep['coupling'].max():.3g} at most")
    return "\n".join(lines)


def merit_at(scenario, at: Sequence[float], freq_hz: float = 1.0) -> dict:
    """The hybrid matrix's figures of merit at one configuration, at ``freq_hz``.

    ``reproducibility``: ``|n^T Z_t n - z_e| / |z_e|`` against the scenario's wall (its
    normal ``n``, stiffness and damping; the DOB school's figure, 0 ideal); ``coupling``:
    :func:`~bilateral.analysis.arm_two_port.coupling`; ``free_mass_kg``: ``Im(h11) / w`` per
    axis, the mass felt in free motion.
    """
    f = np.array([freq_hz])
    h4 = tp.port_admittance(arm_parts_at(scenario, at), f).hybrid()
    env = scenario.environment
    z_e = tp.environment_z(_wall_kd(scenario), f,
                           scenario.sim.period_s, scenario.sim.substeps)
    z_t = wall_transmitted(h4, z_e, env.normal)
    w = 2 * math.pi * freq_hz
    return {"reproducibility": float(abs(z_t[0] - z_e[0]) / abs(z_e[0])),
            "coupling": float(coupling(h4)[0]),
            "free_mass_kg": [float(h4[0, c, c].imag / w) for c in range(2)]}


def merit_map(scenario, q1: np.ndarray, q2: np.ndarray, freq_hz: float = 1.0,
              progress: bool = False) -> dict:
    """:func:`merit_at` over a grid of the slave's first two joints, arrays ``(len(q2), len(q1))``;
    NaN where the configuration is refused (a joint limit)."""
    from ..progress import Progress

    rest = list(scenario.slave.initial_angles_rad[2:])
    keys = ("reproducibility", "coupling")
    out = {k: np.full((len(q2), len(q1)), np.nan) for k in keys}
    with Progress(len(q1) * len(q2), lambda d, _t: f"{d:.0f} configurations", "transparency map",
                  enabled=progress) as bar:
        for i, b in enumerate(q2):
            for j, a in enumerate(q1):
                try:
                    m = merit_at(scenario, [a, b, *rest], freq_hz)
                except (ConfigError, RuntimeError):
                    continue
                finally:
                    bar.update(i * len(q1) + j + 1)
                for k in keys:
                    out[k][i, j] = m[k]
    return out
