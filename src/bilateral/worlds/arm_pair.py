"""The arm world's physics when both arms have the same joint count: one body for the two arms.

The physics of the ``arm`` world steps each arm's plant (:func:`bilateral.plants.arm_kernel.arm_substep`,
``M(q) q'' + C q' + g = tau + J^T F``) over the sample's ``n_sub`` sub-steps; the hand holds
the master's tip, the wall stands before the slave's. Two inlined copies of that sub-step
were a third of the world's compiled code (``bench/README.md``, "Cold compile"). When the
slave has the master's joint count, the arms' bands are laid out evenly spaced instead, so
that one body, typed and lowered once, steps both in a run-time loop over the arms::

    for arm in (0, 1):
        band(arm) <- q, q', i, force sums of the arm's joints         (copy in)
        n_sub sub-steps of the lane loop: sub(p, s, i, j, dt, arm)    (one body)
        q, q', force sums <- band(arm)                                (copy out)

Arm ``a`` reads ``P`` rows ``c + a * p_shift`` (its :func:`~bilateral.plants.arm_kernel.arm_rows`
band and its tip band: the hand's rows for the master, the wall's for the slave) and ``S``
rows ``c + a * s_shift`` (its copy band and its scratch band), with ``c`` the master's rows.
Within one arm every row the lane loop stores is the same run-time base plus a constant, so
the loop vectorises as the constant rows did (``bench/simd_report.py``). The joints' own rows
(placed by the roster, the sensing's) are not evenly spaced with the scratch, hence the copy,
about ``5 n + 4`` rows per arm per sample against ``n_sub`` sub-steps of the whole arm.

The arithmetic per arm and element is that of the arm's own sub-step (the tip's force is
selected between the hand's and the wall's, each its own expression, a plug-in's law
included: :func:`~bilateral.plants.tip_loads.hand_or_wall`), so every trajectory keeps its
bits (``tests/test_golden.py``). The kinematics (phase 3) and the joint actuation (phase 6)
are one body each likewise (:func:`pair_steps`), each arm's rows the master's plus a shift
per group of rows (:func:`pair_shifts`). With a slave of more joints (3) than the master (2)
they are still one body each: every band has room for the slave's joints, the slave's joint
``a`` is the master's row plus the group's shift for every ``a`` (:func:`room_joints`: past
the master's joints, rows the master never reads), and each arm's joint count is a run-time
value, ``n0 + arm * dn`` (:func:`joint_counts`). The joint loops still run to the
compile-time room, so that LLVM unrolls them and the lane loop around the body stays the
innermost loop; a joint past the arm's count is skipped (a guarded block), or in the
velocity-product sum its term not taken (a select: guarded, that sum kept the kinematics'
lane loop from vectorising, measured with ``bench/simd_report.py``'s count), so each arm's
operations are its own, in the same order: the same bits. The
physics of such a pair stays one phase per arm (``worlds/arm_split.py``): one body computed
the master's missing joint on every sub-step (``bench/README.md``).
"""

from __future__ import annotations

from typing import NamedTuple

from numba import njit

from ..controllers.task_space_kernels import ArmShifts, actuation_body, kinematics_body
from ..layout import declare
from ..plants.arm_kernel import arm_state, arm_substep
from ..plants.tip_loads import hand_or_wall
from ..sim.roster import JointRows


def copy_rows(n: int):
    """An arm's copy band: its joints' angles, rates and currents, its tip's force sums."""
    return declare("arm copy", ("q", n), ("v", n), ("i", n), "fx", "fy")


def add_pair_bands(S, n: int) -> dict:
    """Append the arms' copy and scratch bands to ``S`` in the pair's order: master, then slave.

    Returns the bands by name (``copy_m``, ``scr_m``, ``copy_s``, ``scr_s``) and ``s_shift``.
    """
    bands = {"copy_m": S.add("copy_m", copy_rows(n)), "scr_m": S.add("arm_m", arm_state(n)),
             "copy_s": S.add("copy_s", copy_rows(n)), "scr_s": S.add("arm_s", arm_state(n))}
    bands["s_shift"] = bands["copy_s"].start - bands["copy_m"].start
    return bands


def _check_even(what: str, master: tuple, slave: tuple) -> int:
    """The one shift between the master's rows and the slave's, or ValueError (a layout bug).

    A slave of more joints than the master: its first ``len(master)`` rows against the master's.
    """
    shifts = {b - a for a, b in zip(master, slave[:len(master)], strict=True)}
    if len(shifts) != 1:
        raise ValueError(f"arm pair: the arms' {what} rows are not evenly spaced ({sorted(shifts)})")
    return shifts.pop()


