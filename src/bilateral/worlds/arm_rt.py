"""The arm world in real time: each arm one device of n joints, task-space data between them.

Each side is one arm (``Device(role, joints=n)``: the master's 2 joints, the slave's 2 or
3), one column of the world's ``P``/``S`` (the simulator's assembly of the scenario), its
joints the device's channels: encoder ``j`` and current ``j`` are joint ``j``'s, sensed by
the device kernels on joint ``j``'s band (:class:`bilateral.sim._shared.SideSteps`'s
``joints``). The sides are built once per slave joint count from the variant's own rows and
inlined steps (:attr:`bilateral.worlds.arm._Variant.steps`), so the controller is the
simulator's code:

* an arm sends its task-space state ``(x, y, x', y', F_x_hat, F_y_hat)`` (its kinematics
  rows: the tip by ``fk(q)``, ``J q'``, the RFOB's ``J^#T tau_ext``), the six values of one
  axis of the n-axis DATA packet (:data:`bilateral.realtime.packets.N_VALUES`), into the
  same rows of the peer's copy of the layout;
* its step is the simulator's phases 3-6 for its arm: ``kinematics`` of its own joints,
  the clutch and Table 2.1 per task-space axis on its own and the peer's rows (each side
  evaluates both modes, as the bilateral world's sides do), its arm's joint actuation
  (``q''_ref = J^# (x''_ref - J' q')``, the DOB per joint), the currents scaled by the
  real-time ramp;
* its inputs of each sample are the world's profiles (the hand's intended point, the
  clutch, the slave's joint reference: :func:`bilateral.worlds.arm.profiles`), written at
  every tick into the profile rows (``SideSteps.profiles``);
* its plant is its arm's half of the physics phase (``ArmPlant``: ``M(q) q'' + C q' + g =
  tau + J^T F`` with the hand or the wall on the tip), the world file's cached entry
  (:data:`bilateral.worlds.arm.RT_PLANTS`), stepped by
  :class:`bilateral.realtime.joint_device.SimulatedJoints` or by the hardware emulators;
  with a plug-in wall or hand (``environment.model``, ``operator.model``) the sides, the
  plants and the arrays are those of the world's variant compiled with their laws
  (:mod:`bilateral.plugins.arm_world`), so the slave meets the plug-in wall and the plug-in
  hand holds the master as in the simulation;
* its safety: a joint past its limit, on the encoder angles, is the side's ``device``
  cause named ``joint_limit_m`` / ``joint_limit_s`` (the simulator's health cause of the
  same name, on the true angles).

Without delay, one side uses the other's task-space state one tick late (the sides tick
one after the other), exactly as the ``bilateral`` world; ``tests/test_rt_arm.py`` derives
the bound of that lag.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..sim._shared import SideSteps
from . import arm


def _module(scenarios: list):
    """The world module the sides run: the package's arm, or its variant compiled with the
    plug-in walls and hands the scenarios name (:func:`bilateral.plugins.arm_world.world_for`;
    each named plug-in loaded and checked first)."""
    from ..plugins import arm_world

    return arm_world.world_for(scenarios)


def assemble(scenarios: list) -> dict:
    """The simulator's packing of the scenarios (``P``, ``S``, ...), in the variant for their
    plug-ins (its ``P`` has the plug-ins' bands after every row of the package's own)."""
    return _module(scenarios).assemble_arm(scenarios)


def check_realtime(sc) -> None:
    """What the real-time sides cannot run, in one line (before any array)."""
    # a plug-in wall and hand run (each arm's plant is its half of the plug-ins' variant:
    # sides_of_variant), checked as the simulation checks them
    arm.check_arm(sc)
    if sc.estimators.velocity_source == "exact":
        # (the joints' true velocities are the plant's, not the side's)
        raise ConfigError("estimators.velocity_source", "'exact' in real time (the side sees encoders)",
                          "'pseudo_derivative'")


def payload_bounds(sc, sender: str, per_axis: int) -> np.ndarray:
    """The largest magnitude each value of an arm's payload can physically have, ``(per_axis,)``.

    * the tip ``x, y``: within the arm's reach of its base, ``sum_a l_a``;
    * its velocity: ``|x'| = |J q'| <= sum_a l_a |omega_a|`` with ``omega_a = sum_{b <= a} q'_b``
      (:mod:`bilateral.plants.arm`), every joint within the simulator's runaway velocity
      ``v_run`` (the arm's health limit of a joint velocity, rad/s):
      ``v_run sum_a (a + 1) l_a``;
    * the force estimate ``J^#T tau_ext``: finite only (inf; the damped inverse has no
      tighter bound that holds at every pose).

    Values beyond these come from a broken or hostile peer, never from an arm: the receiver
    drops them (``bad_value``), as for the other worlds
    (:func:`bilateral.realtime.worlds.payload_bounds`).
    """
    arm_p = sc.sections[sender]
    lengths = np.asarray(arm_p.link_lengths_m, dtype=float)
    reach = float(lengths.sum())
    speed = sc.sim.runaway_velocity_m_s * float(np.sum(np.arange(1, lengths.size + 1) * lengths))
    out = np.zeros(per_axis)
    out[:6] = (reach, reach, speed, speed, np.inf, np.inf)
    return out


def rt_sides(sc) -> dict[str, SideSteps]:
    """``{device name: SideSteps}`` of the scenario's arms (``master``, ``slave``), in the
    world's variant for the scenario's plug-in wall and hand (the package's own without)."""
    return sides_of_variant(sc.slave.joints, _module([sc]))


def _side_step(kin, law, act, a_rows: tuple[int, int], i_rows: tuple[int, ...], rt_rows, engaged_row: int):
    """One arm's sample after sensing and receiving: the simulator's phases 3-6 for it.

    ``step(p, s, lanes, gain)``: its kinematics, the clutch and the law on its own and the
    peer's task-space rows, its joints' actuation, every joint's current times ``gain``.
    Until the peer's first payload the clutch reads released, so that it engages (and takes
    its offsets ``x_m0``, ``x_s0``) on the first sample that has both arms' data.
    """
    ax_row, ay_row = a_rows
    n = len(i_rows)
    fresh_row, seen_row = rt_rows

    @njit(inline="always")
    def step(p, s, lanes, gain):
        for i in range(lanes):
            kin(p, s, i)
        for i in range(lanes):
            seen = s[seen_row, i] > 0.5 or s[fresh_row, i] > 0.5
            s[seen_row, i] = 1.0 if seen else 0.0
            s[engaged_row, i] = s[engaged_row, i] if seen else 0.0
            law(p, s, i)
        for i in range(lanes):
            act(p, s, i, s[ax_row, i], s[ay_row, i])
        for i in range(lanes):
            for a in range(n):
                s[i_rows[a], i] = s[i_rows[a], i] * gain

    return step


def _joint_limit(q_rows: tuple[int, ...], mid0: int, inv0: int):
    """``safety(p, s)``: ``max_j |q_j - q_mid,j| / q_half,j`` on the encoder angles (> 1: past a limit)."""
    n = len(q_rows)

    @njit
    def safety(p, s):
        worst = 0.0
        for a in range(n):
            r = abs(s[q_rows[a], 0] - p[mid0 + a, 0]) * p[inv0 + a, 0]
            worst = r if r > worst else worst
        return worst

    return safety


@cache
def sides_of_variant(ns: int, module=arm) -> dict[str, SideSteps]:
    """The two sides of the arm world with a slave of ``ns`` joints (built once per process and
    world module: ``module`` the package's ``worlds/arm.py`` or a plug-in variant of it).

    Each side's ``plant`` is its arm's half of ``module``'s physics phase, the cached entry
    :data:`bilateral.worlds.arm.RT_PLANTS` of that module: the slave against its wall's law,
    the master held by its hand's (a plug-in's inlined), as the simulation's sample.
    """
    v = module.VARIANTS[ns]
    plants = module.RT_PLANTS[ns]
    st, r = v.steps, v.rows
    sm, sums, lim = r["sample"], r["sums"], r["limits"]
    out = {}
    for tag, dev, plant, is_master in (("m", v.master, plants[0], True),
                                       ("s", v.slave, plants[1], False)):
        kin, peer = r[f"kin_{tag}"], r["kin_s" if is_master else "kin_m"]
        joints = dev.joints
        i_rows = tuple(j.dev_s.i_prev for j in joints)
        a_rows = (sm.ax_m, sm.ay_m) if is_master else (sm.ax_s, sm.ay_s)
        rt_rows = r["rt"]
        step = _side_step(st[f"kin_{tag}"], st["law"], st[f"act_{tag}"], a_rows, i_rows,
                          (rt_rows.fresh, rt_rows.peer_seen), sm.engaged)
        mid0, inv0 = (lim.mid_m, lim.inv_half_m) if is_master else (lim.mid_s, lim.inv_half_s)
        safety = _joint_limit(tuple(j.dev_s.x_prev for j in joints), mid0, inv0)
        f_sums = (sums.f_op_x, sums.f_op_y) if is_master else (sums.f_env_x, sums.f_env_y)
        name = dev.device.name
        out[name] = SideSteps(
            name, joints[0].dev_p, joints[0].dev_s, step, _task_rows(kin), _task_rows(peer), rt_rows.fresh,
            kin.qdd_ref, (), plant, (), (joints[0].x, joints[0].v, i_rows[0], f_sums[0]),
            joints=joints, joint_a_ref_rows=tuple(kin.qdd_ref + a for a in range(len(joints))),
            operator=is_master, profiles=module.profiles, profile_rows=st["profile_rows"], sum_rows=f_sums,
            safety=safety, safety_name=f"joint_limit_{tag}")
    return out


def _task_rows(kin) -> tuple[int, ...]:
    """An arm's task-space state, the six values it sends: ``x, y, x', y', F_x_hat, F_y_hat``."""
    return (kin.x, kin.y, kin.vx, kin.vy, kin.fx, kin.fy)
