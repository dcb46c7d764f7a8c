"""``identify`` on the emulators recovers their plants' parameters within the intervals it reports."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from hw_helpers import can_mit, dynamixel, fast_thread_switching
from rt_helpers import config

import bilateral as bl
from bilateral.cli import main
from bilateral.hardware import dxl_protocol as dp
from bilateral.hardware.identify import H, IdentifyAborted, excite, fit

N_CHECKS = 10
LOAD = 0.5  # kg added for the second run (a known mass)
RANGE = 0.02


def _identify(make, query, seconds=3.0):
    cfg = config({"environment.enabled": False})
    with fast_thread_switching():
        dev, emu = make(cfg, "slave", query)
        plant = (emu.servos if hasattr(emu, "servos") else emu.motors)[1].plant
        try:
            first = excite(dev, 0, 0.4, RANGE, seconds, cfg.period_s, realtime=False)
            plant.set_load(LOAD)
            loaded = excite(dev, 0, 0.4, RANGE, seconds, cfg.period_s, realtime=False)
        finally:
            dev.close()
            emu.close()
    return cfg, first, loaded, fit(first, 10.0, loaded, LOAD)


@pytest.mark.parametrize(("make", "query"), [
    (dynamixel, "axis_kind=linear"), (can_mit, "axis_kind=linear&p_max=0.5&t_max=12")],
    ids=["dynamixel", "can"])
def test_identify_recovers_the_emulated_plant_within_its_intervals(make, query):
    cfg, first, loaded, r = _identify(make, query)
    m = cfg.scenario.slave
    # each reported interval is a 95 % one; this module checks 10 of them (5 parameters on 2
    # emulators), so that all hold together with 95 % each is widened by Bonferroni to
    # 1 - 0.05 / 10 (without, one miss in the ten is to be expected two times in five)
    from scipy import stats

    dof = r.windows - 4
    w = stats.t.ppf(1 - 0.025 / N_CHECKS, dof) / stats.t.ppf(0.975, dof)
    # the emulated plant integrates with semi-implicit Euler on sub-steps dt: its momentum
    # balance carries (M - B dt / 2) per sampled velocity difference (derived in
    # identify.py's fit; a continuous plant has M), so the inertia may sit B dt off M
    dt = cfg.period_s / cfg.scenario.sim.substeps
    assert abs(r.inertia - m.mass_kg) <= w * r.inertia_ci + m.viscous_n_s_per_m * dt
    assert abs(r.viscous - m.viscous_n_s_per_m) <= w * r.viscous_ci
    assert abs(r.coulomb - m.coulomb_n) <= w * r.coulomb_ci
    assert abs(r.gravity - m.gravity_n) <= w * r.gravity_ci
    assert abs(r.torque_constant - m.force_constant_n_per_a) <= w * r.torque_constant_ci
    # the intervals say something: a few per cent at most
    assert r.inertia_ci < 0.03 * m.mass_kg and r.torque_constant_ci < 0.03 * m.force_constant_n_per_a
    # the excitation stayed within its range: it reverses when the stopping distance at the
    # first push's acceleration (friction only shortens it) reaches RANGE / 2; the backward
    # difference velocity it uses lags by H / 2 ticks of travel at most
    for rec in (first, loaded):
        v_max = np.max(np.abs(np.diff(rec.x))) / cfg.period_s
        assert np.max(np.abs(rec.x)) <= RANGE / 2 + v_max * H * cfg.period_s
        assert np.max(np.abs(rec.i)) <= 0.4 + 3e-3  # never above the excitation current
    # the snippet is a scenario's [estimators] section
    data = tomllib.loads(r.toml())
    sc = bl.load_scenario("bilateral-free-contact").with_changes(
        {f"estimators.{k}": v for k, v in data["estimators"].items()})
    assert sc.estimators.nominal_mass_kg == pytest.approx(r.inertia, rel=1e-5)
    assert sc.estimators.nominal_force_constant_n_per_a == pytest.approx(r.torque_constant, rel=1e-5)


def test_identify_aborts_on_the_first_fault_with_the_torque_off():
    cfg = config({"environment.enabled": False})
    with fast_thread_switching():
        dev, emu = dynamixel(cfg, "slave", "axis_kind=linear")
        emu.at(400, lambda e: e.servos[1].set_hardware_error(dp.HWERR_OVERHEAT))
        try:
            with pytest.raises(IdentifyAborted, match="overheat"):
                excite(dev, 0, 0.4, RANGE, 3.0, cfg.period_s, realtime=False)
            assert emu.servos[1].table[dp.TORQUE_ENABLE] == 0 and dev.torque_off_ok
            assert 400 <= emu.cycles <= 403  # stopped at once, not at the end of the run
        finally:
            dev.close()
            emu.close()


def test_identify_command_prints_the_fit_and_writes_a_snippet(tmp_path, capsys):
    out = tmp_path / "nominal.toml"
    dev = ("can:cli-identify?interface=virtual&emulate=1&emulate_clock=tick&axis_kind=linear"
           "&p_max=0.5&t_max=12&frame_timeout_ms=50")
    rc = main(["rt", "identify", "bilateral-free-contact", "--set", "environment.enabled=false",
               "--device", dev, "--seconds", "2", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "inertia J" in text and "(nominal, not identified: --load)" in text
    est = tomllib.loads(out.read_text())["estimators"]
    # without a load K is the nominal 10 N/A: J comes out as M K_n / K (0.55 x 10 / 9.5)
    assert est["nominal_mass_kg"] == pytest.approx(0.55 * 10 / 9.5, rel=0.03)


def test_identify_refuses_bad_input_in_one_line(capsys):
    rc = main(["rt", "identify", "bilateral-free-contact", "--device", "sim"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--device" in err[0]
