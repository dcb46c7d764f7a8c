"""The task-space law's steps of the arms, built per world from the arm's placed rows (issue 24).

:func:`kinematics_body` (fk, Jacobian, damped least-squares inverse, manipulability, the
model-based RFOB mapped to task space) and :func:`actuation_body` (task acceleration
to joint references, the null-space term, the joint PD of ``mode = 'joint_tracking'``, the
DOB actuation per joint, the joint-limit row) are inlined closures, one body for both arms
of a world (an arm index shifts its rows, :class:`ArmShifts`), whose rows are the arms'
constants (a closure's free variables, which numba compiles as constants, as
:mod:`bilateral.sim.phases` builds the roster's phases). The equations are in
:mod:`bilateral.controllers.task_space` and :mod:`bilateral.plants.arm`; they read the
device rows by attribute (``rows.joints[j].dev_s.x_prev``, ...).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit

from ..devices import P_KN, P_MN, P_RFOB_POLE, S_D_HAT, S_I_PREV, device_force_actuate
from ..layout import declare
from ..plants.arm_kernel import velocity_product
from . import task_space as ts
from .task_space import dls_gram_inverse


def kinematics_rows(n: int):
    """The scratch rows of one arm's task-space state (:func:`kinematics_body`)."""
    return declare("kinematics", "x", "y", "vx", "vy", "fx", "fy", "w", "jdq_x", "jdq_y",
                   ("jx", n), ("jy", n), ("pinv_x", n), ("pinv_y", n), ("qdd_ref", n), ("cos", n),
                   ("sin", n), ("omega", n), ("tau_ext", n), ("comp_f", n), "limit")


class ArmShifts(NamedTuple):
    """How far each group of an arm's rows lies from the first arm's, per arm index (rows).

    An arm ``a`` of a pair stepped by one body (:func:`kinematics_body`, :func:`actuation_body`)
    reads row ``c + a * shift`` for each row ``c`` of the first arm: ``dev_s`` / ``dev_p``
    its joints' device bands in ``S`` / ``P``, ``joint`` its joints' true angles, ``arm_p`` its
    arm band in ``P``, ``kin`` its kinematics band in ``S``, ``w0``, ``limits``, ``posture``
    its manipulability threshold, joint-limit and posture rows. All 0: one arm's own rows.
    """

    dev_s: int = 0
    dev_p: int = 0
    joint: int = 0
    arm_p: int = 0
    kin: int = 0
    w0: int = 0
    limits: int = 0
    posture: int = 0


