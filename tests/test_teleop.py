"""The teleop world: each scheme's law against its equations, and the comparison's claims.

Block laws are checked on a scripted input to 1e-12 (relative); the loop-level tests run
short horizons (<= 3 s) in small batches, on the one-lane path that the golden test
compiles anyway.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import bilateral as bl
from bilateral.cli import main
from bilateral.compare import _run_batch, parse_schemes, teleop_scenario
from bilateral.controllers.teleop.fourch import fourch_master_force, fourch_slave_force
from bilateral.controllers.teleop.params import (
    APPLIES,
    BY_NAME,
    RECORDS,
    SCHEME_CODE,
    SCHEMES,
    TeleopParams,
    check_scheme_fields,
    for_scheme,
    scheme_record,
)
from bilateral.controllers.teleop.pf import pf_master_force, pf_slave_force
from bilateral.controllers.teleop.pp import pp_master_force, pp_slave_force
from bilateral.controllers.teleop.predictors import NAMES as PREDICTORS
from bilateral.controllers.teleop.scheme import COMMON_FIELDS
from bilateral.controllers.teleop.tdpa import passivity_step
from bilateral.controllers.teleop.wave import wave_filter, wave_master, wave_slave
from bilateral.errors import ConfigError

RNG = np.random.default_rng(11)
N = 200
# a scripted input: positions in mm, velocities in cm/s, forces in N, accelerations in m/s²
X = RNG.uniform(-0.01, 0.01, (4, N))
V = RNG.uniform(-0.1, 0.1, (4, N))
F = RNG.uniform(-5.0, 5.0, (3, N))
A = RNG.uniform(-2.0, 2.0, (2, N))


def close(got, want):
    assert abs(got - want) <= 1e-12 * max(1.0, abs(want)), (got, want)


def test_pp_and_pf_laws_are_their_equations():
    kp, kd, bm, bs, kf = 800.0, 20.0, 5.0, 3.0, 0.7
    for j in range(N):
        x_m, x_s, x_md, x_sd = X[:, j]
        v_m, v_s, v_md, v_sd = V[:, j]
        close(pp_master_force(kp, kd, bm, x_m, v_m, x_sd, v_sd),
              kp * (x_sd - x_m) + kd * (v_sd - v_m) - bm * v_m)
        close(pp_slave_force(kp, kd, bs, x_s, v_s, x_md, v_md),
              kp * (x_md - x_s) + kd * (v_md - v_s) - bs * v_s)
        close(pf_master_force(kf, bm, v_m, F[0, j]), -kf * F[0, j] - bm * v_m)
        close(pf_slave_force(kp, kd, x_s, v_s, x_md, v_md), kp * (x_md - x_s) + kd * (v_md - v_s))


def test_fourch_law_is_lawrence_with_its_transparency_conditions():
    """f_m = -C_m v_m - C4 v_s,d + C6 f_h - C2 f_e,d with C4 = -(Z_m + C_m), on positions."""
    kp, kd, m_ff, c5, c6 = 800.0, 20.0, 0.25, -0.3, 0.4
    c2, c3 = 1.0 + c6, 1.0 + c5
    for j in range(N):
        x_m, x_s, x_md, x_sd = X[:, j]
        v_m, v_s, v_md, v_sd = V[:, j]
        f_h, f_e, fric = F[:, j]
        # C_m v = K_d v + K_p x; -C4 v_s = (Z_m + C_m) v_s = m_ff a_s + B_n + K_d v_s + K_p x_s
        want_m = (-(kd * v_m + kp * x_m) + (m_ff * A[1, j] + fric + kd * v_sd + kp * x_sd)
                  + c6 * f_h - c2 * f_e)
        close(fourch_master_force(kp, kd, m_ff, c2, c6, x_m, v_m, f_h, x_sd, v_sd, A[1, j], fric, f_e),
              want_m)
        want_s = (-(kd * v_s + kp * x_s) + (m_ff * A[0, j] + fric + kd * v_md + kp * x_md)
                  + c3 * f_h - c5 * f_e)
        close(fourch_slave_force(kp, kd, m_ff, c3, c5, x_s, v_s, f_e, x_md, v_md, A[0, j], fric, f_h),
              want_s)


def test_wave_transformation_is_niemeyer_slotine_and_power_preserving():
    b, kp, kd, period = 20.0, 800.0, 20.0, 1e-3
    waves = RNG.uniform(-0.5, 0.5, (2, N))
    for j in range(N):
        v_m, v_s = V[0, j], V[1, j]
        f_m, u_m = wave_master(b, v_m, waves[0, j])
        big_f = -f_m                       # the force F_m the channel exerts against the master
        close(big_f, b * v_m - math.sqrt(2 * b) * waves[0, j])
        close(u_m, (b * v_m + big_f) / math.sqrt(2 * b))
        # power into the channel at the master: F_m v_m = (u_m^2 - v_m^2) / 2
        close(big_f * v_m, 0.5 * (u_m**2 - waves[0, j] ** 2))
        f_s, v_out, x_sd, v_sd = wave_slave(b, kp, kd, period, waves[1, j], X[1, j], v_s, X[0, j])
        close(x_sd, X[0, j] + period * v_sd)
        close(f_s, kp * (x_sd - X[1, j]) + kd * (v_sd - v_s))
        close(b * v_sd, math.sqrt(2 * b) * waves[1, j] - f_s)            # the algebraic loop, solved
        close(v_out, (b * v_sd - f_s) / math.sqrt(2 * b))
        close(f_s * v_sd, 0.5 * (waves[1, j] ** 2 - v_out**2))           # power out at the slave
    close(wave_filter(0.9, 2.0, 3.0), 0.9 * 2.0 + 0.1 * 3.0)
    close(wave_filter(0.0, 2.0, 3.0), 3.0)


def test_passivity_controller_zeroes_the_observed_deficit_and_never_reverses_the_force():
    period = 1e-3
    acted = 0
    for j in range(N):
        f, v = F[0, j], V[0, j]
        e_in_prev, e_in_remote = 0.01, 0.02
        e_out_prev = e_in_remote - RNG.uniform(0.0, 2e-4)        # W[k-1] >= 0
        off = passivity_step(0.0, period, e_in_prev, e_out_prev, e_in_remote, f, v)
        on = passivity_step(1.0, period, e_in_prev, e_out_prev, e_in_remote, f, v)
        p = f * v
        # the observer: energies by direction, W = E_in,remote - E_out
        close(off[0], f)
        close(off[2], e_out_prev + period * max(p, 0.0))
        close(off[1], e_in_prev + period * max(-p, 0.0))
        close(off[3], e_in_remote - off[2])
        if off[3] < 0.0:
            acted += 1
            close(on[3] + 1.0, 1.0)                                # W after the controller: 0
            assert 0.0 <= on[0] / f <= 1.0                         # between 0 and f
            close(on[0], f - on[4] * v)                            # a series damper alpha
            close(on[4], -off[3] / (period * v * v))               # alpha = -W / (T v^2)
        else:
            assert on == off
    assert acted > 20


def _scenario(**sections):
    data = {"world": "teleop", "sim": {"duration_s": 3.0},
            "operator": {"intent": "waypoints", "waypoint_times_s": [0.0, 0.3, 1.3, 2.0, 2.6],
                         "waypoint_positions_m": [0.0, 0.0, 0.009, 0.009, 0.013]},
            "environment": {"enabled": True, "position_m": 0.003, "stiffness_n_per_m": 10000.0},
            "control_channel": {"constant_s": 0.0, "variable": "none", "variable_s": 0.0},
            "measurement_channel": {"constant_s": 0.0, "variable": "none", "variable_s": 0.0}}
    for key, values in sections.items():
        data.setdefault(key, {}).update(values)
    return bl.Scenario.from_dict(data)


def test_delay_free_4ch_reproduces_the_environment_force_at_the_master_within_its_bound():
    """Matched devices (M = M_n, K = K_n, viscous friction only, identified exactly), ideal sensors.

    Adding the two device equations, ``M a_m = f_op + f_m - B v_m`` and ``M a_s = -f_env + f_s -
    B v_s``, and the two laws without delay (the position and velocity couplings cancel, C2 = C3 = 1,
    C5 = C6 = 0, the ideal sensors give the previous sample's mean forces) leaves, per sample k,

        e[k] + e[k-1] = M_n (a_m + a_s) - m_ff (â_m + â_s) - B (v̂_m - v̄_m) - B (v̂_s - v̄_s)

    with ``e = f_op - f_env``, ``a`` the true mean accelerations over the sample, ``â`` the
    estimates the laws used, ``v̄`` the mean true velocities. The right side, evaluated from the
    recorded signals (``v̄`` as the trapezoid of the sample's end points, off by at most
    ``B T |a| / 2`` per device; the plant drops its viscous term below the stick velocity, at
    most ``B v_stick``), bounds what the operator feels apart from the wall's force. Measured
    at Lawrence's full mass (``fourch_mass_feedforward = 1``) the loop saturates (docs/schemes.md);
    the default 0.5 and 0 are checked.
    """
    ideal = {"mass_kg": 0.5, "force_constant_n_per_a": 10.0, "coulomb_n": 0.0, "static_n": 0.0,
             "viscous_n_s_per_m": 2.0}
    sc = _scenario(master=ideal, slave=ideal, controller={"scheme": "4ch", "force_source": "ideal"},
                   estimators={"known_coulomb_n": 0.0, "known_viscous_n_s_per_m": 2.0})
    traj = bl.simulate([sc, sc.with_changes({"controller.fourch_mass_feedforward": 0.0})])
    period, m_n, visc, v_stick = sc.sim.period_s, 0.5, 2.0, sc.slave.stick_velocity_m_s
    for b, m_ff in enumerate((0.25, 0.0)):
        g = {n: traj[n][b] for n in ("f_op", "f_env", "v_m", "v_s", "v_m_hat", "v_s_hat",
                                     "a_m_hat", "a_s_hat")}
        e = g["f_op"] - g["f_env"]
        a_m, a_s = np.diff(g["v_m"]) / period, np.diff(g["v_s"]) / period
        vbar_m, vbar_s = 0.5 * (g["v_m"][1:] + g["v_m"][:-1]), 0.5 * (g["v_s"][1:] + g["v_s"][:-1])
        k = slice(1, None)   # samples 1 .. T-2 (sample 0 has no previous force)
        rhs = (m_n * (a_m + a_s) - m_ff * (g["a_m_hat"][:-1] + g["a_s_hat"][:-1])
               - visc * (g["v_m_hat"][:-1] - vbar_m) - visc * (g["v_s_hat"][:-1] - vbar_s))
        lhs = e[:-1] + np.concatenate([[0.0], e[:-2]])
        # the trapezoid's error, and the viscous term the plant drops below its stick velocity
        slack = visc * period * (np.abs(a_m) + np.abs(a_s)) / 2 + 2 * visc * v_stick + 1e-9
        assert np.all(np.abs(lhs[k] - rhs[k]) <= slack[k] + 1e-6 * np.abs(rhs[k]))
        # what the operator feels beyond the wall's force, two-sample mean, within the bound
        contact = traj["f_env"][b][1:-1] > 0.0
        felt = np.abs(0.5 * lhs[k])[contact]
        assert np.all(felt <= 0.5 * (np.abs(rhs[k]) + slack[k])[contact])
        assert np.sqrt(np.mean(felt**2)) < 0.02 * traj["f_env"][b].max()


def test_wave_stays_stable_against_a_stiff_wall_where_pp_goes_unstable():
    """100 ms each way, a 10 kN/m wall at 3 mm, the linear devices (no Coulomb friction or
    stiction, which damp small oscillations, and no drive limit, at which an instability
    limit-cycles instead of running away; a 5 cm stroke as the runaway limit). pp as the undamped
    P-P coupling of Anderson & Spong's example (K_d = 0, no local damping), whose loop gain
    K_p^2 / |D_m D_s| is about 22 at the 38 rad/s resonances (docs/schemes.md); wave with its
    defaults. The hand presses the wall, then lets go: pinned by the wall the slave cannot take
    part in the oscillation (pp is stable in steady contact), which grows once the hand pulls it
    off. Both measured in one batch; the compare driver reruns the stable one. (The presets' damped
    pp: the next test; with the presets' friction it sticks instead of oscillating.)"""
    linear = {"max_force_n": 1e6, "coulomb_n": 0.0, "static_n": 0.0}
    delay = {"constant_s": 0.1, "variable": "none", "variable_s": 0.0}
    sc = _scenario(master=linear, slave=linear, control_channel=delay, measurement_channel=delay,
                   sim={"runaway_position_m": 0.05, "duration_s": 6.0},
                   operator={"waypoint_times_s": [0.0, 0.3, 1.3, 2.0, 2.6],
                             "waypoint_positions_m": [0.0, 0.0, 0.009, 0.009, 0.0]})
    pp = sc.with_changes({"controller.scheme": "pp", "controller.velocity_gain_n_s_per_m": 0.0,
                          "controller.master_damping_n_s_per_m": 0.0,
                          "controller.slave_damping_n_s_per_m": 0.0})
    wave = teleop_scenario(sc, "wave", {})
    runs, failures = _run_batch([pp, wave])
    assert 0 in failures and 1 not in failures, failures
    assert failures[0][1] > 2.0                       # after the contact, as the hand lets go
    assert np.isfinite(runs[1]["x_s"]).all()
    assert np.abs(runs[1]["x_s"]).max() < 0.015 and runs[1]["f_env"].max() > 1.0


def test_wave_decays_where_the_presets_damped_pp_grows_at_its_exact_loop_rate():
    """The same press through 100 ms each way with pp at the presets' gains (K_d = 20 N s/m, 5 N s/m
    local damping each side): its free-motion margin is 100 ms of round trip (the exact discrete
    loop), so after the hand lets go its oscillation grows, slowly, at ``ln(rho) / T`` (0.23 /s, rho
    the closed loop's spectral radius at the delay). Measured as the peak-to-peak of x_s over 2 s
    windows from 4-6 s to 14-16 s, within 10 % (a window's peak-to-peak follows the envelope to
    within the growth over half a period of the 27 rad/s mode, 3 %, 1 % of the rate over 10 s; the
    rest for the decaying modes' remainder at 4 s); wave,
    same run, decays. Only on linear devices: the presets' stiction holds both devices still
    (peak-to-peak 0 after the press, measured), so with them the pp run shows nothing."""
    from bilateral.analysis.teleop_loop import teleop_margin

    linear = {"max_force_n": 1e6, "coulomb_n": 0.0, "static_n": 0.0, "stick_velocity_m_s": 1e-12}
    delay = {"constant_s": 0.1, "variable": "none", "variable_s": 0.0}
    sc = _scenario(master=linear, slave=linear, control_channel=delay, measurement_channel=delay,
                   sim={"runaway_position_m": 0.05, "duration_s": 16.0},
                   operator={"waypoint_times_s": [0.0, 0.3, 1.3, 2.0, 2.6],
                             "waypoint_positions_m": [0.0, 0.0, 0.009, 0.009, 0.0]})
    pp, wave = teleop_scenario(sc, "pp", {}), teleop_scenario(sc, "wave", {})
    margin = teleop_margin(pp, contact=False)
    assert margin["margin_s"] < 0.2 and not margin["stable_at_delay"]
    rate = math.log(margin["spectral_radius_at_delay"]) / sc.sim.period_s
    runs, failures = _run_batch([pp, wave])
    assert not failures
    per_s = round(1.0 / sc.sim.period_s)
    ptp = [[np.ptp(np.ravel(r["x_s"])[k * per_s:(k + 2) * per_s]) for k in (4, 14)] for r in runs]
    measured = math.log(ptp[0][1] / ptp[0][0]) / 10.0
    assert abs(measured / rate - 1.0) < 0.1, (measured, rate)
    assert ptp[1][1] < 1e-3 * ptp[1][0]


def test_tdpa_observer_stays_above_tolerance_with_its_controller_and_goes_negative_without():
    """tdpa on the force-reflecting base (pf) against the wall through 50 ms each way, one batch:
    controller on and off. With it on W[k] = 0 wherever it acts (rounding only: the tolerance is
    64 eps of the largest energy per sample); off, the same observers see the active energy."""
    delay = {"constant_s": 0.05, "variable": "none", "variable_s": 0.0}
    sc = _scenario(controller={"scheme": "tdpa", "tdpa_base": "pf"}, control_channel=delay,
                   measurement_channel=delay)
    traj = bl.simulate([sc, sc.with_changes({"controller.tdpa_controller": False})])
    n = traj["t"].size
    for b, on in enumerate((True, False)):
        po = np.minimum(traj["po_master_j"][b], traj["po_slave_j"][b])
        if on:
            scale = 1.0 + np.abs(traj["po_master_j"][b]).max() + 1.0
            assert po.min() >= -64 * np.finfo(float).eps * n * scale
            assert traj["pc_damping_m"][b].max() > 0.0 or traj["pc_damping_s"][b].max() > 0.0
        else:
            assert po.min() < -0.01


def _received(ein_sent, age, period):
    """The other side's ``E_in`` as held at each sample: the payload of the packet whose age is
    recorded (``age = (k - seq) T``), 0 before the first one arrives (``age`` NaN)."""
    k = np.arange(age.size)
    seq = k - np.rint(np.nan_to_num(age) / period).astype(np.int64)
    return np.where(np.isnan(age), 0.0, ein_sent[np.clip(seq, 0, age.size - 1)])


def test_tdpa_energy_bookkeeping_rebuilt_from_the_record_port_by_port():
    """Each side's passivity observer and controller, rebuilt from the record alone.

    tdpa on pf against the wall through asymmetric delays (20 ms forward, 45 ms back, so the
    two sides' packets differ in age and the two velocities differ). From the recorded
    command ``f`` (after the controller) and velocity ``v`` of *its own* device each side's
    energies are ``E_in = sum T max(0, -f v)``, ``E_out = sum T max(0, f v)``; the master sends
    its ``E_in`` after its step of sample ``k``, the slave its ``E_in`` of sample ``k - 1`` (its
    packet leaves before its step). So, per sample::

        W_m[k] = E_in,s(packet held at the master) - E_out,m[k]
        W_s[k] = E_in,m(packet held at the slave)  - E_out,s[k]

    and each controller, where it acts (``alpha > 0``), removes through its series damper
    exactly the deficit its own observer saw before it acted: ``T alpha v^2 = -W_free`` with
    ``W_free = E_in,remote - (E_out[k-1] + T max(0, f_pre v))``, ``f_pre = f + alpha v``; it
    acts wherever that deficit is positive while ``f_pre v > 0``, and nowhere else.

    Tolerance: the kernel and the rebuild sum the same float terms in the same order, so they
    agree to the rounding of a running sum: ``n`` samples of one rounding each, ``4 n eps`` of
    the largest energy (a port or a delay taken from the wrong side shifts ``W`` by mJ).
    """
    delay = {"variable": "none", "variable_s": 0.0}
    sc = _scenario(controller={"scheme": "tdpa", "tdpa_base": "pf"},
                   control_channel={**delay, "constant_s": 0.02},
                   measurement_channel={**delay, "constant_s": 0.045})
    traj = bl.simulate(sc)
    period = sc.sim.period_s

    def row(name):
        return np.ravel(traj[name])

    sides = {}
    for side, f, v in (("m", row("f_m_cmd"), row("v_m_hat")), ("s", row("f_s_cmd"), row("v_s_hat"))):
        p = f * v
        sides[side] = {"f": f, "v": v, "e_in": np.cumsum(period * np.maximum(-p, 0.0)),
                       "e_out": np.cumsum(period * np.maximum(p, 0.0))}
    n = sides["m"]["f"].size
    slave_sent = np.concatenate([[0.0], sides["s"]["e_in"][:-1]])
    sides["m"].update(rx=_received(slave_sent, row("age_meas"), period),
                      w=row("po_master_j"), alpha=row("pc_damping_m"))
    sides["s"].update(rx=_received(sides["m"]["e_in"], row("age_ctrl"), period),
                      w=row("po_slave_j"), alpha=row("pc_damping_s"))
    scale = max(float(np.abs(d[key]).max()) for d in sides.values() for key in ("e_in", "e_out", "rx"))
    tol = 4 * n * np.finfo(float).eps * scale
    for side, d in sides.items():                                                 # the observers
        assert np.abs(d["w"] - (d["rx"] - d["e_out"])).max() <= tol, side
    for side, d in sides.items():                                                 # the controllers
        f, v, alpha = d["f"], d["v"], d["alpha"]
        acts = alpha > 0.0
        assert acts.sum() > 20, side                    # both controllers act in this run
        f_pre = f + alpha * v
        e_out_prev = np.concatenate([[0.0], d["e_out"][:-1]])
        w_free = d["rx"] - (e_out_prev + period * np.maximum(f_pre * v, 0.0))
        removed = period * alpha * v * v
        assert np.abs(removed[acts] + w_free[acts]).max() <= tol, side
        assert np.abs(d["w"][acts]).max() <= tol, side
        assert not np.any(~acts & (w_free < -tol) & (f_pre * v > 0.0)), side    # and only there
        assert np.all(alpha[~acts] == 0.0), side


def test_every_scheme_runs_delay_free_and_compare_batches_them():
    # the field's schemes (the predictors' master feels a model, MMT's empty before its first
    # contact, so the 5 mm bound is not theirs: tests/test_predictors.py)
    field = [s for s in SCHEMES if s not in PREDICTORS]
    scenarios = [teleop_scenario(_scenario(), s, {}) for s in field]
    traj = bl.simulate(scenarios)    # one batch, the scheme a per-element value
    assert np.isfinite(traj["x_s"]).all()
    err = np.abs(traj["x_s"] - traj["x_m"])
    assert err.max() < 0.005


def test_scheme_fields_and_names_are_checked():
    with pytest.raises(ConfigError, match="controller.wave_impedance_n_s_per_m"):
        check_scheme_fields(TeleopParams(scheme="pp", wave_impedance_n_s_per_m=30.0))
    for field, owners in APPLIES.items():
        assert owners and owners <= set(SCHEMES), field
    with pytest.raises(ConfigError, match="--schemes"):
        parse_schemes("pp,lqr")


def test_the_registry_is_the_one_list_of_schemes():
    """Every field is common or opted into by a record; the codes follow the registry order."""
    import dataclasses

    from bilateral.analysis.teleop_loop import scheme_gains_text
    from bilateral.controllers.teleop import params as tp

    names = [f.name for f in dataclasses.fields(TeleopParams)]
    assert SCHEMES == tuple(r.name for r in RECORDS) == TeleopParams.__dataclass_fields__[
        "scheme"].metadata["choices"]
    assert [SCHEME_CODE[s] for s in SCHEMES] == list(range(len(SCHEMES)))
    assert [SCHEMES.index(m.SCHEME.name) for m in (tp.pp, tp.pf, tp.fourch, tp.wave, tp.tdpa)] == [
        0, 1, 2, 3, 4]
    assert [r.name for r in RECORDS if r.passivity] == ["tdpa"]
    assert set(COMMON_FIELDS) <= set(names)
    for r in RECORDS:
        assert set(r.fields) <= set(names) and not set(r.fields) & set(COMMON_FIELDS), r.name
        text = scheme_gains_text(TeleopParams(scheme=r.name))
        assert [part.split(" = ")[0] for part in text.split(", ")] == [lbl for _, lbl in r.gain_labels]
    unowned = [n for n in names if not APPLIES[n]]
    assert not unowned, f"fields no scheme opts into: {unowned}"
    assert [r.name for r in RECORDS if not r.linear] == ["tdpa"]
    assert "K_f = 0.7" in scheme_gains_text(TeleopParams(scheme="pf", force_reflection_gain=0.7))
    with pytest.raises(ValueError, match="nonlinear"):
        from bilateral.analysis.teleop_loop import teleop_margin

        teleop_margin(bl.load_scenario("teleop-tdpa"), contact=False)
    assert scheme_record("4ch").owns("fourch_c5") and not scheme_record("pp").owns("fourch_c5")


# the schemes with a preset teleop-<scheme> (the predictors run from compare-predictors)
@pytest.mark.parametrize("scheme", [s for s in SCHEMES if s not in PREDICTORS])
def test_show_of_a_scheme_prints_only_its_fields_and_loads_back(scheme, capsys):
    owned = {f for f in APPLIES if scheme in APPLIES[f]}
    assert main(["show", f"teleop-{scheme}"]) == 0
    text = capsys.readouterr().out
    section = text.split("[controller]\n")[1].split("\n\n")[0]
    assert {ln.split(" = ")[0] for ln in section.splitlines()} == owned
    sc = bl.Scenario.from_toml(text)
    assert sc == bl.load_scenario(f"teleop-{scheme}")
    # a field of its own away from its default is written, and read back
    field = next(f for f in scheme_record(scheme).fields if isinstance(getattr(sc.controller, f), float))
    changed = sc.with_changes({f"controller.{field}": getattr(sc.controller, field) + 0.5})
    assert bl.Scenario.from_toml(changed.to_toml()) == changed
    assert for_scheme(changed.controller, scheme) == changed.controller


@pytest.mark.parametrize("argv", [
    ["show", "teleop-pp", "--set", "controller.scheme=lqr"],
    ["show", "teleop-pp", "--set", "controller.wave_impedance_n_s_per_m=30"],
    ["compare", "compare-wall", "--schemes", "pp,lqr"],
    ["compare", "compare-wall", "--schemes", "pp,pf", "--set", "controller.fourch_c5=1"],
])
def test_bad_scheme_or_foreign_parameter_is_one_line_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "allowed" in err, err


def test_stability_of_the_built_loop_wave_delay_independent_pf_margin_exact():
    """From the compiled kernels' Jacobians: wave (defaults) is stable for every constant delay,
    free and in contact; pf against the wall has a finite margin N*, and the closed loop built
    with delay lines is stable one sample of round trip below it and unstable one above."""
    from bilateral.analysis.teleop_loop import closed_loop_matrix, loop_model, teleop_margin

    wave = bl.load_scenario("teleop-wave")
    for contact in (False, True):
        r = teleop_margin(wave, contact)
        assert r["delay_independent"] and r["sup_loop_eigenvalue"] < 1.0
    pf = bl.load_scenario("teleop-pf")
    r = teleop_margin(pf, True)
    assert not r["delay_independent"] and not r["stable_at_delay"]
    n_star = r["margin_samples"]
    model = loop_model(pf, True)
    below, above = int(math.floor(n_star)), int(math.ceil(n_star)) + 1

    def radius(n):
        return float(np.abs(np.linalg.eigvals(closed_loop_matrix(model, n - n // 2, n // 2))).max())

    assert radius(below) < 1.0 < radius(above)


def test_teleop_verdict_is_at_the_round_trip_with_asymmetric_delays():
    """Every loop of a teleop scheme goes master -> slave -> master, through both channels, so
    its verdict depends on the round trip ``n_f + n_b`` only. pf against the wall has a margin
    ``N*`` of about 22 samples: at (forward, back) = (4, 20) samples neither one-way delay
    reaches it but the round trip does (unstable), at (16, 4) the round trip does not (stable).
    The verdict at the scenario's delays must say so, at ``delay_s = (n_f + n_b) T``."""
    from bilateral.analysis.teleop_loop import teleop_margin

    pf = bl.load_scenario("teleop-pf")
    period = pf.sim.period_s
    n_star = teleop_margin(pf, True)["margin_samples"]
    assert 20.5 < n_star < 23.5
    for n_f, n_b in ((4, 20), (16, 4)):
        sc = pf.with_changes({f"{ch}.{key}": value for ch, n in (("control_channel", n_f),
                                                                 ("measurement_channel", n_b))
                              for key, value in (("constant_s", n * period), ("variable", "none"),
                                                 ("variable_s", 0.0))})
        r = teleop_margin(sc, True)
        assert max(n_f, n_b) < n_star
        assert r["round_trip_s"] == pytest.approx((n_f + n_b) * period)
        assert r["stable_at_delay"] is bool(n_f + n_b < n_star), (n_f, n_b)


def test_stability_command_for_teleop(capsys):
    assert main(["stability", "teleop-tdpa"]) == 0
    assert "nonlinear" in capsys.readouterr().out


def test_compare_json_and_out(tmp_path, capsys):
    """The table as JSON ({scheme: {metric: value}}) and the --out folder: a trajectory folder
    per scheme (as `bilateral run`) and the overlay figures."""
    import json

    argv = ["compare", "compare-wall", "--schemes", "wave,dob-network", "--set", "sim.duration_s=1.5",
            "--set", "controller.wave_impedance_n_s_per_m=30", "--out", str(tmp_path), "--json"]
    assert main(argv) == 0
    got = json.loads(capsys.readouterr().out)
    assert list(got) == ["wave", "dob-network"]
    assert got["wave"]["stable"] == "bounded" and got["wave"]["wall_stiffness_n_per_m"] == 10000.0
    assert got["dob-network"]["po_min_master_j"] is None          # the network world has none
    for scheme in got:
        assert (tmp_path / scheme / "trajectory.npz").is_file()
        assert (tmp_path / scheme / "scenario.toml").is_file()
        assert json.loads((tmp_path / scheme / "metrics.json").read_text())["scheme"] == scheme
    assert 'wave_impedance_n_s_per_m = 30.0' in (tmp_path / "wave" / "scenario.toml").read_text()
    for fig in ("compare_positions.png", "compare_forces.png", "compare_perceived_force.png"):
        assert (tmp_path / fig).stat().st_size > 10_000


def test_teleop_verdict_delay_ignores_the_variable_part_of_a_channel_without_one():
    # variable = "none" means no variable part, whatever variable_s says: the worst-case
    # delay the verdict checks is constant_s alone (it once added variable_s anyway)
    from bilateral.analysis.teleop_loop import teleop_margin

    base = bl.load_scenario("teleop-pp")
    changes = {f"{ch}.{k}": v for ch in ("control_channel", "measurement_channel")
               for k, v in (("constant_s", 0.01), ("variable", "none"))}
    with_s = teleop_margin(base.with_changes({**changes, "control_channel.variable_s": 0.05,
                                              "measurement_channel.variable_s": 0.05}), contact=False,
                           n_grid=201)
    without = teleop_margin(base.with_changes({**changes, "control_channel.variable_s": 0.0,
                                               "measurement_channel.variable_s": 0.0}), contact=False,
                            n_grid=201)
    period = base.sim.period_s
    assert with_s["round_trip_s"] == without["round_trip_s"] == pytest.approx(0.02, abs=period / 2)


def test_the_compiled_selection_is_each_records_law():
    """``select_law`` of the records gives, for each scheme code, that record's own laws (to the
    bit), on both sides; the passivity flag follows the records."""
    from bilateral.controllers.teleop.predictors import STATE as PREDICTOR_ROWS
    from bilateral.controllers.teleop.scheme import N_PARAMS, SCHEME_STATE_ROWS, select_law, select_passivity

    rng = np.random.default_rng(3)
    p = rng.uniform(0.1, 2.0, (N_PARAMS + 2, 1))
    c = 2  # the band need not start at row 0
    args = tuple(float(a) for a in rng.normal(size=9))  # x, v, f_own, x_rx, .., w_rx, friction_rx
    on = select_passivity(RECORDS)
    for side in ("master", "slave"):
        chosen = select_law(RECORDS, side)
        # the master's laws read (and cdob's, mmt's keep) the predictors' rows from st
        st = 1
        for code, record in enumerate(RECORDS):
            s_before = rng.normal(size=(max(SCHEME_STATE_ROWS, PREDICTOR_ROWS.size) + 1, 1))
            s_sel, s_own = s_before.copy(), s_before.copy()
            got = chosen(float(code), p, c, s_sel, 0, st, *args)
            assert got == getattr(record, side)(p, c, s_own, 0, st, *args), (side, record.name)
            # every law runs under every code (selects, not branches): the wave law keeps its
            # state rows whichever scheme the element runs, as does the cdob master (MMT's wall
            # model is updated before the laws, in predictor_step: its law only reads it)
            expected = s_before.copy()
            if side == "slave":
                BY_NAME["wave"].slave(p, c, expected, 0, st, *args)
            else:
                BY_NAME["cdob"].master(p, c, expected, 0, st, *args)
            assert np.array_equal(s_sel, expected), (side, record.name)
            assert on(float(code)) == record.passivity
