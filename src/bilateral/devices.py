"""A device: one motor's sensing and actuation side (encoder, estimators, drive limit).

The estimators are the velocity (pseudo-derivative, or the functional observer of
thesis §2.4), the DOB (or the functional observer's disturbance) and the RFOB.
This is the code that runs on a master or slave controller every sample, in the
simulator and in the real-time loop alike. It works on explicit arrays:

* ``P`` — parameters, ``N_PARAMS`` rows starting at row ``p0``, built once by
  :func:`pack_device`;
* ``S`` — state, ``N_STATE`` rows starting at row ``s0``, built by
  :func:`initial_device_state`;

and the kernels :func:`device_sense` and :func:`device_actuate` update column ``b``.
Rows are fields, columns are batch elements, so each field is a contiguous
``(B,)`` array (batch on axis 0 of every field) and the sample loop vectorises
over the batch. The offsets let a whole system keep *one* parameter array and
*one* state array (with a dozen separate arrays each needs an overlap check
against the others; see ``bench/simd_report.py`` for what the compiler emits).
:class:`Device` wraps the kernels for one-sample-at-a-time use (real time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ._kernels import clip
from .filters import (
    PSEUDO_DERIVATIVE_METHODS,
    lowpass_pole,
    pseudo_derivative_coefficients,
    pseudo_derivative_step,
)
from .layout import declare
from .observers import functional as fo
from .observers.dob import acceleration_to_current, dob_update
from .observers.rfob import known_friction, rfob_update
from .parameters import Params, param
from .plants.motor import quantise

VELOCITY_SOURCES = ("pseudo_derivative", "exact", "functional_observer")
DISTURBANCE_SOURCES = ("dob", "functional_observer")

# parameter rows (the functional observer, thesis §2.4: flags, then its velocity and
# disturbance coefficients, fo.N_COEFFS rows each)
PARAMS = declare(
    "device", "period", "kn", "mn", "vel_pole", "vel_gain", "exact_velocity", "dob_pole",
    "rfob_pole", "known_viscous", "known_coulomb", "coulomb_vel", "known_gravity", "max_current",
    "resolution", "fobs_velocity", "fobs_disturbance", ("fo_v", fo.N_COEFFS), ("fo_d", fo.N_COEFFS))
(P_PERIOD, P_KN, P_MN, P_VEL_POLE, P_VEL_GAIN, P_EXACT_VELOCITY, P_DOB_POLE, P_RFOB_POLE,
 P_KNOWN_VISCOUS, P_KNOWN_COULOMB, P_COULOMB_VEL, P_KNOWN_GRAVITY, P_MAX_CURRENT, P_RESOLUTION,
 P_FOBS_VELOCITY, P_FOBS_DISTURBANCE, P_FO_V0, P_FO_D0) = PARAMS.offsets
N_PARAMS = PARAMS.size

# state rows (d_hat: the disturbance estimate compensated, d_dob: the DOB's own; fo_v, fo_d:
# the functional observer's outputs of this sample, read by the selection in
# device_sense_estimates)
STATE = declare("device state", "x_prev", "v_pd", "v_prev", "d_hat", "f_hat", "i_prev",
                "fo_v_y1", "fo_v_y2", "fo_d_y1", "fo_d_y2", "d_dob", "fo_v", "fo_d")
(S_X_PREV, S_V_PD, S_V_PREV, S_D_HAT, S_F_HAT, S_I_PREV, S_FO_V_Y1, S_FO_V_Y2, S_FO_D_Y1,
 S_FO_D_Y2, S_D_DOB, S_FO_V, S_FO_D) = STATE.offsets
N_STATE = STATE.size


@dataclass(frozen=True)
class EstimatorParams(Params):
    """What a device's controller knows and how it estimates (identical on master and slave)."""

    nominal_mass_kg: float = param(0.5, lo=0.0, lo_open=True, hi=1e3, unit="kg",
                                   doc="nominal mass M_n",
                                   source="assumption: thesis gives no M_n for the ADA motors")
    nominal_force_constant_n_per_a: float = param(
        10.0, lo=0.0, lo_open=True, hi=1e4, unit="N/A", doc="nominal force constant K_n",
        source="assumption: b = K_n/M_n = 20 >= 1.5625 needed by Table 3.1 (errata)")
    velocity_source: str = param("pseudo_derivative", choices=VELOCITY_SOURCES,
                                 doc="velocity used by controller and observers "
                                     "('exact' = ideal sensor, for analysis)")
    velocity_cutoff_rad_s: float = param(200.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
                                         doc="pseudo-derivative cut-off",
                                         source="thesis §3.1.3: g = 200 for velocity")
    velocity_discretisation: str = param("tustin", choices=PSEUDO_DERIVATIVE_METHODS,
                                         doc="discretisation of the pseudo-derivative")
    dob_cutoff_rad_s: float = param(1000.0, tunable=True, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
                                    doc="DOB low-pass cut-off g",
                                    source="thesis §3.1.3: g = 1000 for the DOB")
    rfob_cutoff_rad_s: float = param(1000.0, tunable=True, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
                                     doc="RFOB low-pass cut-off g_r",
                                     source="assumption: equal to the DOB cut-off")
    known_viscous_n_s_per_m: float = param(2.0, lo=0.0, hi=1e4, unit="N s/m",
                                           doc="identified viscous friction removed by the RFOB",
                                           source="assumption: identified exactly")
    known_coulomb_n: float = param(0.3, lo=0.0, hi=1e3, unit="N",
                                   doc="identified Coulomb friction removed by the RFOB",
                                   source="assumption: identified exactly")
    coulomb_velocity_m_s: float = param(0.002, lo=0.0, lo_open=True, hi=1.0, unit="m/s",
                                        doc="boundary layer of the known Coulomb term (sat(v/v_c))",
                                        source="assumption: 2 quantisation steps per sample")
    known_gravity_n: float = param(0.0, lo=-1e4, hi=1e4, unit="N",
                                   doc="identified gravity removed by the RFOB")
    disturbance_source: str = param("dob", choices=DISTURBANCE_SOURCES,
                                    doc="disturbance estimate compensated by the acceleration control")
    functional_observer_velocity_cutoff_rad_s: float = param(
        200.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
        doc="g of the functional observer's velocity configuration (velocity_source = "
            "'functional_observer')",
        source="assumption: equal to the pseudo-derivative's 200 rad/s (thesis §3.1.3)")
    functional_observer_disturbance_cutoff_rad_s: float = param(
        1000.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
        doc="g of the functional observer's disturbance configuration (disturbance_source = "
            "'functional_observer')",
        source="assumption: equal to the DOB's 1000 rad/s (thesis §3.1.3)")


