"""The stability map: delay margins over a grid of two scenario parameters, vectorised."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from .delay_margin import batched_delay_margins
from .stability import gains_of, real_loop_quasipolynomial, thesis_quasipolynomial

MAP_MODELS = ("real_loop", "thesis_exact", "compiled_loop")
# the closed-form models are of the built-in blocks; a plug-in's loop is the compiled one
CLOSED_FORM_MODELS = ("real_loop", "thesis_exact")


def stability_map(scenario, param_x: str, range_x: tuple[float, float], param_y: str,
                  range_y: tuple[float, float], n: int = 41, model: str = "real_loop",
                  progress: bool = False) -> dict:
    """Delay margin over a grid of two scenario parameters.

    Parameters
    ----------
    scenario : Scenario
        A network-world scenario; every grid point is ``scenario.with_changes`` of it
        (so the parameters are validated and any field may be mapped, delays included).
    param_x, param_y : str
        Dotted keys, e.g. ``"controller.network_observer_cutoff_rad_s"``.
    range_x, range_y : (float, float)
        Closed ranges; ``n`` points each (log-spaced if both ends are positive and
        their ratio exceeds 20, else linear).
    model : {"real_loop", "thesis_exact"}
    progress : bool
        A tqdm bar over the grid points (building the scenarios dominates).

    Returns
    -------
    dict
        ``x``, ``y`` (n,), ``margin_s`` (n, n) indexed ``[iy, ix]``, ``delay_s`` (n, n)
        (the delay the model runs at: ``T_rt`` or ``D_c``), ``delay_independent``
        (n, n) bool, ``stable`` (n, n) bool, and the inputs.
    """
    if model not in MAP_MODELS:
        raise ConfigError("model", f"{model!r} is not known", ", ".join(MAP_MODELS))
    if model in CLOSED_FORM_MODELS:
        from ..plugins.kinds import refuse_plugins

        # the closed forms model the built-in blocks: a plug-in's map is the compiled loop's
        refuse_plugins(scenario, f"the map's model {model!r}",
                       hint="--model compiled_loop (the loop as compiled, plug-ins included)")

    def axis(lo, hi):
        if lo > 0 and hi > 0 and max(hi / lo, lo / hi) > 20:
            return np.geomspace(lo, hi, n)
        return np.linspace(lo, hi, n)

    xs, ys = axis(*range_x), axis(*range_y)
    points = [(x, y) for y in ys for x in xs]
    it = points
    if progress:
        from tqdm import tqdm

        it = tqdm(points, desc="stability map", unit="point", leave=False)
    r = point_stability([scenario.with_changes({param_x: float(x), param_y: float(y)})
                         for x, y in it], model)
    shape = (len(ys), len(xs))
    return {"x": xs, "y": ys, "param_x": param_x, "param_y": param_y, "model": model,
            "margin_s": r["margin_s"].reshape(shape), "delay_s": r["delay_s"].reshape(shape),
            "delay_independent": r["delay_independent"].reshape(shape),
            "stable": r["stable"].reshape(shape)}


def point_stability(scenarios: list, model: str = "real_loop") -> dict[str, np.ndarray]:
    """Exact delay margin of each scenario's loop, batched (the map and ``bilateral sweep``).

    Parameters
    ----------
    scenarios : list of Scenario
        Network-world scenarios.
    model : {"real_loop", "thesis_exact", "compiled_loop"}
        The built loop at ``T_rt = D_c + D_m``, or eq 66 at ``D_c`` (worst-case delays); or
        the loop as compiled, linearised in free motion (:func:`~.network_loop.network_margin`:
        the exact discrete margin from the compiled sample's Jacobians, plug-ins included; one
        sample's Jacobian per point, not batched) at ``T_rt``.

    Returns
    -------
    dict
        ``margin_s``, ``delay_s``, ``delay_independent``, ``stable`` (margin > delay), each (N,).
    """
    if model not in MAP_MODELS:
        raise ConfigError("model", f"{model!r} is not known", ", ".join(MAP_MODELS))
    if model == "compiled_loop":
        from .network_loop import network_margin

        found = [network_margin(sc, contact=False) for sc in scenarios]
        margin = np.array([math.inf if r["delay_independent"] else r["margin_s"] for r in found])
        delay = np.array([sc.control_channel.max_delay_s + sc.measurement_channel.max_delay_s
                          for sc in scenarios])
        return {"margin_s": margin, "delay_s": delay,
                "delay_independent": np.array([r["delay_independent"] for r in found]),
                "stable": margin > delay}
    rows = [gains_of(sc) for sc in scenarios]
    # the models are the verdicts' own (stability.py); only the margins are batched
    if model == "real_loop":
        polys = [real_loop_quasipolynomial(r["kpc"], r["kdc"], r["kp"], r["kd"], r["b"], r["g"])
                 for r in rows]
        delay = np.array([r["control_delay_s"] + r["measurement_delay_s"] for r in rows])
    else:
        polys = [thesis_quasipolynomial(r["kpc"], r["kdc"], r["kp"], r["kd"], r["b"]) for r in rows]
        delay = np.array([r["control_delay_s"] for r in rows])
    res = batched_delay_margins(np.stack([p for p, _ in polys]), np.stack([q for _, q in polys]))
    return {"margin_s": res["margin_s"], "delay_s": delay,
            "delay_independent": res["delay_independent"], "stable": res["margin_s"] > delay}
