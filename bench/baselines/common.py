"""What every baseline shares: the loop's constants, its intended motion, its initial state.

The constants are read from a resolved :class:`bilateral.Scenario` field by
field (not from the engine's packed parameter array), so the baselines do not
depend on the engine's row layout; the few derived coefficients (filter poles,
Table 2.1 gains) come from the project's documented helper functions, which is
exactly what the engine packs. Everything is a plain Python ``float`` (or
``int``) in nested ``NamedTuple``s, which pure Python reads by attribute and
numba accepts as a typed argument.

Units: SI throughout (m, m/s, N, A, kg, s).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from bilateral.filters import lowpass_pole, pseudo_derivative_coefficients
from bilateral.plants.operator import intended_motion


class MotorConstants(NamedTuple):
    """True parameters of one motor (the plant the controller does not know exactly)."""

    inv_mass: float  # 1 / moving mass; for the master the hand mass is included
    force_constant: float
    viscous: float
    coulomb: float
    static: float
    stick_velocity: float
    gravity: float


class DeviceConstants(NamedTuple):
    """What one device's controller knows: nominal plant, filter coefficients, limits."""

    period: float
    kn: float  # nominal force constant
    mn: float  # nominal mass
    vel_pole: float  # pseudo-derivative v[k] = vel_pole v[k-1] + vel_gain (x[k] - x[k-1])
    vel_gain: float
    exact_velocity: float  # 1.0: use the true velocity (ideal sensor), 0.0: pseudo-derivative
    dob_pole: float
    rfob_pole: float
    known_viscous: float
    known_coulomb: float
    coulomb_velocity: float
    known_gravity: float
    max_current: float
    resolution: float  # encoder quantum, m (0 = ideal)


class ControllerConstants(NamedTuple):
    """Table 2.1 gains and the scaling of eq 7."""

    k1: float
    k2: float
    k3: float
    alpha: float
    beta: float


class LoopConstants(NamedTuple):
    """Every constant of the delay-free bilateral loop."""

    master: MotorConstants
    slave: MotorConstants
    dev_m: DeviceConstants
    dev_s: DeviceConstants
    ctrl: ControllerConstants
    hand_mass: float
    hand_stiffness: float
    hand_damping: float
    wall_position: float
    wall_stiffness: float  # 0 when the wall is disabled
    wall_damping: float
    period: float
    n_sub: int
    x0_m: float
    x0_s: float
    x_limit: float  # runaway limits of the health check
    v_limit: float


def _motor(m, extra_mass: float = 0.0) -> MotorConstants:
    return MotorConstants(1.0 / (m.mass_kg + extra_mass), m.force_constant_n_per_a,
                          m.viscous_n_s_per_m, m.coulomb_n, m.static_n, m.stick_velocity_m_s,
                          m.gravity_n)


def _device(est, max_force: float, resolution: float, period: float) -> DeviceConstants:
    pole, gain = pseudo_derivative_coefficients(est.velocity_cutoff_rad_s, period,
                                                est.velocity_discretisation)
    return DeviceConstants(
        period=period, kn=est.nominal_force_constant_n_per_a, mn=est.nominal_mass_kg,
        vel_pole=pole, vel_gain=gain,
        exact_velocity=1.0 if est.velocity_source == "exact" else 0.0,
        dob_pole=lowpass_pole(est.dob_cutoff_rad_s, period),
        rfob_pole=lowpass_pole(est.rfob_cutoff_rad_s, period),
        known_viscous=est.known_viscous_n_s_per_m, known_coulomb=est.known_coulomb_n,
        coulomb_velocity=est.coulomb_velocity_m_s, known_gravity=est.known_gravity_n,
        max_current=max_force / est.nominal_force_constant_n_per_a, resolution=resolution)


def loop_constants(sc) -> LoopConstants:
    """All constants of scenario ``sc`` (a resolved :class:`bilateral.Scenario`)."""
    period = float(sc.sim.period_s)
    est = sc.estimators
    res = float(sc.encoder.resolution_m)
    k1, k2, k3 = sc.controller.table_2_1(est.nominal_mass_kg)
    env = sc.environment
    return LoopConstants(
        master=_motor(sc.master, sc.operator.hand_mass_kg),
        slave=_motor(sc.slave),
        dev_m=_device(est, sc.master.max_force_n, res, period),
        dev_s=_device(est, sc.slave.max_force_n, res, period),
        ctrl=ControllerConstants(k1, k2, k3, sc.controller.position_scale,
                                 sc.controller.force_scale),
        hand_mass=sc.operator.hand_mass_kg,
        hand_stiffness=sc.operator.hand_stiffness_n_per_m,
        hand_damping=sc.operator.hand_damping_n_s_per_m,
        wall_position=env.position_m,
        wall_stiffness=env.stiffness_n_per_m if env.enabled else 0.0,
        wall_damping=env.damping_n_s_per_m if env.enabled else 0.0,
        period=period, n_sub=int(sc.sim.substeps),
        x0_m=sc.master.initial_position_m, x0_s=sc.slave.initial_position_m,
        x_limit=sc.sim.runaway_position_m, v_limit=sc.sim.runaway_velocity_m_s)


def n_samples(sc) -> int:
    """Control samples of the whole horizon, both ends included (10 s at 1 kHz: 10001)."""
    return int(round(sc.sim.duration_s / sc.sim.period_s)) + 1


def intent(sc, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The operator's intended position and velocity at the sample times, shape ``(n,)`` each.

    The intended motion is open loop (time only), so every implementation gets
    it precomputed, as the engine does.
    """
    n = n_samples(sc) if n is None else n
    t = np.arange(n) * sc.sim.period_s
    x, v = intended_motion(sc.operator, t, sc.sim.seed)
    return np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(v, dtype=float)


def quantise(position: float, resolution: float) -> float:
    """Encoder reading ``res * floor(x / res + 0.5)`` (identity for ``res = 0``)."""
    if resolution > 0.0:
        return resolution * float(math.floor(position / resolution + 0.5))
    return position


# device state fields, in this order wherever a device state is a flat vector
DEVICE_STATE_FIELDS = ("x_prev", "v_pd", "v_prev", "tau_hat", "f_hat", "i_prev")


def initial_device_state(x0: float, resolution: float) -> list[float]:
    """Device state at rest at ``x0`` (encoder primed with the quantised position)."""
    return [quantise(x0, resolution), 0.0, 0.0, 0.0, 0.0, 0.0]