def kinematics_body(rows, arm_p0: int, kin, ctrl_p0: int, w0_row: int, shifts: ArmShifts,
                    joints: tuple[int, int] | None = None) -> Any:
    """3: the arm's task-space state from its joints' estimates, ``kinematics(p, s, i, arm)`` (inlined).

    ``rows``, ``arm_p0``, ``kin``, ``w0_row`` are the first arm's; arm ``arm`` reads them shifted
    by :class:`ArmShifts` (one body, lowered once, for the arms of one joint count). ``joints =
    (n0, dn)``: arm ``arm`` has ``n0 + arm * dn`` joints (a run-time count, arms of different
    joint counts in one body: :mod:`bilateral.worlds.arm_pair`), at most ``len(rows.joints)``,
    the room its rows (``kin``, ``arm_p0``'s band) have; every joint loop runs to that literal
    room (LLVM unrolls it, the lane loop around the body stays innermost) and skips a joint past
    the arm's count, so each arm's operations are its own, in the same order (the same bits);
    ``None``: every arm has ``len(rows.joints)``.

    The joints' RFOBs see every torque their nominal model ``M_n,j q''_j`` leaves out: the
    tip's load, and the arm's own coupling, Coriolis and gravity torques. The known part
    is removed before the map to task space (a model-based RFOB, the arm's model identified
    exactly: an assumption), with the previous sample's joint reference standing for the
    acceleration (the DOBs make ``q'' = q''_ref``; where a drive saturated, the acceleration its
    current gives, ``(K_n i - d_hat)/M_n``), through the RFOB's own low-pass ``Q_r``
    (the RFOB sees these torques through it; unfiltered, the difference ``(1 - Q_r)`` of the
    inertial term closes a loop through the common mode that diverges, measured):
    ``tau_ext = tau_hat - Q_r [(M(q) - diag M_n) q''_ref + C(q, q') q' + g(q)]``,
    ``F_hat = J^#T tau_ext``.
    """
    n = len(rows.joints)
    n0, dn = (n, 0) if joints is None else joints
    q_rows = tuple(j.dev_s.x_prev for j in rows.joints)
    v_rows = tuple(j.dev_s.v_prev for j in rows.joints)
    f_rows = tuple(j.dev_s.f_hat for j in rows.joints)
    mn_rows = tuple(j.dev_p.start + P_MN for j in rows.joints)
    pole_rows = tuple(j.dev_p.start + P_RFOB_POLE for j in rows.joints)
    cf0 = kin.comp_f
    mu0, gam0, len0, rot0 = arm_p0, arm_p0 + n * n, arm_p0 + n * n + n, arm_p0 + n * n + 2 * n
    cos0, sin0, om0, te0, qdd0 = kin.cos, kin.sin, kin.omega, kin.tau_ext, kin.qdd_ref
    jx0, jy0, px0, py0 = kin.jx, kin.jy, kin.pinv_x, kin.pinv_y
    lam_row = ctrl_p0 + ts.P_LAMBDA_MAX_SQ
    sh_ds, sh_dp, sh_ap, sh_ks, sh_w0 = shifts.dev_s, shifts.dev_p, shifts.arm_p, shifts.kin, shifts.w0
    kx0, ky0, kvx0, kvy0, kfx0, kfy0, kw0, kjx0, kjy0 = (kin.x, kin.y, kin.vx, kin.vy, kin.fx, kin.fy, kin.w,
                                                         kin.jdq_x, kin.jdq_y)

    @njit(inline="always")
    def kinematics(p, s, i, arm):
        ds = arm * sh_ds
        dp = arm * sh_dp
        ap = arm * sh_ap
        ks = arm * sh_ks
        na = n0 + arm * dn  # this arm's joints (n: the rows' room)
        theta = 0.0
        omega = 0.0
        x = 0.0
        y = 0.0
        ax = 0.0
        ay = 0.0
        for a in range(n):
            if a >= na:
                continue
            theta += s[q_rows[a] + ds, i]
            omega += s[v_rows[a] + ds, i]
            la = p[len0 + ap + a, i]
            ca = np.cos(theta)
            sa = np.sin(theta)
            x += la * ca
            y += la * sa
            # J' q' = -sum l_a u(theta_a) omega_a^2 (the tip's centripetal acceleration)
            ax -= la * ca * omega * omega
            ay -= la * sa * omega * omega
            s[jx0 + ks + a, i] = -la * sa
            s[jy0 + ks + a, i] = la * ca
            s[cos0 + ks + a, i] = ca
            s[sin0 + ks + a, i] = sa
            s[om0 + ks + a, i] = omega
        for a in range(n - 2, -1, -1):  # J's columns are suffix sums of the links' terms
            if a + 1 < na:
                s[jx0 + ks + a, i] += s[jx0 + ks + a + 1, i]
                s[jy0 + ks + a, i] += s[jy0 + ks + a + 1, i]
        # the known torques, plants/arm.py: L^T (h + G) + (L^T A L + diag(rotor) - diag(M_n)) q''
        suffix = 0.0
        for a in range(n - 1, -1, -1):
            if a >= na:
                continue
            ca = s[cos0 + ks + a, i]
            h = velocity_product(p, s, i, a, na, n, mu0 + ap, cos0 + ks, sin0 + ks, om0 + ks)
            suffix += h + p[gam0 + ap + a, i] * ca
            s[te0 + ks + a, i] = suffix
        for jj in range(n):
            if jj >= na:
                continue
            row = 0.0
            inertial = 0.0
            for kk in range(n - 1, -1, -1):
                if kk >= na:
                    continue
                col = 0.0
                for a in range(jj, n):
                    if a < na:
                        col += p[mu0 + ap + a * n + kk, i] * (s[cos0 + ks + a, i] * s[cos0 + ks + kk, i]
                                                         + s[sin0 + ks + a, i] * s[sin0 + ks + kk, i])
                row += col
                m_jk = row + (p[rot0 + ap + jj, i] - p[mn_rows[jj] + dp, i] if kk == jj else 0.0)
                inertial += m_jk * s[qdd0 + ks + kk, i]
            pole = p[pole_rows[jj] + dp, i]
            comp = pole * s[cf0 + ks + jj, i] + (1.0 - pole) * (s[te0 + ks + jj, i] + inertial)
            s[cf0 + ks + jj, i] = comp
            s[te0 + ks + jj, i] = s[f_rows[jj] + ds, i] - comp
        vx = 0.0
        vy = 0.0
        jxx = 0.0
        jxy = 0.0
        jyy = 0.0
        for a in range(n):
            if a >= na:
                continue
            jx = s[jx0 + ks + a, i]
            jy = s[jy0 + ks + a, i]
            vx += jx * s[v_rows[a] + ds, i]
            vy += jy * s[v_rows[a] + ds, i]
            jxx += jx * jx
            jxy += jx * jy
            jyy += jy * jy
        gxx, gxy, gyy, w = dls_gram_inverse(jxx, jxy, jyy, p[w0_row + arm * sh_w0, i], p[lam_row, i])
        fx = 0.0
        fy = 0.0
        for a in range(n):  # J^# = J^T G, F_hat = J^#T tau_hat
            if a >= na:
                continue
            jx = s[jx0 + ks + a, i]
            jy = s[jy0 + ks + a, i]
            pxa = jx * gxx + jy * gxy
            pya = jx * gxy + jy * gyy
            s[px0 + ks + a, i] = pxa
            s[py0 + ks + a, i] = pya
            fx += pxa * s[te0 + ks + a, i]
            fy += pya * s[te0 + ks + a, i]
        s[kx0 + ks, i] = x
        s[ky0 + ks, i] = y
        s[kvx0 + ks, i] = vx
        s[kvy0 + ks, i] = vy
        s[kfx0 + ks, i] = fx
        s[kfy0 + ks, i] = fy
        s[kw0 + ks, i] = w
        s[kjx0 + ks, i] = ax
        s[kjy0 + ks, i] = ay

    return kinematics


