"""Environment on the slave side: a contact that only pushes (§2.2.4, thesis Ch. 4 item 2).

Three contact models, chosen per element by ``environment.model`` (a parameter row,
so one batch may mix them), each a function of the penetration ``p = x - x_w`` and
its rate ``ṗ = v`` while ``p > 0``, and 0 outside contact:

- ``'linear'``: the thesis's spring-damper, ``F = k p + d ṗ`` (§2.2.4);
- ``'hunt-crossley'``: ``F = k_n pⁿ + λ pⁿ ṗ = pⁿ (k_n + λ ṗ)`` (Hunt and Crossley,
  ASME J. Appl. Mech. 1975; the form estimated by Diolaiti et al., IEEE TRO 2005):
  the damping vanishes with the penetration, so the force is continuous at the
  first touch and, for ``n = 3/2``, is Hertz's sphere on a half-space;
- ``'layered'``: a soft Kelvin-Voigt layer of thickness ``h`` on a stiffer substrate,
  ``F = k p + d ṗ + (k_2 - k) max(0, p - h)``: slope ``k`` through the layer,
  ``k_2`` once it is pressed through (a stand-in for tissue over bone, a mat on a
  table);
- ``'table'``: a measured force-penetration curve ``F_c(p)`` from ``curve_file``
  (CSV, NPZ or ``.mat``, units declared: :func:`bilateral.plants.recorded.read_curve`),
  ``F = F_c(p) + d ṗ``, ``F_c`` piecewise-linear between the curve's points (at most
  :data:`TABLE_POINTS`, the first at ``p = 0``, forces never decreasing) and beyond its
  last point extrapolated along its last segment. Each segment ``j`` is kept as its
  slope and intercept, ``F_c = s_j p + c_j`` on ``[p_j, p_j+1)``, so a curve on the
  line ``k p`` whose slopes round to ``k`` and intercepts to 0 is the linear wall bit
  for bit.

Every model only pushes: ``F = max(0, F_model)`` in contact, so a damper cannot pull
the slave back as it leaves (the Hunt-Crossley force pulls for ``ṗ < -k_n/λ``
without the clamp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..parameters import Params, param
from .recorded import read_curve

ENVIRONMENT_MODELS = ("linear", "hunt-crossley", "layered", "table")
MODEL_LINEAR, MODEL_HUNT_CROSSLEY, MODEL_LAYERED, MODEL_TABLE = 0.0, 1.0, 2.0, 3.0
# the most points of a 'table' curve: its segments are parameter rows of every wall
# (three per segment), and the table body scans them all on each sub-step
TABLE_POINTS = 32
TABLE_SEGMENTS = TABLE_POINTS - 1


@dataclass(frozen=True)
class WallParams(Params):
    """A contact surface ahead of the slave in the +x direction, and its force model."""

    enabled: bool = param(True, doc="whether the wall exists")
    position_m: float = param(0.007, lo=-1.0, hi=1.0, unit="m", doc="wall surface position",
                              source="thesis §2.2.4: 7 mm from the initial position")
    stiffness_n_per_m: float = param(5000.0, lo=0.0, hi=1e8, unit="N/m",
                                     doc="contact stiffness k ('linear'; the soft layer's for "
                                         "'layered')",
                                     source="assumption: a stiff rubber pad")
    damping_n_s_per_m: float = param(20.0, lo=0.0, hi=1e6, unit="N s/m",
                                     doc="contact damping d ('linear', 'layered')",
                                     source="assumption")
    model: str = param("linear", choices=ENVIRONMENT_MODELS,
                       doc="'linear' k p + d ṗ; 'hunt-crossley' pⁿ (k_n + λ ṗ); 'layered' "
                           "k p + d ṗ + (k_2 - k) max(0, p - h); all push only",
                       source="thesis §2.2.4 (linear); Hunt & Crossley 1975; issue 25")
    hc_stiffness_n_per_m_n: float = param(3.0e3, lo=0.0, hi=1e10, unit="N/m^n",
                                          doc="k_n of the Hunt-Crossley model",
                                          source="assumption: Hertz, 4/3 E* √R for a 5 mm tip "
                                                 "on a 30 kPa foam (E* = 34 kPa, ν = 0.3)")
    hc_damping_n_s_per_m_n1: float = param(8.0e4, lo=0.0, hi=1e12, unit="N s/m^(n+1)",
                                           doc="λ of the Hunt-Crossley model",
                                           source="assumption: λ = 3/2 k_n (1 - e)/v_in with "
                                                  "restitution e = 0.1 at v_in = 0.05 m/s "
                                                  "(Hunt & Crossley 1975)")
    hc_exponent: float = param(1.5, lo=1.0, hi=3.0, unit="1",
                               doc="n of the Hunt-Crossley model (n >= 1: the force and its "
                                   "slope are continuous at the first touch)",
                               source="Hertz contact of a sphere: 3/2")
    layer_thickness_m: float = param(0.001, lo=0.0, hi=1.0, unit="m",
                                     doc="h: thickness of the soft layer ('layered')",
                                     source="assumption: a 1 mm mat")
    substrate_stiffness_n_per_m: float = param(2.0e4, lo=0.0, hi=1e8, unit="N/m",
                                               doc="k_2: slope once the layer is pressed "
                                                   "through ('layered')",
                                               source="assumption: 4x the default soft layer")
    curve_file: str = param("", doc="measured force-penetration curve ('table'): a .csv with a "
                                    "header 'p [mm], f [N]', an .npz or a .mat; piecewise-linear "
                                    "between its points, extrapolated along its last segment; "
                                    "plus damping_n_s_per_m ṗ (docs/measured-data.md)")
    curve_penetration_column: str = param("p", doc="the curve's penetration column ('table'; "
                                                   "strictly increasing from 0, a length unit)")
    curve_force_column: str = param("f", doc="the curve's force column ('table'; N, never "
                                             "decreasing, >= 0)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.model == "table" and not self.curve_file:
            raise ConfigError("environment.curve_file", "empty", "a path, for model = 'table'")
        if self.model == "layered" and self.substrate_stiffness_n_per_m < self.stiffness_n_per_m:
            raise ConfigError("environment.substrate_stiffness_n_per_m",
                              f"{self.substrate_stiffness_n_per_m!r} is below the layer's "
                              f"stiffness_n_per_m {self.stiffness_n_per_m!r}",
                              f"[{self.stiffness_n_per_m:g}, 1e+08] N/m (the substrate is the "
                              f"stiffer one)")


def linear_wall(env: WallParams, what: str) -> tuple[float, float]:
    """``(k, d)`` of a linear wall; a one-line error naming ``environment.model`` otherwise.

    The linear analyses (delay margins through the environment, the hybrid matrix, the
    two-port) need one stiffness; a Hunt-Crossley or layered surface has none, and using
    its unused ``stiffness_n_per_m`` would be a silent wrong answer.
    """
    if env.model != "linear":
        raise ConfigError("environment.model", f"{env.model!r}: {what} needs a linear wall "
                          "(one stiffness)", "'linear'")
    return env.stiffness_n_per_m, env.damping_n_s_per_m


@lru_cache(maxsize=64)
def _curve(path: str, penetration_column: str, force_column: str, stamp: tuple
           ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~bilateral.plants.recorded.read_curve`, once per file version (``stamp``:
    its modification time and size; a batch's elements share one read)."""
    return read_curve(path, penetration_column, force_column, "environment.curve_file",
                      TABLE_POINTS)


