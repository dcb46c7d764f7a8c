"""Both sides on emulated hardware in lockstep: the trajectory of the simulated-device run, within
the quantisation of the protocols' fields (bound derived from the loop's own impulse responses)."""

from __future__ import annotations

import numpy as np
import pytest
from hw_helpers import (
    Perturbed,
    can_mit,
    dynamixel,
    fast_thread_switching,
    pair_with,
    run_positions,
    run_settled,
)
from rt_helpers import config, pair

from bilateral.hardware import mit

SECONDS = 2.5
# a linear loop: no wall, no friction discontinuity (Coulomb, stiction), no soft-start ramp;
# the hand still moves the master along the preset's waypoints
LINEAR = {"environment.enabled": False, "sim.duration_s": SECONDS + 1.0,
          "master.coulomb_n": 0.0, "master.static_n": 0.0,
          "slave.coulomb_n": 0.0, "slave.static_n": 0.0, "estimators.known_coulomb_n": 0.0}
RT = {"realtime.soft_start_s": 0.0}


def _sim_run(cfg, n, dev_m=None, dev_s=None):
    if dev_m is None and dev_s is None:
        p = pair(cfg)
    else:
        from bilateral.realtime.devices import SimulatedDevice

        p = pair_with(cfg, dev_m or SimulatedDevice(cfg, "master"), dev_s or SimulatedDevice(cfg, "slave"))
    return run_positions(p, n, lambda: p.master.device.truth()[0], lambda: p.slave.device.truth()[0])


def error_gains(n: int, extra: dict | None = None) -> dict[str, np.ndarray]:
    """l1 norms (over ``n`` ticks) of the loop's responses to a unit error at one tick, per output.

    The loop with an ideal encoder is linear here (LINEAR, RT), so the difference of two runs
    is the sum of its responses to their differences: a current error (the plant gets ``di``
    more than the loop commanded: the current field's rounding) and a position error (the
    reading differs by ``dx``: the encoders' rounding). Keys ``di_master`` ... ``dx_slave``;
    values ``(2, axes)``: gain to the master's and the slave's position of each axis. The axes
    are independent (a run of n axes is, axis by axis, its one-axis runs: test_rt_axes), so
    one perturbed run of n axes gives every axis's own response in its column.
    """
    cfg = config({**LINEAR, **(extra or {}), "encoder.resolution_m": 0.0}, RT)
    at, m = 5, n + 5
    base = _sim_run(cfg, m)
    gains = {}
    for role in ("master", "slave"):
        for name, kw, eps in (("di", "di", 1e-3), ("dx", "dx", 1e-6)):
            dev = Perturbed(cfg, role, at, **{kw: eps})
            run = _sim_run(cfg, m, **({"dev_m": dev} if role == "master" else {"dev_s": dev}))
            h = (run - base)[at - 1:] / eps
            gains[f"{name}_{role}"] = np.abs(h).sum(axis=0)
    return gains


# two axes that differ (their hands' motions, their slaves' masses, their hands' stiffness):
# each has its own bound
TWO_AXES = {"sim.axes": 2, "operator.intent": "sine", "operator.amplitude_m": [0.005, 0.008],
            "slave.mass_kg": [0.55, 0.8], "operator.hand_stiffness_n_per_m": [400.0, 250.0]}


@pytest.fixture(scope="module")
def gains():
    return error_gains(int(round(SECONDS / 1e-3)))


@pytest.fixture(scope="module")
def gains_2():
    return error_gains(int(round(SECONDS / 1e-3)), TWO_AXES)