def pack_device(est: EstimatorParams, max_force_n: float, encoder_resolution_m: float,
                period_s: float) -> np.ndarray:
    """Kernel coefficients of one device, shape ``(N_PARAMS,)``."""
    p = np.zeros(N_PARAMS)
    pole, gain = pseudo_derivative_coefficients(est.velocity_cutoff_rad_s, period_s,
                                                est.velocity_discretisation)
    p[P_PERIOD] = period_s
    p[P_KN] = est.nominal_force_constant_n_per_a
    p[P_MN] = est.nominal_mass_kg
    p[P_VEL_POLE], p[P_VEL_GAIN] = pole, gain
    p[P_EXACT_VELOCITY] = 1.0 if est.velocity_source == "exact" else 0.0
    p[P_DOB_POLE] = lowpass_pole(est.dob_cutoff_rad_s, period_s)
    p[P_RFOB_POLE] = lowpass_pole(est.rfob_cutoff_rad_s, period_s)
    p[P_KNOWN_VISCOUS] = est.known_viscous_n_s_per_m
    p[P_KNOWN_COULOMB] = est.known_coulomb_n
    p[P_COULOMB_VEL] = est.coulomb_velocity_m_s
    p[P_KNOWN_GRAVITY] = est.known_gravity_n
    p[P_MAX_CURRENT] = max_force_n / est.nominal_force_constant_n_per_a
    p[P_RESOLUTION] = encoder_resolution_m
    p[P_FOBS_VELOCITY] = 1.0 if est.velocity_source == "functional_observer" else 0.0
    p[P_FOBS_DISTURBANCE] = 1.0 if est.disturbance_source == "functional_observer" else 0.0
    kn, mn = est.nominal_force_constant_n_per_a, est.nominal_mass_kg
    p[P_FO_V0:P_FO_V0 + fo.N_COEFFS] = fo.pack_functional_observer(
        "velocity", est.functional_observer_velocity_cutoff_rad_s, kn, mn, period_s)
    p[P_FO_D0:P_FO_D0 + fo.N_COEFFS] = fo.pack_functional_observer(
        "disturbance", est.functional_observer_disturbance_cutoff_rad_s, kn, mn, period_s)
    return p


