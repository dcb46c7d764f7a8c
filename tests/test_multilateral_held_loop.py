"""The held object in the loop analysis: the grasp linearised, against the world's own samples.

``analysis/multilateral_held.py`` makes the two slaves and the object one block of the
world's kernels and takes its Jacobian about the grasp's operating point (both contacts
pressed). Derived, not tuned:

* the operating point is the derived grasp: ``F_1 = F_2 = (K/K_n) F_ref`` (at rest the RFOB
  reads ``K_n i`` where the true force is ``K i``), squeezes ``F/K_o``, the object and the
  master at 0; the world's sample leaves it in place to rounding;
* the linearised loop against the compiled world (its linear part) started off that point:
  while both contacts press the sample is affine, so the world's deviation equals
  ``A^k dx`` to rounding;
* the exact margin ``N*`` against the world on both sides: with every link ``floor(N*)``
  samples the deviation decays, with ``floor(N*) + 1`` it grows (contacts pressed throughout),
  each at the loop's spectral radius;
* the mode that goes unstable is named; the grasp mode takes no part in it (the slaves are
  alike, so the squeeze decouples from the master's modes by symmetry);
* in the limit where it holds (plant equal to its nominal model, estimators and sampling
  fast) the grasp mode's eigenvalues are the roots of ``s^2 + (K_f D_o/M_n) s + K_f K_o/M_n``
  within the first-order shift of the loop's lags, and the grasp mode feels the contact's
  spring and damper, ``Z = s M_n/K_f + D_o + K_o/s``, within the same shift;
* the command line prints them (exit 0) and refuses an open contact in one line (exit 2).

Compile cost: the held shape's single-run path (shared with tests/test_multilateral_grasp.py
through numba's cache), runs of at most 3 s of 1 kHz samples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import bilateral
from bilateral.analysis.loop_margin import spectral_radius_at
from bilateral.analysis.multilateral_held import grasp_operating_point, held_parts
from bilateral.analysis.multilateral_held_report import held_transparency
from bilateral.analysis.multilateral_loop import multilateral_margin
from bilateral.analysis.multilateral_parts import linear_scenario
from bilateral.analysis.two_port import state_space
from bilateral.cli import main
from bilateral.controllers.multilateral import mode_matrix
from bilateral.sim.loop import run_loop
from bilateral.worlds.multilateral import loop, shape_of

EPS = np.finfo(float).eps
STATES = ("x_m1", "v_m1", "x_s1", "v_s1", "x_s2", "v_s2", "x_o", "v_o")


@pytest.fixture(scope="module")
def preset():
    return bilateral.load_scenario("multilateral-1m2s-grasp")


@pytest.fixture(scope="module")
def point(preset):
    return grasp_operating_point(preset)


@pytest.fixture(scope="module")
def margin(preset):
    return multilateral_margin(preset)


def _world_from(sc, state: np.ndarray, delay_samples: int, duration_s: float):
    """The compiled world (linear part, hands holding) started at the full state column ``state``,
    every link ``delay_samples`` long; each device's view of the others is their state's."""
    lin = linear_scenario(sc, loaded=True).with_changes({
        "channel.constant_s": delay_samples * sc.sim.period_s, "sim.duration_s": duration_s})
    sh = shape_of(lin)
    a = sh.assemble([lin])
    S = a["S"]
    rows = [r for d in sh.devs for r in (d.x, d.v, *range(d.dev_s.start, d.dev_s.stop))]
    rows += [sh.x_o, sh.v_o]
    S[rows, 0] = state[rows]
    for view in sh.view:
        for j, d in enumerate(sh.devs):
            S[view.x + j], S[view.x + sh.n + j], S[view.x + 2 * sh.n + j] = (
                S[d.dev_s.x_prev], S[d.dev_s.v_prev], S[d.dev_s.f_hat])
    inputs = (a["ring"], a["plans"], a["intent_x"], a["intent_v"], a["intent_rows"])
    tr = run_loop(loop(1, 2, True), a["P"], S, inputs, a["t"], [lin])
    return lin, sh, tr


def _perturbation(sh, point) -> np.ndarray:
    # a small push off the grasp: the master 20 um ahead, slave 1 at 1 mm/s, the object 5 um
    # aside (1 % of the 1.9 mm squeeze at most: both contacts stay pressed)
    dx = np.zeros_like(point.state)
    dx[sh.devs[0].x], dx[sh.devs[1].v], dx[sh.x_o] = 2e-5, 1e-3, 5e-6
    return dx


def test_the_operating_point_is_the_derived_grasp(preset, point):
    k_ratio = (preset.sections["slave.1"].force_constant_n_per_a
               / preset.estimators.nominal_force_constant_n_per_a)
    f_g = k_ratio * preset.controller.grasp_force_n
    k_o = preset.sections["object"].stiffness_n_per_m
    np.testing.assert_allclose(point.force_n, (f_g, f_g), rtol=1e-12)
    np.testing.assert_allclose(point.squeeze_m, (f_g / k_o, f_g / k_o), rtol=1e-12)
    sh = shape_of(preset)
    scale = np.abs(point.state).max()
    # the master at its hand's hold (0), the object centred between the slaves
    assert abs(point.state[sh.devs[0].x]) <= 100 * EPS * scale
    assert abs(point.state[sh.x_o]) <= 100 * EPS * scale
    assert point.residual <= 100 * EPS * scale


def test_the_linearised_sample_is_the_world_s_sample_while_pressed(preset, point):
    n = 40
    sh = shape_of(preset)
    dx = _perturbation(sh, point)
    lin, _, tr = _world_from(preset, point.state + dx, 0, n * preset.sim.period_s)
    parts = held_parts(preset, "loaded", 0)
    a = state_space(parts)[0]
    index = [r for blk in parts.blocks for r in blk.state_rows]
    rows = {"x_m1": sh.devs[0].x, "v_m1": sh.devs[0].v, "x_s1": sh.devs[1].x, "v_s1": sh.devs[1].v,
            "x_s2": sh.devs[2].x, "v_s2": sh.devs[2].v, "x_o": sh.x_o, "v_o": sh.v_o}
    pick = [index.index(rows[name]) for name in STATES]
    x = dx[index]
    predicted = []
    for _ in range(n):
        predicted.append(x[pick])
        x = a @ x
    world = np.array([tr[name][0, :n] for name in STATES]).T - point.state[[rows[s] for s in STATES]]
    assert (tr["f_env_s1"][0] > 0).all() and (tr["f_env_s2"][0] < 0).all(), "both contacts press"
    # rounding: the Jacobian's difference quotients err by eps |x*| / h (h its step, a quarter of
    # the squeeze), the world's samples by eps |x*| per operation (1e3 bounds the operations of
    # one sample: 10 sub-steps of three bodies, the estimators, the law); over n samples of a
    # stable loop, n times both, per unit of the deviation
    h = 0.25 * min(point.squeeze_m)
    scale = np.abs(point.state).max()
    tol = n * 1e3 * EPS * scale * (1.0 + 1.0 / h) * np.abs(dx).max()
    np.testing.assert_allclose(world, np.array(predicted), rtol=0, atol=tol)
    assert np.abs(world).max() > 1e3 * tol, "the deviation must be far above the tolerance"


WINDOW = 200


def _envelope_ratio(tr, names, half: int) -> float:
    """max |v| over the last window over max |v| over the window ending at half the run."""
    v = np.sqrt(sum(tr[f"v_{t}"][0] ** 2 for t in names))
    return v[-WINDOW:].max() / v[half - WINDOW:half].max()


def test_the_margin_against_the_world_on_both_sides(preset, point, margin):
    below = math.floor(margin["margin_samples"])
    parts = held_parts(preset, "loaded", 1)
    sh = shape_of(preset)
    dx = _perturbation(sh, point)
    duration = 3.0
    half = int(round(duration / 2 / preset.sim.period_s))
    for n_link, side in ((below, "decays"), (below + 1, "grows")):
        rho = spectral_radius_at(parts, n_link)
        _, _, tr = _world_from(preset, point.state + dx, n_link, duration)
        assert (tr["f_env_s1"][0] > 0).all() and (tr["f_env_s2"][0] < 0).all(), "both contacts press"
        ratio = _envelope_ratio(tr, ("m1", "s1", "s2", "o"), half)
        assert (ratio < 1.0) if side == "decays" else (ratio > 1.0)
        # over half the run the slowest mode's envelope moves by rho^half; each window's maximum
        # (200 samples, more than a period of the 8.3 Hz crossing) lies within rho^200 of it
        lo, hi = sorted((rho ** (half - WINDOW), rho ** (half + WINDOW)))
        assert lo <= ratio <= hi, (side, rho, ratio)


def test_the_unstable_mode_is_named_and_the_grasp_takes_no_part(margin):
    assert margin["stable_without_delay"] and not margin["delay_independent"]
    assert margin["mode"] == 1 and margin["function"] == "position"
    assert margin["mode_label"].startswith("position: the masters' mean")
    assert sum(margin["mode_share"]) == pytest.approx(1.0)
    # the squeeze (0, 1, -1) is orthogonal to every other mode's coupling of two alike slaves
    assert margin["mode_share"][2] <= 1e-9
    assert margin["eigenvalue_abs"] > 1.0


def test_the_grasp_mode_in_its_limit_is_the_derived_equation(preset):
    # the limit of an ideal acceleration control and exact estimates: each plant equal to its
    # nominal model (mass, force constant; viscous friction known), DOB, RFOB and velocity
    # filter at g = 1e5 rad/s, T = 10 us
    g, period = 1e5, 1e-5
    est = preset.estimators
    nominal = (("mass_kg", est.nominal_mass_kg),
               ("force_constant_n_per_a", est.nominal_force_constant_n_per_a),
               ("viscous_n_s_per_m", est.known_viscous_n_s_per_m))
    changes = {f"{dev}.{key}": value for dev in ("master.1", "slave.1", "slave.2") for key, value in nominal}
    changes.update({"estimators.dob_cutoff_rad_s": g, "estimators.rfob_cutoff_rad_s": g,
                    "estimators.velocity_cutoff_rad_s": g, "sim.period_s": period, "sim.duration_s": 0.01})
    sc = preset.with_changes(changes)
    parts = held_parts(sc, "loaded", 0)
    lam, vec = np.linalg.eig(state_space(parts)[0])
    sh = shape_of(sc)
    index = [r for blk in parts.blocks for r in blk.state_rows]
    modes = np.abs(mode_matrix(sc.controller, 1, 2) @ vec[[index.index(d.x) for d in sh.devs]])
    grasp_share = modes[2] / np.maximum(modes.sum(axis=0), 1e-300)
    obj, k_f, m_n = sc.sections["object"], sc.controller.force_gain, est.nominal_mass_kg
    a, b = k_f * obj.damping_n_s_per_m / m_n, k_f * obj.stiffness_n_per_m / m_n
    s_g = np.roots([1.0, a, b])
    # first-order shift of a root of p(s) = s^2 + a s + b by a lag tau of the force loop
    # (p(s) - tau s (a s + b) = 0): ds = tau s (a s + b) / p'(s); the lags: three first-order
    # filters 1/g each, the hold and the sensing's one sample, 2 T
    tau = 3.0 / g + 2.0 * period
    bound = np.abs(tau * s_g * (a * s_g + b) / (2 * s_g + a)).max()
    s_world = np.log(lam[(grasp_share > 0.99) & (np.abs(lam.imag) > 0)].astype(complex)) / period
    assert s_world.size == 2
    for s in s_g:
        assert np.abs(s_world - s).min() <= bound
    # what the grasp mode feels there: Z = s M_n/K_f + D_o + K_o/s (a probe force on each slave),
    # the same lag shifting it by tau w |K_o + j w D_o| at first order
    w = 2 * np.pi * 1.0
    z = held_transparency(sc, np.array([1.0]))["z_mode"][0, 2, 2]
    ideal = 1j * w * m_n / k_f + obj.damping_n_s_per_m + obj.stiffness_n_per_m / (1j * w)
    assert abs(z - ideal) <= tau * w * abs(obj.stiffness_n_per_m + 1j * w * obj.damping_n_s_per_m)


def test_the_command_line_prints_them_and_refuses_an_open_contact(tmp_path, capsys):
    assert main(["stability", "multilateral-1m2s-grasp", "--set", "channel.constant_s=0.03"]) == 0
    out = capsys.readouterr().out
    assert "both contacts pressed at 1.9 N" in out and "UNSTABLE at 30 ms" in out
    assert "mode 1 (position: the masters' mean against the slaves' mean)" in out
    assert main(["transparency", "multilateral-1m2s-grasp", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "2-port of the held object" in out and "object (environment)" in out and "mode 2 grasp" in out
    assert main(["stability", "multilateral-1m2s-grasp", "--set", "controller.grasp_force_n=0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "controller.grasp_force_n" in err and "contact open" in err and "\n" not in err
