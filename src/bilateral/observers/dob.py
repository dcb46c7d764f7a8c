"""Disturbance observer and acceleration control (thesis §2.1.2, eqs 11-14).

The plant seen by the controller is ``M_n x'' = K_n i - tau_dis`` (eq 11) where,
with the actual plant ``M x'' = K i - f`` and ``dM = M - M_n``, ``dK = K - K_n``,

    tau_dis = dM x'' - dK i + f                               (eq 12, corrected: E1)

The DOB estimates it through the low-pass ``Q_g = g/(s+g)``:

    d_hat = Q_g (K_n I - M_n s V)

and the acceleration controller cancels it,
``i = (M_n a_ref + d_hat) / K_n``, so that ``M_n x'' = M_n a_ref - (tau_dis - d_hat)``
and the response integrates the estimation error with a *minus* sign (eq 14,
corrected: E2, ``v_res = v_ref - (1/M_n) ∫ delta_tau``).
"""

from __future__ import annotations

from numba import njit

from .._kernels import clip


@njit(inline="always", cache=True)
def dob_update(
    pole: float,
    nominal_force_constant: float,
    nominal_mass: float,
    period_s: float,
    d_prev: float,
    current_prev: float,
    velocity: float,
    velocity_prev: float,
) -> float:
    """One sample of the disturbance observer.

    Parameters
    ----------
    pole : float
        ``a = exp(-g T)`` of the observer low-pass (cut-off ``g``, rad/s).
    nominal_force_constant : float
        ``K_n``, N/A.
    nominal_mass : float
        ``M_n``, kg.
    period_s : float
        Sample period ``T``, s.
    d_prev : float
        Previous estimate ``d_hat[k-1]``, N.
    current_prev : float
        Current ``i[k-1]`` applied during the previous sample (after saturation), A.
    velocity, velocity_prev : float
        Velocity ``v[k]``, ``v[k-1]``, m/s.

    Returns
    -------
    d_hat : float
        ``d_hat[k]``, N.

    Notes
    -----
    ``d_raw = K_n i[k-1] - M_n (v[k] - v[k-1]) / T`` is the disturbance that
    explains the last sample exactly; it is low-passed by the exact ZOH map
    ``d_hat[k] = a d_hat[k-1] + (1 - a) d_raw``. With exact velocity and a
    step ``d0`` starting at sample ``k0``, ``d_hat[k0 + n] = d0 (1 - a**n)``.

    References
    ----------
    Thesis eqs 11-13, Fig 2.1; errata E1 (sign of ``dK i`` in eq 12).
    """
    d_raw = nominal_force_constant * current_prev - nominal_mass * (velocity - velocity_prev) / period_s
    return pole * d_prev + (1.0 - pole) * d_raw


@njit(inline="always", cache=True)
def acceleration_to_current(
    acceleration_ref: float,
    d_hat: float,
    nominal_mass: float,
    nominal_force_constant: float,
    max_current: float,
) -> float:
    """Acceleration control through the DOB: ``i = sat((M_n a_ref + d_hat) / K_n)``.

    The *saturated* current is returned; the caller stores it as ``i[k]`` so that
    the observers see what was really applied (otherwise saturation winds the
    DOB up).
    """
    current = (nominal_mass * acceleration_ref + d_hat) / nominal_force_constant
    return clip(current, -max_current, max_current)