def _initial_one(p: np.ndarray, x0: float, s: np.ndarray) -> None:
    """:func:`initial_device_state` of one column ``p`` into ``s``: the same IEEE operations."""
    res = float(p[P_RESOLUTION])
    x_prev = res * float(math.floor(x0 / res + 0.5)) if res > 0 else x0
    s[S_X_PREV] = x_prev
    for c0, y1, y2 in ((P_FO_V0, S_FO_V_Y1, S_FO_V_Y2), (P_FO_D0, S_FO_D_Y1, S_FO_D_Y2)):
        first = float(p[c0 + fo.C_F1_X]) * x_prev
        s[y1] = first
        s[y2] = float(p[c0 + fo.C_F2_X]) * x_prev + first


def initial_device_state(P: np.ndarray, initial_position_m: np.ndarray) -> np.ndarray:
    """Device state at rest at the given positions, shape ``(N_STATE, B)``; ``P`` is ``(N_PARAMS, B)``."""
    batch = P.shape[1]
    S = np.zeros((N_STATE, batch))
    if batch == 1:  # a single run: the same operations on floats (a tenth of the NumPy calls' time)
        _initial_one(P[:, 0], float(np.asarray(initial_position_m, dtype=float).reshape(-1)[0]),
                     S[:, 0])
        return S
    res = P[P_RESOLUTION]
    x0 = np.asarray(initial_position_m, dtype=float) * np.ones(batch)
    S[S_X_PREV] = np.where(res > 0, res * np.floor(x0 / np.where(res > 0, res, 1.0) + 0.5), x0)
    # the functional observer's filters at rest at the encoder reading (no start-up transient)
    for c0, y1, y2 in ((P_FO_V0, S_FO_V_Y1, S_FO_V_Y2), (P_FO_D0, S_FO_D_Y1, S_FO_D_Y2)):
        S[y1] = P[c0 + fo.C_F1_X] * S[S_X_PREV]
        S[y2] = P[c0 + fo.C_F2_X] * S[S_X_PREV] + S[y1]
    return S


@njit(inline="always", cache=True)
def device_sense(P, p0, S, s0, b, x_true, v_true):
    """Sense and estimate at the start of a sample.

    Parameters
    ----------
    P, S : ndarray, shape (n_params, B), (n_state, B)
        Parameter and state arrays holding this device at rows ``p0``, ``s0``
        onwards; column ``b`` is read and updated.
    p0, s0 : int
        First row of the device's parameters and state.
    b : int
        Batch element.
    x_true, v_true : float
        True position (m) and velocity (m/s); the velocity is used only when
        ``velocity_source = 'exact'``.

    Returns
    -------
    x_enc, v, d_hat, f_hat : float
        Encoder position (m), velocity used (m/s), disturbance estimate compensated
        (N; the DOB's, or the functional observer's) and RFOB reaction force estimate (N).

    Notes
    -----
    :func:`device_functional_observer` then :func:`device_sense_estimates`. A
    batched loop may run the first only when some element selects the
    functional observer (its outputs are otherwise unused), with identical
    results.
    """
    device_functional_observer(P, p0, S, s0, b, x_true)
    return device_sense_estimates(P, p0, S, s0, b, x_true, v_true)


