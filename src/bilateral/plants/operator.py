"""The operator on the master side: an impedance (hand) driven by an intended motion.

The hand is a mass-spring-damper attached to the master handle::

    f_op = k_h (x_int - x_m) + d_h (v_int - v_m) - m_h x_m''

so a stiff hand with no mass tracks a computer-generated reference (the thesis's
"computer generated" runs), and a soft hand with mass is a "human" whose
intended motion is resisted by what the master reflects. The hand mass moves with
the handle, so the master's moving mass becomes ``M + m_h``.

The intended motion is open loop: it depends on time only, so it is generated
for the whole horizon before the sample loop (``intended_motion``).

A recorded intended force ``f_int(t)`` (``intent = 'force-file'``) is the hand's own
push added to its impedance about the rest posture ``x_0 = offset_m``::

    f_op = f_int + k_h (x_0 - x_m) - d_h v_m - m_h x_m''

which is the hand law above with the set point ``x_int = x_0 + f_int / k_h``,
``v_int = 0`` (``k_h > 0``), or, for a hand without stiffness, ``x_int = x_0``,
``v_int = f_int / d_h``: the same kernels, equal to rounding. ``f_int`` is resampled
at each sample's start and held over the sample (``v_int = 0`` keeps the hand's
damper out of it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..parameters import Params, param
from .recorded import FORCE_UNITS, RESAMPLE_METHODS, recorded_motion, recorded_series

INTENT_KINDS = ("waypoints", "sine", "random", "hold", "file", "force-file")
# the position limit of an intent, m (as the waypoint and offset fields)
INTENT_LIMIT_M = 1.0
# the largest recorded hand force, N: far above what a hand pushes (a few tens of N)
INTENT_FORCE_LIMIT_N = 1000.0


@dataclass(frozen=True)
class OperatorParams(Params):
    """Operator hand impedance and intended motion."""

    hand_mass_kg: float = param(0.3, lo=0.0, hi=100.0, unit="kg", doc="hand mass m_h",
                                source="assumption: a finger-and-wrist grip, 0.3 kg")
    hand_stiffness_n_per_m: float = param(400.0, lo=0.0, hi=1e7, unit="N/m",
                                          doc="hand stiffness k_h",
                                          source="assumption: relaxed grip, a few hundred N/m")
    hand_damping_n_s_per_m: float = param(8.0, lo=0.0, hi=1e5, unit="N s/m",
                                          doc="hand damping d_h", source="assumption")
    intent: str = param("waypoints", choices=INTENT_KINDS, doc="kind of intended motion")
    waypoint_times_s: tuple = param((0.0, 1.0, 3.0, 4.0), lo=0.0, hi=1e6, unit="s",
                                    doc="waypoint times (intent = 'waypoints')")
    waypoint_positions_m: tuple = param((0.0, 0.004, 0.004, 0.0), lo=-1.0, hi=1.0, unit="m",
                                        doc="waypoint positions, joined by minimum-jerk segments")
    offset_m: float = param(0.0, lo=-1.0, hi=1.0, unit="m", doc="offset ('sine', 'random')")
    amplitude_m: float = param(0.005, lo=0.0, hi=1.0, unit="m",
                               doc="amplitude ('sine'); RMS ('random')")
    frequency_hz: float = param(0.5, lo=0.0, hi=100.0, unit="Hz", doc="frequency ('sine')")
    bandwidth_hz: float = param(1.0, lo=0.0, lo_open=True, hi=100.0, unit="Hz",
                                doc="highest frequency of the seeded random motion ('random')")
    intent_file: str = param("", doc="recorded intended position ('file') or hand force "
                                     "('force-file'): a .csv with a header 't [s], x [mm]', an "
                                     ".npz or a .mat with t and the column, units declared in the "
                                     "file (bilateral.plants.recorded; docs/measured-data.md)")
    intent_column: str = param("x_int", doc="the column of intent_file: a position ('file'; "
                                            "'x_m[1]': axis 1 of a run's trajectory) or a force "
                                            "in N ('force-file', added to the hand's impedance "
                                            "about offset_m, held over each sample)")
    intent_resample: str = param("linear", choices=RESAMPLE_METHODS,
                                 doc="resampling to the control rate ('file', 'force-file'): "
                                     "'linear' (piecewise-linear between the recorded samples) "
                                     "or 'pchip' (monotone cubic, C1, no overshoot); a "
                                     "position's velocity is the interpolant's derivative")


def _minimum_jerk_sorted(times, points, t, x, v):
    """:func:`_minimum_jerk` on sorted times ``t``, into ``x`` (filled with ``points[0]``) and
    ``v`` (zeros): the samples of each segment are the slice of ``t`` found by bisection, and
    all segments' samples are computed at once with each sample's segment constants, by the
    same operations as the masked path (the same bits).

    Why not masks: a single run's intent in masks was a third of its Python-side cost. Why
    NumPy and not compiled code (as before): the compiled loop cost every world's first run
    about 0.6 s of cold compile (its own and ``searchsorted``'s).
    """
    edges = np.searchsorted(t, times)
    x[edges[-1]:] = points[-1]
    first, end = edges[0], edges[-1]
    if end <= first:
        return
    # per sample: its segment's start time, duration, start point and rise
    counts = np.diff(edges)
    t0 = np.repeat(times[:-1], counts)
    span = np.repeat(np.diff(times), counts)
    rise = np.repeat(np.diff(points), counts)
    s = (t[first:end] - t0) / span
    # powers as products, as below
    s2 = s * s
    s3 = s2 * s
    s4 = s3 * s
    s5 = s4 * s
    x[first:end] = np.repeat(points[:-1], counts) + rise * (10 * s3 - 15 * s4 + 6 * s5)
    v[first:end] = rise * (30 * s2 - 60 * s3 + 30 * s4) / span


def _minimum_jerk(times: np.ndarray, points: np.ndarray, t: np.ndarray):
    x = np.full_like(t, points[0])
    v = np.zeros_like(t)
    if t.ndim == 1 and bool(np.all(t[1:] >= t[:-1])):
        # sorted times (every simulation's grid): each segment is a slice
        _minimum_jerk_sorted(times, points, t, x, v)
        return x, v
    x[t >= times[-1]] = points[-1]
    for j in range(len(times) - 1):
        t0, t1 = times[j], times[j + 1]
        inside = (t >= t0) & (t < t1)
        span = t1 - t0
        s = (t[inside] - t0) / span
        if s.size == 0:
            continue
        # powers as products: NumPy's float power (like its exp, log, arctan2) is dispatched
        # to SIMD code that rounds differently on CPUs with and without AVX-512, and every
        # trajectory would then depend on the machine; a product is rounded alike everywhere
        s2 = s * s
        s3 = s2 * s
        s4 = s3 * s
        s5 = s4 * s
        x[inside] = points[j] + (points[j + 1] - points[j]) * (10 * s3 - 15 * s4 + 6 * s5)
        v[inside] = (points[j + 1] - points[j]) * (30 * s2 - 60 * s3 + 30 * s4) / span
    return x, v


def _exp(x: np.ndarray) -> np.ndarray:
    """``exp`` of each element by the C library (``math.exp``), not NumPy's SIMD ``exp``.

    NumPy's float64 ``exp`` takes an AVX-512 code path where the CPU has one, which rounds
    some values differently from the C library that it uses elsewhere: the random intent
    (and every trajectory driven by it) would depend on the machine.
    """
    x = np.asarray(x, dtype=float)
    return np.fromiter(map(math.exp, x.ravel()), dtype=float, count=x.size).reshape(x.shape)


def intent_seed(sim) -> int | tuple[int, int]:
    """Seed of the random intent of axis ``sim.axis`` of a run with seed ``sim.seed``.

    Axis 0 keeps the run's seed (a one-axis run is unchanged); axis ``a > 0``
    uses the pair ``(seed, a)`` as NumPy seed-sequence entropy. A pair, not
    ``seed + a``: batch element ``b`` already runs with ``seed + b``, so sums
    would give two axes of different elements the same motion.
    """
    return sim.seed if sim.axis == 0 else (sim.seed, sim.axis)


def intended_motion(params: OperatorParams, t: np.ndarray,
                    seed: int | tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Intended position and velocity of the hand at the times ``t``.

    Parameters
    ----------
    params : OperatorParams
    t : ndarray, shape (T,)
        Sample times, s.
    seed : int or (int, int)
        Seed of the ``'random'`` intent (:func:`intent_seed` of the run's
        ``sim``): a sum of 16 sinusoids with seeded phases, spread up to
        ``bandwidth_hz`` with a 1/f amplitude law, scaled to the RMS
        ``amplitude_m`` about ``offset_m``, faded in over about a second from
        rest at the offset; unused otherwise. ``'file'`` reads ``intent_file``
        (:func:`bilateral.plants.recorded.recorded_motion`: units declared in the file,
        resampled by ``intent_resample``, refused in one line where unfit);
        ``'force-file'`` a force from it, as the hand's equivalent set point
        (:func:`force_intent`).

    Returns
    -------
    x_int, v_int : ndarray, shape (T,)
        Intended position (m) and velocity (m/s); the velocity is the exact
        derivative of the position.
    """
    t = np.asarray(t, dtype=float)
    kind = params.intent
    if kind == "hold":
        return np.full_like(t, params.offset_m), np.zeros_like(t)
    if kind == "waypoints":
        times = np.asarray(params.waypoint_times_s, dtype=float)
        points = np.asarray(params.waypoint_positions_m, dtype=float)
        if len(times) != len(points) or len(times) < 1:
            raise ConfigError("operator.waypoint_times_s",
                              f"{len(times)} times for {len(points)} positions",
                              "as many times as positions, at least one")
        if np.any(np.diff(times) <= 0):
            raise ConfigError("operator.waypoint_times_s", "times must increase strictly",
                              "strictly increasing times")
        return _minimum_jerk(times, points, t)
    if kind == "sine":
        w = 2 * np.pi * params.frequency_hz
        return (params.offset_m + params.amplitude_m * np.sin(w * t),
                params.amplitude_m * w * np.cos(w * t))
    if kind == "random":
        rng = np.random.default_rng(seed)
        n = 16
        freqs = params.bandwidth_hz * np.linspace(1.0 / n, 1.0, n)
        amps = 1.0 / freqs
        amps *= params.amplitude_m / np.sqrt(0.5 * np.sum(amps**2))
        phases = rng.uniform(0, 2 * np.pi, n)
        w = 2 * np.pi * freqs
        arg = np.outer(t, w) + phases
        # x = offset + fade(t) S(t), S = sum a sin(w t + phi) (zero mean, RMS = amplitude),
        # fade = (1 - exp(-t/tau))^2: starts at the offset at rest (fade = fade' = 0 at
        # t = 0) and is centred on the offset once faded in (tau = 0.5 s)
        tau = 0.5
        decay = _exp(-t / tau)
        rise = 1.0 - decay
        fade = rise * rise
        fade_rate = 2.0 * rise * decay / tau
        # the sums in a fixed order, one sinusoid after the other: a matrix product goes to
        # the BLAS, whose kernels (and so the rounding) differ from one CPU to another
        s_val = np.zeros_like(t)
        c_val = np.zeros_like(t)
        for i in range(n):
            s_val += amps[i] * np.sin(arg[:, i])
            c_val += (amps[i] * w[i]) * np.cos(arg[:, i])
        x_out = params.offset_m + fade * s_val
        v_out = fade * c_val + fade_rate * s_val
        return x_out, v_out
    if kind == "file":
        if not params.intent_file:
            raise ConfigError("operator.intent_file", "empty", "a path, for intent = 'file'")
        return recorded_motion(params.intent_file, params.intent_column, t, params.intent_resample,
                               "operator.intent_file", INTENT_LIMIT_M)
    if kind == "force-file":
        return force_intent(params, t)
    raise ConfigError("operator.intent", f"{kind!r} is not known", ", ".join(INTENT_KINDS))


def force_intent(params: OperatorParams, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The set point ``(x_int, v_int)`` at which the hand law adds the recorded force ``f_int``.

    ``f_int`` from ``intent_file``'s column ``intent_column`` (N, :data:`FORCE_UNITS`;
    ``|f_int| <= INTENT_FORCE_LIMIT_N``), resampled by ``intent_resample`` at ``t``.
    With ``k_h > 0``: ``x_int = x_0 + f_int / k_h``, ``v_int = 0``, so that ``k_h (x_int -
    x_m) + d_h (v_int - v_m) = f_int + k_h (x_0 - x_m) - d_h v_m`` (the module's law);
    with ``k_h = 0 < d_h``: ``x_int = x_0``, ``v_int = f_int / d_h``; a hand with neither
    cannot push and is refused.
    """
    if not params.intent_file:
        raise ConfigError("operator.intent_file", "empty", "a path, for intent = 'force-file'")
    k_h, d_h = params.hand_stiffness_n_per_m, params.hand_damping_n_s_per_m
    if k_h <= 0.0 and d_h <= 0.0:
        raise ConfigError("operator.hand_stiffness_n_per_m", "0 with hand_damping_n_s_per_m 0: the "
                          "hand cannot apply intent = 'force-file'", "> 0 N/m (or a damping > 0)")
    f_int, _ = recorded_series(params.intent_file, params.intent_column, t, params.intent_resample,
                               "operator.intent_file", INTENT_FORCE_LIMIT_N, FORCE_UNITS, "N")
    rest = np.full_like(f_int, params.offset_m)
    if k_h > 0.0:
        return rest + f_int / k_h, np.zeros_like(f_int)
    return rest, f_int / d_h


@njit(inline="always", cache=True)
def hand_force(stiffness: float, damping: float, x_int: float, v_int: float, x: float, v: float) -> float:
    """Spring-damper part of the hand force on the master, +x, N: ``k_h (x_int - x) + d_h (v_int - v)``."""
    return stiffness * (x_int - x) + damping * (v_int - v)
