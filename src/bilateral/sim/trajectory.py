"""Simulation (or real-time log) results: named signals with batch on axis 0."""

from __future__ import annotations

import csv
import json
import re
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

UNITS = {
    "t": "s", "x_m": "m", "x_s": "m", "v_m": "m/s", "v_s": "m/s",
    "x_m_enc": "m", "x_s_enc": "m", "v_m_hat": "m/s", "v_s_hat": "m/s",
    "f_m_hat": "N", "f_s_hat": "N", "d_m_hat": "N", "d_s_hat": "N",
    "i_m": "A", "i_s": "A", "a_m_ref": "m/s^2", "a_s_ref": "m/s^2",
    "f_op": "N", "f_env": "N", "x_int": "m",
    # grasp world (thesis §2.3)
    "x_o": "m", "x_o_ref": "m", "v_o_ref": "m/s", "f_g_ref": "N", "f_g_hat": "N", "f_obj": "N",
    # world fobs
    "x_true": "m", "v_true": "m/s", "x_enc": "m", "i": "A", "v_ref": "m/s", "f_ext": "N",
    "a_true": "m/s^2", "d_true": "N", "v_fobs": "m/s", "v_pd": "m/s", "a_fobs": "m/s^2",
    "a_dd": "m/s^2", "a_offline": "m/s^2", "d_fobs": "N", "d_dob": "N",
    # network world (thesis §3.1)
    "x_hat": "m", "v_hat": "m/s", "tau_nw_hat": "N", "x_d": "m", "v_d": "m/s",
    "i_c": "A", "i_rx": "A", "age_meas": "s", "age_ctrl": "s",
    # force under delay (thesis §3.1.4-3.2)
    "f_s_delayed": "N", "f_s_used": "N", "k_hat": "N/m", "x_virtual": "m", "sigma": "m/s",
    "u_smc": "A",
    # environment estimators (controllers/environment_estimation.py)
    "k_env_hat": "N/m or N/m^n", "d_env_hat": "N s/m or N s/m^(n+1)", "n_env_hat": "1",
}
# real-time runs (bilateral.realtime.trajectory): per side, _m master, _s slave
UNITS.update({
    "lateness_m": "s", "lateness_s": "s", "compute_m": "s", "compute_s": "s",
    "mode_m": "1", "mode_s": "1", "data_age_m": "s", "data_age_s": "s",
    "ramp_m": "1", "ramp_s": "1", "recorded_m": "1", "recorded_s": "1",
})

# multilateral world (issue 23): every device tagged m1 .. m5, s1 .. s5
for _tag, _role in [(f"{r}{i}", "master" if r == "m" else "slave") for r in "ms" for i in range(1, 6)]:
    UNITS.update({f"x_{_tag}": "m", f"v_{_tag}": "m/s", f"x_{_tag}_enc": "m", f"v_{_tag}_hat": "m/s",
                  f"f_{_tag}_hat": "N", f"d_{_tag}_hat": "N", f"i_{_tag}": "A", f"a_{_tag}_ref": "m/s^2"})
    if _role == "master":
        UNITS.update({f"x_int_{_tag}": "m", f"f_op_{_tag}": "N"})
    else:
        UNITS[f"f_env_{_tag}"] = "N"

# the scenario's declaration of rotary axes, as Scenario.to_toml writes it in [sim]
_ROTARY = re.compile(r'^axis_kind = "rotary"', re.MULTILINE)

