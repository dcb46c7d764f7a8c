"""Grasping force controller in common and differential modes (thesis §2.3, Table 2.2).

Two identical actuators on one axis (errata E6) squeeze an object of known
stiffness ``K_o`` and damping ``D_o``. With the squeeze ``delta = x_m - x_s`` and the
centre ``x_o = (x_m + x_s)/2``, the DOBs make each device an acceleration-controlled
plant, and the two goals decouple into the two modes of the bilateral controller.

Position (common mode), eqs 30-34::

    eps_x = C (x_o_ref - x_o) + (x_o_ref' - x_o'),      eps_x' = -K_x eps_x
    a_com = 2 (x_o_ref'' + K1 x_o_ref' + K2 x_o_ref) - K1 (v_m + v_s) - K2 (x_m + x_s)
    K1 = K_x + C,   K2 = K_x C

Force (differential mode), eqs 35-38, eq 37 CORRECTED (errata E7)::

    eps_f = F_ref - K_o delta - D_o delta',             eps_f' = -K_f eps_f
    D_o a_dif = F_ref' + K_f F_ref - (K_f D_o + K_o) delta' - K_f K_o delta
    a_dif = K3 F_ref' + K4 F_ref - K5 (v_m - v_s) - K6 (x_m - x_s)
    K3 = 1/D_o,  K4 = K_f/D_o,  K5 = K_f + K_o/D_o,  K6 = K_f K_o/D_o

Back to the devices (eq 22)::

    a_m = (a_com + a_dif)/2,   a_s = (a_com - a_dif)/2

Under ideal acceleration control the common mode has the characteristic
polynomial ``(s + K_x)(s + C)`` and the differential mode ``(s + K_f)(D_o s + K_o)``:
``eps_x`` decays at ``K_x`` and ``eps_f`` at ``K_f``. The printed eq 37 writes
``- K_f K_o (x_m - x_s)`` inside the braces that are subtracted, i.e. ``+K6 delta``;
its polynomial ``D_o s^2 + (K_f D_o + K_o) s - K_f K_o`` has a right-half-plane
root and the grasp diverges. Eq 38 and Table 2.2 are right; this module
implements them. ``K_o`` and ``D_o`` here are what the controller *assumes*; the
true object is :class:`bilateral.plants.grasped_object.ObjectParams`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..layout import declare
from ..parameters import Params, param

PARAMS = declare("grasp controller", "k1", "k2", "k3", "k4", "k5", "k6", "ko", "do")
P_K1, P_K2, P_K3, P_K4, P_K5, P_K6, P_KO, P_DO = PARAMS.offsets
N_PARAMS = PARAMS.size

REFERENCE_SIGNALS = ("x_o_ref", "v_o_ref", "a_o_ref", "f_g_ref", "df_g_ref")


@dataclass(frozen=True)
class GraspParams(Params):
    """Gains of Table 2.2 in explicit names, and the object model the controller assumes."""

    position_decay_rate_rad_s: float = param(
        40.0, lo=0.0, lo_open=True, hi=1e4, unit="1/s",
        doc="K_x: decay rate of eps_x = C (x_o_ref - x_o) + (x_o_ref' - x_o')",
        source="chosen: 40 rad/s as for the bilateral preset, 5x below the 200 rad/s velocity filter")
    position_weight_rad_s: float = param(
        40.0, lo=0.0, lo_open=True, hi=1e4, unit="1/s",
        doc="C: weight of the position error in eps_x; the second common-mode pole",
        source="chosen: C = K_x, a critically damped double pole")
    force_decay_rate_rad_s: float = param(
        40.0, lo=0.0, lo_open=True, hi=1e4, unit="1/s",
        doc="K_f: decay rate of eps_f = F_ref - K_o delta - D_o delta'",
        source="chosen: 40 rad/s; with K_o/D_o = 50 rad/s the velocity gain K5 = 90 1/s")
    object_stiffness_n_per_m: float = param(
        1000.0, lo=0.0, hi=1e8, unit="N/m",
        doc="K_o the controller assumes (known a priori, thesis §2.3.1)",
        source="assumption: equal to the true object (object.stiffness_n_per_m)")
    object_damping_n_s_per_m: float = param(
        20.0, lo=0.0, lo_open=True, hi=1e6, unit="N s/m",
        doc="D_o the controller assumes; K3 = 1/D_o needs D_o > 0",
        source="assumption: equal to the true object (object.damping_n_s_per_m)")

    def table_2_2(self) -> tuple[float, float, float, float, float, float]:
        """Gains ``(K1, K2, K3, K4, K5, K6)`` of Table 2.2, in 1/s, 1/s², m/(N s), m/(N s²), 1/s, 1/s²."""
        kx, c, kf = self.position_decay_rate_rad_s, self.position_weight_rad_s, self.force_decay_rate_rad_s
        ko, do = self.object_stiffness_n_per_m, self.object_damping_n_s_per_m
        return kx + c, kx * c, 1.0 / do, kf / do, kf + ko / do, kf * ko / do


@dataclass(frozen=True)
class GraspReferenceParams(Params):
    """References: a sinusoidal centre position and a constant or sinusoidal grasp force."""

    position_offset_m: float = param(0.0, lo=-1.0, hi=1.0, unit="m",
                                     doc="mean of x_o_ref (x_o = 0: centred at first contact)",
                                     source="assumption: centred where the grasp starts")
    position_amplitude_m: float = param(0.005, lo=0.0, hi=1.0, unit="m",
                                        doc="amplitude of x_o_ref = offset + A sin(2 pi f t)",
                                        source="assumption: thesis §2.3.5 says 'sinus', no values")
    position_frequency_hz: float = param(0.5, lo=0.0, hi=1e3, unit="Hz",
                                         doc="frequency of x_o_ref",
                                         source="assumption: a slow hand-like motion")
    force_mean_n: float = param(2.0, lo=-1e3, hi=1e3, unit="N",
                                doc="constant part of F_ref (a step from 0 N at t = 0)",
                                source="assumption: well inside the 12 N drive limit")
    force_amplitude_n: float = param(0.0, lo=0.0, hi=1e3, unit="N",
                                     doc="amplitude of F_ref = mean + A sin(2 pi f t) (0: constant)",
                                     source="thesis §2.3.5: constant or sinus force reference")
    force_frequency_hz: float = param(0.5, lo=0.0, hi=1e3, unit="Hz",
                                      doc="frequency of the sinusoidal part of F_ref",
                                      source="assumption: comparable to the position reference")


def pack_grasp(params: GraspParams) -> np.ndarray:
    """Kernel coefficients ``(K1, ..., K6, K_o, D_o)``, shape ``(N_PARAMS,)``."""
    return np.array([*params.table_2_2(), params.object_stiffness_n_per_m,
                     params.object_damping_n_s_per_m])


def _printed_eq37_pack_grasp(params: GraspParams) -> np.ndarray:
    """THE PRINTED, WRONG eq 37 (errata E7), for tests only: ``+K6 (x_m - x_s)``.

    Kept so that a test can show that it diverges; never used by a scenario.
    """
    packed = pack_grasp(params)
    packed[P_K6] = -packed[P_K6]
    return packed


def grasp_reference_signals(ref: GraspReferenceParams, t: np.ndarray) -> np.ndarray:
    """The references at the sample times and their analytic derivatives, shape ``(5, T)``.

    Rows (``REFERENCE_SIGNALS``): ``x_o_ref = x0 + A sin(w t)`` (m), its first and
    second derivatives (m/s, m/s²), ``F_ref = F0 + A_f sin(w_f t)`` (N) and its
    derivative (N/s). The derivatives are analytic, not differentiated
    numerically: the reference is known in advance (thesis §2.3.3). They are
    generated once per distinct reference, outside the compiled loop, like the
    operator's intended motion of the bilateral world.
    """
    t = np.asarray(t, dtype=float)
    w = 2.0 * math.pi * ref.position_frequency_hz
    wf = 2.0 * math.pi * ref.force_frequency_hz
    amp, amp_f = ref.position_amplitude_m, ref.force_amplitude_n
    s, c = np.sin(w * t), np.cos(w * t)
    return np.stack([ref.position_offset_m + amp * s, amp * w * c, -amp * w * w * s,
                     ref.force_mean_n + amp_f * np.sin(wf * t), amp_f * wf * np.cos(wf * t)])


@njit(inline="always", cache=True)
def grasp_accelerations(P, p0, b, x_m, v_m, x_s, v_s, x_ref, v_ref, a_ref, f_ref, df_ref):
    """Acceleration references of the two actuators (Table 2.2, eqs 34, 38, 22).

    Parameters
    ----------
    P : ndarray, shape (n_params, B)
        Parameter array holding the packed gains at rows ``p0 .. p0 + N_PARAMS``.
    p0, b : int
        First row of the gains, and the batch element.
    x_m, v_m, x_s, v_s : float
        Positions (m) and velocities (m/s) of the two contact points on the
        common axis (errata E6).
    x_ref, v_ref, a_ref : float
        ``x_o_ref`` and its derivatives (m, m/s, m/s²).
    f_ref, df_ref : float
        ``F_ref`` (N) and its analytic derivative (N/s).

    Returns
    -------
    a_m_ref, a_s_ref : float
        Acceleration references, m/s², for the DOB acceleration controllers.

    Notes
    -----
    ``a_com = 2(a_ref + K1 v_ref + K2 x_ref) - K1(v_m + v_s) - K2(x_m + x_s)`` (eq 34);
    ``a_dif = K3 F_ref' + K4 F_ref - K5(v_m - v_s) - K6(x_m - x_s)`` (eq 38, which
    agrees with the corrected eq 37; the printed eq 37 has ``+K6``: errata E7);
    ``a_m = (a_com + a_dif)/2``, ``a_s = (a_com - a_dif)/2`` (eq 22).

    References
    ----------
    Thesis §2.3.2-2.3.4, eqs 30-38, Table 2.2; errata E6, E7.
    """
    k1 = P[p0 + P_K1, b]
    k2 = P[p0 + P_K2, b]
    a_com = 2.0 * (a_ref + k1 * v_ref + k2 * x_ref) - k1 * (v_m + v_s) - k2 * (x_m + x_s)
    a_dif = (P[p0 + P_K3, b] * df_ref + P[p0 + P_K4, b] * f_ref
             - P[p0 + P_K5, b] * (v_m - v_s) - P[p0 + P_K6, b] * (x_m - x_s))
    return 0.5 * (a_com + a_dif), 0.5 * (a_com - a_dif)


@njit(inline="always", cache=True)
def modelled_grasp_force(P, p0, b, x_m, v_m, x_s, v_s):
    """The grasp force the controller believes in, ``K_o (x_m - x_s) + D_o (v_m - v_s)`` (eq 26), N."""
    return P[p0 + P_KO, b] * (x_m - x_s) + P[p0 + P_DO, b] * (v_m - v_s)
