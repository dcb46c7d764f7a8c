"""Faults of emulated hardware in lockstep: each is named, the side goes safe, torque off through
the protocol, and the peer follows."""

from __future__ import annotations

import time

import pytest
from hw_helpers import can_mit, dynamixel, fast_thread_switching, pair_with
from rt_helpers import config

from bilateral.hardware import dxl_protocol as dp
from bilateral.hardware import mit
from bilateral.realtime.side import CAUSE_DEVICE, CAUSE_PEER_SAFE, SAFE, cause_names

AT = 300  # bus cycle of the fault (0.3 s at 1 kHz)


def _run(make, fault, query="axis_kind=linear&max_speed=2", ticks=900):
    cfg = config({"environment.enabled": False, "sim.duration_s": 5.0})
    with fast_thread_switching():
        dev_m, emu_m = make(cfg, "master", query)
        dev_s, emu_s = make(cfg, "slave", query)
        try:
            emu_s.at(AT, fault)
            p = pair_with(cfg, dev_m, dev_s)
            p.step(ticks)
        finally:
            for dev, emu in ((dev_m, emu_m), (dev_s, emu_s)):
                dev.close()
                emu.close()
    return p, dev_s, emu_s, dev_m, emu_m


def _check_safe(p, dev_s, cause_name):
    assert p.slave.mode == SAFE and p.master.mode == SAFE
    assert p.slave.entry_causes == CAUSE_DEVICE, cause_names(p.slave.entry_causes)
    assert p.master.entry_causes & CAUSE_PEER_SAFE
    assert cause_name in dev_s.cause_names(), (dev_s.cause_names(), dev_s.fault_text)
    # the fault latched within the tolerance of bridged ticks of the fault's cycle
    assert AT - 1 <= dev_s.fault_tick <= AT + 4, dev_s.fault_tick
    assert dev_s.summary()["causes"] == dev_s.cause_names()


SERVO_FAULTS = {
    "no_status": lambda e: setattr(e.servos[1], "silent", True),
    "corrupt_status": lambda e: setattr(e.servos[1], "corrupt", 4),
    "overload": lambda e: e.servos[1].set_hardware_error(dp.HWERR_OVERLOAD),
    "overheat": lambda e: e.servos[1].set_hardware_error(dp.HWERR_OVERHEAT),
    "position_jump": lambda e: setattr(e.servos[1], "offset", 0.02),
}


@pytest.mark.parametrize("name", list(SERVO_FAULTS))
def test_dynamixel_faults_are_named_and_end_in_torque_off(name):
    p, dev_s, emu_s, dev_m, emu_m = _run(dynamixel, SERVO_FAULTS[name])
    _check_safe(p, dev_s, name)
    # the master's servo is switched off through the protocol, acknowledged
    assert emu_m.servos[1].table[dp.TORQUE_ENABLE] == 0 and dev_m.torque_off_ok
    assert (AT, "torque", 1, 0) <= max(e for e in emu_m.log if e[1] == "torque")
    servo = emu_s.servos[1]
    if name == "no_status":
        # a silent servo cannot acknowledge: said so, not hidden
        assert dev_s.torque_off_ok is False and servo.table[dp.TORQUE_ENABLE] == 1
    else:
        assert servo.table[dp.TORQUE_ENABLE] == 0 and dev_s.torque_off_ok
        assert servo.plant.current_a == 0.0


def test_one_corrupt_status_packet_is_bridged_not_a_fault():
    p, dev_s, emu_s, _, _ = _run(dynamixel, lambda e: setattr(e.servos[1], "corrupt", 1), ticks=600)
    assert dev_s.hw_causes == 0 and not p.slave.faulted and p.slave.mode != SAFE, (
        cause_names(p.slave.entry_causes), cause_names(p.master.entry_causes), dev_s.fault_text,
        p.master.device.fault_text)


MOTOR_FAULTS = {
    "no_status": lambda e: setattr(e.motors[1], "silent", True),
    "bus_off": lambda e: e.go_bus_off(),
    "overload": lambda e: setattr(e.motors[1], "state_override", mit.STATE_OVERLOAD),
    "overheat": lambda e: setattr(e.motors[1], "state_override", mit.STATE_ROTOR_OVERTEMP),
    "position_jump": lambda e: setattr(e.motors[1], "offset", 0.02),
}


@pytest.mark.parametrize("name", list(MOTOR_FAULTS))
def test_can_faults_are_named_and_end_in_torque_off(name):
    p, dev_s, emu_s, dev_m, emu_m = _run(can_mit, MOTOR_FAULTS[name],
                                         "axis_kind=linear&max_speed=2&p_max=0.5&t_max=12")
    _check_safe(p, dev_s, name)
    assert not emu_m.motors[1].enabled and dev_m.torque_off_ok
    motor = emu_s.motors[1]
    if name in ("no_status", "bus_off"):
        assert dev_s.torque_off_ok is False
    else:
        assert not motor.enabled and dev_s.torque_off_ok and motor.plant.current_a == 0.0


def test_a_stall_between_a_command_and_its_reading_is_motion_not_a_position_jump():
    """Seen on CI: a process stalled for 120 ms between a command and its reading. The motor
    moved on the wall clock all that time; the tick count says one period. The jump check
    allows max_speed over the time since the previous reading's request, so the move is not
    called a jump. Here: the answer to command 1 is the state before a 0.15 s pause; the
    answer to command 2 (one tick later) is the state after it."""
    cfg = config({"environment.enabled": False, "sim.duration_s": 5.0})
    with fast_thread_switching():
        dev, emu = can_mit(cfg, "slave", "axis_kind=linear&max_speed=2&p_max=0.5&t_max=12",
                           clock="wall")
        try:
            dev.enable()
            x0 = dev.read(0)[0][0]
            dev.write_current([dev.max_current_a[0]])
            x1 = dev.read(1)[0][0]  # the state when command 1 arrived
            time.sleep(0.15)  # the stall: the motor accelerates under the held current
            dev.write_current([dev.max_current_a[0]])
            x2 = dev.read(2)[0][0]
        finally:
            dev.close()
            emu.close()
    assert dev.hw_causes == 0, dev.fault_text
    allowed_in_one_tick = 2.0 * cfg.period_s + 2.0 * dev.count_size
    assert abs(x2 - x1) > 5 * allowed_in_one_tick, (x0, x1, x2)  # the check is exercised
    assert abs(x2 - x1) <= 2.0 * 0.15 + 2.0 * dev.count_size + 2.0 * 0.05  # physical, not a jump
