"""Measured data in: a recorded signal from CSV, NPZ or MATLAB ``.mat``, with its units.

One reader for every recorded input, in simulation and in ``bilateral rt`` alike: the
operator's intended position (``operator.intent = 'file'``, ``realtime.operator_file``),
the hand's intended force (``operator.intent = 'force-file'``) and an environment's
force-penetration curve (``environment.model = 'table'``). Every file is refused the
same way: in one line naming the file and the column, for a missing file or column, a
missing or unknown unit, non-finite values, times (or penetrations) that do not increase
strictly, a recording too short for the run or a curve of too few points, and values
out of range.

Formats (the ones ``bilateral run`` writes, so a run's own output is a valid input):

* ``.csv``: a header row naming each column with its unit in brackets, ``t [s], x [mm]``
  (as ``trajectory.csv``: ``x_int [m]``); the time column is ``t``.
* ``.npz``: arrays ``t`` and the named column, ``(T,)``, ``(1, T)`` (batch element 0) or
  ``(1, T, n)`` (``name[a]`` picks axis ``a``); units in ``_units`` (a JSON object, as
  ``trajectory.npz``) or in an array ``units_<name>`` holding the unit text.
* ``.mat``: variables ``t`` (row or column) and the column, units in a struct ``units``
  (as ``trajectory.mat``).

Resampling to the control rate (``method``): ``"linear"`` (the default: piecewise-linear
between the recorded samples), or ``"pchip"``, the shape-preserving cubic
(Fritsch-Carlson; C1, no overshoot between samples); a position's velocity is the exact
derivative of the interpolant. Nothing is low-passed: content above the
control rate's Nyquist frequency aliases, so filter a fast recording first.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np

from ..errors import ConfigError

# unit text -> factor to SI (m, rad, s); what a lab's logger writes
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6}
ANGLE_UNITS = {"rad": 1.0, "mrad": 1e-3, "deg": np.pi / 180.0}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
FORCE_UNITS = {"N": 1.0, "mN": 1e-3, "kN": 1e3}
# the default first: piecewise-linear, no new extrema and no ringing between samples
RESAMPLE_METHODS = ("linear", "pchip")
_HEADER = re.compile(r"^\s*(.*?)\s*\[\s*([^\]]*?)\s*\]\s*$")
_AXIS = re.compile(r"^(.*)\[(\d+)\]$")


def _fail(key: str, path: Path, column: str | None, message: str, allowed: str) -> ConfigError:
    where = f"{path.name!s}" + (f" column {column!r}" if column else "")
    return ConfigError(key, f"{where}: {message}", allowed)


def _read_csv(path: Path, key: str) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        raise _fail(key, path, None, "is empty", "a header 't [s], x [m]' and rows of numbers")
    if all(_is_number(c) for c in rows[0]):
        raise _fail(key, path, None, "has no header row naming the columns and their units",
                    "a first row such as 't [s], x [mm]'")
    names, units = [], {}
    for cell in rows[0]:
        found = _HEADER.match(cell)
        name = (found.group(1) if found else cell).strip()
        names.append(name)
        if found:
            units[name] = found.group(2)
    try:
        values = np.array([[float(c) for c in row] for row in rows[1:] if row], dtype=float)
    except ValueError:
        raise _fail(key, path, None, "holds a cell that is not a number",
                    "numbers below the header") from None
    if values.ndim != 2 or values.shape[1] != len(names):
        raise _fail(key, path, None, f"rows of {values.shape[-1] if values.size else 0} cells under "
                    f"{len(names)} names", "one number per named column")
    return {n: values[:, j] for j, n in enumerate(names)}, units


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _pick(arrays: dict, name: str, path: Path, key: str) -> np.ndarray:
    base, axis = name, None
    found = _AXIS.match(name)
    if found and found.group(1) in arrays:
        base, axis = found.group(1), int(found.group(2))
    value = np.asarray(arrays[base], dtype=float)
    if value.ndim == 3:
        if axis is None or not 0 <= axis < value.shape[2]:
            raise _fail(key, path, name, f"has {value.shape[2]} axes", f"{base}[0] .. "
                        f"{base}[{value.shape[2] - 1}]")
        value = value[0, :, axis]
    elif value.ndim == 2:
        value = value[0] if value.shape[0] == 1 or value.shape[1] > 1 else value[:, 0]
    return value.ravel()


def _read_arrays(path: Path, key: str) -> tuple[dict, dict[str, str]]:
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        units = json.loads(str(arrays.pop("_units"))) if "_units" in arrays else {}
        for k in [k for k in arrays if k.startswith("units_")]:
            units[k[len("units_"):]] = str(arrays.pop(k))
        return arrays, units
    from scipy.io import loadmat

    data = loadmat(path, squeeze_me=False, chars_as_strings=True)
    arrays = {k: v for k, v in data.items() if not k.startswith("__")}
    units = {}
    if "units" in arrays:
        struct = arrays.pop("units")
        for name in struct.dtype.names or ():
            units[name] = str(np.ravel(struct[name][0, 0])[0])
    arrays = {k: v for k, v in arrays.items() if np.asarray(v).dtype.kind in "fiu"}
    return arrays, units


def read_signal(path: str | Path, column: str, quantity_units: dict[str, float], key: str,
                time_column: str = "t", index_units: dict[str, float] = TIME_UNITS,
                index_si: str = "s") -> tuple[np.ndarray, np.ndarray]:
    """The times (s) and values (SI) of one recorded column, refused in one line where unfit.

    Parameters
    ----------
    path : str or Path
        A ``.csv``, ``.npz`` or ``.mat`` file (the module's formats).
    column : str
        The column (``x``, ``x_int``, ``x_m[1]``).
    quantity_units : dict of str to float
        The units the column may declare and their factors to SI (:data:`LENGTH_UNITS`).
    key : str
        The scenario key named in a refusal (``operator.intent_file``).
    time_column : str
        The time column, declared in :data:`TIME_UNITS`.
    index_units, index_si : dict of str to float, str
        The units of the index column and the SI unit named in a refusal: a curve's
        penetration is indexed by :data:`LENGTH_UNITS`, ``"m"``.

    Returns
    -------
    t, values : ndarray, shape (N,)
        Strictly increasing times, s, and finite values in SI units.
    """
    path = Path(path)
    if path.suffix not in (".csv", ".npz", ".mat"):
        raise ConfigError(key, f"{str(path)!r} is not a .csv, .npz or .mat file", ".csv, .npz or .mat")
    try:
        arrays, units = _read_csv(path, key) if path.suffix == ".csv" else _read_arrays(path, key)
    except ConfigError:
        raise  # already one line naming the file (a ConfigError is a ValueError)
    except OSError as err:
        raise ConfigError(key, f"cannot read {str(path)!r}: {err.strerror or err}",
                          "a readable .csv, .npz or .mat file") from None
    except (ValueError, KeyError, TypeError, IndexError) as err:
        raise ConfigError(key, f"cannot read {str(path)!r}: {err}",
                          "a .csv, .npz or .mat file of the formats in docs") from None
    out = []
    for name, allowed in ((time_column, index_units), (column, quantity_units)):
        base = _AXIS.match(name).group(1) if _AXIS.match(name) and name not in arrays else name
        if base not in arrays:
            raise _fail(key, path, name, "is not in the file",
                        "one of " + ", ".join(sorted(arrays)) if arrays else "a named column")
        unit = units.get(name, units.get(base))
        if not unit:
            raise _fail(key, path, name, "declares no unit",
                        "a unit in the header 'name [unit]', _units (npz) or the units struct (mat)")
        if unit not in allowed:
            raise _fail(key, path, name, f"unit {unit!r} is not known", ", ".join(allowed))
        value = _pick(arrays, name, path, key) * allowed[unit]
        bad = np.flatnonzero(~np.isfinite(value))
        if bad.size:
            raise _fail(key, path, name, f"holds a non-finite value at sample {bad[0]}",
                        "finite numbers")
        out.append(value)
    t, values = out
    if t.size != values.size:
        raise _fail(key, path, column, f"{values.size} samples against {t.size} times",
                    "one value per time")
    if t.size < 2:
        raise _fail(key, path, time_column, f"{t.size} sample(s)", "at least 2 samples")
    step = np.flatnonzero(np.diff(t) <= 0)
    if step.size:
        j = int(step[0]) + 1
        raise _fail(key, path, time_column, f"does not increase strictly at sample {j} "
                    f"({t[j]:.6g} {index_si} after {t[j - 1]:.6g} {index_si})",
                    "strictly increasing values")
    return t, values


def resample(t_rec: np.ndarray, x_rec: np.ndarray, t: np.ndarray, method: str = "linear"
             ) -> tuple[np.ndarray, np.ndarray]:
    """``x`` and its exact derivative at the times ``t``, interpolated from the recording.

    ``method``: ``"pchip"`` (monotone piecewise cubic Hermite, Fritsch & Carlson 1980) or
    ``"linear"`` (the segment's slope as velocity; the right-hand one at a knot). ``t``
    must lie inside ``[t_rec[0], t_rec[-1]]`` (the caller checks the coverage).
    """
    if method == "pchip":
        from scipy.interpolate import PchipInterpolator

        spline = PchipInterpolator(t_rec, x_rec, extrapolate=False)
        return spline(t), spline.derivative()(t)
    if method == "linear":
        seg = np.clip(np.searchsorted(t_rec, t, side="right") - 1, 0, t_rec.size - 2)
        slope = np.diff(x_rec) / np.diff(t_rec)
        return np.interp(t, t_rec, x_rec), slope[seg]
    raise ConfigError("method", f"{method!r}", ", ".join(RESAMPLE_METHODS))


def recorded_series(path: str | Path, column: str, t: np.ndarray, method: str, key: str,
                    limit: float, units: dict[str, float], si: str
                    ) -> tuple[np.ndarray, np.ndarray]:
    """A recorded column resampled on the run's times ``t``: ``(value, rate)``, SI, ``(T,)``.

    The recording must cover ``t`` (its first time at or before ``t[0]``, its last at or
    after ``t[-1]``: nothing is extrapolated) and stay within ``|value| <= limit`` (in
    ``si``, the SI unit of ``units``); ``rate`` is the interpolant's exact derivative.
    """
    t_rec, x_rec = read_signal(path, column, units, key)
    name = Path(path).name
    if t_rec[0] > t[0] + 1e-12 or t_rec[-1] < t[-1] - 1e-12:
        raise ConfigError(key, f"{name} column 't' covers {t_rec[0]:.6g} to {t_rec[-1]:.6g} s, the "
                          f"run {t[0]:.6g} to {t[-1]:.6g} s (too short)",
                          "a recording that covers the run (or a shorter sim.duration_s)")
    worst = int(np.argmax(np.abs(x_rec)))
    if abs(x_rec[worst]) > limit:
        raise ConfigError(key, f"{name} column {column!r}: {x_rec[worst]:.6g} {si} at "
                          f"t = {t_rec[worst]:.6g} s is out of range", f"[-{limit:g}, {limit:g}] {si}")
    return resample(t_rec, x_rec, np.clip(t, t_rec[0], t_rec[-1]), method)


def recorded_motion(path: str | Path, column: str, t: np.ndarray, method: str, key: str,
                    limit: float, axis_kind: str = "linear") -> tuple[np.ndarray, np.ndarray]:
    """A recorded position resampled on the run's times ``t``: ``(x, v)``, SI, shape ``(T,)``.

    :func:`recorded_series` with the units of a position (:data:`LENGTH_UNITS`, or
    :data:`ANGLE_UNITS` on a rotary axis), ``|x| <= limit``.
    """
    rotary = axis_kind == "rotary"
    return recorded_series(path, column, t, method, key, limit,
                           ANGLE_UNITS if rotary else LENGTH_UNITS, "rad" if rotary else "m")


def read_curve(path: str | Path, penetration_column: str, force_column: str, key: str,
               max_points: int, max_penetration_m: float = 1.0, max_force_n: float = 1e6
               ) -> tuple[np.ndarray, np.ndarray]:
    """A force-penetration curve ``(p, F)``, m and N, refused in one line where unfit.

    The penetration column is the index (strictly increasing, declared in
    :data:`LENGTH_UNITS`), the force column declared in :data:`FORCE_UNITS`. The curve
    starts at the surface (``p[0] = 0``), has 2 to ``max_points`` points, ``p <=
    max_penetration_m`` and ``0 <= F <= max_force_n`` never decreasing (a wall pushes
    harder the deeper it is pressed: a falling segment would be a negative stiffness).
    """
    p, f = read_signal(path, force_column, FORCE_UNITS, key, time_column=penetration_column,
                       index_units=LENGTH_UNITS, index_si="m")
    name = Path(path).name

    def refuse(column: str, what: str, allowed: str) -> ConfigError:
        return ConfigError(key, f"{name} column {column!r}: {what}", allowed)

    if p.size > max_points:
        raise refuse(penetration_column, f"{p.size} points", f"2 to {max_points} points (thin "
                     "the curve: it is interpolated piecewise-linearly between them)")
    if p[0] != 0.0:
        raise refuse(penetration_column, f"starts at {p[0]:.6g} m", "a first point at penetration "
                     "0 (the surface)")
    if p[-1] > max_penetration_m:
        raise refuse(penetration_column, f"{p[-1]:.6g} m is out of range",
                     f"[0, {max_penetration_m:g}] m")
    worst = int(np.argmax(np.abs(f - 0.5 * max_force_n)))
    if not 0.0 <= f[worst] <= max_force_n:
        raise refuse(force_column, f"{f[worst]:.6g} N at {p[worst]:.6g} m is out of range",
                     f"[0, {max_force_n:g}] N (the wall only pushes)")
    fall = np.flatnonzero(np.diff(f) < 0)
    if fall.size:
        j = int(fall[0]) + 1
        raise refuse(force_column, f"decreases at point {j} ({f[j]:.6g} N after {f[j - 1]:.6g} N)",
                     "a force that never decreases with the penetration")
    return p, f
