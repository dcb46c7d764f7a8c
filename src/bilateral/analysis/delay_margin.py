"""Exact stability tests of a retarded quasi-polynomial ``p0(s) + p1(s) e^(-s tau)``.

With ``deg p1 < deg p0``:

* stable for every delay (delay-independent) iff ``p0`` is Hurwitz and
  ``|p1(jw)| < |p0(jw)|`` for all ``w >= 0``;
* otherwise, if stable at ``tau = 0``, the delay margin is the smallest
  ``tau = ((-arg(-p0(jw)/p1(jw))) mod 2 pi) / w`` over the frequencies where
  ``|p0(jw)| = |p1(jw)|`` (the real roots of a polynomial in ``w``).

One polynomial at a time (:func:`delay_margin`, used by the verdicts of
:mod:`bilateral.analysis.stability`) or many at once
(:func:`batched_delay_margins`, used by the stability map).
"""

from __future__ import annotations

import math

import numpy as np

# numerical tolerances: roots of |p0|^2 - |p1|^2 within this of the real axis are real
_REAL_ROOT_TOL = 1e-7


# -- polynomials --------------------------------------------------------------------
def polyval_jw(coeffs: np.ndarray, w) -> np.ndarray:
    """``p(jw)`` for coefficients highest power first."""
    return np.polyval(np.asarray(coeffs, dtype=float), 1j * np.asarray(w, dtype=float))


def is_hurwitz_poly(coeffs: np.ndarray) -> tuple[bool, float]:
    """Whether all roots have negative real part, and the largest real part."""
    roots = np.roots(np.asarray(coeffs, dtype=float))
    top = float(roots.real.max()) if roots.size else -math.inf
    return top < 0.0, top


def is_hurwitz(matrix: np.ndarray) -> tuple[bool, float]:
    """Whether all eigenvalues have negative real part, and the largest real part."""
    top = float(np.linalg.eigvals(np.asarray(matrix, dtype=float)).real.max())
    return top < 0.0, top


