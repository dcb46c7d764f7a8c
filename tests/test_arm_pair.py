"""The arm world's two arms stepped by one body (``worlds/arm_pair.py``): each arm keeps its own
arithmetic.

The whole loop's bits are the golden test's (``tests/test_golden.py``: every arm preset single,
``arm-free-contact`` batched, a vector chunk and a one-lane remainder). Here: the pair's
layout is what its shifts assume, an uneven layout is refused, and the selected tip force is
each load's own force to the bit (the select must not change an operation).
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from bilateral.controllers.arm_sections import MasterArmParams
from bilateral.controllers.task_space_kernels import kinematics_rows
from bilateral.plants.arm_kernel import arm_rows, pack_arm
from bilateral.plants.tip_loads import TIP_HAND, TIP_WALL, TipHand, TipWall, hand_or_wall
from bilateral.worlds import arm, arm_pair


def test_the_two_joint_shape_lays_each_arms_rows_the_masters_plus_one_shift_per_group():
    v = arm.VARIANTS[2]
    r = v.rows
    sh = arm_pair.pair_shifts(v.master, v.slave, r)
    # the arm band and its tip band move together (P), the copy and scratch bands too (S)
    assert r["arm_s"].start - r["arm_m"].start == r["wall"].start - r["hand"].start == sh.arm_p
    bands = v.s_layout.bands
    assert bands["copy_s"].start - bands["copy_m"].start == r["scr_s"].start - r["scr_m"].start > 0
    lim = r["limits"]
    assert (lim.mid_s - lim.mid_m, lim.inv_half_s - lim.inv_half_m) == (sh.limits, sh.limits)
    assert r["kin_s"].start - r["kin_m"].start == sh.kin
    for jm, js in zip(v.master.joints, v.slave.joints, strict=True):
        assert (js.x - jm.x, js.dev_s.start - jm.dev_s.start, js.dev_p.start - jm.dev_p.start) == (
            sh.joint, sh.dev_s, sh.dev_p)
    # the 3-joint slave's physics is one phase per arm (worlds/arm_split.py): no copy bands
    assert "copy_m" not in arm.VARIANTS[3].s_layout.bands and "copy_m" in v.s_layout.bands


def test_the_three_joint_shape_gives_both_arms_room_for_the_slaves_joints():
    """One kinematics and one actuation body for a 2-joint master and a 3-joint slave: arm 1's
    rows are arm 0's plus the group's shift for every joint of the slave, its third included
    (arm_pair.room_joints), and the master's bands are laid out for 3 joints."""
    v = arm.VARIANTS[3]
    r = v.rows
    assert (r["arm_m"].stop - r["arm_m"].start, r["arm_s"].stop - r["arm_s"].start) == (arm_rows(3).size,) * 2
    assert r["kin_m"].stop - r["kin_m"].start == r["kin_s"].stop - r["kin_s"].start == kinematics_rows(3).size
    sh = arm_pair.pair_shifts(v.master, v.slave, r)
    assert r["arm_s"].start - r["arm_m"].start == r["wall"].start - r["hand"].start == sh.arm_p
    assert r["posture"].q_s - r["posture"].q_m == sh.posture == 3
    arms = arm_pair.room_joints(v.master, v.slave, sh)
    assert arms.joints[:2] == v.master.joints and len(arms.joints) == 3
    for virtual, js in zip(arms.joints, v.slave.joints, strict=True):
        assert [row + sh.dev_s for row in virtual.dev_s] == list(js.dev_s)
        assert [row + sh.dev_p for row in virtual.dev_p] == list(js.dev_p)
        assert virtual.x + sh.joint == js.x
    assert arm_pair.joint_counts(v.master, v.slave) == (2, 1)
    with pytest.raises(ValueError, match="the slave must have at least the master's joints"):
        arm_pair.joint_counts(v.slave, v.master)


