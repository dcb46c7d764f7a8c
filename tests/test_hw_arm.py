"""A 2-joint arm on the Dynamixel and CAN emulators (``ids=1,2``): one coupled plant behind two drives.

The emulators' plant for a device of several ids whose side is an arm is the arm world's own
coupled plant (:class:`~bilateral.hardware.emulators.plant.PlantArm`: ``ArmPlant``'s
``M(q)`` sub-steps), advanced once per bus cycle when both joints have their command. So a
run through the real protocols is the arm plant's run for the currents the drives applied:
checked to the bit against :class:`~bilateral.realtime.joint_device.SimulatedJoints` fed with
those currents. Then a master arm on emulated Dynamixels and a slave arm on emulated CAN
motors run in lockstep.
"""

from __future__ import annotations

import numpy as np
import pytest
from hw_helpers import can_mit, dynamixel, fast_thread_switching, pair_with, run_settled
from rt_helpers import config

from bilateral.errors import ConfigError
from bilateral.hardware.registry import make_device
from bilateral.plants.arm import forward_kinematics
from bilateral.realtime.joint_device import SimulatedJoints

PRESET = "arm-free-contact"
IDS = (1, 2)
DXL_Q = "axis_kind=rotary"
# the CAN fields: position code over +-4 rad (16 bits), torque over +-t_max (12 bits) above the
# arms' joint torque limits (max current x N K_t)
CAN_Q = "axis_kind=rotary&p_max=4&t_max=2"


def _make(backend, cfg, role):
    if backend == "dynamixel":
        return dynamixel(cfg, role, DXL_Q, ids=IDS)
    return can_mit(cfg, role, CAN_Q, ids=IDS)


def _drives(backend, emu):
    return [(emu.servos if backend == "dynamixel" else emu.motors)[i].plant for i in IDS]


@pytest.mark.parametrize("backend", ["dynamixel", "can"])
def test_an_emulated_two_joint_arm_steps_the_arm_plant(backend):
    # currents of opposite sign on the two joints of the slave arm for 60 ticks, through the
    # protocol: after each bus cycle the emulated arm is where the arm plant puts it for the
    # currents the drives applied (the same sub-steps of the same equations: to the bit), both
    # joints advanced once per cycle (coupled: one M(q) step, not one step per id)
    cfg = config({"sim.duration_s": 1.0}, scenario=PRESET)
    n = 60
    with fast_thread_switching():
        dev, emu = _make(backend, cfg, "slave")
        drives = _drives(backend, emu)
        try:
            assert dev.axes == 2 and drives[0].arm is drives[1].arm
            dev.enable()
            applied, q = np.zeros((n, 2)), np.zeros((n, 2))
            readings = np.zeros((n, 2))
            cmd = np.array([0.4, -0.3])
            for k in range(n):
                x, _ = dev.read(k + 1) if k else dev.read(0)
                readings[k] = x
                dev.write_current(cmd)
                run_settled_tick(drives, k + 1)
                applied[k] = [d.current_a for d in drives]
                q[k] = [d.position for d in drives]
        finally:
            dev.close()
            emu.close()
    assert not dev.faulted
    ref = SimulatedJoints(cfg, "slave")
    ref.enable()
    for k in range(n):
        ref.write_current(applied[k])
        ref.read(k + 1)
        np.testing.assert_array_equal(q[k], ref.q, err_msg=f"tick {k}")
    assert np.all(np.abs(q[-1] - q[0]) > 1e-3)  # both joints moved
    # the drives applied the command within their field's resolution (2.69 mA; 12-bit torque)
    assert np.abs(applied[-1] - cmd).max() < 5e-3


def run_settled_tick(drives, tick: int, timeout_s: float = 5.0) -> None:
    """Wait until the emulator's thread has served the command of ``tick`` (the arm advanced)."""
    import time

    deadline = time.monotonic() + timeout_s
    while drives[0].tick < tick:
        if time.monotonic() > deadline:
            raise AssertionError(f"tick {tick}: the arm is at {drives[0].tick}")
        time.sleep(0)


def test_a_master_arm_on_dynamixels_and_a_slave_arm_on_can_motors_run_in_lockstep():
    # the smoke run of the loopback pair: both arms' joints on emulated drives (two ids each), the
    # sides in lockstep; by 1 s the hand has moved the master's tip ~ 6 mm (minimum jerk from
    # 0.5 s), the slave's tip follows (alpha = 1): within a fifth of the travel (the exact check
    # of the plant is the test above; the loop itself is tests/test_rt_arm.py's, through
    # SimulatedJoints)
    seconds = 1.0
    cfg = config({"sim.duration_s": seconds + 0.5}, {"realtime.soft_start_s": 0.0}, scenario=PRESET)
    sc = cfg.scenario
    n = int(round(seconds / cfg.period_s))
    with fast_thread_switching():
        dev_m, emu_m = dynamixel(cfg, "master", DXL_Q, ids=IDS)
        dev_s, emu_s = can_mit(cfg, "slave", CAN_Q, ids=IDS)
        try:
            p = pair_with(cfg, dev_m, dev_s)
            got = run_settled(p, n, _drives("dynamixel", emu_m), _drives("can", emu_s))
        finally:
            for dev, emu in ((dev_m, emu_m), (dev_s, emu_s)):
                dev.close()
                emu.close()
    assert not p.master.faulted and not p.slave.faulted
    assert dev_m.hw_causes == 0 and dev_s.hw_causes == 0
    tips = {tag: np.array([forward_kinematics(arm.link_lengths_m, q) for q in got[:, j]])
            for j, (tag, arm) in enumerate((("m", sc.master), ("s", sc.slave)))}
    d_m, d_s = tips["m"] - tips["m"][0], tips["s"] - tips["s"][0]
    travel = np.linalg.norm(d_m, axis=1).max()
    assert travel > 0.003
    assert np.linalg.norm(d_s - d_m, axis=1).max() < 0.2 * travel


def test_an_arm_device_needs_one_rotary_id_per_joint():
    cfg = config({"sim.duration_s": 1.0}, scenario=PRESET)
    with pytest.raises(ConfigError) as err:
        make_device("can:arm-ids?interface=virtual&emulate=1&ids=1,2,3&axis_kind=rotary", cfg, "master")
    assert err.value.key == "device.ids" and "the master arm has 2 joints" in str(err.value)
    with pytest.raises(ConfigError) as err:
        make_device("can:arm-kind?interface=virtual&emulate=1&ids=1,2&axis_kind=linear", cfg, "master")
    assert err.value.key == "device.axis_kind"
