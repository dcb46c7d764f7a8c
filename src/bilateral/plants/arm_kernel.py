"""The planar arm as a plant block over a device's joints: one physics sub-step of the whole arm.

The equations are those of :mod:`bilateral.plants.arm`; per sub-step, on column ``i``,
with the currents ``i_j`` held over the sample:

    theta_a = sum_{k <= a} q_k,  omega_a = sum_{k <= a} q'_k,
    tip x = sum_a l_a u(theta_a),  x' = sum_a l_a u'(theta_a) omega_a,  F = load(x, x')
    drive_j = N_j K_t,j i_j + L^T(l_a u'(theta_a) . F - h_a - gamma_a g cos theta_a)_j
    M(q) q'' = drive - friction(q', drive)         (Cholesky, M symmetric positive definite)
    q'[j+1] = q'[j] + dt q'',   q[j+1] = q[j] + dt q'[j+1]

integrated as every motor of the package, semi-implicit (symplectic) Euler on the
physics sub-step (:func:`bilateral.plants.motor.motor_substep`). Joint friction is
Karnopp's, joint by joint, as the linear motor's: a joint slower than the stick band
whose own drive (motor, gravity, Coriolis and the tip load on it) is within the static
level is held at rest; otherwise ``B q' + F_c sgn(q')`` (kinetic friction at break-away
at most the drive), and friction alone never reverses a joint within a sub-step. The
coupling torque that the other joints' accelerations put on a stuck joint through
``M`` is left out of its break-away test: a simplification of the constrained
(stuck-joint) dynamics, exact for independent joints.

A load on the tip is a task-space block (:class:`TipHand`, :class:`TipWall` in
:mod:`bilateral.plants.tip_loads`) or none; its force enters as ``J^T F``. The block
reads the device's rows by duck typing (``rows.joints[j].x``, ``.v``, ``.dev_s.i_prev``),
as :mod:`bilateral.plants.coupled` does, and keeps its per-sub-step values in scratch
rows of ``S`` (the chunk's private copy: they stay in L1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..layout import Declaration, declare
from .arm import ArmParams, link_coefficients


def arm_rows(joints: int) -> Declaration:
    """The parameter rows of an arm of ``joints`` joints (module docstring's symbols)."""
    n = joints
    return declare("arm", ("mu", n * n), ("gamma_g", n), ("length", n), ("rotor", n),
                   ("joint_kt", n), ("viscous", n), ("coulomb", n), ("static", n), "stick_v")


def arm_state(joints: int) -> Declaration:
    """The block's scratch rows: cos, sin, absolute rates, M (its Cholesky factor), the drive, q''."""
    n = joints
    return declare("arm scratch", ("cos", n), ("sin", n), ("omega", n), ("mass", n * n),
                   ("drive", n), ("acc", n), ("stuck", n))


def pack_arm(arm: ArmParams, tip_mass_kg: float = 0.0, room: int | None = None) -> np.ndarray:
    """The rows of :func:`arm_rows` for ``arm`` (a point mass at the tip folded into ``mu``).

    ``room``: the rows of ``arm_rows(room)`` for an arm of fewer joints (its ``mu`` the top-left
    block of ``room x room``, each per-joint group its first rows; the rest 0, never read: the
    sub-step's and the kinematics' loops stop at the arm's joints, :func:`arm_substep`'s
    ``room``); None: ``arm.joints``.
    """
    n = arm.joints
    room = n if room is None else room
    if room < n:
        raise ValueError(f"pack_arm: room for {room} joints, the arm has {n}")
    mu, gamma = link_coefficients(arm, tip_mass_kg)
    mu_room = np.zeros((room, room))
    mu_room[:n, :n] = mu

    def pad(values):
        out = np.zeros(room)
        out[:n] = values
        return out

    return np.concatenate([mu_room.ravel(), pad(gamma * arm.gravity_m_s2), pad(arm.link_lengths_m),
                           pad(arm.reflected_rotor_inertias), pad(arm.joint_torque_constants),
                           pad(arm.viscous_n_m_s_per_rad), pad(arm.coulomb_n_m), pad(arm.static_n_m),
                           [arm.stick_velocity_rad_s]])


@njit(inline="always", cache=True)
def velocity_product(p, s, i, a, n, stride, mu0, cos0, sin0, om0):
    """``h_a = sum_b mu_ab sin(theta_a - theta_b) omega_b^2``, link ``a``'s velocity-product term
    (:mod:`.arm`), from the absolute angles' cosines, sines and rates in rows ``cos0``,
    ``sin0``, ``om0``; the plant's dynamics and the controller's known torques share it.

    ``n`` joints (the sum's ``b < n``) in rows with room for ``stride`` (``mu`` row-major
    ``stride x stride``, ``stride`` a compile-time constant). ``n`` may be a run-time joint
    count (:func:`bilateral.controllers.task_space_kernels.kinematics_body` of arms of
    different joint counts): the loop runs to ``stride`` and a term past ``n`` is not taken
    (a select, not a guarded block: the lane loop around it stays one block that vectorises),
    so the sum is the arm's own, term for term in the same order.
    """
    ca = s[cos0 + a, i]
    sa = s[sin0 + a, i]
    h = 0.0
    for b in range(stride):
        # sin(theta_a - theta_b) = s_a c_b - c_a s_b
        ob = s[om0 + b, i]
        term = p[mu0 + a * stride + b, i] * (sa * s[cos0 + b, i] - ca * s[sin0 + b, i]) * ob * ob
        h = h + term if b < n else h
    return h


@njit(inline="always", cache=True)
def no_tip_load(p, s, i, j, dt, x, y, vx, vy):
    """A free tip: no force."""
    return 0.0, 0.0


@dataclass(frozen=True)
class ArmPlant:
    """The arm placed in a world: where its rows are, and what acts on its tip.

    Attributes
    ----------
    params_p0 : int
        First row of its band in ``P`` (:func:`arm_rows`).
    scratch_s0 : int
        First row of its scratch band in ``S`` (:func:`arm_state`).
    load : object or None
        A tip load with ``tip_force() -> f(p, s, i, j, dt, x, y, vx, vy) -> (fx, fy)`` (which
        also sums the force into its rows), or None for a free tip.
    coupled : bool
        False: the same arm with independent joints, each a constant inertia (its joint's
        nominal ``M_n,j``, read from its device band at ``rows.joints[j].dev_p.start +
        nominal_mass_row``) with its friction and the tip load's ``J^T F``, no coupling, Coriolis
        or gravity: the baseline ``bench/arm_world.py`` measures the coupled plant against.
    nominal_mass_row : int
        The nominal mass's offset in a device band (``bilateral.devices.P_MN``), for ``coupled = False``.
    room : int or None
        The joints its bands have room for (``arm_rows(room)``, ``arm_state(room)``; its own
        joints first, :func:`pack_arm`'s ``room``), at least its joints; None: its joints.
    """

    params_p0: int
    scratch_s0: int
    load: object = None
    coupled: bool = True
    nominal_mass_row: int = 0
    room: int | None = None

    def substep(self, rows):
        """The inlined sub-step ``sub(p, s, i, j, dt)`` of the arm whose joint rows are ``rows``."""
        tip_force = no_tip_load if self.load is None else self.load.tip_force()

        @njit(inline="always")
        def tip(p, s, i, j, dt, x, y, vx, vy, arm):
            return tip_force(p, s, i, j, dt, x, y, vx, vy)

        body = arm_substep(tuple(jr.x for jr in rows.joints), tuple(jr.v for jr in rows.joints),
                           tuple(jr.dev_s.i_prev for jr in rows.joints),
                           tuple(jr.dev_p.start + self.nominal_mass_row for jr in rows.joints),
                           self.params_p0, self.scratch_s0, tip, self.coupled, (0, 0, 0), self.room)

        @njit(inline="always")
        def sub(p, s, i, j, dt):
            body(p, s, i, j, dt, 0)

        return sub


def arm_substep(q_rows: tuple, v_rows: tuple, i_rows: tuple, mn_rows: tuple, params_p0: int,
                scratch_s0: int, tip_force, coupled: bool, shifts: tuple[int, int, int],
                room: int | None = None):
    """The arm's sub-step as ``sub(p, s, i, j, dt, arm)`` (inlined; the module docstring's equations).

    Every row is a constant of the closure plus a shift per arm: ``arm * shifts[0]`` in ``P``,
    ``arm * shifts[1]`` in ``S`` and ``arm * shifts[2]`` for the nominal masses ``mn_rows``
    (``coupled = False`` only), so that one body, lowered once, steps several arms of the same
    joint count whose bands are evenly spaced (:func:`bilateral.worlds.arm_pair.pair_physics`,
    a run-time loop over the arms); ``shifts = (0, 0, 0)`` is one arm's own rows. ``tip_force(p,
    s, i, j, dt, x, y, vx, vy, arm)`` is the load on the tip (it sums its force itself).
    ``room``: the joints the bands have room for (``arm_rows(room)``, ``arm_state(room)``: an
    arm of fewer joints in bands laid out for another arm's count), at least ``len(q_rows)``;
    None: ``len(q_rows)``. The loops run over the arm's own joints.
    """
    n = len(q_rows)
    m = n if room is None else room  # the bands' room: their rows' strides
    if m < n:
        raise ValueError(f"arm_substep: bands with room for {m} joints, the arm has {n}")
    p0 = params_p0
    mu0, gam0, len0, rot0 = p0, p0 + m * m, p0 + m * m + m, p0 + m * m + 2 * m
    kt0, vis0, cou0, sta0 = p0 + m * m + 3 * m, p0 + m * m + 4 * m, p0 + m * m + 5 * m, p0 + m * m + 6 * m
    stick = p0 + m * m + 7 * m
    s0 = scratch_s0
    cos0, sin0, om0, m0, dr0, acc0, st0 = (s0, s0 + m, s0 + 2 * m, s0 + 3 * m, s0 + 3 * m + m * m,
                                           s0 + 4 * m + m * m, s0 + 5 * m + m * m)
    p_shift, s_shift, mn_shift = shifts

    @njit(inline="always")
    def sub(p, s, i, j, dt, arm):
        po = arm * p_shift
        so = arm * s_shift
        # absolute angles and rates, their cosines and sines, the tip and its velocity
        theta = 0.0
        omega = 0.0
        x = 0.0
        y = 0.0
        vx = 0.0
        vy = 0.0
        for a in range(n):
            theta += s[q_rows[a] + so, i]
            omega += s[v_rows[a] + so, i]
            ca = math.cos(theta)
            sa = math.sin(theta)
            s[cos0 + so + a, i] = ca
            s[sin0 + so + a, i] = sa
            s[om0 + so + a, i] = omega
            la = p[len0 + po + a, i]
            x += la * ca
            y += la * sa
            vx -= la * sa * omega
            vy += la * ca * omega
        fx, fy = tip_force(p, s, i, j, dt, x, y, vx, vy, arm)
        # absolute-angle torques Q_a - h_a - G_a, then their suffix sums (L^T) into drive
        acc_sum = 0.0
        for a in range(n - 1, -1, -1):
            ca = s[cos0 + so + a, i]
            sa = s[sin0 + so + a, i]
            h = velocity_product(p, s, i, a, n, m, mu0 + po, cos0 + so, sin0 + so, om0 + so)
            la = p[len0 + po + a, i]
            if coupled:
                acc_sum += la * (ca * fy - sa * fx) - h - p[gam0 + po + a, i] * ca
            else:
                acc_sum += la * (ca * fy - sa * fx)
            s[dr0 + so + a, i] = acc_sum + p[kt0 + po + a, i] * s[i_rows[a] + so, i]
        # M = L^T A L + diag(rotor): B_jb = sum_{a >= j} A_ab, then M_jk = sum_{b >= k} B_jb
        for jj in range(n if coupled else 0):
            row = 0.0
            for kk in range(n - 1, -1, -1):
                col = 0.0
                for a in range(jj, n):
                    ca = s[cos0 + so + a, i]
                    sa = s[sin0 + so + a, i]
                    col += p[mu0 + po + a * m + kk, i] * (ca * s[cos0 + so + kk, i]
                                                          + sa * s[sin0 + so + kk, i])
                row += col
                s[m0 + so + jj * m + kk, i] = row
            s[m0 + so + jj * m + jj, i] += p[rot0 + po + jj, i]
        # Karnopp friction per joint on its own drive (module docstring)
        st = p[stick + po, i]
        for a in range(n):
            v = s[v_rows[a] + so, i]
            drive = s[dr0 + so + a, i]
            slow = abs(v) < st
            stuck = slow & (abs(drive) <= p[sta0 + po + a, i])
            direction = v if not slow else drive
            sign = 1.0 if direction > 0.0 else -1.0
            cou = p[cou0 + po + a, i]
            kinetic = (cou if cou < abs(drive) else abs(drive)) if slow else cou
            friction = kinetic * sign + (0.0 if slow else p[vis0 + po + a, i] * v)
            s[dr0 + so + a, i] = 0.0 if stuck else drive - friction
            s[st0 + so + a, i] = 1.0 if stuck else (0.0 if abs(drive) > cou else -1.0)
        if not coupled:  # independent joints: q''_j = drive_j / M_n,j
            for r in range(n):
                s[acc0 + so + r, i] = s[dr0 + so + r, i] / p[mn_rows[r] + arm * mn_shift, i]
        # Cholesky M = R R^T in place (lower triangle), then R R^T q'' = drive
        for r in range(n if coupled else 0):
            for c in range(r + 1):
                acc = s[m0 + so + r * m + c, i]
                for k in range(c):
                    acc -= s[m0 + so + r * m + k, i] * s[m0 + so + c * m + k, i]
                if r == c:
                    s[m0 + so + r * m + r, i] = math.sqrt(acc)
                else:
                    s[m0 + so + r * m + c, i] = acc / s[m0 + so + c * m + c, i]
        for r in range(n if coupled else 0):
            acc = s[dr0 + so + r, i]
            for k in range(r):
                acc -= s[m0 + so + r * m + k, i] * s[acc0 + so + k, i]
            s[acc0 + so + r, i] = acc / s[m0 + so + r * m + r, i]
        for r in range(n - 1 if coupled else -1, -1, -1):
            acc = s[acc0 + so + r, i]
            for k in range(r + 1, n):
                acc -= s[m0 + so + k * m + r, i] * s[acc0 + so + k, i]
            s[acc0 + so + r, i] = acc / s[m0 + so + r * m + r, i]
        for a in range(n):
            v = s[v_rows[a] + so, i]
            v_new = v + s[acc0 + so + a, i] * dt
            # a stuck joint rests; friction alone (drive within Coulomb) never reverses one
            hold = (s[st0 + so + a, i] > 0.5) | ((v_new * v < 0.0) & (s[st0 + so + a, i] < -0.5))
            v_new = 0.0 if hold else v_new
            s[v_rows[a] + so, i] = v_new
            s[q_rows[a] + so, i] = s[q_rows[a] + so, i] + v_new * dt

    return sub