class ArmJoints(NamedTuple):
    """The joint rows a body of both arms is built on (its ``rows.joints``): the master's, then
    the slave's further joints shifted back by the master-to-slave shifts, so that arm 1 reads
    the slave's own rows; arm 0 (the master) never uses those (its joint count stops before)."""

    joints: tuple


def _shifted(band, shift: int):
    """A layout band (a named tuple of rows) moved by ``shift`` rows."""
    return type(band)(*(row + shift for row in band))


def joint_counts(master, slave) -> tuple[int, int]:
    """``(n0, dn)``: arm ``a`` of the pair has ``n0 + a * dn`` joints (the bodies' ``joints``);
    ValueError for a master of more joints than the slave (its rows would not be the room's)."""
    n_m, n_s = len(master.joints), len(slave.joints)
    if n_s < n_m:
        raise ValueError(f"arm pair: a master of {n_m} joints and a slave of {n_s}: the slave must "
                         "have at least the master's joints")
    return n_m, n_s - n_m


def room_joints(master, slave, shifts: ArmShifts) -> ArmJoints:
    """The master's joints and, past them, the slave's shifted back (:class:`ArmJoints`)."""
    extra = tuple(JointRows(None, _shifted(j.dev_p, -shifts.dev_p), _shifted(j.dev_s, -shifts.dev_s),
                            j.x - shifts.joint, j.v - shifts.joint)
                  for j in slave.joints[len(master.joints):])
    return ArmJoints(tuple(master.joints) + extra)


def pair_physics(master, slave, rows: dict, bands: dict, coupled: bool, nominal_mass_row: int,
                 laws: tuple = ((), ())):
    """``(physics, physics_m, physics_s)``: both arms' physics phase, and each arm's alone.

    Each is ``physics(p, s, lanes, n_sub, dt, rows)`` (:mod:`bilateral.sim.sample`'s physics);
    ``physics_m`` / ``physics_s`` step one arm (the real-time sides' plants, worlds/arm_rt.py).
    ``rows`` are the world's bands (``arm_m``, ``arm_s``, ``hand``, ``wall``, ``sample``,
    ``sums``), ``bands`` those of :func:`add_pair_bands`; ``laws``: the plug-in operator models
    and environment laws (``plugins/arm_building.py``), none for the built-in hand and wall.
    """
    n = len(master.joints)
    if len(slave.joints) != n:  # a slave of more joints: one physics phase per arm (worlds/arm.py)
        raise ValueError(f"arm pair physics: a master of {n} joints and a slave of {len(slave.joints)}")
    p_shift = _check_even("parameter", (rows["arm_m"].start, rows["hand"].start),
                          (rows["arm_s"].start, rows["wall"].start))
    s_shift = _check_even("state", (bands["copy_m"].start, bands["scr_m"].start),
                          (bands["copy_s"].start, bands["scr_s"].start))
    mn_shift = _check_even("nominal mass", tuple(j.dev_p.start for j in master.joints),
                           tuple(j.dev_p.start for j in slave.joints))
    cm, sm, sums = bands["copy_m"], rows["sample"], rows["sums"]
    tip = hand_or_wall(rows["hand"].start, (sm.x_int, sm.y_int, sm.vx_int, sm.vy_int), cm.fx,
                       (p_shift, s_shift), *laws)
    body = arm_substep(tuple(cm.q + a for a in range(n)), tuple(cm.v + a for a in range(n)),
                       tuple(cm.i + a for a in range(n)),
                       tuple(j.dev_p.start + nominal_mass_row for j in master.joints),
                       rows["arm_m"].start, bands["scr_m"].start, tip, coupled, (p_shift, s_shift, mn_shift))
    # each arm's source rows in the order of its copy band (q, q', i, then the force sums)
    sources = ()
    for dev, f_sums in ((master, (sums.f_op_x, sums.f_op_y)), (slave, (sums.f_env_x, sums.f_env_y))):
        sources += (*(j.x for j in dev.joints), *(j.v for j in dev.joints),
                    *(j.dev_s.i_prev for j in dev.joints), *f_sums)
    width = 3 * n + 2
    c0 = cm.start

    @njit(inline="always")
    def step_arm(p, s, lanes, n_sub, dt, arm):
        band = c0 + arm * s_shift
        for r in range(width):
            src = sources[arm * width + r]
            for i in range(lanes):
                s[band + r, i] = s[src, i]
        for j in range(n_sub):
            for i in range(lanes):
                body(p, s, i, j, dt, arm)
        # back: the angles, rates and sums (the currents come back unchanged)
        for r in range(width):
            dst = sources[arm * width + r]
            for i in range(lanes):
                s[dst, i] = s[band + r, i]

    @njit(inline="always")
    def physics(p, s, lanes, n_sub, dt, rows):
        for arm in range(2):
            step_arm(p, s, lanes, n_sub, dt, arm)

    @njit(inline="always")
    def physics_m(p, s, lanes, n_sub, dt, rows):
        step_arm(p, s, lanes, n_sub, dt, 0)

    @njit(inline="always")
    def physics_s(p, s, lanes, n_sub, dt, rows):
        step_arm(p, s, lanes, n_sub, dt, 1)

    return physics, physics_m, physics_s


