"""The ``arm`` world: a 2-link master arm and a 2- or 3-link slave arm in task-space bilateral control.

Two devices of the roster, each an arm whose joints are a sub-band of its rows
(``Device(role, joints=n)``), each joint sensed by the package's device kernels (encoder,
velocity, DOB and RFOB with the joint's nominal inertia ``M_n,j``: the diagonal nominal
model), each arm's joints coupled in one plant block (:class:`bilateral.plants.arm_kernel.ArmPlant`:
``M(q) q'' + C q' + g = tau + J^T F``). The operator's 2-D hand holds the master's tip, a
wall line at any angle stands before the slave's. The law is Table 2.1 per task-space axis
(:mod:`bilateral.controllers.task_space`). For sample ``k``::

    1. operator    the hand's intended point, its velocity and the clutch at t_k (profiles)
    2. sensing     every joint of both arms: encoder, velocity, DOB, RFOB       (SENSE)
    3. kinematics  each arm: x = fk(q), x' = J q', J' q', w = sqrt(det J J^T),
                   J^# (damped least squares), F_hat = J^#T tau_hat            (_kinematics)
    4. clutch      on engaging, the offsets x_m0, x_s0 (engage-relative); on release, x_hold
    5. controller  Table 2.1 per axis -> x''_m,ref, x''_s,ref (released: master free, slave holds);
                   q''_ref = J^# (x''_ref - J' q') (+ the null-space term of a 3-link slave);
                   mode 'joint_tracking': the slave's joint PD instead, the master holds
    6. actuation   per joint: i = sat((M_n,j q''_ref,j + dob d_hat_j) / (N_j K_t,j))
    7. record, 8. physics (n_sub sub-steps of both arms, hand and wall on the tips), 9. health
       (a joint past its limit is the named safety stop 'joint_limit_m' / 'joint_limit_s')

The slave's joint count shapes the loop (its rows are compile-time constants), so the
world has one compiled variant per count (2, 3), each compiled when first used; a batch
shares one (``slave.link_lengths_m`` is structural in length). Steps 3 and 6 are one body
each for both arms, a run-time loop over the arms (:mod:`bilateral.worlds.arm_pair`: a
shorter cold compile, the same bits); with a slave of more joints than the master, each arm's
joint count is a run-time value in that body (the bands have room for the slave's joints).
Step 8 is one body too for a slave of the master's joint count, one phase per arm otherwise
(:mod:`bilateral.worlds.arm_split`, out of line).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from ..controllers import bilateral as table21
from ..controllers import task_space as ts
from ..controllers.arm_sections import (
    ArmOperatorParams,
    ArmWallParams,
    JointEstimatorParams,
    JointReferenceParams,
    MasterArmParams,
    minimum_jerk,
)
from ..controllers.bilateral import bilateral_accelerations
from ..controllers.task_space import TaskSpaceParams
from ..controllers.task_space_kernels import kinematics_rows
from ..devices import P_MN, pack_device
from ..errors import ConfigError
from ..layout import Layout, span
from ..plants.arm import ArmParams, best_manipulability, forward_kinematics
from ..plants.arm_kernel import arm_rows, arm_state, pack_arm
from ..plants.tip_loads import TIP_HAND, TIP_WALL
from ..plugins import arm_building
from ..plugins import kinds as plugin_kinds
from ..sim._shared import FINITE, LANES, LIMIT, POSITION, VELOCITY, chunk_index
from ..sim.assembly import check_structural, shared_columns
from ..sim.loop import LoopSpec, run_loop
from ..sim.params import SimParams
from ..sim.phases import sense_phase
from ..sim.recording import RunEstimate, check_memory, record_counts, sample_times, select_signals
from ..sim.roster import Device, Roster
from ..sim.sample import chunk_runner
from ..sim.trajectory import Trajectory
from .arm_pair import add_pair_bands, pair_physics, pair_steps
from .arm_split import split_phases, split_physics

SECTIONS: dict[str, type] = {
    "sim": SimParams, "master": MasterArmParams, "slave": ArmParams, "estimators": JointEstimatorParams,
    "controller": TaskSpaceParams, "operator": ArmOperatorParams, "environment": ArmWallParams,
    "reference": JointReferenceParams,
}
# a loaded environment law's or operator model's own section (plugins/kinds.py)
plugin_kinds.attach_sections(SECTIONS)
MASTER_JOINTS = 2
SLAVE_JOINTS = (2, 3)

# the profiles each element reads per sample: the hand's intent (x, y, x', y'), the clutch, and the
# slave's joint reference q_r, q_r', q_r'' (3 joints' room)
PROFILE_ROWS = 5 + 9


@dataclass(frozen=True)
class _Variant:
    """One compiled shape of the world: its layouts, rows, phases and chunk (slave of ``ns`` joints)."""

    ns: int
    p_layout: Layout
    s_layout: Layout
    master: Any
    slave: Any
    rows: dict
    run_chunk: Any
    signals: tuple
    record_rows: np.ndarray
    health_signals: tuple
    health_kinds: tuple
    # the sample's inlined steps by name, for the real-time sides (worlds/arm_rt.py): the
    # same functions ``head`` and ``physics`` call
    steps: dict | None = None
    # the plug-in bands (plugins/arm_building.py): none but in a variant built for plug-ins
    plugins: Any = None
    # the one-lane path's chunk where it differs from ``run_chunk`` (the vector path's): out-of-line
    # steps are compiled per literal lane count (sim/outline.py)
    run_chunk_one: Any = None


def _variant(ns: int, coupled: bool = True) -> _Variant:
    """The world's shape for a slave of ``ns`` joints; ``coupled = False``: both arms' joints
    independent (constant nominal inertias, no Coriolis or gravity: ``bench/arm_world.py``'s
    baseline)."""
    roster = Roster(Device("master", joints=MASTER_JOINTS), Device("slave", joints=ns))
    P, S = Layout(f"arm{ns} parameters"), Layout(f"arm{ns} state")
    master, slave = roster.place(P, S)
    # every arm band has room for the slave's joints (ns >= the master's), so that one body steps
    # both arms (worlds/arm_pair.py); each arm's band, then its tip's (the hand's, padded to the
    # wall's size, and the wall's): the two arms' bands are evenly spaced
    room = ns
    r = {"arm_m": P.add("arm_m", arm_rows(room)), "hand": P.add("hand", TIP_HAND)}
    P.rows("hand_pad", ("unused", TIP_WALL.size - TIP_HAND.size))
    r |= {
        "arm_s": P.add("arm_s", arm_rows(ns)), "wall": P.add("wall", TIP_WALL),
        "ctrl": P.add("ctrl", ts.PARAMS), "law_x": P.add("law_x", table21.PARAMS),
        "law_y": P.add("law_y", table21.PARAMS),
        "limits": P.rows("limits", ("mid_m", room), ("inv_half_m", room), ("mid_s", ns),
                         ("inv_half_s", ns), "w0_m", "w0_s"),
        "posture": P.rows("posture", ("q_m", room), ("q_s", ns)),
    }
    # plug-in hands and walls: a selection band and a band each after every row above, only in
    # a variant of this module built for them (plugins/arm_world.py); none here
    plug = arm_building.parameter_bands(P)
    # one kinematics and one actuation body for both arms (worlds/arm_pair.py); one physics body
    # too for arms of one joint count, a physics phase per arm otherwise (worlds/arm_split.py)
    pair = ns == MASTER_JOINTS
    if pair:
        bands = add_pair_bands(S, ns)
        r["scr_m"], r["scr_s"] = bands["scr_m"], bands["scr_s"]
    else:
        r["scr_m"], r["scr_s"] = S.add("arm_m", arm_state(room)), S.add("arm_s", arm_state(ns))
    r["kin_m"] = S.add("kin_m", kinematics_rows(room))
    r["kin_s"] = S.add("kin_s", kinematics_rows(ns))
    r["sample"] = S.rows("sample", "x_int", "y_int", "vx_int", "vy_int", "engaged", "engaged_prev",
                         "x_m0", "y_m0", "x_s0", "y_s0", "x_hold", "y_hold", "ax_m", "ay_m", "ax_s",
                         "ay_s", ("q_r", 3), ("qd_r", 3), ("qdd_r", 3))
    r["sums"] = S.rows("sums", "f_op_x", "f_op_y", "f_env_x", "f_env_y")
    # the real-time sides' own rows (worlds/arm_rt.py: a new payload this tick, the peer heard
    # from); last, so that no row of the simulation moves
    r["rt"] = S.rows("rt", "fresh", "peer_seen")
    sm, sums, kin_m, kin_s = r["sample"], r["sums"], r["kin_m"], r["kin_s"]
    # no functional observer: no joint can select it (JointEstimatorParams has no such source),
    # so its body is not lowered at all; the joints stay unrolled (looped=True compiled a little
    # faster but its batched loop measured up to 16 % slower on the loaded machine: bench/README.md)
    sense = sense_phase((master, slave), fobs=False)
    laws = (arm_building.hand_laws(plug), arm_building.wall_laws(plug)) if plug.plugins else ((), ())
    if pair:
        physics, physics_m, physics_s = pair_physics(master, slave, r, bands, coupled, P_MN, laws)
    else:
        physics_m, physics_s = split_physics(master, slave, r, coupled, P_MN, laws, room)

    refs = (tuple(sm.q_r + a for a in range(ns)), tuple(sm.qd_r + a for a in range(ns)),
            tuple(sm.qdd_r + a for a in range(ns)))
    # 3 and 6 of both arms: one body each (worlds/arm_pair.py)
    kin_both, act_both, per_arm = pair_steps(master, slave, r, refs)
    kin_fn_m, kin_fn_s, act_m, act_s = (per_arm[k] for k in ("kin_m", "kin_s", "act_m", "act_s"))

    lx, ly = r["law_x"].start, r["law_y"].start
    k1, k2 = lx + table21.P_K1, lx + table21.P_K2
    prof_rows = (sm.x_int, sm.y_int, sm.vx_int, sm.vy_int, sm.engaged,
                 *(sm.q_r + a for a in range(3)), *(sm.qd_r + a for a in range(3)),
                 *(sm.qdd_r + a for a in range(3)))
    n_prof = len(prof_rows)

    @njit(inline="always")
    def prepare(p, inputs, lo, width, lanes):
        profiles, profile_row = inputs
        return profiles, chunk_index(profile_row, lo, width, lanes)

    @njit(inline="always")
    def clutch_and_law(p, s, i):
        """4-5: the clutch's offsets, Table 2.1 per axis, or the released motion."""
        eng = s[sm.engaged, i] > 0.5
        rise = eng & (s[sm.engaged_prev, i] < 0.5)
        fall = (not eng) & (s[sm.engaged_prev, i] > 0.5)
        s[sm.engaged_prev, i] = 1.0 if eng else 0.0
        xm, ym, xs, ys = s[kin_m.x, i], s[kin_m.y, i], s[kin_s.x, i], s[kin_s.y, i]
        s[sm.x_m0, i] = xm if rise else s[sm.x_m0, i]
        s[sm.y_m0, i] = ym if rise else s[sm.y_m0, i]
        s[sm.x_s0, i] = xs if rise else s[sm.x_s0, i]
        s[sm.y_s0, i] = ys if rise else s[sm.y_s0, i]
        s[sm.x_hold, i] = xs if fall else s[sm.x_hold, i]
        s[sm.y_hold, i] = ys if fall else s[sm.y_hold, i]
        axm, axs = bilateral_accelerations(p, lx, i, xm - s[sm.x_m0, i], s[kin_m.vx, i], s[kin_m.fx, i],
                                           xs - s[sm.x_s0, i], s[kin_s.vx, i], s[kin_s.fx, i])
        aym, ays = bilateral_accelerations(p, ly, i, ym - s[sm.y_m0, i], s[kin_m.vy, i], s[kin_m.fy, i],
                                           ys - s[sm.y_s0, i], s[kin_s.vy, i], s[kin_s.fy, i])
        # released: the master free, the slave holding its tip (the differential mode's poles)
        hold_x = p[k1, i] * (xs - s[sm.x_hold, i]) + p[k2, i] * s[kin_s.vx, i]
        hold_y = p[k1, i] * (ys - s[sm.y_hold, i]) + p[k2, i] * s[kin_s.vy, i]
        s[sm.ax_m, i] = axm if eng else 0.0
        s[sm.ay_m, i] = aym if eng else 0.0
        s[sm.ax_s, i] = axs if eng else hold_x
        s[sm.ay_s, i] = ays if eng else hold_y

    def head_for(kin_both, act_both):
        """Steps 1-6 of the sample with the given steps 3 and 6."""

        @njit(inline="always")
        def head(p, s, work, k, lanes, period_s):
            profiles, src = work
            for row in range(n_prof):  # 1: the profiles at t_k
                for i in range(lanes):
                    s[prof_rows[row], i] = profiles[src[i], row, k]
            sense(p, s, lanes, False)  # 2
            # 3-6 as one lane loop per step: each element's arithmetic is that of one loop, and the
            # smaller bodies vectorise (bench/simd_report.py)
            kin_both(p, s, lanes)
            for i in range(lanes):
                clutch_and_law(p, s, i)
            act_both(p, s, lanes)
            for i in range(lanes):
                s[sums.f_op_x, i] = 0.0
                s[sums.f_op_y, i] = 0.0
                s[sums.f_env_x, i] = 0.0
                s[sums.f_env_y, i] = 0.0

        return head

    signals, rec = [], []
    for tag, dev in (("m", master), ("s", slave)):
        for j, jr in enumerate(dev.joints):
            signals += [f"q_{tag}{j}", f"qd_{tag}{j}", f"i_{tag}{j}", f"d_{tag}{j}_hat", f"tau_{tag}{j}_hat"]
            rec += [jr.x, jr.v, jr.dev_s.i_prev, jr.dev_s.d_hat, jr.dev_s.f_hat]
        kin = r[f"kin_{tag}"]
        signals += [f"x_{tag}", f"y_{tag}", f"fx_{tag}_hat", f"fy_{tag}_hat", f"w_{tag}"]
        rec += [kin.x, kin.y, kin.fx, kin.fy, kin.w]
    signals += ["q_r0", "q_r1", "x_int", "y_int", "engaged", "f_op_x", "f_op_y", "f_env_x", "f_env_y"]
    rec += [sm.q_r, sm.q_r + 1, sm.x_int, sm.y_int, sm.engaged, sums.f_op_x, sums.f_op_y, sums.f_env_x,
            sums.f_env_y]
    health, kinds, hrows = [], [], []
    for tag, dev in (("m", master), ("s", slave)):
        kin = r[f"kin_{tag}"]
        health += [f"x_{tag}", f"y_{tag}"] + [f"qd_{tag}{j}" for j in range(len(dev.joints))] + [
            f"d_{tag}{j}_hat" for j in range(len(dev.joints))] + [f"joint_limit_{tag}"]
        hrows += [kin.x, kin.y] + [jr.v for jr in dev.joints] + [jr.dev_s.d_hat for jr in dev.joints] + [
            kin.limit]
        kinds += [POSITION, POSITION] + [VELOCITY] * len(dev.joints) + [FINITE] * len(dev.joints) + [LIMIT]
    def chunk_for(lanes: int):
        # the pair: every step inlined; a 3-joint slave: steps 3, 6 and 8 out of line, compiled
        # for the path's literal lane count (worlds/arm_split.py, sim/outline.py)
        kin, act, phys = (kin_both, act_both, physics) if pair else split_phases(
            lanes, kin_both, act_both, physics_m, physics_s)
        return chunk_runner(prepare, head_for(kin, act), phys, (),
                            (sums.f_env_x, sums.f_env_y, sums.f_op_x, sums.f_op_y), tuple(hrows),
                            tuple(kinds))

    run_chunk = chunk_for(LANES)
    run_chunk_one = run_chunk if pair else chunk_for(1)
    steps = {"kin_m": kin_fn_m, "kin_s": kin_fn_s, "law": clutch_and_law, "act_m": act_m, "act_s": act_s,
             "physics_m": physics_m, "physics_s": physics_s, "profile_rows": prof_rows}
    return _Variant(ns, P, S, master, slave, r, run_chunk, tuple(signals), np.array(rec, dtype=np.int64),
                    tuple(health), tuple(kinds), steps, plug, run_chunk_one)


