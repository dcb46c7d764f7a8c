"""Device interface of the real-time loop, and a simulated backend stepping the plant models.

A device is what the loop talks to on each side: it reads the encoder and the
current, takes a current command, and can be enabled and disabled. The loop's
estimators (velocity, DOB, RFOB: :class:`bilateral.devices.Device`) and
controller sit above it and do not know whether the motor is real.

:class:`SimulatedDevice` steps the simulator's plant models (``motor_substep``
with Karnopp friction, the hand impedance on the master, the wall on the slave)
through one control period per tick, in real time, with the current held over
the period exactly as the simulator's sample loop does. A real drive is a
subclass of :class:`DeviceInterface`; ``docs/realtime.md`` ("Writing a driver")
and :mod:`bilateral.realtime.driver_template` show what to fill in.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..plants.environment import wall_force
from ..plants.motor import motor_substep, quantise
from ..plants.operator import hand_force, intended_motion, intent_seed


class DeviceInterface(ABC):
    """What the real-time loop needs from one motor and its drive.

    Every method is called from the loop, once per tick, so it must return
    within a few tens of microseconds and must not allocate or block.
    """

    #: the drive's own current limit, A (commands are clipped to it)
    max_current_a: float = math.inf

    @abstractmethod
    def enable(self) -> None:
        """Power the drive (current commands take effect from now on)."""

    @abstractmethod
    def disable(self) -> None:
        """Cut the drive's current (and its power stage where it has one). Idempotent."""

    @abstractmethod
    def read(self, tick: int) -> tuple[float, float]:
        """Encoder position (m) and measured current (A) at the start of tick ``tick``."""

    @abstractmethod
    def write_current(self, current_a: float) -> None:
        """Command a current, A, held until the next command."""

    def truth(self) -> tuple[float, float, float, float]:
        """True position, velocity, external force and operator intent (NaN for a real device)."""
        return math.nan, math.nan, math.nan, math.nan


# plant parameter and state rows of the simulated device
(Q_INV_MASS, Q_K, Q_VISCOUS, Q_COULOMB, Q_STATIC, Q_STICK_V, Q_GRAVITY, Q_HAND_MASS, Q_HAND_K,
 Q_HAND_D, Q_WALL_X, Q_WALL_K, Q_WALL_D, Q_KINEMATIC) = range(14)
N_Q = 14
Z_X, Z_V, Z_F_EXT, Z_X_INT = range(4)


@njit(cache=True)
def advance_plant(q, z, intent_x, intent_v, k0, k1, n_sub, period, current):
    """Advance the plant from tick ``k0`` to ``k1`` with ``current`` held (thesis §2.1.1).

    Master (hand) and slave (wall) share this kernel: a zero hand stiffness, or
    a zero wall stiffness, removes that term. The external force of the last
    tick (hand force on the master, wall force on the slave; sample means, as in
    the simulator's ``f_op`` and ``f_env``) is left in ``z[Z_F_EXT]``. With
    ``q[Q_KINEMATIC] = 1`` the handle is moved exactly along the intent.
    """
    last = intent_x.shape[0] - 1
    dt = period / n_sub
    for k in range(k0, k1):
        j = min(k, last)
        x_int0 = intent_x[j]
        v_int = intent_v[j]
        if q[Q_KINEMATIC] > 0.5:
            jn = min(k + 1, last)
            z[Z_X] = intent_x[jn]
            z[Z_V] = intent_v[jn]
            z[Z_F_EXT] = np.nan
            continue
        x = z[Z_X]
        v = z[Z_V]
        f_sum = 0.0
        for i in range(n_sub):
            x_int = x_int0 + v_int * (i * dt)
            f_hand = hand_force(q[Q_HAND_K], q[Q_HAND_D], x_int, v_int, x, v)
            f_wall = wall_force(q[Q_WALL_X], q[Q_WALL_K], q[Q_WALL_D], x, v)
            x, v, acc = motor_substep(q[Q_INV_MASS], q[Q_K], q[Q_VISCOUS], q[Q_COULOMB],
                                      q[Q_STATIC], q[Q_STICK_V], q[Q_GRAVITY], current,
                                      f_hand - f_wall, x, v, dt)
            # master: the hand's force f_op (spring-damper less the hand's inertia), slave: the
            # wall's force f_env (towards -x); the other term is zero on each side
            f_sum += f_hand - q[Q_HAND_MASS] * acc + f_wall
        z[Z_X] = x
        z[Z_V] = v
        z[Z_F_EXT] = f_sum / n_sub
    jn = min(k1, last)
    z[Z_X_INT] = intent_x[jn]


