"""Joints inside a device: the roster's per-joint rows and the coupled plant block.

A device with ``joints = J`` has a device band and true motion rows per joint (the
device kernels run per joint, unchanged) and its plant block sees every joint in one
call (``plants/coupled.py``: a constant inertia matrix ``M`` couples them). The checks
are the mechanics: one sub-step is ``v' = v + dt M^-1 (K i - B v)``, ``x' = x + dt v'``;
from rest under constant currents the momentum ``M v`` equals the impulse ``n dt K i``;
with ``M`` diagonal a joint does not see another's current (bit for bit), with a
coupling term it does, by exactly ``dt (M^-1)_01 K_1 i_1``; and independent joints in
one device are the same arithmetic as one-joint devices.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from bilateral.errors import ConfigError
from bilateral.layout import Layout, span
from bilateral.plants.coupled import (
    CoupledInertia,
    CoupledInertiaParams,
    coupled_inertia_rows,
    coupled_inertia_state,
)
from bilateral.sim.phases import physics_phase
from bilateral.sim.roster import Device, Roster

M_COUPLED = ((0.6, 0.2), (0.2, 0.9))
K, B = (9.5, 8.0), (2.0, 3.0)


def _world(inertia=M_COUPLED, damping=B):
    P, S = Layout("p"), Layout("s")
    (arm,) = Roster(Device("slave", joints=2)).place(P, S)
    plant_p = P.add("plant", coupled_inertia_rows(2))
    plant_s = S.add("plant", coupled_inertia_state(2))
    p = np.zeros((P.size, 1))
    p[span(plant_p), 0] = CoupledInertiaParams(inertia, K, damping).pack()
    physics = physics_phase((arm,), (CoupledInertia(plant_p.start, plant_s.start),))
    step = njit(lambda p, s, n_sub, dt: physics(p, s, 1, n_sub, dt, ()))
    return arm, p, np.zeros((S.size, 1)), step


def test_a_device_with_joints_has_rows_per_joint_adjacent_and_named():
    P, S = Layout("p"), Layout("s")
    (arm,) = Roster(Device("slave", joints=3)).place(P, S)
    assert [b for b, _, _ in P.table()] == ["motor_s_j0", "motor_s_j1", "motor_s_j2",
                                             "dev_s_j0", "dev_s_j1", "dev_s_j2"]
    assert S.bands["true"]._fields[:6] == ("x_s_j0", "v_s_j0", "x_s_j1", "v_s_j1", "x_s_j2", "v_s_j2")
    assert len(arm.joints) == 3
    with pytest.raises(ValueError, match="has 3 joints"):
        _ = arm.x


def test_one_substep_is_semi_implicit_euler_on_m_inverse():
    arm, p, s, step = _world()
    x0, v0, cur = np.array([0.01, -0.02]), np.array([0.3, -0.1]), np.array([0.5, -0.25])
    for j, joint in enumerate(arm.joints):
        s[joint.x, 0], s[joint.v, 0], s[joint.dev_s.i_prev, 0] = x0[j], v0[j], cur[j]
    dt = 1e-4
    step(p, s, 1, dt)
    v1 = v0 + dt * np.linalg.solve(np.array(M_COUPLED), np.array(K) * cur - np.array(B) * v0)
    x1 = x0 + dt * v1
    got_v = [s[joint.v, 0] for joint in arm.joints]
    got_x = [s[joint.x, 0] for joint in arm.joints]
    np.testing.assert_allclose(got_v, v1, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(got_x, x1, rtol=1e-13, atol=1e-16)


def test_momentum_equals_the_impulse_from_rest():
    # no damping: M v[n] = n dt K i (each sub-step adds dt M^-1 K i to v)
    arm, p, s, step = _world(damping=(0.0, 0.0))
    cur = np.array([0.4, 0.7])
    for j, joint in enumerate(arm.joints):
        s[joint.dev_s.i_prev, 0] = cur[j]
    n_sub, dt = 10, 1e-4
    for _ in range(50):
        step(p, s, n_sub, dt)
    v = np.array([s[joint.v, 0] for joint in arm.joints])
    np.testing.assert_allclose(np.array(M_COUPLED) @ v, 500 * dt * np.array(K) * cur, rtol=1e-12)


def test_a_diagonal_inertia_decouples_the_joints_exactly():
    arm, p, s, step = _world(inertia=((0.6, 0.0), (0.0, 0.9)))
    j0, j1 = arm.joints
    s[j0.dev_s.i_prev, 0] = 0.3
    alone = s.copy()
    step(p, alone, 10, 1e-4)
    s[j1.dev_s.i_prev, 0] = 5.0  # the other joint driven hard
    step(p, s, 10, 1e-4)
    assert s[j0.x, 0] == alone[j0.x, 0] and s[j0.v, 0] == alone[j0.v, 0]


def test_a_coupling_term_carries_the_other_joints_force():
    arm, p, s, step = _world()
    j0, j1 = arm.joints
    s[j1.dev_s.i_prev, 0] = 1.0
    dt = 1e-4
    step(p, s, 1, dt)
    inv = np.linalg.inv(np.array(M_COUPLED))
    assert s[j0.v, 0] == pytest.approx(dt * inv[0, 1] * K[1] * 1.0, rel=1e-13)
    assert inv[0, 1] < 0 and s[j0.v, 0] < 0  # a positive push on joint 1 pulls joint 0 back


def test_independent_joints_are_the_arithmetic_of_one_joint_devices():
    # a two-joint device with a free actuator per joint against two one-joint devices
    P2, S2 = Layout("p2"), Layout("s2")
    (arm,) = Roster(Device("slave", joints=2)).place(P2, S2)
    P1, S1 = Layout("p1"), Layout("s1")
    pair = Roster(Device("master"), Device("slave")).place(P1, S1)
    assert P1.size == P2.size and S1.size == S2.size
    rng = np.random.default_rng(5)
    p = np.zeros((P1.size, 3))
    for rows in pair:
        p[span(rows.motor)] = np.array([1 / 0.55, 9.5, 2.0, 0.3, 0.5, 1e-4, 0.0])[:, None]
    s = rng.normal(0.0, 1e-2, (S1.size, 3))
    ph2 = physics_phase((arm,), ((None, None),))
    ph1 = physics_phase(pair, (None, None))
    a, b = s.copy(), s.copy()
    njit(lambda p, s: ph2(p, s, 3, 10, 1e-4, ()))(p, a)
    njit(lambda p, s: ph1(p, s, 3, 10, 1e-4, ()))(p, b)
    # the same rows in the same places (motor_s_j0 where motor_m was, ...): the same bits
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"inertia_kg": ((0.6, 0.2), (0.1, 0.9))}, "symmetric"),
    ({"inertia_kg": ((0.1, 0.5), (0.5, 0.1))}, "positive definite"),
    ({"inertia_kg": ((0.6, 0.2, 0.1), (0.2, 0.9, 0.0))}, "square"),
    ({"force_constant_n_per_a": (9.5,)}, "1 values for 2 joints"),
    ({"viscous_n_s_per_m": (2.0, -1.0)}, "out of range"),
    ({"force_constant_n_per_a": (9.5, float("inf"))}, "out of range"),
])
def test_bad_plant_parameters_are_refused_naming_the_field(kwargs, match):
    args = {"inertia_kg": M_COUPLED, "force_constant_n_per_a": K, "viscous_n_s_per_m": B, **kwargs}
    with pytest.raises(ConfigError, match=match):
        CoupledInertiaParams(**args)


def test_too_many_joints_are_refused():
    with pytest.raises(ValueError, match="joints 17"):
        Device("slave", joints=17)
