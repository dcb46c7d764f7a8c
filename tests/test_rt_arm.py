"""The arm world in real time: each arm one device of n joints, two sides in lockstep.

The sides tick in turn on a fake clock over an in-memory link (``rt_helpers``), each arm
stepped by :class:`~bilateral.realtime.joint_device.SimulatedJoints` (the world's own
coupled plant). One lockstep run of ``arm-free-contact`` (free motion into the 45 deg wall)
is shared by the tests of this module: the sides compile once.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import rt_helpers as h

import bilateral as bl
from bilateral.errors import ConfigError
from bilateral.plants.arm import forward_kinematics
from bilateral.realtime import side as sd
from bilateral.realtime.device_spec import make_device
from bilateral.realtime.joint_device import SimulatedJoints
from bilateral.realtime.link import C, Link
from bilateral.realtime.packets import DATA, Codec
from bilateral.realtime.run import peer_bounds
from bilateral.realtime.side import Side
from bilateral.realtime.timing import FakeClock
from bilateral.realtime.transport import mock_pair

PRESET = "arm-free-contact"
# the hand's intent moves from 0.5 s (minimum jerk to 2 s); the slave's tip meets the wall
# 15 mm ahead at about 1.3 s
SECONDS = 2.0
START_S = 100.0


def arm_pair(cfg) -> h.Pair:
    """Two arm sides in lockstep: one column, one axis of DATA (six task-space values)."""
    clock = FakeClock(START_S)
    wire_m, wire_s = mock_pair()
    rt, period = cfg.realtime, cfg.period_s
    link_m = Link(wire_m, Codec(h.KEY, "master", 1), h.SESSION, 0.0, START_S, period, rt, None,
                  bounds=peer_bounds(cfg, "master"))
    link_s = Link(wire_s, Codec(h.KEY, "slave", 1), h.SESSION, 0.0, START_S, period, rt, None,
                  bounds=peer_bounds(cfg, "slave"))
    master = Side("master", cfg, SimulatedJoints(cfg, "master"), link_m, clock, START_S)
    slave = Side("slave", cfg, SimulatedJoints(cfg, "slave"), link_s, clock, START_S)
    return h.Pair(cfg, clock, master, slave, wire_m, wire_s, START_S)


def run_pair(p: h.Pair, seconds: float) -> dict[str, np.ndarray]:
    """Step ``seconds``; per tick the joints' true angles and the encoder readings of each arm."""
    n = int(round(seconds / p.period))
    out = {f"{what}_{tag}": np.full((n, side.channels), np.nan)
           for tag, side in (("m", p.master), ("s", p.slave)) for what in ("q", "enc")}
    for k in range(n):
        p.step(1)
        for tag, side in (("m", p.master), ("s", p.slave)):
            out[f"q_{tag}"][k] = side.device.truth()[0]
            out[f"enc_{tag}"][k] = side.device.position
    return out


@pytest.fixture(scope="module")
def lockstep():
    cfg = h.config({"sim.duration_s": SECONDS + 0.5}, {"realtime.soft_start_s": 0.0}, scenario=PRESET)
    p = arm_pair(cfg)
    r = run_pair(p, SECONDS)
    return cfg, p, r, bl.simulate(cfg.scenario)


def test_an_arm_side_is_one_column_its_joints_the_devices_channels(lockstep):
    cfg, p, _, _ = lockstep
    assert (p.master.axes, p.master.channels) == (1, 2)
    assert (p.slave.axes, p.slave.channels) == (1, cfg.scenario.slave.joints)
    # the task-space state (x, y, x', y', Fx, Fy) is one axis of the n-axis DATA packet
    assert p.master.link.codec.axes == 1 and p.master.tx_values.shape == (6,)
    assert len(p.master.log_fields()) == len(sd.log_fields(2))


def test_lockstep_arms_reproduce_the_simulation_within_the_one_tick_lag(lockstep):
    # the only difference to the simulator's sample: the master uses the slave's task-space
    # state of the previous tick (the slave ticks after it), the bilateral world's one-sample
    # lag (tests/test_rt_side.py): it displaces the peer's data by at most v_max T, which the
    # closed loop (gain ~1 at low frequency, differential mode critically damped at K_x) passes
    # at most a few times; the same bound, 5 v_max T, on both tips in the plane
    cfg, p, r, traj = lockstep
    sc, T = cfg.scenario, cfg.period_s
    n = r["q_m"].shape[0]
    for tag, arm in (("m", sc.master), ("s", sc.slave)):
        tip = np.array([forward_kinematics(arm.link_lengths_m, q) for q in r[f"q_{tag}"]])
        ref = np.stack([traj[f"x_{tag}"][0][:n], traj[f"y_{tag}"][0][:n]], axis=1)
        v_max = np.linalg.norm(np.diff(ref, axis=0), axis=1).max() / T
        err = np.linalg.norm(tip - ref, axis=1).max()
        assert err <= 5 * v_max * T, (tag, err, v_max)
        assert np.linalg.norm(ref - ref[0], axis=1).max() > 0.01  # the tip did move (>= 10 mm)
    # the slave met the wall: the simulated contact force is the real time's too
    assert np.abs(traj["f_env_x"][0][:n]).max() > 0.5
    for side in (p.master, p.slave):
        assert side.mode == sd.RUN and side.causes == 0


