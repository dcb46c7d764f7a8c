"""The classical estimators the functional observer is compared with (thesis §2.4.3).

* velocity: the first-order filtered derivative ``s g/(s+g)`` (the thesis's
  "classical observer"), :func:`bilateral.filters.pseudo_derivative_step`;
* acceleration: the double-filtered second derivative ``(s g/(s+g))^2``, the same
  pseudo-derivative applied twice, and the *offline* second derivative of the
  logged encoder record over a window of 5 samples (:func:`offline_second_derivative`);
* disturbance: the classical DOB, :func:`bilateral.observers.dob.dob_update`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..parameters import Params, param


@dataclass(frozen=True)
class ComparisonParams(Params):
    """Settings of the comparison estimators that the bilateral devices do not have."""

    double_derivative_cutoff_rad_s: float = param(
        200.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
        doc="cut-off g of each of the two filtered derivatives",
        source="assumption: the velocity filter's 200 rad/s (thesis §3.1.3)")
    offline_window_samples: int = param(
        5, lo=3, hi=101, doc="window of the offline second derivative (odd)",
        source="thesis §2.4.3: 'a window size of 5 consecutive steps'")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.offline_window_samples % 2 == 0:
            from ..errors import ConfigError

            raise ConfigError("offline_window_samples",
                              f"{self.offline_window_samples} is even", "an odd number >= 3")


def offline_second_derivative(position_m: np.ndarray, period_s: float, window: int = 5) -> np.ndarray:
    """Second derivative of a logged position record by a centred least-squares quadratic.

    Parameters
    ----------
    position_m : ndarray, shape (B, T) or (T,)
        Encoder record, m.
    period_s : float
        Sample period, s.
    window : int
        Odd window length ``2h + 1``; the thesis uses 5.

    Returns
    -------
    ndarray, same shape
        m/s^2; NaN within ``h`` samples of either end.

    Notes
    -----
    A quadratic fitted by least squares to ``x[k-h..k+h]`` has second derivative
    ``sum_j w_j x[k+j] / T^2`` with ``w_j = (j^2 - m) / (sum_j j^4 - m sum_j j^2) * 2``,
    ``m = mean(j^2)`` (Savitzky-Golay); for ``h = 2``, ``w = (2, -1, -2, -1, 2)/7``.
    It is exact on quadratics and, being centred, has no lag; it needs the
    future samples, so it exists only offline, as in the thesis.
    """
    h = window // 2
    j = np.arange(-h, h + 1, dtype=float)
    m = np.mean(j * j)
    w = 2.0 * (j * j - m) / (np.sum(j**4) - m * np.sum(j * j))
    x = np.atleast_2d(np.asarray(position_m, dtype=float))
    out = np.full_like(x, np.nan)
    n = x.shape[1]
    if n > 2 * h:
        acc = np.zeros((x.shape[0], n - 2 * h))
        for q, wq in enumerate(w):
            acc += wq * x[:, q:n - 2 * h + q]
        out[:, h:n - h] = acc / period_s**2
    return out if np.ndim(position_m) > 1 else out[0]