def pair_shifts(master, slave, rows: dict) -> ArmShifts:
    """The slave's rows less the master's, per group (:class:`ArmShifts`); ValueError where a
    group is not evenly spaced (a layout bug)."""
    lim, post = rows["limits"], rows["posture"]

    def even(what, row):  # a slave of more joints: its first joints against the master's
        return _check_even(what, tuple(row(j) for j in master.joints), tuple(row(j) for j in slave.joints))

    return ArmShifts(
        dev_s=even("device state", lambda j: j.dev_s.start),
        dev_p=even("device parameter", lambda j: j.dev_p.start),
        joint=even("joint", lambda j: j.x),
        arm_p=rows["arm_s"].start - rows["arm_m"].start,
        kin=rows["kin_s"].start - rows["kin_m"].start,
        w0=lim.w0_s - lim.w0_m,
        limits=_check_even("joint-limit", (lim.mid_m, lim.inv_half_m), (lim.mid_s, lim.inv_half_s)),
        posture=post.q_s - post.q_m)


def pair_steps(master, slave, rows: dict, refs: tuple) -> tuple:
    """``(kinematics, actuation, per_arm)``: phases 3 and 6 of both arms, one body each.

    ``kinematics(p, s, lanes)`` and ``actuation(p, s, lanes)`` run a lane loop per arm over one
    body (:func:`~bilateral.controllers.task_space_kernels.kinematics_body`, ``actuation_body``:
    the master's rows shifted by :func:`pair_shifts`), the actuation on each arm's task
    acceleration rows (``ax_m, ay_m`` / ``ax_s, ay_s``). ``per_arm``: the same bodies for one
    arm, by the names of ``_Variant.steps`` (``kin_m``, ``kin_s``, ``act_m``, ``act_s``).
    """
    shifts = pair_shifts(master, slave, rows)
    counts = joint_counts(master, slave)
    arms = room_joints(master, slave, shifts)
    ctrl0, lim, sm = rows["ctrl"].start, rows["limits"], rows["sample"]
    kin = kinematics_body(arms, rows["arm_m"].start, rows["kin_m"], ctrl0, lim.w0_m, shifts, counts)
    act = actuation_body(arms, rows["kin_m"], ctrl0, (lim.mid_m, lim.inv_half_m), rows["posture"].q_m, refs,
                         shifts, counts)
    a_shift = _check_even("task acceleration", (sm.ax_m, sm.ay_m), (sm.ax_s, sm.ay_s))
    ax0, ay0 = sm.ax_m, sm.ay_m

    @njit(inline="always")
    def kinematics(p, s, lanes):
        for arm in range(2):
            for i in range(lanes):
                kin(p, s, i, arm)

    @njit(inline="always")
    def actuation(p, s, lanes):
        for arm in range(2):
            ax = ax0 + arm * a_shift
            ay = ay0 + arm * a_shift
            for i in range(lanes):
                act(p, s, i, s[ax, i], s[ay, i], arm)

    @njit(inline="always")
    def kin_m(p, s, i):
        kin(p, s, i, 0)

    @njit(inline="always")
    def kin_s(p, s, i):
        kin(p, s, i, 1)

    @njit(inline="always")
    def act_m(p, s, i, ax_ref, ay_ref):
        act(p, s, i, ax_ref, ay_ref, 0)

    @njit(inline="always")
    def act_s(p, s, i, ax_ref, ay_ref):
        act(p, s, i, ax_ref, ay_ref, 1)

    return kinematics, actuation, {"kin_m": kin_m, "kin_s": kin_s, "act_m": act_m, "act_s": act_s}
