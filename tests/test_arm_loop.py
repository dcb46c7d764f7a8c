"""The arm world linearised at q0 (:mod:`bilateral.analysis.arm_loop`) against its own simulation.

* At rest the linearisation point is a fixed point of the compiled sample (every state an
  equilibrium of Table 2.1 with the intent held): the residual is rounding only.
* The exact discrete margin ``K_f*`` (the force gain where the one-sample map's spectral
  radius reaches 1) splits the simulated runs of the same linear scenario: at
  ``0.8 K_f*`` an excitation dies out, at ``1.02 K_f*`` it grows as the unstable
  eigenvalue predicts, ``|x_N| / |x_0| ~ rho^N`` (the bound checked is the square root of
  the predicted factor, far from what rounding or the excitation's start can give).
* ``bilateral stability NAME --at q0`` prints it; a bad ``--at`` is one line, exit 2.

Single-run path only (the perturbations are single runs), so this shares the arm world's
single-run compile with tests/test_arm_world.py.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import bilateral
from bilateral.analysis import arm_loop
from bilateral.cli import main
from bilateral.errors import SimulationUnstable

Q0 = (0.5, 1.2)  # the preset's slave start: elbow bent, far from the singular pose


@pytest.fixture(scope="module")
def scenario():
    return bilateral.load_scenario("arm-free-contact")


@pytest.fixture(scope="module")
def margin(scenario):
    return arm_loop.arm_margin(scenario, Q0, bisections=16)


def test_rest_is_a_fixed_point(scenario):
    jac = arm_loop.sample_jacobian(scenario, Q0)
    assert jac["fixed_point_residual"] <= 1e-12
    assert jac["a"].shape[0] == len(jac["rows"]) > 0


def _excited_run(scenario, force_gain: float, duration_s: float):
    """The linear scenario at ``Q0`` with the hand's intent stepped by 0.1 mm in x over 20 ms."""
    sc = arm_loop.linear_arm_scenario(scenario, Q0).with_changes({
        "controller.force_gain": force_gain, "sim.duration_s": duration_s,
        "operator.waypoint_times_s": [0.0, 0.02], "operator.waypoint_dx_m": [0.0, 1e-4],
        "operator.waypoint_dy_m": [0.0, 0.0],
        # no drive limit: a clipped current would cap the growth the linear loop predicts
        "master.max_currents_a": [1000.0, 1000.0], "slave.max_currents_a": [1000.0, 1000.0]})
    return bilateral.simulate(sc)


def _ripple(traj, t0: float, t1: float) -> float:
    """RMS of the sample-to-sample change of the slave's joint velocities in [t0, t1): the
    fast motion of the force loop, without the slow settling of the step itself."""
    t = traj.t
    inside = (t >= t0) & (t < t1)
    d = np.concatenate([np.diff(traj[f"qd_s{j}"][0][inside]) for j in range(2)])
    return float(np.sqrt(np.mean(d * d)))


def test_margin_is_finite_and_above_the_preset_gain(scenario, margin):
    assert margin["stable"]
    assert math.isfinite(margin["force_gain_margin"])
    assert margin["force_gain_margin"] > scenario.controller.force_gain


def test_below_the_margin_an_excitation_dies_out(scenario, margin):
    traj = _excited_run(scenario, 0.8 * margin["force_gain_margin"], 0.6)
    assert np.all(np.isfinite(traj["qd_s0"]))
    assert _ripple(traj, 0.4, 0.6) < _ripple(traj, 0.02, 0.22)


def test_above_the_margin_an_excitation_grows_as_predicted(scenario, margin):
    # 2 % above K_f*: rho ~ 1.03 (an eigenvalue through z = -1, a 500 Hz flip), so 200
    # samples grow ~500x, and the run is still far from its runaway limits by 0.42 s. The
    # windows start at 0.2 s: before, the step's own transient (which decays) dominates the
    # ripple and hides the mode's growth (measured: the ripple grows ~160x from 0.2 to 0.4 s)
    gain = 1.02 * margin["force_gain_margin"]
    rho = arm_loop.sample_jacobian(scenario.with_changes({"controller.force_gain": gain}),
                                   Q0)["spectral_radius"]
    assert rho > 1.0
    window = 200  # samples between the two ripple windows' starts
    predicted = rho ** window
    try:
        traj = _excited_run(scenario, gain, 0.45)
    except SimulationUnstable as err:  # the windows lie before any runaway: read them all the same
        traj = err.trajectory
    early = _ripple(traj, 0.2, 0.22)
    late = _ripple(traj, 0.2 + window * 1e-3, 0.22 + window * 1e-3)
    assert np.isfinite(late)
    assert late / early > math.sqrt(predicted) > 1.0


def test_cli_stability_at_q0(capsys, margin):
    assert main(["stability", "arm-free-contact", "--at", "0.5,1.2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["world"] == "arm" and out["at_rad"] == [0.5, 1.2]
    # the CLI bisects 40 times, the fixture 16, in the same bracket (K*/2 .. K* wide at most,
    # the doubling's): they agree to 2^-16 of K*, asked to 2^-12
    assert out["force_gain_margin"] == pytest.approx(margin["force_gain_margin"], rel=2.0 ** -12)


@pytest.mark.parametrize("argv,key", [
    (["stability", "arm-free-contact", "--at", "0.5,1.2,0.3"], "--at"),
    (["stability", "arm-free-contact", "--at", "half,1"], "--at"),
    (["stability", "delay-step", "--at", "0.5,1.2"], "--at"),
    (["stability", "arm-free-contact", "--at", "2.9,1.0"], "--at"),  # beyond the joint limit
])
def test_cli_bad_at_is_one_line(capsys, argv, key):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0]


def test_margin_map_is_the_margin_at_each_configuration(scenario):
    q1, q2 = np.array([0.5]), np.array([1.2, 2.9])  # 2.9 rad: beyond the elbow's limit
    grid = arm_loop.arm_margin_map(scenario, q1, q2, bisections=8)
    assert grid.shape == (2, 1)
    assert grid[0, 0] == arm_loop.arm_margin(scenario, [0.5, 1.2], 8)["force_gain_margin"]
    assert np.isnan(grid[1, 0])