VARIANTS = {ns: _variant(ns) for ns in SLAVE_JOINTS}
_run_chunk2 = VARIANTS[2].run_chunk
_run_chunk3 = VARIANTS[3].run_chunk
_run_chunk3_one = VARIANTS[3].run_chunk_one
# tests/test_sample_tail.py reads a world's chunk here: the 2-link slave's
_run_chunk = _run_chunk2

# cold compile of one path of one variant (single-run or batched), s, on the 2-core machine
# (bench/compile_times.py, bench/README.md): the 2-joint slave's, whose arms are one pair
# (worlds/arm_pair.py); the 3-joint slave's, its kinematics and actuation one body for both
# arms, its physics a phase per arm, out of line (worlds/arm_split.py). Best of three rounds
# of bench/compile_times.py on the quiet machine (2026-12-21, bench/README.md "Side compiles
# gone"), single / batched / B = 1000, CPU s: 6.4 / 7.5 / 7.5 and 8.9 / 8.4 / 8.5
COMPILE_S = 8
COMPILE_S_3 = 9


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk2(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _run_chunk2(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane2(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _run_chunk2(P, S, inputs, cfg, status, b, 1, 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk3(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _run_chunk3(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane3(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _run_chunk3_one(P, S, inputs, cfg, status, b, 1, 1)


LOOPS = {ns: LoopSpec(v.signals, v.record_rows, v.health_signals, v.health_kinds, vec, one,
                      world=f"arm (slave of {ns} joints)", compile_s=COMPILE_S if ns == 2 else COMPILE_S_3)
         for (ns, v), vec, one in zip(VARIANTS.items(), (_vector_chunk2, _vector_chunk3),
                                      (_one_lane2, _one_lane3), strict=True)}
# the default variant's signals (registry, docs); a 3-link slave adds its joint 2's
SIGNALS, RECORD_ROWS = VARIANTS[2].signals, VARIANTS[2].record_rows

# the real-time sides' simulated arms (worlds/arm_rt.py, realtime/joint_device.py): each arm's
# half of the physics phase, ``plant(p, s, lanes, n_sub, dt, rows)``, as a cached entry of this
# file. A variant built for plug-in walls and hands runs from a copy of this file named by the
# plug-ins' source digest (plugins/arm_world.py), so its entries, their laws inlined, are cached
# with that copy: an entry built at run time would compile in every process
_PHYSICS_M2, _PHYSICS_S2 = VARIANTS[2].steps["physics_m"], VARIANTS[2].steps["physics_s"]
_PHYSICS_M3, _PHYSICS_S3 = VARIANTS[3].steps["physics_m"], VARIANTS[3].steps["physics_s"]


@njit(cache=True, error_model="numpy", nogil=True)
def _rt_plant_m2(p, s, lanes, n_sub, dt, rows):
    """The master's physics of the 2-joint-slave shape (its hand on the tip)."""
    _PHYSICS_M2(p, s, lanes, n_sub, dt, rows)


@njit(cache=True, error_model="numpy", nogil=True)
def _rt_plant_s2(p, s, lanes, n_sub, dt, rows):
    """The 2-joint slave's physics (the wall on its tip)."""
    _PHYSICS_S2(p, s, lanes, n_sub, dt, rows)


@njit(cache=True, error_model="numpy", nogil=True)
def _rt_plant_m3(p, s, lanes, n_sub, dt, rows):
    """The master's physics of the 3-joint-slave shape (its rows are that layout's)."""
    _PHYSICS_M3(p, s, lanes, n_sub, dt, rows)


@njit(cache=True, error_model="numpy", nogil=True)
def _rt_plant_s3(p, s, lanes, n_sub, dt, rows):
    """The 3-joint slave's physics."""
    _PHYSICS_S3(p, s, lanes, n_sub, dt, rows)


# ``{slave joints: (master's plant, slave's plant)}``
RT_PLANTS = {2: (_rt_plant_m2, _rt_plant_s2), 3: (_rt_plant_m3, _rt_plant_s3)}


def check_arm(sc) -> None:
    """The cross-section checks: one set of arms (no sim.axes), contacts the sub-step integrates."""
    # (the check sees the one-axis scenarios of sim.axes = n: axis 1 exists only for n > 1)
    if sc.sim.axes != 1 or sc.sim.axis != 0:
        raise ConfigError("sim.axes", "more than one axis for arms (their joints are the device's, "
                          "not independent axes)", "1")
    dt = sc.sim.period_s / sc.sim.substeps
    # the stiffest contact mode: the wall (or the hand) on the lightest tip mass the arm can
    # show, bounded below by the lightest link; dt sqrt(k/m) <= 0.2 as the 1-D worlds demand
    # (a plug-in wall's or hand's stiffness: its law's local slope, plugins/law_slopes.py)
    from ..plugins.law_slopes import tip_stiffnesses

    for (key, k), arm in zip(tip_stiffnesses(sc), (sc.slave, sc.master), strict=True):
        m = min(arm.link_masses_kg)
        limit = m * (0.2 / dt) ** 2
        if k > limit:
            raise ConfigError(key, f"{k:g} N/m is too stiff for the physics sub-step {dt:g} s "
                              "(raise sim.substeps)",
                              f"<= {limit:.4g} N/m at sim.substeps = {sc.sim.substeps}")


def _param_column(sc, variant: _Variant) -> np.ndarray:
    r = variant.rows
    col = np.zeros(variant.p_layout.size)
    hand_mass = sc.operator.hand_mass_kg
    for dev, arm in ((variant.master, sc.master), (variant.slave, sc.slave)):
        for j, joint in enumerate(dev.joints):
            est = sc.estimators.for_joint(arm, j)
            max_torque = arm.max_currents_a[j] * arm.joint_torque_constants[j]
            col[span(joint.dev_p)] = pack_device(est, max_torque, arm.encoder_resolution_rad, sc.sim.period_s)
    col[span(r["arm_m"])] = pack_arm(sc.master, hand_mass, variant.ns)  # room for the slave's joints
    col[span(r["arm_s"])] = pack_arm(sc.slave)
    col[span(r["ctrl"])] = sc.controller.pack()
    col[span(r["law_x"])] = sc.controller.pack_axis(0)
    col[span(r["law_y"])] = sc.controller.pack_axis(1)
    col[span(r["hand"])] = (sc.operator.hand_stiffness_n_per_m, sc.operator.hand_damping_n_s_per_m)
    col[span(r["wall"])] = sc.environment.rows()
    lim = r["limits"]
    for arm, mid, inv, w0 in ((sc.master, lim.mid_m, lim.inv_half_m, lim.w0_m),
                              (sc.slave, lim.mid_s, lim.inv_half_s, lim.w0_s)):
        lo, hi = np.asarray(arm.joint_lower_limits_rad), np.asarray(arm.joint_upper_limits_rad)
        col[mid:mid + arm.joints], col[inv:inv + arm.joints] = 0.5 * (lo + hi), 2.0 / (hi - lo)
        col[w0] = sc.controller.manipulability_threshold * best_manipulability(arm.link_lengths_m)
    post = r["posture"]
    col[post.q_m:post.q_m + MASTER_JOINTS] = sc.master.initial_angles_rad
    col[post.q_s:post.q_s + variant.ns] = sc.slave.initial_angles_rad
    arm_building.pack(col, sc, variant.plugins)  # plug-in codes and bands (none in this world)
    return col


def profiles(sc, t: np.ndarray) -> np.ndarray:
    """The element's profiles ``(PROFILE_ROWS, T)``: the hand's intent, the clutch, the joint reference."""
    out = np.zeros((PROFILE_ROWS, t.size))
    op = sc.operator
    tip0 = forward_kinematics(sc.master.link_lengths_m, sc.master.initial_angles_rad)
    for axis, offsets in enumerate((op.waypoint_dx_m, op.waypoint_dy_m)):
        x, v, _ = minimum_jerk(op.waypoint_times_s, tip0[axis] + np.asarray(offsets), t)
        out[axis], out[2 + axis] = x, v
    # engaged at t = 0, toggled at each clutch time
    out[4] = (np.searchsorted(np.asarray(op.clutch_times_s, float), t, side="right") % 2 == 0)
    ref = sc.reference
    for j in range(sc.slave.joints):
        points = sc.slave.initial_angles_rad[j] + np.asarray(getattr(ref, f"joint{j}_rad"))
        out[5 + j], out[8 + j], out[11 + j] = minimum_jerk(ref.times_s, points, t)
    return out


def _variant_of(scenarios: Sequence) -> _Variant:
    counts = {sc.slave.joints for sc in scenarios}
    if len(counts) != 1:
        raise ConfigError("slave.link_lengths_m", f"the batch mixes slaves of {sorted(counts)} joints",
                          "one joint count for every element")
    return VARIANTS[counts.pop()]


def assemble_arm(scenarios: list) -> dict[str, Any]:
    """``P``, ``S``, the profiles and each element's row of them, and ``t``."""
    check_structural(scenarios)
    variant = _variant_of(scenarios)
    t = sample_times(scenarios[0].sim)
    P = shared_columns(scenarios, lambda sc: _param_column(sc, variant))
    S = np.zeros((variant.s_layout.size, len(scenarios)))
    for dev, name in ((variant.master, "master"), (variant.slave, "slave")):
        for j, joint in enumerate(dev.joints):
            S[joint.x] = [sc.sections[name].initial_angles_rad[j] for sc in scenarios]
            S[span(joint.dev_s)] = _initial_state(P[span(joint.dev_p)], S[joint.x])
    distinct: dict[int, int] = {}
    rows = []
    row_of = np.zeros(len(scenarios), dtype=np.int64)
    for b, sc in enumerate(scenarios):
        key = id(sc.__dict__.get("_sections_token"))
        if key not in distinct:
            distinct[key] = len(rows)
            rows.append(profiles(sc, t))
        row_of[b] = distinct[key]
    return {"P": P, "S": S, "profiles": np.ascontiguousarray(np.stack(rows)), "profile_row": row_of,
            "t": t, "variant": variant}


def _initial_state(p, x0):
    from ..devices import initial_device_state

    return initial_device_state(p, x0)


def simulate_arm(scenarios: list, progress: bool = False, signals: Sequence[str] | None = None) -> Trajectory:
    """Run a batch of ``arm``-world scenarios through the loop of their slave's joint count."""
    variant = _variant_of(scenarios)
    spec = LOOPS[variant.ns]
    names, rows = select_signals(spec.signals, spec.record_rows, signals)
    n_samples, n_rec = record_counts(scenarios[0].sim)
    batch = len(scenarios)
    per_element = variant.p_layout.size + variant.s_layout.size + 8 + (PROFILE_ROWS + 1) * n_samples
    check_memory(RunEstimate(len(rows), n_rec, batch, 8 * per_element * batch))
    a = assemble_arm(scenarios)
    inputs = (a["profiles"], a["profile_row"])
    return run_loop(spec, a["P"], a["S"], inputs, a["t"], scenarios, progress, record=(names, rows))
