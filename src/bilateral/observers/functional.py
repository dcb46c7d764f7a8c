"""Functional observer of velocity, acceleration and disturbance (thesis §2.4, Fig 2.15, Table 2.3).

The plant seen by the observer is the nominal one, ``M_n s^2 X = K_n I - T_dis``
(eqs 39-41). The observer estimates ``Z = H_i X`` from the current and the
encoder position only,

    Z_hat = H_2(s) X + H_1(s) I                                              (eq 44)

and with ``H_1 = K_n H_d``, ``H_2 = H_i - M_n s^2 H_d`` (eq 46) the estimate is

    Z_hat = H_i X + H_d T_dis                                        (eq 45, E9 sign)

so its error depends on the disturbance only, never on the current. With
``H_i = alpha s^2 + beta s`` and ``H_d = g^2 s (gamma s + delta) / (M_n (s+g)^2)``
(eq 47), eqs 51-52 give (eq 53, corrected: E10)

    H_1 = K_n [alpha s^2 + (beta + 2 g alpha) s] / (M_n (s+g)^2)
    H_2 = g s [(g alpha + 2 beta) s + g beta] / (s+g)^2

realised with two first-order low-passes ``Q = g/(s+g)`` (Fig 2.15):

    H_1 = sigma_0 (sigma_3 + sigma_2 Q + sigma_1 Q^2),
    H_2 = mu_0 (mu_3 + mu_2 Q + mu_1 Q^2)                                 (eqs 54-55)

with the gains of Table 2.3 (:func:`table_2_3`). The three configurations
(estimate; error = estimate - truth):

* velocity, ``Z = s X``: ``v + s/(M_n (s+g)^2) T_dis``; error ``s/(M_n (s+g)^2) T_dis``;
* acceleration, ``Z = s^2 X``: ``(K_n I - Q^2 T_dis)/M_n``; error ``(1 - Q^2) T_dis/M_n``;
* disturbance, ``Z = K_n I - M_n s^2 X`` (E11): ``Q^2 T_dis``; error ``(Q^2 - 1) T_dis``.

Discretisation (chosen so that the sampled observer keeps the defining property
exactly, an error independent of the current on the sampled nominal plant, and
matches the continuous ``H_1``, ``H_2`` within 2 % up to a tenth of the Nyquist
frequency; see Notes of :func:`functional_observer_update`): both low-passes
are Tustin, ``y[k] = p y[k-1] + c (u[k] + u[k-1])``, ``p = (2-gT)/(2+gT)``,
``c = gT/(2+gT)``, for the position part of their input; the current part of
their input is the held current, whose exact integral over the last sample is
``T i[k-1]``, so it enters as ``2 c i[k-1]`` instead of the trapezoid. The
matched-pole (ZOH) low-pass is *not* used: it gives a velocity gain error of
about 10 % at ``g = 200 rad/s`` (``tests/test_functional_observer.py`` shows it
failing the frequency-response test that the Tustin form passes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..layout import declare
from ..parameters import Params, param

CONFIGURATIONS = ("velocity", "acceleration", "disturbance")

# coefficient layout of one configuration (pack_functional_observer)
COEFFS = declare("functional observer", "pole", "gain", "f1_i", "f1_x", "f2_i", "f2_x", "out_i", "out_x")
C_POLE, C_GAIN, C_F1_I, C_F1_X, C_F2_I, C_F2_X, C_OUT_I, C_OUT_X = COEFFS.offsets
N_COEFFS = COEFFS.size


@dataclass(frozen=True)
class FunctionalObserverParams(Params):
    """Cut-offs of the functional observer, one per configuration of Table 2.3."""

    velocity_cutoff_rad_s: float = param(
        200.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
        doc="g of the velocity configuration",
        source="assumption: equal to the classical velocity filter (thesis §3.1.3: 200 rad/s), "
               "a like-for-like comparison")
    acceleration_cutoff_rad_s: float = param(
        200.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
        doc="g of the acceleration configuration",
        source="assumption: equal to the double-filtered differentiator it is compared with")
    disturbance_cutoff_rad_s: float = param(
        1000.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
        doc="g of the disturbance configuration",
        source="assumption: equal to the classical DOB (thesis §3.1.3: 1000 rad/s), as the "
               "thesis compares them in §2.4.3")

    def cutoff(self, configuration: str) -> float:
        """The cut-off ``g`` of one configuration, rad/s."""
        _check_configuration(configuration)
        return getattr(self, f"{configuration}_cutoff_rad_s")


def _check_configuration(configuration: str) -> None:
    if configuration not in CONFIGURATIONS:
        raise ConfigError("configuration", f"{configuration!r} is not known",
                          "one of " + ", ".join(CONFIGURATIONS))


def table_2_3(configuration: str, cutoff_rad_s: float, nominal_force_constant: float,
              nominal_mass: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Gains ``(sigma_0..sigma_3), (mu_0..mu_3)`` of Table 2.3.

    Parameters
    ----------
    configuration : {"velocity", "acceleration", "disturbance"}
    cutoff_rad_s : float
        ``g``, rad/s.
    nominal_force_constant, nominal_mass : float
        ``K_n`` (N/A) and ``M_n`` (kg).

    Returns
    -------
    sigma, mu : tuple of 4 floats
        ``sigma_0`` carries ``K_n`` (E10: the corrected ``H_1`` of eq 53; eq 54
        prints it without ``K_n``).

    References
    ----------
    Thesis Table 2.3, eqs 53-55; errata E10, E11.
    """
    _check_configuration(configuration)
    g, kn, mn = cutoff_rad_s, nominal_force_constant, nominal_mass
    if configuration == "velocity":
        return (kn / (g * mn), -1.0, 1.0, 0.0), (g, 1.0, -3.0, 2.0)
    if configuration == "acceleration":
        return (kn / mn, -1.0, 0.0, 1.0), (g * g, 1.0, -2.0, 1.0)
    return (-kn, -1.0, 0.0, 0.0), (-mn * g * g, 1.0, -2.0, 1.0)