def _match(backend, cfg, gains, ids):
    """Emulated hardware (servos/motors ``ids`` per side) against the simulated devices."""
    sc = cfg.scenario
    n = int(round(SECONDS / cfg.period_s))
    r = sc.encoder.resolution_m
    # position and current errors of one side's readings and currents against the simulated
    # device's (each rounds to its own grid: the difference is bounded by the two half-codes)
    if backend == "dynamixel":
        query = "axis_kind=linear"  # one count = the encoder's 1 µm: the same grid
        make = dynamixel
        unit = 2.69e-3
        di, dx = unit / 2, r
    else:
        # the position field's code (±p_max over 16 bits) below the encoder's resolution, the
        # torque field's (±t_max over 12 bits) below the Dynamixel's current LSB
        p_max, t_max = 0.03, 5.0
        query = f"axis_kind=linear&p_max={p_max}&t_max={t_max}"
        make = can_mit
        k_t = sc.estimators.nominal_force_constant_n_per_a
        di = mit.lsb(-t_max, t_max, 12) / 2 / k_t
        dx = mit.lsb(-p_max, p_max, 16) / 2 + r / 2
    bound = sum(gains[f"di_{role}"] * di + gains[f"dx_{role}"] * dx for role in ("master", "slave"))
    reference = _sim_run(cfg, n + 1)[1:]  # the state of tick j + 1: run_settled's row j
    with fast_thread_switching():
        dev_m, emu_m = make(cfg, "master", query, ids=ids)
        dev_s, emu_s = make(cfg, "slave", query, ids=ids)
        plants_m = [(emu_m.servos if backend == "dynamixel" else emu_m.motors)[i].plant for i in ids]
        plants_s = [(emu_s.servos if backend == "dynamixel" else emu_s.motors)[i].plant for i in ids]
        try:
            p = pair_with(cfg, dev_m, dev_s)
            got = run_settled(p, n, plants_m, plants_s)
            i_max = np.array([[abs(pl.current_a) for pl in plants] for plants in (plants_m, plants_s)])
        finally:
            for dev, emu in ((dev_m, emu_m), (dev_s, emu_s)):
                dev.close()
                emu.close()
    assert not p.master.faulted and not p.slave.faulted
    assert dev_m.hw_causes == 0 and dev_s.hw_causes == 0
    assert np.all(i_max < dev_m.max_current_a)  # no saturation: the loop stayed linear
    err = np.max(np.abs(got - reference), axis=0)  # (side, axis)
    travel = np.max(np.abs(reference), axis=0)
    assert np.all(travel[0] > 2e-3)  # the hand did move each master axis (and the slave followed)
    print(f"{backend} x {len(ids)}: max error {err.tolist()} m, bound {bound.tolist()} m, "
          f"travel {travel.tolist()} m")
    assert np.all(err <= bound), f"{backend}: max error {err} m, bound {bound} m"
    # and the bound is not vacuous: well below the motion
    assert np.all(bound < 0.1 * travel), (bound, travel)
    return reference, bound


@pytest.mark.parametrize("backend", ["dynamixel", "can"])
def test_emulated_hardware_run_matches_the_simulated_device_within_the_field_quantisation(
        backend, gains):
    _match(backend, config(LINEAR, RT), gains, (1,))


@pytest.mark.parametrize("backend", ["dynamixel", "can"])
def test_two_axis_emulated_run_matches_the_two_axis_simulated_run_axis_by_axis(backend, gains_2):
    # ids 1, 2 are axes 0, 1 of sim.axes = 2 on each side, in one bus cycle per tick; each axis
    # within its own bound (its own impulse responses), and the axes did differ
    reference, bound = _match(backend, config({**LINEAR, **TWO_AXES}, RT), gains_2, (1, 2))
    assert bound.shape == (2, 2)
    # the two axes' runs differ by more than twice the bound, so axes swapped or mixed up
    # (an error of at least difference - bound > bound) would fail the check above
    apart = np.max(np.abs(reference[:, :, 0] - reference[:, :, 1]), axis=0)
    print(f"{backend}: axes apart by {apart.tolist()} m")
    assert np.all(apart > 2 * bound.max(axis=1)), (apart, bound)