@njit(inline="always", cache=True)
def device_functional_observer(P, p0, S, s0, b, x_true):
    """The functional observer's velocity and disturbance configurations (thesis §2.4).

    From the encoder reading ``x[k] = Q(x)``, ``x[k-1]`` and ``i[k-1]``; stores
    the two outputs in rows ``S_FO_V``, ``S_FO_D`` for
    :func:`device_sense_estimates`, which must run after it in the same sample.
    """
    x_enc = quantise(x_true, P[p0 + P_RESOLUTION, b])
    x_prev = S[s0 + S_X_PREV, b]
    i_prev = S[s0 + S_I_PREV, b]
    v_fo, v_y1, v_y2 = fo.functional_observer_update(
        P[p0 + P_FO_V0 + fo.C_POLE, b], P[p0 + P_FO_V0 + fo.C_GAIN, b],
        P[p0 + P_FO_V0 + fo.C_F1_I, b], P[p0 + P_FO_V0 + fo.C_F1_X, b],
        P[p0 + P_FO_V0 + fo.C_F2_I, b], P[p0 + P_FO_V0 + fo.C_F2_X, b],
        P[p0 + P_FO_V0 + fo.C_OUT_I, b], P[p0 + P_FO_V0 + fo.C_OUT_X, b],
        S[s0 + S_FO_V_Y1, b], S[s0 + S_FO_V_Y2, b], x_enc, x_prev, i_prev)
    d_fo, d_y1, d_y2 = fo.functional_observer_update(
        P[p0 + P_FO_D0 + fo.C_POLE, b], P[p0 + P_FO_D0 + fo.C_GAIN, b],
        P[p0 + P_FO_D0 + fo.C_F1_I, b], P[p0 + P_FO_D0 + fo.C_F1_X, b],
        P[p0 + P_FO_D0 + fo.C_F2_I, b], P[p0 + P_FO_D0 + fo.C_F2_X, b],
        P[p0 + P_FO_D0 + fo.C_OUT_I, b], P[p0 + P_FO_D0 + fo.C_OUT_X, b],
        S[s0 + S_FO_D_Y1, b], S[s0 + S_FO_D_Y2, b], x_enc, x_prev, i_prev)
    S[s0 + S_FO_V_Y1, b] = v_y1
    S[s0 + S_FO_V_Y2, b] = v_y2
    S[s0 + S_FO_D_Y1, b] = d_y1
    S[s0 + S_FO_D_Y2, b] = d_y2
    S[s0 + S_FO_V, b] = v_fo
    S[s0 + S_FO_D, b] = d_fo


@njit(inline="always", cache=True)
def uses_functional_observer(P, p0, b):
    """Whether element ``b`` of this device selects the functional observer for anything."""
    return (P[p0 + P_FOBS_VELOCITY, b] > 0.5) | (P[p0 + P_FOBS_DISTURBANCE, b] > 0.5)


@njit(inline="always", cache=True)
def device_sense_estimates(P, p0, S, s0, b, x_true, v_true):
    """Encoder, pseudo-derivative, DOB and RFOB, and the choice of velocity and disturbance.

    Order: ``x[k] = Q(x)``; ``v[k]`` = pseudo-derivative, exact, or the functional
    observer's (``velocity_source``; rows written by :func:`device_functional_observer`
    this sample); ``d_dob[k]`` from ``i[k-1]`` and ``v[k] - v[k-1]`` (DOB);
    ``d_hat[k]`` = DOB or functional observer (``disturbance_source``);
    ``f_hat[k]`` as the DOB with the known friction and gravity removed (RFOB).
    Returns ``x_enc, v, d_hat, f_hat`` as :func:`device_sense`.
    """
    x_enc = quantise(x_true, P[p0 + P_RESOLUTION, b])
    x_prev = S[s0 + S_X_PREV, b]
    i_prev = S[s0 + S_I_PREV, b]
    v_pd = pseudo_derivative_step(P[p0 + P_VEL_POLE, b], P[p0 + P_VEL_GAIN, b], S[s0 + S_V_PD, b],
                                  x_enc, x_prev)
    exact = P[p0 + P_EXACT_VELOCITY, b]
    v_est = S[s0 + S_FO_V, b] if P[p0 + P_FOBS_VELOCITY, b] > 0.5 else v_pd
    v = v_true if exact > 0.5 else v_est
    kn = P[p0 + P_KN, b]
    mn = P[p0 + P_MN, b]
    period = P[p0 + P_PERIOD, b]
    v_prev = S[s0 + S_V_PREV, b]
    d_dob = dob_update(P[p0 + P_DOB_POLE, b], kn, mn, period, S[s0 + S_D_DOB, b], i_prev, v, v_prev)
    d_hat = S[s0 + S_FO_D, b] if P[p0 + P_FOBS_DISTURBANCE, b] > 0.5 else d_dob
    known = known_friction(P[p0 + P_KNOWN_VISCOUS, b], P[p0 + P_KNOWN_COULOMB, b],
                           P[p0 + P_COULOMB_VEL, b], v)
    f_hat = rfob_update(P[p0 + P_RFOB_POLE, b], kn, mn, period, S[s0 + S_F_HAT, b], i_prev, v, v_prev,
                        known + P[p0 + P_KNOWN_GRAVITY, b])
    S[s0 + S_X_PREV, b] = x_enc
    S[s0 + S_V_PD, b] = v_pd
    S[s0 + S_V_PREV, b] = v
    S[s0 + S_D_HAT, b] = d_hat
    S[s0 + S_F_HAT, b] = f_hat
    S[s0 + S_D_DOB, b] = d_dob
    return x_enc, v, d_hat, f_hat