def tustin_lowpass_coefficients(cutoff_rad_s: float, period_s: float) -> tuple[float, float]:
    """``(p, c)`` of the Tustin low-pass ``y[k] = p y[k-1] + c (u[k] + u[k-1])``.

    ``p = (2 - gT)/(2 + gT)``, ``c = gT/(2 + gT)``; the DC gain ``2c/(1-p)`` is exactly 1.
    """
    gT = cutoff_rad_s * period_s
    return (2.0 - gT) / (2.0 + gT), gT / (2.0 + gT)


def pack_functional_observer(configuration: str, cutoff_rad_s: float, nominal_force_constant: float,
                             nominal_mass: float, period_s: float,
                             sigma: tuple[float, ...] | None = None) -> np.ndarray:
    """Kernel coefficients of one configuration, shape ``(N_COEFFS,)`` (layout ``C_*``).

    ``sigma`` overrides the current gains of Table 2.3 (used only to show that the
    printed ``H_1`` of eqs 53/54 fails, erratum E10).
    """
    table_sigma, mu = table_2_3(configuration, cutoff_rad_s, nominal_force_constant, nominal_mass)
    s = table_sigma if sigma is None else sigma
    p, c = tustin_lowpass_coefficients(cutoff_rad_s, period_s)
    out = np.zeros(N_COEFFS)
    out[C_POLE], out[C_GAIN] = p, c
    out[C_F1_I], out[C_F1_X] = s[0] * s[1], mu[0] * mu[1]
    out[C_F2_I], out[C_F2_X] = s[0] * s[2], mu[0] * mu[2]
    out[C_OUT_I], out[C_OUT_X] = s[0] * s[3], mu[0] * mu[3]
    return out


