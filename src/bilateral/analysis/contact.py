"""The DOB residual in contact (thesis eq 69): why the slave lags in proportion to speed.

The DOB estimates ``τ̂ = Q_g τ_dis`` with ``Q_g = g/(s + g)``, so it leaves::

    δτ = τ_dis - τ̂ = (1 - Q_g) τ_dis = (s/g) Q_g τ_dis            (eq 69)

a filtered, scaled derivative of the disturbance. Against a spring environment
``τ_dis = K_e x_e`` and the residual is ``(K_e/g) Q_g x_e'``: for a steady
approach speed ``v`` it tends to ``K_e v / g``, proportional to the speed of
motion (Fig 3.6).

The discrete DOB of :func:`bilateral.observers.dob.dob_update` sees the
disturbance of the previous sample through the ZOH low-pass, so its residual is
``δτ[k] = τ[k] - τ̂[k]`` with ``τ̂[k] = a τ̂[k-1] + (1 - a) τ[k-1]``, ``a = exp(-gT)``
(:func:`dob_residual`); for a ramp ``τ = r t`` it settles at ``r (T/(1 - a))``,
which is ``r/g + r T/2 + O(T²)``: the continuous ``r/g`` plus half a sample.
"""

from __future__ import annotations

import numpy as np

from ..filters import lowpass_pole


def dob_residual_response(omega_rad_s: np.ndarray, cutoff_rad_s: float) -> np.ndarray:
    """Continuous ``δτ/τ_dis = (s/g) g/(s + g) = s/(s + g)`` at ``s = jω`` (eq 69)."""
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    return (s / cutoff_rad_s) * cutoff_rad_s / (s + cutoff_rad_s)


def dob_residual(disturbance_n: np.ndarray, cutoff_rad_s: float, period_s: float) -> np.ndarray:
    """Residual ``δτ[k] = τ[k] - τ̂[k]`` of the discrete DOB for a given disturbance history.

    Parameters
    ----------
    disturbance_n : ndarray, shape (..., T)
        Disturbance ``τ_dis`` at the samples (the last axis is time), N.
    cutoff_rad_s, period_s : float
        DOB cut-off ``g`` and sample period ``T``.

    Returns
    -------
    ndarray, same shape
        ``δτ``, N, assuming the DOB starts from ``τ̂ = 0`` and the disturbance
        was 0 before the first sample.

    Notes
    -----
    ``τ̂[k] = a τ̂[k-1] + (1 - a) τ[k-1]``: what ``dob_update`` computes on a
    plant whose one-sample balance is exact (see ``tests/test_observers.py``).
    """
    tau = np.asarray(disturbance_n, dtype=float)
    a = lowpass_pole(cutoff_rad_s, period_s)
    est = np.zeros_like(tau)
    prev_est = np.zeros(tau.shape[:-1])
    prev_tau = np.zeros(tau.shape[:-1])
    for k in range(tau.shape[-1]):
        prev_est = a * prev_est + (1.0 - a) * prev_tau
        est[..., k] = prev_est
        prev_tau = tau[..., k]
    return tau - est


def contact_residual_estimate(stiffness_n_per_m: float, approach_speed_m_s: np.ndarray,
                              cutoff_rad_s: float) -> np.ndarray:
    """Steady residual ``K_e v / g`` (N) of a DOB against a spring approached at speed ``v``."""
    return stiffness_n_per_m * np.asarray(approach_speed_m_s, dtype=float) / cutoff_rad_s
