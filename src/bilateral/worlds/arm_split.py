"""The arm world's phases when the arms' joint counts differ: one phase per arm, out of line.

A slave of 3 joints is not a pair (:mod:`bilateral.worlds.arm_pair`): its joints' loops are
compile-time bounds, so each arm has its own kinematics (step 3), joint actuation (6) and
plant sub-step (8: :class:`bilateral.plants.arm_kernel.ArmPlant`,
``M(q) q'' + C q' + g = tau + J^T F``, the hand on the master's tip, the wall on the
slave's). Each is a compiled function of its own per arm (:mod:`bilateral.sim.outline`),
holding its own lane loop and called once per sample, for the literal lane count of one
path: the chunk and six smaller functions instead of one function holding all of them. The
arithmetic per element is that of the inlined phases (the same bits, ``tests/test_golden.py``);
the batched loop vectorises more of it (``bench/README.md``, "The arm world's 3-joint slave").
"""

from __future__ import annotations

from numba import njit

from ..controllers.task_space_kernels import joint_actuation_step, kinematics_step
from ..plants.arm_kernel import ArmPlant
from ..plants.tip_loads import TipHand, TipWall
from ..sim.outline import outlined_lanes, outlined_physics
from ..sim.phases import physics_phase


def split_physics(master, slave, rows: dict, coupled: bool, nominal_mass_row: int,
                  laws: tuple = ((), ())) -> tuple:
    """``(physics_m, physics_s)``: each arm's physics phase, ``physics(p, s, lanes, n_sub, dt, rows)``.

    One after the other they are the world's physics: the arms share no row in the physics,
    so this is the same arithmetic per element as one loop over both. ``laws``: the plug-in
    operator models and environment laws (``plugins/arm_building.py``).
    """
    sm, sums = rows["sample"], rows["sums"]
    physics_m = physics_phase((master,), (ArmPlant(
        rows["arm_m"].start, rows["scr_m"].start,
        TipHand(rows["hand"].start, (sm.x_int, sm.y_int, sm.vx_int, sm.vy_int), (sums.f_op_x, sums.f_op_y),
                laws[0]),
        coupled, nominal_mass_row),))
    physics_s = physics_phase((slave,), (ArmPlant(
        rows["arm_s"].start, rows["scr_s"].start,
        TipWall(rows["wall"].start, (sums.f_env_x, sums.f_env_y), laws[1]),
        coupled, nominal_mass_row),))
    return physics_m, physics_s


def split_steps(master, slave, rows: dict, refs: tuple) -> tuple:
    """``(per_arm, lane_steps)``: each arm's kinematics and actuation.

    ``per_arm``: the per-element steps by the names of ``_Variant.steps`` (``kin_m``,
    ``kin_s``, ``act_m``, ``act_s``; the real-time sides'); ``lane_steps``: the same in a lane
    loop each, ``step(p, s, lanes)``, the actuation on each arm's task acceleration rows.
    """
    ctrl0, lim, sm = rows["ctrl"].start, rows["limits"], rows["sample"]
    kin_m, kin_s, post = rows["kin_m"], rows["kin_s"], rows["posture"]
    kin_fn_m = kinematics_step(master, rows["arm_m"].start, kin_m, ctrl0, lim.w0_m)
    kin_fn_s = kinematics_step(slave, rows["arm_s"].start, kin_s, ctrl0, lim.w0_s)
    act_m = joint_actuation_step(master, kin_m, ctrl0, (lim.mid_m, lim.inv_half_m), post.q_m, refs, False)
    act_s = joint_actuation_step(slave, kin_s, ctrl0, (lim.mid_s, lim.inv_half_s), post.q_s, refs, True)

    # one lane loop per arm and step: each element's arithmetic is that of one loop, and the
    # smaller bodies vectorise (bench/simd_report.py)
    @njit(inline="always")
    def kin_lanes_m(p, s, lanes):
        for i in range(lanes):
            kin_fn_m(p, s, i)

    @njit(inline="always")
    def kin_lanes_s(p, s, lanes):
        for i in range(lanes):
            kin_fn_s(p, s, i)

    @njit(inline="always")
    def act_lanes_m(p, s, lanes):
        for i in range(lanes):
            act_m(p, s, i, s[sm.ax_m, i], s[sm.ay_m, i])

    @njit(inline="always")
    def act_lanes_s(p, s, lanes):
        for i in range(lanes):
            act_s(p, s, i, s[sm.ax_s, i], s[sm.ay_s, i])

    per_arm = {"kin_m": kin_fn_m, "kin_s": kin_fn_s, "act_m": act_m, "act_s": act_s}
    return per_arm, (kin_lanes_m, kin_lanes_s, act_lanes_m, act_lanes_s)


def split_phases(lanes: int, physics_m, physics_s, lane_steps: tuple) -> tuple:
    """``(kinematics, actuation, physics)`` of a chunk of ``lanes`` lanes, each arm's out of line.

    ``kinematics(p, s, lanes)``, ``actuation(p, s, lanes)``, ``physics(p, s, lanes, n_sub, dt,
    rows)`` call one compiled function per arm (the master's, then the slave's), compiled for
    ``lanes`` (:func:`~bilateral.sim.outline.outlined_lanes`): the chunk runner of one path.
    """
    kin_m_run, kin_s_run, act_m_run, act_s_run = (outlined_lanes(f, lanes) for f in lane_steps)
    # the two arms' physics are different bodies (2 and 3 joints): out of line this saves no
    # typing, but each is optimised alone and its lane loop vectorises (bench/README.md)
    run_m, run_s = outlined_physics(physics_m, lanes), outlined_physics(physics_s, lanes)

    @njit(inline="always")
    def kinematics(p, s, lanes):
        kin_m_run(p, s, lanes)
        kin_s_run(p, s, lanes)

    @njit(inline="always")
    def actuation(p, s, lanes):
        act_m_run(p, s, lanes)
        act_s_run(p, s, lanes)

    @njit(inline="always")
    def physics(p, s, lanes, n_sub, dt, rows):
        run_m(p, s, lanes, n_sub, dt, rows)
        run_s(p, s, lanes, n_sub, dt, rows)

    return kinematics, actuation, physics