def initial_filter_state(coeffs: np.ndarray, position_m: float) -> tuple[float, float]:
    """Filter outputs ``(y1, y2)`` at rest at ``position_m`` with no current (no start-up transient)."""
    y1 = coeffs[C_F1_X] * position_m
    return y1, coeffs[C_F2_X] * position_m + y1


@njit(inline="always", cache=True)
def functional_observer_update(p, c, f1_i, f1_x, f2_i, f2_x, out_i, out_x,
                               y1_prev, y2_prev, x, x_prev, current_prev):
    """One sample of the functional observer (Fig 2.15) in one configuration.

    Parameters
    ----------
    p, c : float
        Tustin low-pass coefficients (:func:`tustin_lowpass_coefficients`).
    f1_i, f1_x, f2_i, f2_x, out_i, out_x : float
        Input weights of the first filter (``sigma_0 sigma_1``, ``mu_0 mu_1``), of the
        second (``sigma_0 sigma_2``, ``mu_0 mu_2``) and of the direct path
        (``sigma_0 sigma_3``, ``mu_0 mu_3``).
    y1_prev, y2_prev : float
        Filter outputs at ``k-1``.
    x, x_prev : float
        Encoder positions ``x[k]``, ``x[k-1]``, m.
    current_prev : float
        Current ``i[k-1]`` held during the last sample (after saturation), A.

    Returns
    -------
    z_hat, y1, y2 : float
        The estimate at ``k`` (m/s, m/s^2 or N) and the new filter outputs.

    Notes
    -----
    ::

        y1[k] = p y1[k-1] + c f1_x (x[k] + x[k-1])                 + 2 c f1_i i[k-1]
        y2[k] = p y2[k-1] + c (f2_x (x[k] + x[k-1]) + y1[k] + y1[k-1]) + 2 c f2_i i[k-1]
        z_hat[k] = out_x x[k] + out_i i[k-1] + y2[k]

    The position path is the Tustin map of ``H_2``. The current is held over
    the sample, so the trapezoid ``(u[k] + u[k-1]) T / 2`` of a Tustin filter is
    replaced by its exact integral ``T i[k-1]``. With ``s_t = (2/T)(z-1)/(z+1)``
    the sampled nominal plant is ``X = (2/(z+1)) (K_n I - T_dis) / (M_n s_t^2)``,
    and this observer gives ``Z_hat = H_i(s_t) X + (2/(z+1)) H_d(s_t) T_dis``
    exactly: the estimation error of the sampled observer is independent of the
    current (to rounding), as eq 45 requires of the continuous one. For a
    disturbance step ``d0`` held from sample ``k0`` the velocity error is
    ``(d0/M_n) 4T/(2+gT)^2 n p^(n-1)`` at ``k0+n``, the sampled form of
    ``(d0/M_n) t exp(-g t)``.

    References
    ----------
    Thesis §2.4.2, eqs 44-55, Fig 2.15, Table 2.3; errata E9, E10, E11.
    """
    y1 = p * y1_prev + c * f1_x * (x + x_prev) + 2.0 * c * f1_i * current_prev
    y2 = (p * y2_prev + c * (f2_x * (x + x_prev) + y1 + y1_prev)
          + 2.0 * c * f2_i * current_prev)
    return out_x * x + out_i * current_prev + y2, y1, y2


@njit(inline="always", cache=True)
def functional_observer_step(coeffs, y1_prev, y2_prev, x, x_prev, current_prev):
    """:func:`functional_observer_update` with the coefficients packed as ``C_*`` rows of ``coeffs``."""
    return functional_observer_update(coeffs[C_POLE], coeffs[C_GAIN], coeffs[C_F1_I], coeffs[C_F1_X],
                                      coeffs[C_F2_I], coeffs[C_F2_X], coeffs[C_OUT_I], coeffs[C_OUT_X],
                                      y1_prev, y2_prev, x, x_prev, current_prev)


