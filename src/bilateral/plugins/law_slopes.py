"""A plug-in wall's and hand's local slopes, read from their compiled laws (the arm world's checks
and linear analyses).

Apart from :mod:`bilateral.plugins.arm_world` because the arm world's own sub-step check
(``worlds/arm.py: check_arm``) reads them, and that module builds variants of the world's
module: it imports the world, which may not import it back (``tests/test_layers.py``).
"""

from __future__ import annotations

import functools

from . import kinds, registry

# the step of the plug-in wall's slopes: a power of 2, so that a law linear in the penetration
# and its rate gives its own coefficients exactly (k (+h) - k (-h) = 2 k h, then / 2 h: no rounding)
SLOPE_STEP = 2.0 ** -20


@functools.cache
def _compiled(ref: str):
    """The plug-in ``ref``'s law compiled alone, callable from Python (as the loader's check)."""
    from numba import njit

    law = registry.KINDS_LOADED[ref].law
    return njit(error_model="numpy")(law.py_func)


def _band(scenario, plugin):
    import numpy as np

    return np.array(kinds.section_values(scenario, plugin) + [0.0])[:, None]


def tip_stiffnesses(scenario) -> tuple[tuple[str, float], tuple[str, float]]:
    """``((key, k_wall), (key, k_hand))``: the stiffness of each tip load the physics sub-step
    must integrate (``worlds/arm.py: check_arm``), and the field a refusal names.

    The built-in wall's and hand's own fields; a plug-in's local slope at rest, by central
    differences of its compiled law (:data:`SLOPE_STEP`): the wall's ``∂F/∂δ`` at first
    contact (:func:`wall_coefficients`), the hand's ``-∂f/∂x`` at ``x = x_int``, ``ẋ = ẋ_int = 0``.
    A disabled wall has none.
    """
    env, op = scenario.environment, scenario.operator
    if not env.enabled:
        wall = ("environment.stiffness_n_per_m", 0.0)
    elif registry.is_reference(env.model):
        wall = ("environment.model", wall_coefficients(scenario)[0])
    else:
        wall = ("environment.stiffness_n_per_m", float(env.stiffness_n_per_m))
    if not registry.is_reference(op.model):
        return wall, ("operator.hand_stiffness_n_per_m", float(op.hand_stiffness_n_per_m))
    plugin = kinds.LOADERS["operator.model"](op.model)
    p, law, h = _band(scenario, plugin), _compiled(op.model), SLOPE_STEP
    k = (law(p, 0, 0, 0.0, 0.0, -h, 0.0) - law(p, 0, 0, 0.0, 0.0, h, 0.0)) / (2.0 * h)
    return wall, ("operator.model", float(k))


def wall_coefficients(scenario) -> tuple[float, float]:
    """``(k, d)`` of the scenario's wall for the linear analyses (``bilateral transparency``).

    The built-in wall's ``environment.stiffness_n_per_m`` and ``damping_n_s_per_m``; a plug-in
    law ``F(p, ṗ)``'s local slopes at first contact, by central differences of its compiled law
    (its own expression on both sides of ``p = 0``, before the package's push-only cut)::

        k = (F(h, 0) - F(-h, 0)) / 2h,   d = (F(0, h) - F(0, -h)) / 2h,   h = 2^-20

    exact for a law linear in ``p`` and ``ṗ`` (a copy of the built-in gives its figures
    bit for bit); a law whose slopes at ``p = 0`` vanish (Hunt-Crossley's ``pⁿ`` terms) is
    felt as free motion there. A non-finite slope is refused in one line naming the law.
    """
    env = scenario.environment
    if not registry.is_reference(env.model):
        return float(env.stiffness_n_per_m), float(env.damping_n_s_per_m)
    return wall_law_slopes(scenario, 0.0, SLOPE_STEP)


def wall_law_force(scenario, penetration_m: float, rate_m_s: float = 0.0) -> float:
    """A plug-in wall law's own force ``F(p, ṗ)`` (before the package's push-only cut)."""
    ref = scenario.environment.model
    plugin = kinds.LOADERS["environment.model"](ref)
    return float(_compiled(ref)(_band(scenario, plugin), 0, 0, penetration_m, rate_m_s))


def wall_law_slopes(scenario, penetration_m: float, step: float) -> tuple[float, float]:
    """``(∂F/∂p, ∂F/∂ṗ)`` of the scenario's plug-in wall law at ``(p_0, 0)``, central
    differences of its compiled law with steps ``h`` (m, m/s)::

        k = (F(p_0 + h, 0) - F(p_0 - h, 0)) / 2h,   d = (F(p_0, h) - F(p_0, -h)) / 2h

    The one implementation of a plug-in wall's slope: at first contact for the arm world's
    checks and analyses (:func:`wall_coefficients`, ``p_0 = 0``, ``h`` = :data:`SLOPE_STEP`) and
    at the contact analyses' operating depth (:func:`bilateral.analysis.local_wall.local_wall`).
    """
    import math

    from ..errors import ConfigError

    ref = scenario.environment.model
    plugin = kinds.LOADERS["environment.model"](ref)
    p, law, h = _band(scenario, plugin), _compiled(ref), step
    k = (law(p, 0, 0, penetration_m + h, 0.0) - law(p, 0, 0, penetration_m - h, 0.0)) / (2.0 * h)
    d = (law(p, 0, 0, penetration_m, h) - law(p, 0, 0, penetration_m, -h)) / (2.0 * h)
    if not (math.isfinite(k) and math.isfinite(d)):
        where = "at first contact" if penetration_m == 0.0 else f"at p = {penetration_m} m"
        raise ConfigError(f"plug-in {ref} ({kinds.law_name(plugin.law)})",
                          f"non-finite slopes k = {k!r}, d = {d!r} {where}",
                          f"a law with finite slopes at p = {penetration_m} (or a built-in wall)")
    return float(k), float(d)
