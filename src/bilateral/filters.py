"""Discrete first-order filters used by the estimators, with their discretisations.

Two filters appear throughout the thesis:

* the low-pass ``Q_g(s) = g / (s + g)`` inside the DOB and RFOB, discretised by
  the exact zero-order-hold map ``y[k] = a y[k-1] + (1 - a) u[k]``, ``a = exp(-gT)``.
  It is chosen on purpose: its step response is exactly ``1 - a**n`` (no
  deadbeat collapse at ``gT = 1`` as forward Euler would give);
* the pseudo-derivative ``s g / (s + g)`` that turns encoder positions into a
  velocity, discretised by Tustin (default) or backward Euler.

The scalar kernels are ``numba`` functions inlined into the sample loop; they are
also callable from plain Python (the real-time loop calls the very same code).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .errors import ConfigError

PSEUDO_DERIVATIVE_METHODS = ("tustin", "backward_euler")


def lowpass_pole(cutoff_rad_s: float, period_s: float) -> float:
    """Pole ``a = exp(-g T)`` of the exact ZOH discretisation of ``g/(s+g)``."""
    return math.exp(-cutoff_rad_s * period_s)


def pseudo_derivative_coefficients(
    cutoff_rad_s: float, period_s: float, method: str = "tustin"
) -> tuple[float, float]:
    """Coefficients ``(p, c)`` of ``v[k] = p v[k-1] + c (x[k] - x[k-1])``.

    Parameters
    ----------
    cutoff_rad_s : float
        Cut-off ``g`` of ``s g / (s + g)``, rad/s.
    period_s : float
        Sample period ``T``, s.
    method : {"tustin", "backward_euler"}
        Tustin: ``p = (2 - gT)/(2 + gT)``, ``c = 2g/(2 + gT)``; exact on the
        frequency axis warped by ``w_c = (2/T) tan(w T / 2)``.
        Backward Euler: ``p = 1/(1 + gT)``, ``c = g/(1 + gT)``; never rings
        (``p > 0`` for any ``gT``) but lags more.

    Returns
    -------
    p, c : float
    """
    gT = cutoff_rad_s * period_s
    if method == "tustin":
        return (2.0 - gT) / (2.0 + gT), 2.0 * cutoff_rad_s / (2.0 + gT)
    if method == "backward_euler":
        return 1.0 / (1.0 + gT), cutoff_rad_s / (1.0 + gT)
    raise ConfigError("velocity_discretisation", f"{method!r} is not known",
                      ", ".join(PSEUDO_DERIVATIVE_METHODS))


def pseudo_derivative_response(
    omega_rad_s: np.ndarray, cutoff_rad_s: float, period_s: float, method: str = "tustin"
) -> np.ndarray:
    """Frequency response of the *discrete* pseudo-derivative at ``z = exp(j w T)``."""
    p, c = pseudo_derivative_coefficients(cutoff_rad_s, period_s, method)
    z = np.exp(1j * np.asarray(omega_rad_s) * period_s)
    return c * (1 - 1 / z) / (1 - p / z)


def pseudo_derivative_continuous(omega_rad_s: np.ndarray, cutoff_rad_s: float) -> np.ndarray:
    """Frequency response of the continuous ``s g / (s + g)`` at ``s = j w``."""
    s = 1j * np.asarray(omega_rad_s)
    return s * cutoff_rad_s / (s + cutoff_rad_s)


@njit(inline="always", cache=True)
def lowpass_step(pole: float, y_prev: float, u: float) -> float:
    """One step of the exact ZOH low-pass: ``y[k] = a y[k-1] + (1 - a) u[k]``."""
    return pole * y_prev + (1.0 - pole) * u


@njit(inline="always", cache=True)
def pseudo_derivative_step(p: float, c: float, v_prev: float, x: float, x_prev: float) -> float:
    """One step of the discrete pseudo-derivative ``v[k] = p v[k-1] + c (x[k] - x[k-1])``."""
    return p * v_prev + c * (x - x_prev)
