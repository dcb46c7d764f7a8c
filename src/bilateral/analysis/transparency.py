"""What ``bilateral transparency`` reports: model (and measured) H, Z_t, Z-width, perceived feel.

Conventions: :mod:`bilateral.analysis.two_port`. Everything is a plain dict of numpy
arrays and floats (:func:`to_json` makes it JSON-safe); the command prints
:func:`format_report` and draws the figures of :mod:`bilateral.plot.transparency_figures`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from . import two_port as tp

TABLE_HZ = (0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
ENTRIES = ("h11", "h12", "h21", "h22")
# ideal scales of the entries for comparing measured with model: h12 and h21 are
# ratios (ideal magnitude 1); h11 and h22 are compared with their own magnitude
_UNIT_SCALE = np.array([[0.0, 1.0], [1.0, 0.0]])


def round_trip_s(scenario) -> float:
    """Round-trip delay of the linear model (0 for the delay-free world)."""
    if scenario.world not in ("network", "teleop"):
        return 0.0
    from .two_port_worlds import channel_samples

    period = scenario.sim.period_s
    return period * (channel_samples(scenario.control_channel, period)
                     + channel_samples(scenario.measurement_channel, period))


def low_band_hz(scenario) -> np.ndarray:
    """Grid of the "low-frequency" fit: a decade up to ``min(0.5 Hz, 0.05 / T_rt)``.

    Well below the loops' bandwidths (6 Hz and up for the shipped gains) and, under
    delay, below ``1 / (2 pi T_rt)`` where the round trip turns the phase.
    """
    t_rt = round_trip_s(scenario)
    hi = 0.5 if t_rt == 0 else min(0.5, 0.05 / t_rt)
    return np.logspace(math.log10(hi / 10), math.log10(hi), 20)


def scenario_wall(scenario) -> tuple[float, float]:
    """``(k, d)`` of the scenario's wall, or of the ``spring_damper`` entry if it has none.

    A measured table or a plug-in law is linearised 1 cm deep (its local slope there,
    :func:`~bilateral.analysis.local_wall.local_wall`).
    """
    from .local_wall import local_wall

    if scenario.environment.enabled:
        k, d = local_wall(scenario, "the hybrid matrix in contact")
        if k > 0:
            return k, d
    return tp.ENVIRONMENTS["spring_damper"]


def entry_deviation(h_meas: np.ndarray, h_model: np.ndarray) -> np.ndarray:
    """``|H_meas - H_model| / max(|H_model|, s)`` per entry, ``s`` = 1 for h12, h21 (ideal 1), else 0."""
    return np.abs(h_meas - h_model) / np.maximum(np.abs(h_model), _UNIT_SCALE)


def transparency_report(scenario, freq_hz=None, measure: bool = False, table_hz=TABLE_HZ,
                        operating_point: str = "rest") -> dict:
    """Model H on a grid, the derived measures and, with ``measure``, the identified H.

    Parameters
    ----------
    scenario : Scenario
        Of a world with a two-port model.
    freq_hz : array_like, optional
        Grid of the model (default :func:`~bilateral.analysis.two_port.default_grid`, 500 points).
    measure : bool
        Also identify H from the nonlinear simulation (:mod:`.hybrid_measure`).
    table_hz : sequence of float
        Frequencies of the printed table (those at or above Nyquist are dropped).
    operating_point : str
        ``"rest"`` or ``"contact"`` (:func:`~bilateral.analysis.two_port.loop_parts`); the
        measurement is always out of contact of eq 79 (``"rest"``).
    """
    # (plug-ins: a hand or a wall is a termination, two_port_teleop.builtin_terminations; a
    # network controller runs through its variant's hooks, two_port_worlds.network_parts)
    period, n_sub = scenario.sim.period_s, scenario.sim.substeps
    parts = tp.loop_parts(scenario, operating_point)
    f = tp.check_frequencies(tp.default_grid(period) if freq_hz is None else freq_hz, period)
    nport = tp.port_admittance(parts, f)
    if [p.kind for p in nport.hybrid_ports] != ["operator", "environment"]:
        # Z-width, Z_t and the perceived parameters are a two-port's: refuse the others here
        raise ConfigError("transparency", f"a two-port report; {scenario.world!r} has the ports "
                          f"{', '.join(f'{p.device} ({p.kind})' for p in nport.ports)}",
                          "one operator and one environment port (NPort.select for the n-port)")
    h = nport.hybrid()
    k_w, d_w = scenario_wall(scenario)
    envs = {**tp.ENVIRONMENTS, "scenario_wall": (k_w, d_w)}
    z_t = {name: tp.transmitted_impedance(h, tp.environment_z(kd, f, period, n_sub))
           for name, kd in envs.items()}
    zw = tp.z_width(h)
    low = low_band_hz(scenario)
    h_low = tp.hybrid_from_admittance(tp.admittance(parts, low))
    devices_kg = device_mass_kg(scenario)
    perceived = {name: tp.perceived_parameters(low, tp.transmitted_impedance(
        h_low, tp.environment_z(kd, low, period, n_sub)), devices_kg)
        for name, kd in envs.items() if name != "rigid"}
    terms = tp.ohnishi_terms(h, f, scenario.estimators.nominal_mass_kg,
                             tp.environment_z((k_w, d_w), f, period, n_sub))
    tab = np.array([x for x in table_hz if 0 < x < 0.5 / period], dtype=float)
    out = {
        "scenario": scenario.name, "world": scenario.world, "period_s": period, "substeps": n_sub,
        "axis_kind": scenario.sim.axis_kind,
        "operating_point": operating_point, "ideal_h": tp.ideal_hybrid(scenario),
        "round_trip_s": round_trip_s(scenario), "model_notes": list(parts.notes),
        "ports": nport.ports, "freq_hz": f, "h": h, "z_t": z_t, "z_width": zw, "environments": envs,
        "perceived": perceived, "low_band_hz": [float(low[0]), float(low[-1])],
        "ohnishi": terms, "table": _table(scenario, parts, tab, (k_w, d_w)),
    }
    if measure:
        out["measured"] = measured_section(scenario, tp.loop_parts(scenario) if operating_point != "rest"
                                           else parts)
    return out


def compare_transparency(scenarios: dict, metrics: dict | None = None) -> dict:
    """The model report of each scheme of ``bilateral compare`` (``{scheme: report}``).

    The network world's scheme (``dob-network``) is linearised in contact
    (``operating_point="contact"``: its eq 79 force with the converged ``K̂``, what the
    operator feels on the wall); the teleop schemes have no contact switch. With
    ``metrics`` (the comparison's), each scheme's gains ``perceived_stiffness_model_n_per_m``
    (Z_t against the scenario's wall, low band) beside the measured
    ``perceived_stiffness_n_per_m``, and ``z_width_db_at_1hz``. The predictors (smith,
    cdob, mmt) are left out (NaN): their two-port is not modelled.
    """
    from ..controllers.teleop.predictors import NAMES

    reports = {}
    for scheme, sc in scenarios.items():
        if sc.world == "teleop" and sc.controller.scheme in NAMES:
            # their two-port (the master's delay line a third channel) is not modelled yet
            if metrics is not None:
                metrics[scheme]["perceived_stiffness_model_n_per_m"] = math.nan
                metrics[scheme]["z_width_db_at_1hz"] = math.nan
            continue
        point = "contact" if contact_switch(sc) else "rest"
        rep = transparency_report(sc, tp.default_grid(sc.sim.period_s, 200), operating_point=point,
                                  table_hz=(1.0,))
        reports[scheme] = rep
        if metrics is not None:
            metrics[scheme]["perceived_stiffness_model_n_per_m"] = \
                rep["perceived"]["scenario_wall"]["stiffness_n_per_m"]
            metrics[scheme]["z_width_db_at_1hz"] = (float(rep["table"]["z_width_db"][0])
                                                    if rep["table"]["freq_hz"].size else math.nan)
    return reports


def contact_switch(scenario) -> bool:
    """Whether the scenario's loop changes on contact, so that ``operating_point="contact"``
    linearises another loop: the estimated force of eq 79 (network world,
    ``force.feedback = 'estimated'``). Every other loop is the same in and out of contact
    (its builder ignores the operating point)."""
    return scenario.world == "network" and scenario.force.feedback == "estimated"


def device_mass_kg(scenario) -> float | None:
    """The largest true mass (or inertia) among the scenario's devices, the yardstick of a
    perceived mass; None for a world without ``master``/``slave`` sections."""
    masses = [getattr(getattr(scenario, role, None), "mass_kg", None) for role in ("master", "slave")]
    masses = [m for m in masses if m is not None]
    return max(masses) if masses else None


def fit_note(p: dict) -> str:
    """``" (fit R² 0.99)"``, or the fit and the reasons the parameters are not a feel."""
    text = f" (fit R² {p['fit_r2']:.3f}"
    if p["implausible"]:
        return text + "; IMPLAUSIBLE as a feel: " + ", ".join(p["implausible"]) + ")"
    return text + ")"


def _table(scenario, parts, tab: np.ndarray, wall) -> dict:
    """H, Z-width, Z_t / Z_e of the wall and operationality at the table's frequencies."""
    if not tab.size:
        return {"freq_hz": tab, "h": np.zeros((0, 2, 2)), "z_width_db": tab, "z_t_wall_over_z_e": tab,
                "operationality": tab}
    h_tab = tp.hybrid_from_admittance(tp.admittance(parts, tab))
    z_e = tp.environment_z(wall, tab, scenario.sim.period_s, scenario.sim.substeps)
    return {"freq_hz": tab, "h": h_tab, "z_width_db": tp.z_width(h_tab)["z_width_db"],
            "z_t_wall_over_z_e": tp.transmitted_impedance(h_tab, z_e) / z_e,
            "operationality": tp.ohnishi_terms(h_tab, tab, scenario.estimators.nominal_mass_kg,
                                               z_e)["operationality"]}


def measured_section(scenario, parts) -> dict:
    """The identified H, its coherence and its deviation from the model on the lines."""
    from .hybrid_measure import measure_hybrid

    m = measure_hybrid(scenario)
    f = m["freq_hz"]
    period = scenario.sim.period_s
    h_model = tp.hybrid_from_admittance(tp.admittance(parts, f))
    dev = entry_deviation(m["h"], h_model)
    wall = m["wall"]
    z_e = tp.environment_z((wall["stiffness_n_per_m"], wall["damping_n_s_per_m"]), f, period,
                           scenario.sim.substeps)
    z_model = tp.transmitted_impedance(h_model, z_e)
    z_from_h = tp.transmitted_impedance(m["h"], z_e)
    coherent = m["coherence"] >= 0.9
    return {
        **{k: m[k] for k in ("freq_hz", "h", "coherence", "h_spread", "condition", "z_t_spring",
                             "contact_lost_fraction", "saturated_fraction", "segments", "wall")},
        "deviation": dev, "z_t_model_at_wall": z_model, "z_t_from_measured_h": z_from_h,
        "coherent_lines": int(coherent.sum()),
        "median_deviation_coherent": ({e: float(np.median(dev[coherent].reshape(-1, 4)[:, i]))
                                       for i, e in enumerate(ENTRIES)} if coherent.any() else None),
    }


def _fmt_c(z: complex) -> str:
    return f"{abs(z):9.3g} {math.degrees(np.angle(z)):6.0f}°"


def format_report(rep: dict) -> str:
    """The printed table (one row per table frequency) and the summary lines."""
    tab = rep["table"]
    ideal = rep["ideal_h"]
    lines = [f"{rep['scenario']} ({rep['world']} world): hybrid matrix [f_h; -v_s] = H [v_m; f_e], "
             f"ideal [[0, {ideal[0, 1]:g}], [{ideal[1, 0]:g}, 0]]; round trip "
             f"{rep['round_trip_s'] * 1e3:g} ms"]
    k_w, d_w = rep["environments"]["scenario_wall"]
    head = (f"{'f Hz':>7} {'|h11| N s/m':>11} {'∠':>4} {'|h12|':>9} {'∠':>4} {'|h21|':>9} {'∠':>4} "
            f"{'|h22| m/N s':>11} {'∠':>4} {'Z-width dB':>10} {'|Zt/Ze| wall':>12}")
    lines.append(head)
    for i, f in enumerate(tab["freq_hz"]):
        h = tab["h"][i]
        lines.append(f"{f:7.3g} " + " ".join(_fmt_c(h.flat[j]) for j in range(4))
                     + f" {tab['z_width_db'][i]:10.1f} {abs(tab['z_t_wall_over_z_e'][i]):12.3g}")
    lo, hi = rep["low_band_hz"]
    p = rep["perceived"]["scenario_wall"]
    lines.append(f"perceived at {lo:.3g}-{hi:.3g} Hz against the wall (k = {k_w:g} N/m, d = {d_w:g} N s/m): "
                 f"stiffness {p['stiffness_n_per_m']:.4g} N/m, damping {p['damping_n_s_per_m']:.4g} N s/m, "
                 f"mass {p['mass_kg']:.4g} kg" + fit_note(p))
    q = rep["perceived"]["free"]
    lines.append(f"perceived in free space: stiffness {q['stiffness_n_per_m']:.3g} N/m, damping "
                 f"{q['damping_n_s_per_m']:.4g} N s/m, mass {q['mass_kg']:.4g} kg" + fit_note(q))
    if tab["freq_hz"].size:
        lines.append(f"DOB school at {tab['freq_hz'][0]:g} Hz: operationality |h11|/(w M_n) = "
                     f"{tab['operationality'][0]:.3g}, reproducibility |Z_t - Z_e|/|Z_e| against the "
                     f"wall = {abs(tab['z_t_wall_over_z_e'][0] - 1):.3g} (0 is ideal for both)")
    lines.extend(f"model: {note}" for note in rep["model_notes"] if "nonlinear" in note)
    meas = rep.get("measured")
    if meas is not None:
        med = meas["median_deviation_coherent"]
        text = (", ".join(f"{e} {v:.2g}" for e, v in med.items()) if med else "none")
        lines.append(f"measured: {len(meas['freq_hz'])} lines, {meas['coherent_lines']} with coherence "
                     f">= 0.9; median deviation from the model there: {text}")
        if meas["contact_lost_fraction"] > 0 or meas["saturated_fraction"] > 0:
            lines.append(f"warning: experiment B off the wall {meas['contact_lost_fraction']:.1%} of the "
                         f"time, a drive at its limit {meas['saturated_fraction']:.1%}: the linear model "
                         "does not hold there")
    return "\n".join(x for x in lines if x)


def to_json(rep: dict) -> dict:
    """JSON-safe: complex arrays as ``{"re": [...], "im": [...]}``, non-finite numbers as null."""
    return _jsonable(rep)


def _jsonable(v):
    from dataclasses import asdict, is_dataclass

    if is_dataclass(v):
        return _jsonable(asdict(v))
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        if np.iscomplexobj(v):
            return {"re": _jsonable(v.real.tolist()), "im": _jsonable(v.imag.tolist())}
        return _jsonable(v.tolist())
    if isinstance(v, complex | np.complexfloating):
        return {"re": _jsonable(float(v.real)), "im": _jsonable(float(v.imag))}
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer | np.bool_):
        return v.item()
    return v