def load_recorded_intent(path: str | Path, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intended motion from a file, resampled on the tick times ``t``.

    ``.npz``: a trajectory (``t`` and ``x_int``, else ``x_m``; batch element 0)
    as written by ``bilateral run`` or ``bilateral plot``; ``.csv``: two columns
    ``t, x`` (a header line is skipped). The velocity is the central difference
    of the resampled position.
    """
    path = Path(path)
    key = "realtime.operator_file"
    try:
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as data:
                name = "x_int" if "x_int" in data.files else "x_m"
                t_rec = np.asarray(data["t"], dtype=float)
                x_rec = np.atleast_2d(np.asarray(data[name], dtype=float))[0]
        elif path.suffix == ".csv":
            arr = np.genfromtxt(path, delimiter=",", skip_header=0)
            arr = arr[np.all(np.isfinite(arr[:, :2]), axis=1)]
            t_rec, x_rec = arr[:, 0], arr[:, 1]
        else:
            raise ConfigError(key, f"{str(path)!r} is neither .npz nor .csv", ".npz or .csv")
    except (OSError, KeyError, IndexError, ValueError) as err:
        raise ConfigError(key, f"cannot read a recorded intent from {str(path)!r}: {err}",
                          "an .npz with t and x_int or x_m, or a .csv with t, x") from None
    ok = np.isfinite(t_rec) & np.isfinite(x_rec)
    t_rec, x_rec = t_rec[ok], x_rec[ok]
    if t_rec.size < 2 or np.any(np.diff(t_rec) <= 0) or np.any(np.abs(x_rec) > 1.0):
        raise ConfigError(key, f"{str(path)!r}: need >= 2 samples, increasing times, |x| <= 1 m",
                          "a recorded intended motion")
    x = np.interp(t, t_rec, x_rec)
    v = np.gradient(x, t) if t.size > 1 else np.zeros_like(x)
    return x, v


class SimulatedDevice(DeviceInterface):
    """The simulator's plant for one side, stepped one control period per tick.

    Parameters
    ----------
    config : RealtimeConfig
    role : {'master', 'slave'}
        The master carries the operator (hand impedance, or a scripted or
        recorded intent), the slave the wall of the scenario.
    """

    def __init__(self, config, role: str) -> None:
        sc = config.scenario
        rt = config.realtime
        motor = sc.master if role == "master" else sc.slave
        # network world, master position-controlled along a reference: no hand attached
        hand_attached = role == "master" and not (
            "master_drive" in sc.sections and sc.master_drive.mode == "reference")
        self.period_s = sc.sim.period_s
        self.n_sub = int(sc.sim.substeps)
        self.resolution_m = sc.encoder.resolution_m
        self.max_current_a = motor.max_force_n / sc.estimators.nominal_force_constant_n_per_a
        q = np.zeros(N_Q)
        hand_mass = sc.operator.hand_mass_kg if hand_attached else 0.0
        q[Q_INV_MASS] = 1.0 / (motor.mass_kg + hand_mass)
        q[Q_K], q[Q_VISCOUS], q[Q_COULOMB] = (motor.force_constant_n_per_a, motor.viscous_n_s_per_m,
                                              motor.coulomb_n)
        q[Q_STATIC], q[Q_STICK_V], q[Q_GRAVITY] = motor.static_n, motor.stick_velocity_m_s, motor.gravity_n
        n_ticks = int(round(sc.sim.duration_s / self.period_s)) + 2
        t = np.arange(n_ticks) * self.period_s
        if role == "master":
            op = sc.operator
            if hand_attached:
                q[Q_HAND_MASS], q[Q_HAND_K], q[Q_HAND_D] = (
                    op.hand_mass_kg, op.hand_stiffness_n_per_m, op.hand_damping_n_s_per_m)
            if rt.operator_source == "file":
                x_int, v_int = load_recorded_intent(rt.operator_file, t)
            else:
                x_int, v_int = intended_motion(op, t, intent_seed(sc.sim))
            q[Q_KINEMATIC] = 1.0 if rt.operator_source == "script" else 0.0
        else:
            env = sc.environment
            x_int, v_int = np.zeros(n_ticks), np.zeros(n_ticks)
            q[Q_WALL_X] = env.position_m
            q[Q_WALL_K] = env.stiffness_n_per_m if env.enabled else 0.0
            q[Q_WALL_D] = env.damping_n_s_per_m if env.enabled else 0.0
        self.q = q
        self.intent_x = np.ascontiguousarray(x_int)
        self.intent_v = np.ascontiguousarray(v_int)
        self.z = np.zeros(4)
        self.z[Z_X] = x_int[0] if q[Q_KINEMATIC] > 0.5 else motor.initial_position_m
        self.z[Z_F_EXT] = math.nan
        self.z[Z_X_INT] = x_int[0]
        self.tick = 0
        self.current_a = 0.0
        self.enabled = False

    def enable(self) -> None:
        self.enabled = True

    def disable(self) -> None:
        self.enabled = False
        self.current_a = 0.0

    def read(self, tick: int) -> tuple[float, float]:
        if tick > self.tick:
            advance_plant(self.q, self.z, self.intent_x, self.intent_v, self.tick, tick, self.n_sub,
                          self.period_s, self.current_a)
            self.tick = tick
        return quantise(self.z[Z_X], self.resolution_m), self.current_a

    def write_current(self, current_a: float) -> None:
        if not self.enabled:
            self.current_a = 0.0
            return
        limit = self.max_current_a
        self.current_a = limit if current_a > limit else (-limit if current_a < -limit else current_a)

    def truth(self) -> tuple[float, float, float, float]:
        z = self.z
        return z[Z_X], z[Z_V], z[Z_F_EXT], z[Z_X_INT]


def make_device(spec: str, config, role: str) -> DeviceInterface:
    """``'sim'`` → :class:`SimulatedDevice`; ``'package.module:Class'`` → ``Class(config, role)``."""
    if spec == "sim":
        return SimulatedDevice(config, role)
    module, sep, name = spec.partition(":")
    if not sep:
        raise ConfigError("device", f"{spec!r} is not 'sim' or 'module:Class'",
                          "sim, or package.module:Class of a DeviceInterface")
    import importlib

    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as err:
        raise ConfigError("device", f"cannot load {spec!r}: {err}", "an importable module:Class") from None
    device = cls(config, role)
    if not isinstance(device, DeviceInterface):
        raise ConfigError("device", f"{spec!r} is not a DeviceInterface", "a DeviceInterface subclass")
    return device
