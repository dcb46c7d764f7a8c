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
    # the 3-joint slave is not a pair: its rows are those of its own phases
    assert "copy_m" not in arm.VARIANTS[3].s_layout.bands and "copy_m" in v.s_layout.bands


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
