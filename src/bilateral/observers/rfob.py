"""Reaction force observer (thesis §2.1.3, eq 15 corrected: E3).

    f_hat = Q_gr [ K_n I - M_n s V - B V - F_c sgn(V) - G ]

i.e. the DOB with the *known* friction and gravity removed, so that what is left
is the external (reaction) force. Sign: ``f_hat`` is the force the environment
(or operator) exerts *against* the positive direction, so a slave pressing a wall
ahead of it reads ``f_hat > 0`` and a master pushed forward by the hand reads
``f_hat < 0``; ideal force tracking is ``f_hat_m + f_hat_s = 0`` (eq 2).
"""

from __future__ import annotations

from numba import njit

from .._kernels import clip


@njit(inline="always", cache=True)
def known_friction(viscous: float, coulomb: float, coulomb_velocity: float, velocity: float) -> float:
    """Identified friction model removed by the RFOB: ``B v + F_c sat(v / v_c)``.

    The boundary layer ``sat(v / v_c) = min(max(v / v_c, -1), 1)`` keeps the
    Coulomb term continuous through zero velocity, where the measured velocity is
    mostly quantisation noise (a piecewise-linear sat rather than tanh: it
    vectorises across the batch).
    """
    ratio = velocity / coulomb_velocity
    return viscous * velocity + coulomb * clip(ratio, -1.0, 1.0)


@njit(inline="always", cache=True)
def rfob_update(
    pole: float,
    nominal_force_constant: float,
    nominal_mass: float,
    period_s: float,
    force_prev: float,
    current_prev: float,
    velocity: float,
    velocity_prev: float,
    known_force: float,
) -> float:
    """One sample of the reaction force observer.

    Parameters
    ----------
    pole : float
        ``a = exp(-g_r T)`` of the RFOB low-pass.
    nominal_force_constant, nominal_mass, period_s : float
        ``K_n`` (N/A), ``M_n`` (kg), ``T`` (s).
    force_prev : float
        ``f_hat[k-1]``, N.
    current_prev : float
        Saturated current ``i[k-1]``, A.
    velocity, velocity_prev : float
        ``v[k]``, ``v[k-1]``, m/s.
    known_force : float
        Known friction plus gravity at ``v[k]`` (``B v + F_c sgn v + G``), N.

    Returns
    -------
    f_hat : float
        Reaction force estimate ``f_hat[k]``, N.

    References
    ----------
    Thesis eq 15 and Fig 2.2; errata E3 (eq 15 mixes time and Laplace forms).
    """
    d_raw = (
        nominal_force_constant * current_prev
        - nominal_mass * (velocity - velocity_prev) / period_s
        - known_force
    )
    return pole * force_prev + (1.0 - pole) * d_raw
