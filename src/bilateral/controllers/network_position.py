"""Position control under network delay (thesis §3.1.2, eqs 59-65, Table 3.1).

Slave side: acceleration control with its DOB, and the *convergence* PD of eq 63,
in current units (the thesis's gains are current gains; errata E15)::

    i_s = i_rx - K_P x_s - K_D v_s  (+ d_hat_s / K_n from the DOB)

so that, with the DOB making the slave nominal, ``x_s'' = b (i_rx - K_P x_s - K_D v_s)``
with ``b = K_n / M_n``. Master side: the network DOB
(:mod:`bilateral.observers.network_dob`) estimates the slave from its delayed
measurement; the estimator gets the *same* convergence terms, so slave and
estimate obey the same local dynamics and their mismatch decays with the
characteristic polynomial ``s^2 + b K_D s + b K_P = (s + K_x)(s + C1/C2)``
(eqs 60-62; Table 3.1 gives ``K_P = M_n K_x C1 / (K_n C2)``,
``K_D = M_n (K_x C2 + C1) / (K_n C2)``). The PD of eq 65 closes the loop on the
estimate and its output is sent over the control channel::

    i_c = K_Pc (x_m - x_hat) + K_Dc (v_m - v_hat)
    u   = i_c - K_P x_hat - K_D v_hat        (the estimator's model current)

Static position ratio: with a constant master position, ``x_hat`` settles where
``K_Pc (x_m - x_hat) = K_P x_hat``, and so does the slave, so
``x_s / x_m = K_Pc / (K_Pc + K_P)`` (0.975 for the thesis's gains). This is below
1 by the structure of the convergence terms and is reported, not tuned away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..filters import lowpass_pole
from ..layout import declare
from ..observers.network_dob import network_dob_update
from ..parameters import Params, param
from ..plugins.registry import ReferenceChoices

# parameter rows
PARAMS = declare("network position controller", "kpc", "kdc", "kp", "kd", "b", "nw_pole", "kn", "mn",
                 "period")
P_KPC, P_KDC, P_KP, P_KD, P_B, P_NW_POLE, P_KN, P_MN, P_PERIOD = PARAMS.offsets
N_PARAMS = PARAMS.size
# state rows: network-DOB state, the model current u[k-1], the delayed velocity held
# one sample ago, the estimate and the current sent
STATE = declare("network position controller state", "tau_nw", "dv", "dx", "u_prev", "vd_prev",
                "x_hat", "v_hat", "i_c")
S_TAU_NW, S_DV, S_DX, S_U_PREV, S_VD_PREV, S_X_HAT, S_V_HAT, S_I_C = STATE.offsets
N_STATE = STATE.size


@dataclass(frozen=True)
class NetworkPositionParams(Params):
    """Gains of the network position controller (current gains, as in the thesis)."""

    position_gain_a_per_m: float = param(
        980.0, tunable=True,
        lo=0.0, hi=1e7, unit="A/m", doc="K_P^con: PD position gain of eq 65 (current gain)",
        source="thesis §3.1.3: K_P^con = 980")
    velocity_gain_a_s_per_m: float = param(
        2.1, tunable=True,
        lo=0.0, hi=1e5, unit="A s/m", doc="K_D^con: PD velocity gain of eq 65 (current gain)",
        source="thesis §3.1.3: K_D^con = 2.1")
    convergence_position_gain_a_per_m: float = param(
        25.0, tunable=True, lo=0.0, hi=1e7, unit="A/m", doc="K_P of eq 63 / Table 3.1 on slave and estimator",
        source="thesis §3.1.3: K_P = 25")
    convergence_velocity_gain_a_s_per_m: float = param(
        8.0, tunable=True,
        lo=0.0, hi=1e5, unit="A s/m", doc="K_D of eq 63 / Table 3.1 on slave and estimator",
        source="thesis §3.1.3: K_D = 8")
    network_observer_cutoff_rad_s: float = param(
        1000.0, tunable=True, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
        doc="cut-off g of the network DOB low-pass",
        source="assumption (thesis gives none): 1000 rad/s, as the slave DOB. The loop needs "
               "g > (K_P+K_Pc)/(K_D+K_Dc) = 99.5 to have a Hurwitz p0 and g > 200.6 to be stable "
               "for every delay (continuous model); at 1000 the continuous sup|p1/p0| is 0.088 and "
               "the discrete loop gain of the delay-step plant 0.36 (2000 would give only 0.28 "
               "and pass more measurement jitter); see docs/delay.md")
    assumed_slave_initial_position_m: float = param(
        0.0, lo=-1.0, hi=1.0, unit="m",
        doc="slave position the master assumes until the first measurement arrives",
        source="assumption: the slave starts at the origin")
    law: str = param(
        "thesis", choices=ReferenceChoices(("thesis",), "controller.law"),
        doc="'thesis': eqs 63-65 with the gains above; or a plug-in controller "
            "'package.module:attribute' (bilateral.plugins: its own section holds its gains)",
        source="thesis §3.1.2; issue 26")

    # -- Table 3.1 form -------------------------------------------------------------
    @classmethod
    def from_table_3_1(cls, decay_rate_rad_s: float, position_weight: float, velocity_weight_s: float,
                       nominal_mass_kg: float, nominal_force_constant_n_per_a: float,
                       **others) -> NetworkPositionParams:
        """Convergence gains from Table 3.1: ``K_x``, ``C1`` (position weight) and ``C2`` (velocity).

        ``K_P = M_n K_x C1 / (K_n C2)`` and ``K_D = M_n (K_x C2 + C1) / (K_n C2)``
        (errata E5: in eq 59 ``C1`` weighs the position error, ``C2`` the velocity error).
        """
        if not velocity_weight_s > 0:
            raise ConfigError("velocity_weight_s", f"{velocity_weight_s!r} is not positive", "(0, inf) s")
        ratio = nominal_mass_kg / nominal_force_constant_n_per_a
        kp = ratio * decay_rate_rad_s * position_weight / velocity_weight_s
        kd = ratio * (decay_rate_rad_s * velocity_weight_s + position_weight) / velocity_weight_s
        return cls(convergence_position_gain_a_per_m=kp, convergence_velocity_gain_a_s_per_m=kd,
                   **others)

    def convergence_rates(self, b_per_kg_a: float) -> tuple[float, float]:
        """The two rates of ``s^2 + b K_D s + b K_P = (s + r1)(s + r2)``, ``r1 <= r2``, 1/s.

        They are ``K_x`` and ``C1/C2`` of Table 3.1 (in either order); complex
        rates are returned as their common real part.
        """
        bkd = b_per_kg_a * self.convergence_velocity_gain_a_s_per_m
        bkp = b_per_kg_a * self.convergence_position_gain_a_per_m
        disc = bkd * bkd / 4.0 - bkp
        if disc < 0:
            return bkd / 2.0, bkd / 2.0
        root = math.sqrt(disc)
        return bkd / 2.0 - root, bkd / 2.0 + root

    def static_position_ratio(self) -> float:
        """``x_s / x_m`` at rest: ``K_Pc / (K_Pc + K_P)`` (below 1 by design)."""
        kpc = self.position_gain_a_per_m
        return kpc / (kpc + self.convergence_position_gain_a_per_m)


def b_of(est) -> float:
    """``b = K_n / M_n`` of an :class:`~bilateral.devices.EstimatorParams`, 1/(kg/A) = m/(s² A)."""
    return est.nominal_force_constant_n_per_a / est.nominal_mass_kg


def pack_network_position(params: NetworkPositionParams, est, period_s: float) -> np.ndarray:
    """Kernel coefficients, shape ``(N_PARAMS,)``; ``est`` is the EstimatorParams."""
    p = np.zeros(N_PARAMS)
    p[P_KPC] = params.position_gain_a_per_m
    p[P_KDC] = params.velocity_gain_a_s_per_m
    p[P_KP] = params.convergence_position_gain_a_per_m
    p[P_KD] = params.convergence_velocity_gain_a_s_per_m
    p[P_B] = b_of(est)
    p[P_NW_POLE] = lowpass_pole(params.network_observer_cutoff_rad_s, period_s)
    p[P_KN] = est.nominal_force_constant_n_per_a
    p[P_MN] = est.nominal_mass_kg
    p[P_PERIOD] = period_s
    return p


@njit(inline="always", cache=True)
def network_master_step(P, p0, S, s0, b, x_m, v_m, x_delayed, v_delayed):
    """Master side of one sample: network DOB, estimate, PD of eq 65.

    Parameters
    ----------
    P, S : ndarray, shape (n_params, B), (n_state, B)
        Parameter and state arrays holding this controller at rows ``p0``, ``s0``.
    b : int
        Batch element.
    x_m, v_m : float
        Master position and velocity (as measured), m, m/s.
    x_delayed, v_delayed : float
        Slave position and velocity held by the measurement receiver, m, m/s.

    Returns
    -------
    i_c, x_hat, v_hat : float
        Control current to send (A), estimated slave position (m) and velocity (m/s).

    Notes
    -----
    Order: network DOB from ``u[k-1]`` and ``v_d[k] - v_d[k-1]``; ``x_hat = x_d + dx``,
    ``v_hat = v_d + dv``; ``i_c = K_Pc (x_m - x_hat) + K_Dc (v_m - v_hat)``;
    ``u[k] = i_c - K_P x_hat - K_D v_hat`` is stored for the next sample.

    References
    ----------
    Thesis eqs 56-58, 63, 65; errata E13, E14, E15.
    """
    tau, dv, dx = network_dob_update(P[p0 + P_NW_POLE, b], P[p0 + P_KN, b], P[p0 + P_MN, b],
                                     P[p0 + P_PERIOD, b], S[s0 + S_TAU_NW, b], S[s0 + S_DV, b],
                                     S[s0 + S_DX, b], S[s0 + S_U_PREV, b], v_delayed,
                                     S[s0 + S_VD_PREV, b])
    x_hat = x_delayed + dx
    v_hat = v_delayed + dv
    i_c = P[p0 + P_KPC, b] * (x_m - x_hat) + P[p0 + P_KDC, b] * (v_m - v_hat)
    u = i_c - P[p0 + P_KP, b] * x_hat - P[p0 + P_KD, b] * v_hat
    S[s0 + S_TAU_NW, b] = tau
    S[s0 + S_DV, b] = dv
    S[s0 + S_DX, b] = dx
    S[s0 + S_U_PREV, b] = u
    S[s0 + S_VD_PREV, b] = v_delayed
    S[s0 + S_X_HAT, b] = x_hat
    S[s0 + S_V_HAT, b] = v_hat
    S[s0 + S_I_C, b] = i_c
    return i_c, x_hat, v_hat


@njit(inline="always", cache=True)
def slave_acceleration(P, p0, b, i_received, x_s, v_s):
    """Slave acceleration reference: ``b (i_rx - K_P x_s - K_D v_s)`` (the DOB adds d_hat/K_n).

    References
    ----------
    Thesis eqs 63, 66 (with the factor ``b``: errata E15).
    """
    return P[p0 + P_B, b] * (i_received - P[p0 + P_KP, b] * x_s - P[p0 + P_KD, b] * v_s)