def test_an_arm_packed_with_room_keeps_its_own_values_first_and_zeros_after():
    """``pack_arm(arm, room=3)`` of a 2-joint arm: each group of arm_rows(3) starts with the
    arm's own values (mu as the top-left 2 x 2 block), the spare rows are 0 and never read."""
    master = MasterArmParams()
    own, roomy = pack_arm(master, 0.3), pack_arm(master, 0.3, room=3)
    small, big = arm_rows(2), arm_rows(3)
    assert roomy.size == big.size
    mu = roomy[big.offsets[0]:big.offsets[0] + 9].reshape(3, 3)
    assert np.array_equal(mu[:2, :2].ravel(), own[:4]) and not mu[2].any() and not mu[:, 2].any()
    # every per-joint group (gamma g, length, rotor, K_t, viscous, Coulomb, static) and the stick band
    groups = [name for name in small.names if name != "mu"]
    for name in groups:
        o_small, o_big = small.offsets[small.names.index(name)], big.offsets[big.names.index(name)]
        width = 1 if name == "stick_v" else 2
        assert np.array_equal(roomy[o_big:o_big + width], own[o_small:o_small + width]), name
        if name != "stick_v":
            assert roomy[o_big + 2] == 0.0, name
    with pytest.raises(ValueError, match="room for 1 joints, the arm has 2"):
        pack_arm(master, room=1)


def test_an_uneven_layout_is_refused_naming_the_group():
    with pytest.raises(ValueError, match="the arms' joint rows are not evenly spaced"):
        arm_pair._check_even("joint", (0, 2), (4, 7))


# P: the hand's band at 0 (padded to the wall's size), the wall's at 6; S: the intent (x, y, x', y')
# at rows 0-3, the arm 0 sums at 4-5, arm 1's at 6-7 (shift 2)
_TIP = hand_or_wall(0, (0, 1, 2, 3), 4, (TIP_WALL.size, 2))
_HAND = TipHand(0, (0, 1, 2, 3), (4, 5)).tip_force()
_WALL = TipWall(TIP_WALL.size, (6, 7)).tip_force()
assert TIP_HAND.size <= TIP_WALL.size


@njit(cache=False)
def _pair_and_own(p, s_pair, s_own, x, y, vx, vy, dt):
    out = np.empty((4, x.size))
    for i in range(x.size):
        for arm_index in range(2):
            fx, fy = _TIP(p, s_pair, i, i % 10, dt, x[i], y[i], vx[i], vy[i], arm_index)
            out[2 * arm_index, i] = fx
            out[2 * arm_index + 1, i] = fy
    own = np.empty((4, x.size))
    for i in range(x.size):
        own[0, i], own[1, i] = _HAND(p, s_own, i, i % 10, dt, x[i], y[i], vx[i], vy[i])
        own[2, i], own[3, i] = _WALL(p, s_own, i, i % 10, dt, x[i], y[i], vx[i], vy[i])
    return out, own


def test_the_selected_tip_force_is_each_loads_own_to_the_bit():
    rng = np.random.default_rng(7)
    n = 257
    p = np.zeros((2 * TIP_WALL.size, n))
    p[0], p[1] = rng.uniform(100.0, 3000.0, n), rng.uniform(0.0, 20.0, n)  # hand k, d
    angle = rng.uniform(-np.pi, np.pi, n)
    w = TIP_WALL.size
    p[w], p[w + 1] = rng.uniform(0.2, 0.4, n), rng.uniform(0.2, 0.4, n)  # a point of the wall's line
    p[w + 2], p[w + 3] = np.cos(angle), np.sin(angle)
    p[w + 4], p[w + 5] = rng.uniform(100.0, 1e4, n), rng.uniform(0.0, 50.0, n)
    s = np.zeros((8, n))
    s[:4] = rng.normal(0.3, 0.1, (4, n))
    s_own = s.copy()
    x, y = rng.uniform(0.2, 0.4, n), rng.uniform(0.2, 0.4, n)
    vx, vy = rng.normal(0.0, 0.3, n), rng.normal(0.0, 0.3, n)
    pair, own = _pair_and_own(p, s, s_own, x, y, vx, vy, 1e-4)
    assert np.array_equal(pair, own)
    assert np.array_equal(s[4:], s_own[4:])  # the sums of each arm are its own load's
    # both loads acted on some elements (the wall pushes only where the tip is past its line)
    assert np.count_nonzero(own[2]) > 10 and np.count_nonzero(own[0]) == n