def discrete_responses(coeffs: np.ndarray, omega_rad_s: np.ndarray,
                       period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Frequency responses ``(H2_d, H1_d)`` of the discrete observer at ``z = exp(j w T)``.

    ``H2_d`` maps the position samples to the estimate; ``H1_d`` maps the current
    samples ``i[k]`` (each held over ``[t_k, t_k+1)``) to the estimate.
    """
    z = np.exp(1j * np.asarray(omega_rad_s, dtype=float) * period_s)
    p, c = coeffs[C_POLE], coeffs[C_GAIN]
    q_x = c * (1 + 1 / z) / (1 - p / z)          # Tustin low-pass on the position part
    q_i = 2 * c / z / (1 - p / z)                 # same filter, held current integrated exactly
    h2 = coeffs[C_OUT_X] + q_x * (coeffs[C_F2_X] + q_x * coeffs[C_F1_X])
    h1 = coeffs[C_OUT_I] / z + q_i * coeffs[C_F2_I] + q_x * q_i * coeffs[C_F1_I]
    return h2, h1


def continuous_responses(configuration: str, cutoff_rad_s: float, nominal_force_constant: float,
                         nominal_mass: float, omega_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(H2(jw), H1(jw))`` of eqs 54-55 with the Table 2.3 gains."""
    sigma, mu = table_2_3(configuration, cutoff_rad_s, nominal_force_constant, nominal_mass)
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    q = cutoff_rad_s / (s + cutoff_rad_s)
    h1 = sigma[0] * (sigma[3] + sigma[2] * q + sigma[1] * q * q)
    h2 = mu[0] * (mu[3] + mu[2] * q + mu[1] * q * q)
    return h2, h1


def printed_sigma(configuration: str, cutoff_rad_s: float, nominal_force_constant: float,
                  nominal_mass: float) -> tuple[float, ...]:
    """Current gains of ``H_1`` *as printed* in eq 54 (no ``K_n``), for the E10 test only.

    Eq 53 prints ``K_n`` on the ``alpha s^2`` term only; for the velocity
    configuration (``alpha = 0``) it is the same as eq 54. Eq 54 without ``K_n``
    is ``sigma_0 / K_n``.
    """
    sigma, _ = table_2_3(configuration, cutoff_rad_s, nominal_force_constant, nominal_mass)
    return (sigma[0] / nominal_force_constant, *sigma[1:])


def held_current_response(configuration: str, cutoff_rad_s: float, nominal_force_constant: float,
                          nominal_mass: float, omega_rad_s: np.ndarray, period_s: float) -> np.ndarray:
    """The continuous ``H_1`` driven by the held current and sampled just before each sample instant.

    This is the reference for the current path of the discrete observer: ``H_1``
    applied to the staircase current ``i(t) = i[k]`` on ``[t_k, t_k+1)`` and read at
    ``t_k^-`` (the observer at sample ``k`` knows ``i[k-1]``, not ``i[k]``). Its
    strictly proper part is discretised exactly (zero-order hold, matrix
    exponential); the direct term ``sigma_0 sigma_3`` reads ``i[k-1]``.
    """
    from scipy.linalg import expm

    sigma, _ = table_2_3(configuration, cutoff_rad_s, nominal_force_constant, nominal_mass)
    g = cutoff_rad_s
    # q1 = Q u, q2 = Q q1: x' = A x + B u, output sigma_0 (sigma_2 q1 + sigma_1 q2)
    a = np.array([[-g, 0.0], [g, -g]])
    bu = np.array([g, 0.0])
    c_out = sigma[0] * np.array([sigma[2], sigma[1]])
    block = np.zeros((3, 3))
    block[:2, :2] = a * period_s
    block[:2, 2] = bu * period_s
    e = expm(block)
    ad, bd = e[:2, :2], e[:2, 2]
    z = np.exp(1j * np.asarray(omega_rad_s, dtype=float) * period_s)
    out = np.empty(z.shape, dtype=complex)
    for n, zn in enumerate(np.ravel(z)):
        out.flat[n] = c_out @ np.linalg.solve(zn * np.eye(2) - ad, bd)
    return out + sigma[0] * sigma[3] / z