def test_rotary_preset_on_emulated_servos_converts_counts_and_amperes():
    # rotary-bilateral on two emulated XM430s: counts of 2 pi / 4096 rad, currents of 2.69 mA
    cfg = config({"sim.duration_s": 5.0}, scenario="rotary-bilateral")
    sc = cfg.scenario
    assert sc.encoder.resolution_m == 2 * np.pi / 4096  # the preset's encoder is the servo's
    with fast_thread_switching():
        dev_m, emu_m = dynamixel(cfg, "master", "axis_kind=rotary")
        dev_s, emu_s = dynamixel(cfg, "slave", "axis_kind=rotary")
        try:
            p = pair_with(cfg, dev_m, dev_s)
            p.step(1500)  # the hand turns the master from 0.5 s on
            for dev, emu in ((dev_m, emu_m), (dev_s, emu_s)):
                servo, hw = emu.servos[1], dev
                ticks = int.from_bytes(servo.table[132:136], "little", signed=True)
                # the reading is the register's counts in rad, and within half a count of the plant
                assert hw.position[0] == ticks * 2 * np.pi / 4096
                assert abs(hw.position[0] - servo.plant.position) <= np.pi / 4096 + 1e-12
                goal = int.from_bytes(servo.table[102:104], "little", signed=True)
                assert abs(goal * 2.69e-3 - hw.command[0]) <= 2.69e-3 / 2 + 1e-12
            assert p.master.device.truth()[0] != p.master.device.truth()[0]  # NaN: real hardware
            assert abs(emu_m.servos[1].plant.position) > 0.05  # turned by the hand
            assert not p.master.faulted and not p.slave.faulted
        finally:
            for dev, emu in ((dev_m, emu_m), (dev_s, emu_s)):
                dev.close()
                emu.close()


@pytest.mark.parametrize("backend", ["dynamixel", "can"])
def test_two_ids_are_two_axes_read_and_written_in_one_bus_cycle(backend):
    cfg = config({"environment.enabled": False, "sim.axes": 2})
    make, query = ((dynamixel, "axis_kind=linear") if backend == "dynamixel"
                   else (can_mit, "axis_kind=linear&p_max=0.5&t_max=12"))
    with fast_thread_switching():
        dev, emu = make(cfg, "slave", query, ids=(1, 2))
        try:
            assert dev.axes == 2 and dev.max_current_a.shape == (2,)
            dev.enable()
            cmd = np.array([0.3, -0.15])
            for k in range(1, 201):
                x, i = dev.read(k)
                dev.write_current(cmd)
            plants = [(emu.servos if backend == "dynamixel" else emu.motors)[j].plant for j in (1, 2)]
            # opposite currents, opposite motion; twice the current, more than twice the travel
            # (Coulomb friction 0.3 N against 2.85 and 1.43 N of drive)
            assert x[0] > 0 > x[1] and x[0] > 2 * -x[1]
            assert [p.current_a for p in plants] == pytest.approx(cmd, abs=3e-3)
            assert dev.n_bus >= 200 and not dev.faulted
        finally:
            dev.close()
            emu.close()
    # two ids are two axes: against a scenario of one axis (or three) refused in one line
    # naming both counts, before any bus is opened
    from bilateral.errors import ConfigError
    from bilateral.hardware.registry import make_device

    for axes in (1, 3):
        other = config({"environment.enabled": False, "sim.axes": axes})
        with pytest.raises(ConfigError) as err:
            make_device(f"{backend}:{'two' if backend == 'can' else 'no-such-port'}?ids=1,2&"
                        + ("interface=virtual&emulate=1&" if backend == "can" else "")
                        + "axis_kind=linear", other, "slave")
        assert err.value.key == "device.ids" and "\n" not in str(err.value)
        assert f"the device has 2 axes (ids=1,2), the scenario sim.axes = {axes}" in str(err.value)


def test_can_set_zero_makes_the_present_position_the_origin():
    cfg = config({"environment.enabled": False, "slave.initial_position_m": 0.1})
    with fast_thread_switching():
        dev, emu = can_mit(cfg, "slave", "axis_kind=linear&p_max=0.5&zero_at_start=true")
        try:
            x, _ = dev.read(0)
            lsb = mit.lsb(-0.5, 0.5, 16)
            assert [e[1] for e in emu.log][:2] == ["disable", "zero"]
            assert emu.motors[1].zero == pytest.approx(0.1)
            assert abs(x[0]) <= lsb / 2 + 1e-12  # 0.1 m from the scenario's origin, 0 on the motor's
        finally:
            dev.close()
            emu.close()
