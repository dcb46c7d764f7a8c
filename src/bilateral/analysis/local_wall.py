"""A wall's force law linearised at an operating point, for the linear analyses.

The linear analyses (the force loop's delay margin, the two-port in contact, the
transmitted impedance ``Z_t`` against the scenario's wall) need a stiffness ``k`` and a
damping ``d``: the wall as ``F ≈ F(p_0, 0) + k (p - p_0) + d ṗ`` about a penetration ``p_0``
at rest. For the linear wall that is its own ``(k, d)`` at every ``p_0 > 0``. For the others
it is the *local* slope, a statement about one point of the law, and the analyses say so:

* ``'table'`` (a measured curve, ``F = F_c(p) + d ṗ`` with ``F_c`` piecewise linear,
  :func:`bilateral.plants.environment.table_spring`): ``k = s_j``, the slope of the segment
  ``j`` that holds ``p_0`` (the one starting at ``p_0`` on a break point, as the kernel
  selects; the last one continues beyond the curve), and the wall's ``d``;
* a plug-in law (``environment.model = 'package.module:attribute'``): its partial derivatives
  at ``(p_0, 0)`` by central differences of the law itself, ``h`` = 0.1 mm and 0.1 mm/s
  (exact to rounding for an affine law; the plug-in declares no stiffness);
* out of contact (``p_0 <= 0``, or a push-only law whose force there is not positive): no
  force and no slope, ``(0, 0)``: the free-motion port.

The Hunt-Crossley and layered walls are still refused in one line
(:func:`bilateral.plants.environment.linear_wall`). :func:`builtin_terminations` puts the
built-in hand and wall in the place of plug-in ones where they terminate a two-port (here, not
in a two-port module, so that every world's two-port may import it without a circle).
"""

from __future__ import annotations

import numpy as np

# the penetration the contact analyses linearise at, m: 1 cm deep (as the compiled loops'
# contact operating point, analysis/teleop_loop.py and analysis/network_loop.py)
CONTACT_DEPTH_M = 0.01
# the central differences' steps for a plug-in law (m, m/s): far above rounding, far below
# the millimetres over which a law bends (the arm's slopes at first contact take a smaller,
# dyadic step, plugins/law_slopes.py: there p_0 = 0 and a linear law's slopes come out exact)
_STEP = 1e-4


def local_wall(scenario, what: str, penetration_m: float = CONTACT_DEPTH_M) -> tuple[float, float]:
    """``(k, d)`` of the scenario's wall at the penetration ``p_0`` (module docstring).

    Parameters
    ----------
    scenario : Scenario
        Its ``environment`` section names the wall.
    what : str
        The analysis, for the one-line refusal of a wall with no linearisation here.
    penetration_m : float
        ``p_0 = x_s - x_w``, m.

    Returns
    -------
    tuple of float
        ``k`` (N/m) and ``d`` (N s/m).
    """
    from ..plants.environment import linear_wall, table_segments
    from ..plugins.registry import is_reference

    env = scenario.environment
    if penetration_m <= 0.0:
        return 0.0, 0.0
    if env.model == "table":
        starts, slopes, intercepts = table_segments(env)
        j = int(np.searchsorted(starts, penetration_m, side="right")) - 1
        force = slopes[j] * penetration_m + intercepts[j]
        return (float(slopes[j]), env.damping_n_s_per_m) if force > 0.0 else (0.0, 0.0)
    if is_reference(env.model):
        return _plugin_slope(scenario, penetration_m)
    return linear_wall(env, what)


def _plugin_slope(scenario, penetration_m: float) -> tuple[float, float]:
    """``(∂F/∂p, ∂F/∂ṗ)`` of a plug-in law at ``(p_0, 0)``, central differences
    (:func:`bilateral.plugins.law_slopes.wall_law_slopes`, the arm world's too)."""
    from ..plugins.law_slopes import wall_law_force, wall_law_slopes

    if wall_law_force(scenario, penetration_m) <= 0.0:
        return 0.0, 0.0  # push-only: no force, no slope
    return wall_law_slopes(scenario, penetration_m, _STEP)


def builtin_terminations(scenario):
    """``scenario`` with the built-in hand and wall in place of plug-in ones (``teleop`` and
    ``network`` worlds): they are the two-port's terminations, which puts its ports in their
    places (the hand zeroed, the wall off); the transmitted impedance against a plug-in wall
    takes its law's local slope (:func:`~bilateral.analysis.local_wall.local_wall`)."""
    from ..plugins.registry import KINDS_LOADED, is_reference

    swaps = [(section, field, builtin) for section, field, builtin in (
        ("operator", "model", "impedance"), ("environment", "model", "linear"))
        if is_reference(getattr(getattr(scenario, section, None), field, None))]
    if not swaps:
        return scenario
    data = scenario.to_dict()
    for section, field, builtin in swaps:
        data.pop(KINDS_LOADED[data[section][field]].name, None)
        data[section][field] = builtin
    return type(scenario).from_dict(data)  # (with_changes would refuse the sections left behind)
