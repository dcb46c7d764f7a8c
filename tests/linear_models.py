"""Linear replicas of the delay-free loops, written out from the equations (not from the kernels).

They take the plant, estimator and controller parameters of a scenario and
step the loop exactly as docs/design.md orders a sample (sense, observe,
control, actuate, sub-stepped physics), for the linear part only: true masses,
force constants and viscous friction; Coulomb friction is left out (in steady
motion the RFOB's known Coulomb term cancels the true one, and both are
constant), as are quantisation and drive limits. Because they are written from
the thesis's equations and share no code with the package, a wrong kernel does
not move them: the tests compare the simulator against them.
"""

from __future__ import annotations

import math

import numpy as np


def tustin(cutoff_rad_s: float, period_s: float) -> tuple[float, float]:
    """``v[k] = p v[k-1] + c (x[k] - x[k-1])`` for ``s g/(s + g)`` by Tustin."""
    gt = cutoff_rad_s * period_s
    return (2.0 - gt) / (2.0 + gt), 2.0 * cutoff_rad_s / (2.0 + gt)


# rows of one device's state: true x, v; encoder x[k-1]; v̂[k-1]; τ̂[k-1]; F̂[k-1]; i[k-1]
X, V, XP, VH, TAU, F, IP = range(7)
N_DEV = 7


def _observe(sc, z, o, p, c, a_dob, a_rfob):
    """Velocity, DOB and RFOB of the device at rows ``o``: ``(v̂[k], τ̂[k], F̂[k])``."""
    est, period = sc.estimators, sc.sim.period_s
    vh = p * z[o + VH] + c * (z[o + X] - z[o + XP])
    d_raw = est.nominal_force_constant_n_per_a * z[o + IP] - est.nominal_mass_kg * (vh - z[o + VH]) / period
    tau = a_dob * z[o + TAU] + (1 - a_dob) * d_raw
    f = a_rfob * z[o + F] + (1 - a_rfob) * (d_raw - est.known_viscous_n_s_per_m * vh)
    return vh, tau, f


def bilateral_sample_map(sc) -> np.ndarray:
    """The one-sample map ``z[k+1] = A z[k]`` of the bilateral world (master rows 0-6, slave 7-13).

    Hand: a spring-damper to a fixed intent (``k_h``, ``d_h``) and its mass moving
    with the master; slave free (no wall).
    """
    return bilateral_sample_maps(sc)[0]


