"""Time profiles given as breakpoints: piecewise-constant steps or piecewise-linear ramps.

Used for the current, velocity-reference and external-force inputs of the
functional-observer world (thesis §2.4.3). A profile is the pair
``(times_s, values)`` with strictly increasing times starting at 0 and an
interpolation, ``"step"`` (each value holds until the next time) or
``"linear"`` (straight lines between the points). Before the first and after the
last point the end values hold.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError

INTERPOLATIONS = ("step", "linear")


def check_profile(key_t: str, times_s: tuple, values_name: str, values: tuple) -> None:
    """Raise :class:`ConfigError` unless ``times_s`` and ``values`` form a profile.

    ``key_t`` and ``values_name`` are the names of the fields holding the times
    and the values (``"current_times_s"``, ``"current_values_a"``).
    """
    if len(times_s) == 0:
        raise ConfigError(key_t, "is empty", "at least one time, the first 0")
    if len(times_s) != len(values):
        raise ConfigError(values_name, f"has {len(values)} values for {len(times_s)} times",
                          f"{len(times_s)} values, one per time in {key_t}")
    if times_s[0] != 0.0:
        raise ConfigError(key_t, f"starts at {times_s[0]!r}", "a first time of 0")
    if any(b <= a for a, b in zip(times_s, times_s[1:], strict=False)):
        raise ConfigError(key_t, "is not strictly increasing", "strictly increasing times")


def sample_profile(times_s: tuple, values: tuple, interpolation: str,
                   t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values and time derivative of a profile at the times ``t``.

    Returns
    -------
    value, slope : ndarray, shape like ``t``
        For ``"step"`` the slope is 0 (the steps are not differentiated); for
        ``"linear"`` it is the slope of the segment holding ``t`` (0 outside).
    """
    tp = np.asarray(times_s, dtype=float)
    vp = np.asarray(values, dtype=float)
    t = np.asarray(t, dtype=float)
    if interpolation == "step":
        idx = np.searchsorted(tp, t, side="right") - 1
        return vp[np.clip(idx, 0, len(vp) - 1)], np.zeros_like(t)
    value = np.interp(t, tp, vp)
    if len(tp) < 2:
        return value, np.zeros_like(t)
    seg = np.clip(np.searchsorted(tp, t, side="right") - 1, 0, len(tp) - 2)
    slope = (vp[seg + 1] - vp[seg]) / (tp[seg + 1] - tp[seg])
    inside = (t >= tp[0]) & (t < tp[-1])
    return value, np.where(inside, slope, 0.0)


def first_change_time(times_s: tuple, values: tuple, interpolation: str) -> float | None:
    """Time at which the profile first leaves its initial value, or None if it never does."""
    for j in range(1, len(values)):
        if values[j] != values[0]:
            return float(times_s[j] if interpolation == "step" else times_s[j - 1])
    return None