@njit(inline="always", cache=True)
def device_actuate(P, p0, S, s0, b, acceleration_ref):
    """Turn an acceleration reference into the current to apply (DOB compensation, saturation).

    The saturated current is stored as ``i[k]`` for the next observer update.
    Returns the current, A.
    """
    current = acceleration_to_current(acceleration_ref, S[s0 + S_D_HAT, b], P[p0 + P_MN, b],
                                      P[p0 + P_KN, b], P[p0 + P_MAX_CURRENT, b])
    S[s0 + S_I_PREV, b] = current
    return current


class Device:
    """One device's estimators and drive, stepped one sample at a time (real-time use).

    Parameters
    ----------
    estimators : EstimatorParams
    max_force_n, encoder_resolution_m, period_s : float
    initial_position_m : float

    Examples
    --------
    >>> dev = Device(EstimatorParams(), 12.0, 1e-6, 1e-3)
    >>> x_enc, v, d_hat, f_hat = dev.sense(0.0, 0.0)
    >>> current = dev.actuate(0.0)
    """

    def __init__(self, estimators: EstimatorParams, max_force_n: float,
                 encoder_resolution_m: float, period_s: float,
                 initial_position_m: float = 0.0) -> None:
        self.params = pack_device(estimators, max_force_n, encoder_resolution_m, period_s)[:, None]
        self.state = initial_device_state(self.params, np.array([initial_position_m]))

    def sense(self, x_true: float, v_true: float = float("nan")):
        """Encoder position, velocity, DOB and RFOB estimates at this sample (see device_sense)."""
        return device_sense(self.params, 0, self.state, 0, 0, x_true, v_true)

    def actuate(self, acceleration_ref: float) -> float:
        """Current to apply for an acceleration reference (see device_actuate)."""
        return device_actuate(self.params, 0, self.state, 0, 0, acceleration_ref)


@njit(inline="always", cache=True)
def device_known_friction(P, p0, b, v):
    """The device's identified friction ``B v + F_c sat(v/v_c)`` at velocity ``v`` (the 4ch's ``B_n``)."""
    return known_friction(P[p0 + P_KNOWN_VISCOUS, b], P[p0 + P_KNOWN_COULOMB, b],
                          P[p0 + P_COULOMB_VEL, b], v)


@njit(inline="always", cache=True)
def device_force_actuate(P, p0, S, s0, b, dob, f_cmd, f_react):
    """Force command -> current: ``sat((f + dob (d_hat - f_react)) / K_n)``, stored as ``i[k]``.

    The teleop schemes' actuation: with ``dob`` = 1 the disturbance estimate is
    compensated and the external force ``f_react`` (as measured) re-injected.
    """
    i_max = P[p0 + P_MAX_CURRENT, b]
    comp = dob * (S[s0 + S_D_HAT, b] - f_react)
    S[s0 + S_I_PREV, b] = clip((f_cmd + comp) / P[p0 + P_KN, b], -i_max, i_max)