def _magnitude_difference(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Coefficients (in ``w``, highest first) of ``|p0(jw)|^2 - |p1(jw)|^2``."""
    def squared(p):
        n = len(p) - 1
        # p(jw) = sum c_k (jw)^(n-k): split into real and imaginary polynomials in w
        re = np.zeros(n + 1)
        im = np.zeros(n + 1)
        for k, c in enumerate(p):
            power = n - k
            unit = 1j ** power
            (re if power % 2 == 0 else im)[k] = c * (unit.real if power % 2 == 0 else unit.imag)
        return np.polyadd(np.polymul(re, re), np.polymul(im, im))

    return np.polysub(squared(np.asarray(p0, float)), squared(np.asarray(p1, float)))


def crossing_frequencies(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Frequencies ``w > 0`` (rad/s) where ``|p0(jw)| = |p1(jw)|``, ascending."""
    diff = np.trim_zeros(_magnitude_difference(p0, p1), "f")
    if diff.size <= 1:
        return np.empty(0)
    roots = np.roots(diff)
    scale = np.maximum(1.0, np.abs(roots))
    real = roots[np.abs(roots.imag) <= _REAL_ROOT_TOL * scale].real
    return np.sort(real[real > 0])


def delay_margin(p0: np.ndarray, p1: np.ndarray) -> float:
    """Smallest delay at which ``p0 + p1 e^(-s tau)`` gains a root on the imaginary axis (s).

    ``inf`` if there is none (no crossing frequency) and ``0`` if the loop is
    already unstable without delay (``p0 + p1`` not Hurwitz).
    """
    stable0, _ = is_hurwitz_poly(np.polyadd(p0, p1))
    if not stable0:
        return 0.0
    ws = crossing_frequencies(p0, p1)
    best = math.inf
    for w in ws:
        ratio = -polyval_jw(p0, w) / polyval_jw(p1, w)
        tau = ((-np.angle(ratio)) % (2 * np.pi)) / w
        best = min(best, float(tau))
    return best


def sup_ratio(p0: np.ndarray, p1: np.ndarray, w_max: float | None = None,
              n: int = 20001) -> tuple[float, float]:
    """``max_w |p1(jw)/p0(jw)|`` on a log grid and where it is attained (for reporting)."""
    roots = np.abs(np.roots(p0))
    top = max(10.0, 100.0 * float(roots.max())) if w_max is None else w_max
    w = np.concatenate([[0.0], np.logspace(-3, math.log10(top), n)])
    r = np.abs(polyval_jw(p1, w) / polyval_jw(p0, w))
    i = int(np.argmax(r))
    return float(r[i]), float(w[i])


# -- many quasi-polynomials at once (the stability map) ------------------------------------------
def _batched_polyval(coeffs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Horner on the last axis: ``coeffs`` (N, n+1) highest first, ``s`` (N, m) -> (N, m)."""
    out = np.zeros(s.shape, dtype=complex)
    for j in range(coeffs.shape[1]):
        out = out * s + coeffs[:, j:j + 1]
    return out


def _batched_conv(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros((a.shape[0], a.shape[1] + b.shape[1] - 1))
    for j in range(a.shape[1]):
        out[:, j:j + b.shape[1]] += a[:, j:j + 1] * b
    return out


def _batched_roots(coeffs: np.ndarray) -> np.ndarray:
    """Roots of polynomials with a non-zero leading coefficient, (N, n+1) -> (N, n), via companions."""
    n = coeffs.shape[1] - 1
    monic = coeffs[:, 1:] / coeffs[:, :1]
    comp = np.zeros((coeffs.shape[0], n, n))
    comp[:, 0, :] = -monic
    comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    return np.linalg.eigvals(comp)


def _magnitude_difference_in_w2(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """``|p0(jw)|^2 - |p1(jw)|^2`` as a polynomial in ``x = w^2`` (highest first), batched."""
    def mirror(p):  # coefficients of p(-s)
        n = p.shape[1] - 1
        sign = np.array([(-1.0) ** (n - k) for k in range(n + 1)])
        return p * sign

    n0 = p0.shape[1]
    p1 = np.concatenate([np.zeros((p1.shape[0], n0 - p1.shape[1])), p1], axis=1)
    q = _batched_conv(p0, mirror(p0)) - _batched_conv(p1, mirror(p1))   # even in s, degree 2n
    deg = q.shape[1] - 1
    powers = deg - np.arange(deg + 1)                 # power of s of each column
    even = powers % 2 == 0
    # q(jw) = sum q_2i (-1)^i w^2i
    return q[:, even] * ((-1.0) ** (powers[even] // 2))


def batched_delay_margins(p0: np.ndarray, p1: np.ndarray) -> dict[str, np.ndarray]:
    """Delay margins of many quasi-polynomials ``p0 + p1 e^(-s tau)`` at once.

    Parameters
    ----------
    p0, p1 : ndarray, shape (N, n0), (N, n1)
        Coefficients, highest power first; ``p0`` has a non-zero leading coefficient.

    Returns
    -------
    dict
        ``margin_s`` (N,) (``inf``: delay-independent or no crossing, ``0``: unstable
        without delay), ``delay_independent`` (N,) bool, ``stable_at_zero`` (N,) bool.
    """
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    n0 = p0.shape[1]
    p1_full = np.concatenate([np.zeros((p1.shape[0], n0 - p1.shape[1])), p1], axis=1)
    stable0 = (_batched_roots(p0 + p1_full).real < 0).all(axis=1)
    p0_hurwitz = (_batched_roots(p0).real < 0).all(axis=1)
    x = _batched_roots(_magnitude_difference_in_w2(p0, p1))
    real = (np.abs(x.imag) <= _REAL_ROOT_TOL * np.maximum(1.0, np.abs(x))) & (x.real > 0)
    w = np.sqrt(np.where(real, x.real, 1.0))
    s = 1j * w
    ratio = -_batched_polyval(p0, s) / _batched_polyval(p1_full, s)
    tau = np.where(real, ((-np.angle(ratio)) % (2 * np.pi)) / w, np.inf)
    margin = tau.min(axis=1)
    zero_ok = np.abs(p1_full[:, -1]) < np.abs(p0[:, -1])
    independent = p0_hurwitz & ~real.any(axis=1) & zero_ok
    margin = np.where(stable0, margin, 0.0)
    margin = np.where(independent, np.inf, margin)
    return {"margin_s": margin, "delay_independent": independent, "stable_at_zero": stable0}
