"""``spring_damper``: the linear wall written again, as a plug-in environment force law.

A copy of the built-in ``environment.model = 'linear'`` (``bilateral/plants/environment.py``,
thesis §2.2.4): with the penetration ``p = x_s - x_w`` and its rate ``ṗ = v_s``::

    F = k p + d ṗ        (pushing the slave towards -x)

The package keeps every environment law push-only (0 unless ``p > 0`` and ``F > 0``), as it
does its own models, and reads the surface position ``x_w`` from ``environment.position_m``.
"""

from dataclasses import dataclass

from numba import njit

from bilateral.parameters import Params, param
from bilateral.plugins import EnvironmentPlugin, rows


@dataclass(frozen=True)
class SpringDamperParams(Params):
    """The wall's coefficients (the ``[spring_damper]`` section of a scenario)."""

    stiffness_n_per_m: float = param(5000.0, lo=0.0, hi=1e8, unit="N/m", doc="k",
                                     source="the built-in linear wall's default")
    damping_n_s_per_m: float = param(20.0, lo=0.0, hi=1e6, unit="N s/m", doc="d",
                                     source="the built-in linear wall's default")


K, D = rows(SpringDamperParams)


@njit(inline="always")
def spring_damper_force(p, c, i, penetration_m, velocity_m_s):
    """``k p + d ṗ``, N, towards -x (push-only is the package's)."""
    return p[c + K, i] * penetration_m + p[c + D, i] * velocity_m_s


spring_damper = EnvironmentPlugin(name="spring_damper", title="linear spring-damper wall (a copy)",
                                  params=SpringDamperParams, law=spring_damper_force)