DESCRIPTIONS = {
    "x_m": "true master position", "x_s": "true slave position",
    "v_m": "true master velocity", "v_s": "true slave velocity",
    "x_m_enc": "master encoder reading", "x_s_enc": "slave encoder reading",
    "v_m_hat": "master velocity used by the controller", "v_s_hat": "slave velocity used",
    "f_m_hat": "master RFOB reaction force estimate", "f_s_hat": "slave RFOB estimate",
    "d_m_hat": "master DOB disturbance estimate", "d_s_hat": "slave DOB estimate",
    "i_m": "master current (saturated)", "i_s": "slave current (saturated)",
    "a_m_ref": "master acceleration reference", "a_s_ref": "slave acceleration reference",
    "f_op": "true force of the hand on the master (+x), sample mean",
    "f_env": "true force of the wall on the slave (towards -x), sample mean",
    "x_int": "operator's intended position",
    # grasp world (thesis §2.3): master and slave contact points on one axis (errata E6)
    "x_o": "true centre of the grasped object (x_m + x_s)/2",
    "x_o_ref": "reference of the object centre", "v_o_ref": "its velocity (analytic)",
    "f_g_ref": "grasp force reference",
    "f_g_hat": "grasp force of the controller's model K_o (x_m - x_s) + D_o (v_m - v_s), from the "
               "encoders and the velocity used",
    "f_obj": "true force of the object on each actuator (>= 0), sample mean",
    # world fobs
    "x_true": "true motor position", "v_true": "true motor velocity",
    "x_enc": "encoder reading", "i": "applied current (saturated)",
    "v_ref": "velocity reference", "f_ext": "external force on the motor (+x), held over the sample",
    "a_true": "true acceleration, mean over the last sample",
    "d_true": "true lumped disturbance K_n i[k-1] - M_n a_true (eq 11)",
    "v_fobs": "functional observer, velocity configuration",
    "v_pd": "first-order filtered derivative of the encoder",
    "a_fobs": "functional observer, acceleration configuration",
    "a_dd": "double-filtered second derivative of the encoder",
    "a_offline": "offline second derivative of the encoder record (centred window)",
    "d_fobs": "functional observer, disturbance configuration",
    "d_dob": "classical DOB disturbance estimate",
    # network world (thesis §3.1)
    "x_hat": "network-DOB estimate of the slave position (leads x_s by D_c, errata E14)",
    "v_hat": "network-DOB estimate of the slave velocity",
    "tau_nw_hat": "estimated network disturbance (eq 56-57)",
    "x_d": "delayed slave position held by the master", "v_d": "delayed slave velocity held",
    "i_c": "control current sent by the master (eq 65)",
    "i_rx": "control current held by the slave (newest packet received)",
    "age_meas": "age of the slave data held by the master (NaN before the first packet)",
    "age_ctrl": "age of the control current held by the slave (NaN before the first packet)",
    # force under delay (thesis §3.1.4-3.2)
    "f_s_delayed": "slave RFOB force as received by the master (D_m late, newest packet)",
    "f_s_used": "slave force the master's force loop uses: the received one low-passed (eq 78) or "
                "K̂ max(0, x̂_s - x_w) (eq 79); 0 without force feedback",
    "k_hat": "master's estimate of the environment stiffness (eq 83 corrected, E19)",
    "x_virtual": "virtual slave of the model-following block: the slave law, same input, no environment",
    "sigma": "sliding variable α Δx + β Δv of the model-following SMC (eq 71)",
    "u_smc": "model-following compensation current applied to the slave (E17)",
    # environment estimators (recorded when an element runs one: estimation.kind != 'thesis')
    "k_env_hat": "environment estimator's stiffness: K̂ (linear kinds) or k̂ of pⁿ (k + λ ṗ)",
    "d_env_hat": "environment estimator's damping: D̂ (linear kinds) or λ̂ (Hunt-Crossley)",
    "n_env_hat": "environment estimator's exponent n̂ (1 for the linear kinds)",
}
for _tag, _role in [(f"{r}{i}", "master" if r == "m" else "slave") for r in "ms" for i in range(1, 6)]:
    _who = f"{_role} {_tag[1:]}"
    DESCRIPTIONS.update({
        f"x_{_tag}": f"true position of {_who}", f"v_{_tag}": f"true velocity of {_who}",
        f"x_{_tag}_enc": f"encoder reading of {_who}", f"v_{_tag}_hat": f"velocity used, {_who}",
        f"f_{_tag}_hat": f"RFOB reaction force estimate of {_who}",
        f"d_{_tag}_hat": f"DOB disturbance estimate of {_who}",
        f"i_{_tag}": f"current of {_who} (saturated)", f"a_{_tag}_ref": f"acceleration reference of {_who}"})
    if _role == "master":
        DESCRIPTIONS.update({f"x_int_{_tag}": f"intended position of operator {_tag[1:]}",
                             f"f_op_{_tag}": f"true force of hand {_tag[1:]} on {_who} (+x), sample mean"})
    else:
        DESCRIPTIONS[f"f_env_{_tag}"] = f"true force of the wall on {_who} (towards -x), sample mean"
DESCRIPTIONS.update({
    "lateness_m": "real time: master tick wake-up after its deadline",
    "lateness_s": "real time: slave tick wake-up after its deadline",
    "compute_m": "real time: master estimator + controller + actuation time per tick",
    "compute_s": "real time: slave estimator + controller + actuation time per tick",
    "mode_m": "real time: master mode (0 wait, 1 run, 2 safe ramp, 3 safe)",
    "mode_s": "real time: slave mode (0 wait, 1 run, 2 safe ramp, 3 safe)",
    "data_age_m": "real time: age of the slave data used by the master",
    "data_age_s": "real time: age of the master data used by the slave",
    "ramp_m": "real time: master current ramp (soft start / safe ramp) factor",
    "ramp_s": "real time: slave current ramp factor",
    "recorded_m": "real time: 1 where the master ran the tick, 0 where it skipped it (interpolated)",
    "recorded_s": "real time: 1 where the slave ran the tick, 0 where it skipped it (interpolated)",
})


