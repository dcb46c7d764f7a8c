"""``grip``: the built-in operator hand written again, as a plug-in operator model.

A copy of the hand of ``bilateral/plants/operator.py``: a spring-damper between the intended
motion and the master handle::

    f_op = k_h (x_int - x_m) + d_h (v_int - v_m)

The hand's mass (``operator.hand_mass_kg``) moves with the master as for the built-in hand,
so the force the hand exerts is ``f_op - m_h x_m''`` (the package's).
"""

from dataclasses import dataclass

from numba import njit

from bilateral.parameters import Params, param
from bilateral.plugins import OperatorPlugin, rows


@dataclass(frozen=True)
class GripParams(Params):
    """The hand's impedance (the ``[grip]`` section of a scenario)."""

    stiffness_n_per_m: float = param(400.0, lo=0.0, hi=1e7, unit="N/m", doc="k_h",
                                     source="the built-in hand's default")
    damping_n_s_per_m: float = param(8.0, lo=0.0, hi=1e5, unit="N s/m", doc="d_h",
                                     source="the built-in hand's default")


K, D = rows(GripParams)


@njit(inline="always")
def grip_force(p, c, i, x_int, v_int, x, v):
    """``k_h (x_int - x) + d_h (v_int - v)``, N, +x on the master."""
    return p[c + K, i] * (x_int - x) + p[c + D, i] * (v_int - v)


grip = OperatorPlugin(name="grip", title="spring-damper hand (a copy)", params=GripParams,
                      law=grip_force)
