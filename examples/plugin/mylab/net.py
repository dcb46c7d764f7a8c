"""``observer_pd``: the thesis's network controller written again, as a plug-in.

A copy of ``bilateral/controllers/network_position.py`` (thesis §3.1.2, eqs 56-65, errata
E12-E15). The master estimates the slave from its delayed measurement with the network
disturbance observer and closes a PD on the estimate; the slave runs the convergence PD on
the current received, in current units (``b = K_n / M_n``)::

    i_c = K_Pc (x_m - x_hat) + K_Dc (v_m - v_hat)                  (eq 65)
    u   = i_c - K_P x_hat - K_D v_hat   (the estimator's model current, next sample)
    a_s = b (i_rx - K_P x_s - K_D v_s)                              (eq 63)

The observer's low-pass pole is ``exp(-g T)``, the exact ZOH map (``bilateral.filters``).
"""

import math
from dataclasses import dataclass

from numba import njit

from bilateral.observers.network_dob import network_dob_update
from bilateral.parameters import Params, param
from bilateral.plugins import NetworkControllerPlugin, rows


@dataclass(frozen=True)
class ObserverPdParams(Params):
    """The gains (the ``[observer_pd]`` section of a scenario): the thesis's, as built in."""

    position_gain_a_per_m: float = param(980.0, lo=0.0, hi=1e7, unit="A/m", doc="K_Pc (eq 65)",
                                         source="thesis §3.1.3")
    velocity_gain_a_s_per_m: float = param(2.1, lo=0.0, hi=1e5, unit="A s/m", doc="K_Dc (eq 65)",
                                           source="thesis §3.1.3")
    convergence_position_gain_a_per_m: float = param(25.0, lo=0.0, hi=1e7, unit="A/m",
                                                     doc="K_P (eq 63)", source="thesis §3.1.3")
    convergence_velocity_gain_a_s_per_m: float = param(8.0, lo=0.0, hi=1e5, unit="A s/m",
                                                       doc="K_D (eq 63)", source="thesis §3.1.3")
    observer_cutoff_rad_s: float = param(1000.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
                                         doc="g of the network DOB",
                                         source="the built-in controller's default")


KPC, KDC, KP, KD, G = rows(ObserverPdParams)
# the master law's state rows
TAU, DV, DX, U_PREV, VD_PREV = range(5)


@njit(inline="always")
def observer_pd_master(p, c, s, st, i, x_m, v_m, x_d, v_d, period_s, mass_n_kg,
                       force_constant_n_per_a):
    """Network DOB, estimate and the PD of eq 65: ``(i_c, x_hat, v_hat)``."""
    pole = math.exp(-p[c + G, i] * period_s)
    tau, dv, dx = network_dob_update(pole, force_constant_n_per_a, mass_n_kg, period_s,
                                     s[st + TAU, i], s[st + DV, i], s[st + DX, i],
                                     s[st + U_PREV, i], v_d, s[st + VD_PREV, i])
    x_hat = x_d + dx
    v_hat = v_d + dv
    i_c = p[c + KPC, i] * (x_m - x_hat) + p[c + KDC, i] * (v_m - v_hat)
    s[st + TAU, i] = tau
    s[st + DV, i] = dv
    s[st + DX, i] = dx
    s[st + U_PREV, i] = i_c - p[c + KP, i] * x_hat - p[c + KD, i] * v_hat
    s[st + VD_PREV, i] = v_d
    return i_c, x_hat, v_hat


@njit(inline="always")
def observer_pd_slave(p, c, i, i_rx, x, v, mass_n_kg, force_constant_n_per_a):
    """``b (i_rx - K_P x_s - K_D v_s)``, m/s^2 (the slave's DOB adds its compensation)."""
    return (force_constant_n_per_a / mass_n_kg) * (i_rx - p[c + KP, i] * x - p[c + KD, i] * v)


observer_pd = NetworkControllerPlugin(
    name="observer_pd", title="network DOB and PD (a copy of the thesis's)", params=ObserverPdParams,
    master=observer_pd_master, slave=observer_pd_slave,
    state=("tau", "dv", "dx", "u_prev", "vd_prev"))