def bilateral_sample_maps(sc) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of ``z[k+1] = A z[k] + B u[k]``, ``u = (force on the master, force on the slave)``.

    The forces (N, +x) are held over the sample, like the simulator's hand and wall
    forces; otherwise as :func:`bilateral_sample_map`.
    """
    est, ctrl, op, period = sc.estimators, sc.controller, sc.operator, sc.sim.period_s
    p, c = tustin(est.velocity_cutoff_rad_s, period)
    a_dob = math.exp(-est.dob_cutoff_rad_s * period)
    a_rfob = math.exp(-est.rfob_cutoff_rad_s * period)
    kx, c1, c2 = ctrl.decay_rate_rad_s, ctrl.velocity_weight_s, ctrl.position_weight
    k1, k2, k3 = -kx * c2 / c1, -(kx * c1 + c2) / c1, -ctrl.force_gain / est.nominal_mass_kg
    mn, kn = est.nominal_mass_kg, est.nominal_force_constant_n_per_a
    n_sub = sc.sim.substeps
    dt = period / n_sub
    M, S = 0, N_DEV

    def step(z, forces=(0.0, 0.0)):
        z = z.copy()
        vm, taum, fm = _observe(sc, z, M, p, c, a_dob, a_rfob)
        vs, taus, fs = _observe(sc, z, S, p, c, a_dob, a_rfob)
        a_dif = k1 * (z[M + X] - z[S + X]) + k2 * (vm - vs)
        a_com = k3 * (fm + fs)
        currents = []
        sides = ((M, (a_com + a_dif) / 2, vm, taum, fm), (S, (a_com - a_dif) / 2, vs, taus, fs))
        for o, acc, vh, tau, f in sides:
            i = (mn * acc + tau) / kn
            z[o + XP], z[o + VH], z[o + TAU], z[o + F], z[o + IP] = z[o + X], vh, tau, f, i
            currents.append(i)
        for _ in range(n_sub):
            for o, motor, i, hand, force in ((M, sc.master, currents[0], True, forces[0]),
                                             (S, sc.slave, currents[1], False, forces[1])):
                x, v = z[o + X], z[o + V]
                drive = motor.force_constant_n_per_a * i - motor.viscous_n_s_per_m * v + force
                mass = motor.mass_kg
                if hand:
                    drive += -op.hand_stiffness_n_per_m * x - op.hand_damping_n_s_per_m * v
                    mass += op.hand_mass_kg
                v = v + drive / mass * dt            # semi-implicit Euler, as the plant
                z[o + V], z[o + X] = v, x + v * dt
        return z

    n = 2 * N_DEV
    zero = np.zeros(n)
    A = np.column_stack([step(np.eye(n)[j]) for j in range(n)])
    B = np.column_stack([step(zero, (1.0, 0.0)), step(zero, (0.0, 1.0))])
    return A, B


def grasp_sample_map(sc) -> np.ndarray:
    """The one-sample map of the grasp world in contact (master rows 0-6, slave 7-13).

    Table 2.2 from its equations (K1 = K_x + C, K2 = K_x C, K3 = 1/D_o, K4 = K_f/D_o,
    K5 = K_f + K_o/D_o, K6 = K_f K_o/D_o) on the encoder positions and the velocity
    estimates; the object a spring-damper ``K_o (x_m - x_s) + D_o (v_m - v_s)``
    pushing the master back and the slave forward; references held (they enter
    the loop as inputs, not in its poles).
    """
    est, ctrl, obj, period = sc.estimators, sc.controller, sc.object, sc.sim.period_s
    p, c = tustin(est.velocity_cutoff_rad_s, period)
    a_dob = math.exp(-est.dob_cutoff_rad_s * period)
    a_rfob = math.exp(-est.rfob_cutoff_rad_s * period)
    kx, cw, kf = ctrl.position_decay_rate_rad_s, ctrl.position_weight_rad_s, ctrl.force_decay_rate_rad_s
    ko, do = ctrl.object_stiffness_n_per_m, ctrl.object_damping_n_s_per_m
    k1, k2, k5, k6 = kx + cw, kx * cw, kf + ko / do, kf * ko / do
    mn, kn = est.nominal_mass_kg, est.nominal_force_constant_n_per_a
    n_sub = sc.sim.substeps
    dt = period / n_sub
    M, S = 0, N_DEV

    def step(z, forces=(0.0, 0.0)):
        z = z.copy()
        vm, taum, fm = _observe(sc, z, M, p, c, a_dob, a_rfob)
        vs, taus, fs = _observe(sc, z, S, p, c, a_dob, a_rfob)
        a_com = -k1 * (vm + vs) - k2 * (z[M + X] + z[S + X])
        a_dif = -k5 * (vm - vs) - k6 * (z[M + X] - z[S + X])
        currents = []
        sides = ((M, (a_com + a_dif) / 2, vm, taum, fm), (S, (a_com - a_dif) / 2, vs, taus, fs))
        for o, acc, vh, tau, f in sides:
            i = (mn * acc + tau) / kn
            z[o + XP], z[o + VH], z[o + TAU], z[o + F], z[o + IP] = z[o + X], vh, tau, f, i
            currents.append(i)
        for _ in range(n_sub):
            f_obj = (obj.stiffness_n_per_m * (z[M + X] - z[S + X])
                     + obj.damping_n_s_per_m * (z[M + V] - z[S + V]))
            for o, motor, i, push in ((M, sc.master, currents[0], -f_obj),
                                      (S, sc.slave, currents[1], f_obj)):
                v = z[o + V]
                drive = motor.force_constant_n_per_a * i - motor.viscous_n_s_per_m * v + push
                v = v + drive / motor.mass_kg * dt
                z[o + V], z[o + X] = v, z[o + X] + v * dt
        return z

    n = 2 * N_DEV
    return np.column_stack([step(np.eye(n)[j]) for j in range(n)])


def critical_gain(sample_map, sc, keys, lo: float, hi: float, rel: float = 1e-3) -> float:
    """The smallest value of ``keys`` (set together) at which ``sample_map`` leaves the unit circle.

    Bisection between ``lo`` (must be stable) and ``hi`` (must not be).
    """
    def stable(value):
        changed = sc.with_changes({key: value for key in keys})
        return spectral_radius(sample_map(changed)) < 1.0
    assert stable(lo) and not stable(hi)
    while hi - lo > rel * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return 0.5 * (lo + hi)


def spectral_radius(A: np.ndarray) -> float:
    return float(np.abs(np.linalg.eigvals(A)).max())


def critical_force_gain(sc, lo: float = 0.1, hi: float = 20.0) -> float:
    """The smallest ``K_f`` at which the linear bilateral loop loses stability."""
    return critical_gain(bilateral_sample_map, sc, ["controller.force_gain"], lo, hi)
