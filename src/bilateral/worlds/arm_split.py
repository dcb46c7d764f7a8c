"""The arm world's phases when the arms' joint counts differ: out of line, the physics per arm.

A slave of 3 joints and the 2-joint master: the kinematics (step 3) and the joint actuation
(6) are one body each for both arms, as for a pair of equal arms
(:func:`bilateral.worlds.arm_pair.pair_steps`), the joint count a run-time value of the arm
(each joint loop to the slave's count, the master's missing joint's terms not taken). The
plant sub-step (8: :class:`bilateral.plants.arm_kernel.ArmPlant`,
``M(q) q'' + C q' + g = tau + J^T F``, the hand on the master's tip, the wall on the
slave's) stays one phase per arm, each with its own compile-time joint count: one body for
both computed the master's missing joint (its cosine, sine and Cholesky row) on every
sub-step and measured 1.44 times the time of the two phases (``bench/README.md``, "The arm
world's 3-joint slave"). Each step is a compiled function of its own
(:mod:`bilateral.sim.outline`), holding its own lane loop and called once per sample, for
the literal lane count of one path: the chunk and four smaller functions. The arithmetic
per element is that of the inlined phases (the same bits, ``tests/test_golden.py``).
"""

from __future__ import annotations

from numba import njit

from ..plants.arm_kernel import ArmPlant
from ..plants.tip_loads import TipHand, TipWall
from ..sim.outline import outlined_lanes, outlined_physics
from ..sim.phases import physics_phase


def split_physics(master, slave, rows: dict, coupled: bool, nominal_mass_row: int,
                  laws: tuple = ((), ()), room: int | None = None) -> tuple:
    """``(physics_m, physics_s)``: each arm's physics phase, ``physics(p, s, lanes, n_sub, dt, rows)``.

    One after the other they are the world's physics: the arms share no row in the physics,
    so this is the same arithmetic per element as one loop over both. ``laws``: the plug-in
    operator models and environment laws (``plugins/arm_building.py``); ``room``: the joints
    the arms' bands have room for (``ArmPlant.room``: the slave's, so that the kinematics'
    one body reads both arms' bands alike).
    """
    sm, sums = rows["sample"], rows["sums"]
    physics_m = physics_phase((master,), (ArmPlant(
        rows["arm_m"].start, rows["scr_m"].start,
        TipHand(rows["hand"].start, (sm.x_int, sm.y_int, sm.vx_int, sm.vy_int), (sums.f_op_x, sums.f_op_y),
                laws[0]),
        coupled, nominal_mass_row, room),))
    physics_s = physics_phase((slave,), (ArmPlant(
        rows["arm_s"].start, rows["scr_s"].start,
        TipWall(rows["wall"].start, (sums.f_env_x, sums.f_env_y), laws[1]),
        coupled, nominal_mass_row, room),))
    return physics_m, physics_s


def split_phases(lanes: int, kinematics, actuation, physics_m, physics_s) -> tuple:
    """``(kinematics, actuation, physics)`` of a chunk of ``lanes`` lanes, out of line.

    ``kinematics(p, s, lanes)`` and ``actuation(p, s, lanes)`` (both arms' one body each) and
    each arm's ``physics(p, s, lanes, n_sub, dt, rows)`` (the master's, then the slave's) as
    compiled functions for ``lanes`` (:func:`~bilateral.sim.outline.outlined_lanes`): the
    chunk runner of one path.
    """
    kin_run, act_run = outlined_lanes(kinematics, lanes), outlined_lanes(actuation, lanes)
    run_m, run_s = outlined_physics(physics_m, lanes), outlined_physics(physics_s, lanes)

    @njit(inline="always")
    def physics(p, s, lanes, n_sub, dt, rows):
        run_m(p, s, lanes, n_sub, dt, rows)
        run_s(p, s, lanes, n_sub, dt, rows)

    return kin_run, act_run, physics