def actuation_body(rows, kin, ctrl_p0: int, limit_rows: tuple[int, int], posture_p0: int, ref_rows,
                   shifts: ArmShifts, joints: tuple[int, int] | None = None):
    """5-6: task acceleration -> joint references -> currents, per joint, on column ``i`` (inlined).

    ``actuate(p, s, i, ax_ref, ay_ref, arm)``: ``rows``, ``kin``, ``limit_rows``, ``posture_p0``
    are the first arm's, arm ``arm`` reads them shifted by :class:`ArmShifts`. In joint-tracking
    mode arm 0 (the master) holds its posture and the others (the slave) track their joint
    reference ``ref_rows`` (q_r, q_r', q_r'' rows per joint); both laws are evaluated and the
    arm's selected, each its own expression (the same bits as a law of its own). ``joints``: as
    :func:`kinematics_body`'s (an arm of more than 2 joints is redundant: its null-space term).
    """
    n = len(rows.joints)
    n0, dn = (n, 0) if joints is None else joints
    q_rows = tuple(j.dev_s.x_prev for j in rows.joints)
    v_rows = tuple(j.dev_s.v_prev for j in rows.joints)
    true_q = tuple(j.x for j in rows.joints)
    dev = tuple((j.dev_p.start, j.dev_s.start) for j in rows.joints)
    px0, py0, jx0, jy0, qdd0 = kin.pinv_x, kin.pinv_y, kin.jx, kin.jy, kin.qdd_ref
    jdqx0, jdqy0, lim_row = kin.jdq_x, kin.jdq_y, kin.limit
    mode_row, dob_row = ctrl_p0 + ts.P_MODE_JOINT, ctrl_p0 + ts.P_DOB
    nkd, nkp = ctrl_p0 + ts.P_NULL_KD, ctrl_p0 + ts.P_NULL_KP
    jkp, jkd = ctrl_p0 + ts.P_JOINT_KP, ctrl_p0 + ts.P_JOINT_KD
    # some arm of the body has more than 2 joints (which one: ``na > 2``, at run time)
    any_redundant = max(n0, n0 + dn) > 2
    mid0, inv0 = limit_rows
    q_r, qd_r, qdd_r = ref_rows
    sh_ds, sh_dp, sh_j, sh_ks = shifts.dev_s, shifts.dev_p, shifts.joint, shifts.kin
    sh_lim, sh_post = shifts.limits, shifts.posture

    @njit(inline="always")
    def actuate(p, s, i, ax_ref, ay_ref, arm):
        ds = arm * sh_ds
        dp = arm * sh_dp
        ks = arm * sh_ks
        lo = arm * sh_lim
        po = posture_p0 + arm * sh_post
        na = n0 + arm * dn  # this arm's joints (n: the rows' room)
        redundant = na > 2
        rx = ax_ref - s[jdqx0 + ks, i]
        ry = ay_ref - s[jdqy0 + ks, i]
        # the null-space term of a redundant arm: q''_0 - J^# J q''_0
        nx = 0.0
        ny = 0.0
        if any_redundant and redundant:
            for a in range(n):
                if a >= na:
                    continue
                q0 = -p[nkd, i] * s[v_rows[a] + ds, i] - p[nkp, i] * (s[q_rows[a] + ds, i] - p[po + a, i])
                s[qdd0 + ks + a, i] = q0
                nx += s[jx0 + ks + a, i] * q0
                ny += s[jy0 + ks + a, i] * q0
        joint_mode = p[mode_row, i] > 0.5
        limit = 0.0
        for a in range(n):
            if a >= na:
                continue
            task = s[px0 + ks + a, i] * (rx - nx) + s[py0 + ks + a, i] * (ry - ny)
            task = task + s[qdd0 + ks + a, i] if redundant else task
            q = s[q_rows[a] + ds, i]
            v = s[v_rows[a] + ds, i]
            # the slave tracks its joint reference, the master holds its posture
            track = s[qdd_r[a], i] + p[jkd, i] * (s[qd_r[a], i] - v) + p[jkp, i] * (s[q_r[a], i] - q)
            hold = -p[jkd, i] * v - p[jkp, i] * (q - p[po + a, i])
            pd = hold if arm == 0 else track
            qdd = pd if joint_mode else task
            dp0, ds0 = dev[a]
            dp0 = dp0 + dp
            ds0 = ds0 + ds
            dob = p[dob_row, i]
            mn = p[dp0 + P_MN, i]
            device_force_actuate(p, dp0, s, ds0, i, dob, mn * qdd, 0.0)
            # the acceleration the (saturated) current gives in the nominal model, the model-based
            # RFOB's q'' of the next sample: q''_ref itself unless the drive saturated
            s[qdd0 + ks + a, i] = (p[dp0 + P_KN, i] * s[ds0 + S_I_PREV, i] - dob * s[ds0 + S_D_HAT, i]) / mn
            # the safety limit: |q - q_mid| / q_half of the true angle (> 1: past a joint limit)
            r = abs(s[true_q[a] + arm * sh_j, i] - p[mid0 + lo + a, i]) * p[inv0 + lo + a, i]
            limit = r if r > limit else limit
        s[lim_row + ks, i] = limit

    return actuate