def test_the_simulated_arm_steps_the_worlds_coupled_plant(lockstep):
    # with the same joint currents the device's motion is the simulator's (no second
    # integrator): replay the simulation's recorded currents, tick by tick, to the bit
    cfg, _, _, traj = lockstep
    dev = SimulatedJoints(cfg, "slave")
    dev.enable()
    n = 300
    q = np.zeros((n, dev.axes))
    for k in range(n):
        dev.write_current(np.array([traj[f"i_s{a}"][0][k] for a in range(dev.axes)]))
        dev.read(k + 1)
        q[k] = dev.truth()[0]
    for a in range(dev.axes):
        np.testing.assert_array_equal(q[:, a], traj[f"q_s{a}"][0][1:n + 1], err_msg=f"joint {a}")


def test_a_joint_past_its_limit_is_the_named_safety_cause_in_real_time():
    # the slave's joint 1 may move 20 mrad above its start; the hand's motion takes it further
    # (the simulation's joint 1 moves > 0.1 rad): the slave side names joint_limit_s on the
    # first tick whose encoder angle is past the limit, and the master follows it into the
    # safe state (peer_safe)
    q1 = bl.load_scenario(PRESET).slave.initial_angles_rad[1]
    cfg = h.config({"sim.duration_s": SECONDS + 0.5, "slave.joint_upper_limits_rad": [2.8, q1 + 0.02],
                    "slave.joint_lower_limits_rad": [-2.8, q1 - 0.02]},
                   {"realtime.soft_start_s": 0.0}, scenario=PRESET)
    p = arm_pair(cfg)
    r = run_pair(p, SECONDS)
    s, m = p.slave, p.master
    assert s.faulted and s.entry_causes & sd.CAUSE_DEVICE and s.safety_cause == "joint_limit_s"
    assert m.faulted and m.entry_causes & sd.CAUSE_PEER_SAFE
    past = np.nonzero(np.abs(r["enc_s"][:, 1] - q1) > 0.02)[0]
    assert past.size and s.t_safe == pytest.approx(START_S + past[0] * cfg.period_s + h.LATE_S)
    assert m.safety_cause == ""


def test_an_arm_payload_beyond_its_reach_is_dropped_and_named_bad_value(lockstep):
    # authentic packets of the master whose tip lies 1 % beyond its links' reach sum l_a
    # (no arm can send that: worlds/arm_rt.py: payload_bounds) are dropped, and after
    # realtime.bad_value_limit of them the slave names bad_value
    cfg = lockstep[0]
    reach = float(np.sum(cfg.scenario.master.link_lengths_m))
    assert peer_bounds(cfg, "slave")[0] == pytest.approx(reach)
    p = arm_pair(cfg)
    p.step(50)
    limit = cfg.realtime.bad_value_limit
    for _ in range(limit):
        forged = (1.01 * reach, *p.master.tx_values[1:])
        buf = bytearray(Codec(h.KEY, "master").data_size)
        n = Codec(h.KEY, "master").encode_values(buf, DATA, 0, h.SESSION, p.k, p.clock.now(), 0.0, forged)
        p.wire_s.inject(bytes(buf[:n]))
        p.step(1)
    assert p.slave.link.counters[C["rx_bad_value"]] == limit
    p.step(5)
    assert "bad_value" in sd.cause_names(p.slave.entry_causes)


def test_an_arm_side_refuses_a_device_of_another_joint_count(lockstep):
    cfg = lockstep[0]
    wire, _ = mock_pair()
    link = Link(wire, Codec(h.KEY, "master", 1), h.SESSION, 0.0, START_S, cfg.period_s, cfg.realtime)
    # (the check comes before the device is read: its axis count is all it needs)
    with pytest.raises(ConfigError, match="the device has 1 axes, the master has 2 joints"):
        Side("master", cfg, SimpleNamespace(axes=1), link, FakeClock(START_S), START_S)
    assert isinstance(make_device("sim", cfg, "slave"), SimulatedJoints)