def table_segments(env: WallParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each segment's start ``p_j`` (m), slope ``s_j`` (N/m) and intercept ``c_j`` (N).

    ``(TABLE_SEGMENTS,)`` each: ``s_j = (F_j+1 - F_j) / (p_j+1 - p_j)``, ``c_j = F_j -
    s_j p_j``, so ``s_j p + c_j`` passes through both points of segment ``j`` (to
    rounding) and the last one continues beyond the curve's end; unused segments start
    at ``+inf`` (never selected). A wall that is not ``'table'``: all zero past ``p_0``.
    """
    starts = np.full(TABLE_SEGMENTS, math.inf)
    slopes = np.zeros(TABLE_SEGMENTS)
    intercepts = np.zeros(TABLE_SEGMENTS)
    starts[0] = 0.0
    if env.model == "table":
        path = Path(env.curve_file)
        try:
            info = path.stat()
            stamp = (info.st_mtime_ns, info.st_size)
        except OSError:
            stamp = None  # read_curve says why the file cannot be read
        p, f = _curve(str(path), env.curve_penetration_column, env.curve_force_column, stamp)
        m = p.size - 1
        starts[:m] = p[:-1]
        slopes[:m] = np.diff(f) / np.diff(p)
        intercepts[:m] = f[:-1] - slopes[:m] * p[:-1]
    return starts, slopes, intercepts


# table_segments of a wall that is not 'table' (its force rows zero, enabled or not)
_NO_CURVE = (0.0, *[math.inf] * (TABLE_SEGMENTS - 1), *[0.0] * (2 * TABLE_SEGMENTS))


def environment_rows(env: WallParams) -> tuple[float, ...]:
    """The rows of :data:`bilateral.sim.blocks.WALL`; every force coefficient 0 when absent."""
    on = 1.0 if env.enabled else 0.0
    if env.model != "table":  # the segments of every other model: constant (table_segments)
        curve = _NO_CURVE
    else:
        starts, slopes, intercepts = table_segments(env)
        curve = (*starts, *(slopes * on), *(intercepts * on))
    return (env.position_m, env.stiffness_n_per_m * on, env.damping_n_s_per_m * on,
            float(ENVIRONMENT_MODELS.index(env.model)), env.hc_exponent,
            env.hc_stiffness_n_per_m_n * on, env.hc_damping_n_s_per_m_n1 * on,
            env.layer_thickness_m, env.substrate_stiffness_n_per_m * on, *curve)


@njit(inline="always", cache=True)
def table_spring(p, starts_row, slopes_row, intercepts_row, b, penetration):
    """The curve's force ``F_c(p) = s_j p + c_j`` of the segment ``j`` holding ``p``, N.

    ``p[starts_row + j, b]`` are the segments' starts (increasing, unused ones ``+inf``),
    ``p[slopes_row + j, b]``, ``p[intercepts_row + j, b]`` their slopes and intercepts
    (:func:`table_segments`). Every segment is checked in turn with selects (the last
    whose start ``p`` reaches wins; segment 0 holds ``p < p_1``). The loop over segments
    keeps the lane loop around it from vectorising, which is why only chunks with a
    table wall run it (:func:`bilateral.sim.phases.physics_phase`).
    """
    slope = p[slopes_row, b]
    intercept = p[intercepts_row, b]
    for j in range(1, TABLE_SEGMENTS):
        beyond = penetration >= p[starts_row + j, b]
        slope = p[slopes_row + j, b] if beyond else slope
        intercept = p[intercepts_row + j, b] if beyond else intercept
    return slope * penetration + intercept


@njit(inline="always", cache=True)
def wall_force(position_m: float, stiffness: float, damping: float, x: float, v: float) -> float:
    """Contact force of the linear wall on the slave, towards -x, N (>= 0).

    ``f = max(0, k (x - x_w) + d v)`` while ``x > x_w``, else 0: the wall only
    pushes, and the damper cannot pull the slave back when it leaves.
    """
    penetration = x - position_m
    force = stiffness * penetration + damping * v
    return force if (penetration > 0.0) & (force > 0.0) else 0.0


@njit(inline="always", cache=True)
def contact_force(position_m, stiffness, damping, model, exponent, hc_stiffness, hc_damping,
                  layer_m, substrate_stiffness, curve_force, x, v):
    """Contact force of the environment of ``model`` on the slave, towards -x, N (>= 0).

    Parameters
    ----------
    position_m : float
        Surface position ``x_w`` (m).
    stiffness, damping : float
        ``k`` (N/m), ``d`` (N s/m) of the linear model and of the soft layer.
    model : float
        ``MODEL_LINEAR``, ``MODEL_HUNT_CROSSLEY`` or ``MODEL_LAYERED``.
    exponent, hc_stiffness, hc_damping : float
        ``n``, ``k_n`` (N/mⁿ), ``λ`` (N s/m^(n+1)) of the Hunt-Crossley model.
    layer_m, substrate_stiffness : float
        ``h`` (m) and ``k_2`` (N/m) of the layered model.
    curve_force : float
        ``F_c(p)`` of the table model (:func:`table_spring` at this ``p``), N.
    x, v : float
        Slave position (m) and velocity (m/s).

    Notes
    -----
    With ``p = x - x_w``: linear ``k p + d v``; Hunt-Crossley ``max(p, 0)ⁿ (k_n + λ v)``;
    layered ``k p + d v + (k_2 - k) max(0, p - h)``; table ``F_c(p) + d v``; the result is ``F`` when
    ``p > 0`` and ``F > 0``, else 0. The linear branch is :func:`wall_force`'s
    expression, so a linear wall gives the same bits through either kernel.
    """
    penetration = x - position_m
    linear = stiffness * penetration + damping * v
    depth = penetration if penetration > 0.0 else 0.0
    hunt_crossley = depth ** exponent * (hc_stiffness + hc_damping * v)
    through = depth - layer_m
    through = through if through > 0.0 else 0.0
    layered = linear + (substrate_stiffness - stiffness) * through
    tabled = curve_force + damping * v
    force = linear if model == MODEL_LINEAR else (
        hunt_crossley if model == MODEL_HUNT_CROSSLEY else (
            layered if model == MODEL_LAYERED else tabled))
    return force if (penetration > 0.0) & (force > 0.0) else 0.0