# zlib level of trajectory.npz. Why 1, not np.savez_compressed's 6: for
# `bilateral run bilateral-free-contact --batch 200` (304 MB of float64) level 1 took
# 0.9-1.2 s against 1.8-2.3 s, for a file of 2.5 MB instead of 1.2 MB (measured on the
# 2-core machine under load); the write was the largest part of the run.
NPZ_LEVEL = 1


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """What ``np.savez_compressed`` writes (``np.load`` reads it), at zlib level ``NPZ_LEVEL``."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=NPZ_LEVEL) as archive:
        for name, value in arrays.items():
            with archive.open(name + ".npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


class Trajectory:
    """Time series of a run: ``t`` of shape ``(T,)`` and signals of shape ``(B, T)``.

    A run of devices with ``sim.axes = n > 1`` has signals of shape ``(B, T, n)``
    (axis last); :meth:`axis` gives one axis as a ``(B, T)`` trajectory.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Sample times, s.
    signals : dict of str to ndarray, shape (B, T) or (B, T, n)
        Named signals (see ``DESCRIPTIONS`` and ``UNITS``).
    scenario_toml : list of str, or a callable returning it
        The resolved scenario of each batch element (enough to rerun it). A
        callable is called on first use (writing a thousand TOML texts costs
        more than simulating them, and most batched runs never save them).
    """

    def __init__(self, t: np.ndarray, signals: dict[str, np.ndarray],
                 scenario_toml: list[str] | Callable[[], list[str]] | None = None) -> None:
        self.t = np.asarray(t, dtype=float)
        # a simulator's record (float64 views of at least 2 dimensions) is taken as it is:
        # atleast_2d(asarray(...)) per signal was a tenth of a single run's Python-side cost
        self.signals = {k: v if type(v) is np.ndarray and v.dtype == np.float64 and v.ndim >= 2
                        else np.atleast_2d(np.asarray(v, dtype=float)) for k, v in signals.items()}
        self._scenario_toml = scenario_toml if callable(scenario_toml) else list(scenario_toml or [])
        for name, value in self.signals.items():
            if value.shape[1] != self.t.shape[0]:
                raise ValueError(f"signal {name} has {value.shape[1]} samples, t has {len(self.t)}")

    @classmethod
    def of_record(cls, t: np.ndarray, names: Sequence[str], record: np.ndarray,
                  scenario_toml: Callable[[], list[str]]) -> Trajectory:
        """A simulator's own record as a Trajectory, without the constructor's checks.

        ``record`` is the loop's float64 ``(signals, T, B)`` array and ``t`` its float64
        ``(T,)`` times, so signal ``names[i]`` is the ``(B, T)`` view ``record[i].T`` and
        every shape is right by construction; the checks and conversions of
        ``__init__`` were about a twentieth of a single run's time outside its kernel.
        """
        traj = cls.__new__(cls)
        traj.t = t
        traj.signals = dict(zip(names, record.transpose(0, 2, 1), strict=True))
        traj._scenario_toml = scenario_toml
        return traj

    @property
    def scenario_toml(self) -> list[str]:
        """The resolved scenario TOML of each batch element."""
        if callable(self._scenario_toml):
            self._scenario_toml = list(self._scenario_toml())
        return self._scenario_toml

    @property
    def units(self) -> dict[str, str]:
        """Each signal's unit: :data:`UNITS`, or their rotary form when the run's scenario says
        ``sim.axis_kind = "rotary"`` (:data:`bilateral.parameters.ROTARY_UNITS`; same values)."""
        from ..parameters import unit_for

        toml = self.scenario_toml
        kind = "rotary" if toml and _ROTARY.search(toml[0]) else "linear"
        return {k: unit_for(u, kind) for k, u in UNITS.items()}

    def __repr__(self) -> str:
        from .labelled import describe

        return describe(self)

    def to_xarray(self):
        """The run as an :class:`xarray.Dataset`, dims ``(element, time, axis)``, units as
        attributes and the scenario in ``attrs["scenario"]`` (see :func:`.labelled.to_xarray`)."""
        from .labelled import to_xarray

        return to_xarray(self, DESCRIPTIONS)

    def to_pandas(self):
        """The run as a :class:`pandas.DataFrame`, a column per signal, indexed by time (and
        element and axis where there are several); ``df.attrs["units"]`` (see
        :func:`.labelled.to_pandas`)."""
        from .labelled import to_pandas

        return to_pandas(self, DESCRIPTIONS)

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "t":
            return self.t
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; signals: {', '.join(self.names)}") from None

    def __contains__(self, name: str) -> bool:
        return name == "t" or name in self.signals

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    @property
    def batch_size(self) -> int:
        return next(iter(self.signals.values())).shape[0]

    @property
    def axes(self) -> int:
        """Axes per device: 1 for signals ``(B, T)``, n for ``(B, T, n)``."""
        first = next(iter(self.signals.values()), None)
        return 1 if first is None or first.ndim == 2 else first.shape[2]

    def axis(self, a: int) -> Trajectory:
        """Axis ``a`` of every signal, as a ``(B, T)`` trajectory (itself if one axis)."""
        if self.axes == 1:
            if a != 0:
                raise IndexError(f"axis {a} of a one-axis trajectory")
            return self
        return Trajectory(self.t, {k: v[:, :, a] for k, v in self.signals.items()},
                          self._scenario_toml)

    def select(self, b: int) -> Trajectory:
        """Batch element ``b`` as a single-run trajectory."""
        toml = self.scenario_toml[b : b + 1] if self.scenario_toml else []
        return Trajectory(self.t, {k: v[b : b + 1] for k, v in self.signals.items()}, toml)

    # -- files -------------------------------------------------------------------------
    def save(self, folder: str | Path, formats: tuple[str, ...] = ("npz", "csv", "mat")) -> list[Path]:
        """Write ``trajectory.npz`` / ``.csv`` / ``.mat`` into ``folder``; returns the paths."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        written = []
        if "npz" in formats:
            path = folder / "trajectory.npz"
            _write_npz(path, {"t": self.t, **self.signals, "_units": np.asarray(json.dumps(self.units)),
                              "_scenario": np.asarray(json.dumps(self.scenario_toml))})
            written.append(path)
        if "csv" in formats:
            path = folder / "trajectory.csv"
            self._write_csv(path)
            written.append(path)
        if "mat" in formats:
            from .labelled import write_mat

            path = folder / "trajectory.mat"
            write_mat(self, path)
            written.append(path)
        return written

    def _write_csv(self, path: Path) -> None:
        """One column per signal (or per signal and axis: ``x_m[0], x_m[1], ...``), ``%.9g`` each.

        The rows are formatted by one ``%`` operation per element over a row template
        repeated for every sample, not by a :mod:`csv` writer call per row (0.4 s of a
        10 s run's 1 s of output before): the bytes are those of ``csv.writer`` (``\\r\\n``
        line ends; a number never needs quoting, so only the header goes through it).
        """
        names = self.names
        batch = self.batch_size
        n_axes = self.axes
        columns = [(n, None) for n in names] if n_axes == 1 else [
            (n, a) for n in names for a in range(n_axes)]
        units = self.units
        head = ["t"] + [f"{n}{'' if a is None else f'[{a}]'} [{units.get(n, '')}]"
                        for n, a in columns]
        row_format = ",".join(["%.9g"] * len(head)) + "\r\n"
        with path.open("w", newline="") as handle:
            csv.writer(handle).writerow((["batch"] if batch > 1 else []) + head)
            for b in range(batch):
                block = np.column_stack([self.t] + [
                    self.signals[n][b] if a is None else self.signals[n][b, :, a] for n, a in columns])
                # float() per element as the row writer's f"{v:.9g}" saw a float64: the same
                # shortest-repr rules, nan/inf spelled alike
                template = (f"{b}," if batch > 1 else "") + row_format
                handle.write((template * block.shape[0]) % tuple(block.ravel().tolist()))

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a ``trajectory.npz`` or ``trajectory.mat`` written by :meth:`save`.

        ``path`` is the file or a folder holding one (npz preferred: it keeps every bit).
        """
        path = Path(path)
        if path.is_dir():
            npz = path / "trajectory.npz"
            path = npz if npz.is_file() or not (path / "trajectory.mat").is_file() else (
                path / "trajectory.mat")
        if path.suffix == ".mat":
            from .labelled import read_mat

            return cls(*read_mat(path))
        with np.load(path, allow_pickle=False) as data:
            signals = {k: data[k] for k in data.files if k != "t" and not k.startswith("_")}
            toml = json.loads(str(data["_scenario"])) if "_scenario" in data.files else []
            return cls(data["t"], signals, toml)
