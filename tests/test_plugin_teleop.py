"""Plug-in environment laws and operator models in the ``teleop`` world, from outside the tree.

The package is ``examples/plugin/mylab`` copied into a temporary folder (the fixture of
``test_plugin_kinds.py``). ``walls:spring_damper`` is the built-in linear wall written again
and ``hands:grip`` the built-in spring-damper hand (plants/environment.py, plants/operator.py):
the same arithmetic in the same order, inlined into the same compiled sample (a variant of the
teleop world with their bands, plugins/teleop_world.py), so a run, a batch, a comparison and
the exact stability margins must be the built-in's *bit for bit*: no tolerance to choose. One
variant is compiled for the file, on the single-run path every check here uses (a batch of
fewer than ``MIN_REAL_LANES`` elements runs one lane at a time, sim/loop.py: chunk_plan).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_plugin_kinds import HAND, WALL, assert_same_signals, package, plugged_pair  # noqa: F401  (the package fixture)

import bilateral as bl
from bilateral.cli import main
from bilateral.plugins import teleop_world

# teleop-pp's hand and 10 kN/m wall, the wall moved to 1 mm so that the slave presses it
# within the 1 s run (the hand's intent reaches 3 mm at 0.63 s): both plugged blocks act
CHANGES = {"sim.duration_s": 1.0, "environment.position_m": 0.001}
# the plug-ins' own sections carry the preset's values (the wall's differ from its default)
PLUGS = {"environment.model": WALL, "spring_damper.stiffness_n_per_m": 10000.0,
         "spring_damper.damping_n_s_per_m": 20.0, "operator.model": HAND}


@pytest.fixture(scope="module")
def pair(package):  # noqa: F811
    return plugged_pair("teleop-pp", CHANGES, PLUGS)



def test_a_plugged_wall_and_hand_run_as_the_builtins_bit_for_bit(pair):
    base, plug, a, b = pair
    assert (plug.environment.model, plug.operator.model) == (WALL, HAND)
    assert_same_signals(a, b)
    # both blocks acted: the wall pushed back, the hand moved the master
    assert np.abs(a["f_env"]).max() > 0.5 and np.abs(a["f_op"]).max() > 0.5
    module = teleop_world.world_for([plug])
    # a selection band (2 rows) and each plug-in's 2 fields; the state layout is the world's
    assert module.N_P == teleop_world.base.N_P + 2 + 2 + 2
    assert module.N_S == teleop_world.base.N_S
    assert teleop_world.world_for([base]) is teleop_world.base


@pytest.mark.parametrize("key, builtin, value", [
    ("spring_damper.stiffness_n_per_m", "environment.stiffness_n_per_m", 4000.0),
    ("grip.stiffness_n_per_m", "operator.hand_stiffness_n_per_m", 900.0)])
def test_each_plugins_own_parameter_changes_the_run_as_the_builtins_does(pair, key, builtin, value):
    base, plug, a, _ = pair
    mine = bl.simulate(plug.with_changes({key: value}))
    theirs = bl.simulate(base.with_changes({builtin: value}))
    np.testing.assert_array_equal(mine["x_s"], theirs["x_s"])
    assert np.abs(mine["x_s"] - a["x_s"]).max() > 1e-6


def test_a_batch_of_plugged_and_builtin_elements_is_each_its_own_run(pair):
    base, plug, a, b = pair
    # a built-in hunt-crossley element too: the variant's contact body selects per element
    hc = base.with_changes({"environment.model": "hunt-crossley"})
    traj = bl.simulate([plug, base, hc])
    alone = bl.simulate(hc)
    for j, single in ((0, b), (1, a), (2, alone)):
        for name in ("x_s", "f_env", "f_op", "f_m_cmd"):
            np.testing.assert_array_equal(traj[name][j], single[name][0], err_msg=name)


def test_compare_runs_the_plugins_in_every_scheme_bit_for_bit(pair):
    from bilateral.compare import network_scenario, run_compare

    changes = {"sim.duration_s": 1.0, "environment.position_m": 0.001}
    schemes = ["pp", "4ch"]
    sc, traj, metrics = run_compare("compare-wall", schemes, {**changes, **PLUGS})
    _, traj0, metrics0 = run_compare("compare-wall", schemes, changes)
    for s in schemes:
        assert (sc[s].environment.model, sc[s].operator.model) == (WALL, HAND)
        assert sc[s].sections["spring_damper"].stiffness_n_per_m == 10000.0
        assert_same_signals(traj[s], traj0[s])
        # every metric the built-in's but the wall's stiffness, which a plug-in law does not
        # declare (NaN, as for the built-in non-linear models: analysis/teleop_metrics.py)
        assert math.isnan(metrics[s].pop("wall_stiffness_n_per_m"))
        assert metrics0[s].pop("wall_stiffness_n_per_m") == 10000.0
        assert metrics[s].keys() == metrics0[s].keys()
        for k, v in metrics[s].items():
            assert v == metrics0[s][k] or (v != v and metrics0[s][k] != metrics0[s][k]), (s, k)
    assert np.abs(traj["pp"]["f_env"]).max() > 0.5
    # dob-network maps the wall and the hand, and their own sections, to the network world (which
    # runs them: test_plugin_kinds.py; not run here, to spare this file a second variant's compile)
    thesis = network_scenario(sc["pp"], {})
    assert (thesis.world, thesis.environment.model, thesis.operator.model) == ("network", WALL, HAND)
    assert thesis.sections["spring_damper"] == sc["pp"].sections["spring_damper"]


@pytest.mark.parametrize("contact", [False, True])
def test_the_exact_margins_are_the_builtins(pair, contact):
    from bilateral.analysis.teleop_loop import loop_model, teleop_margin

    # teleop-pp's own 10 kN/m wall: a finite margin (129 ms) in free motion, delay-independent
    # in contact (docs/schemes.md); the plugged loop's Jacobians are the built-in's exactly, so
    # every figure is (a coarser frequency grid than the CLI's: the equality does not depend on it)
    base = bl.load_scenario("teleop-pp")
    plug = base.with_changes(PLUGS)
    for m, b in zip(loop_model(plug, contact), loop_model(base, contact), strict=True):
        np.testing.assert_array_equal(m, b)
    mine, theirs = teleop_margin(plug, contact, n_grid=401), teleop_margin(base, contact, n_grid=401)
    assert mine == theirs
    assert theirs["delay_independent"] if contact else math.isfinite(theirs["margin_s"])


def test_transparency_takes_a_plugged_hand_out_and_the_measurement_refuses_a_plugged_wall(pair, capsys):
    from bilateral.analysis.transparency import transparency_report

    # the two-port puts its operator port in the hand's place: the hand's model cannot matter
    free = bl.load_scenario("teleop-pp").with_changes({"environment.enabled": False})
    grip = free.with_changes({"operator.model": HAND, "grip.stiffness_n_per_m": 123.0})
    np.testing.assert_array_equal(transparency_report(grip)["h"], transparency_report(free)["h"])
    # the model takes a plugged wall's local slope (tests/test_plugin_analysis.py); the identified
    # matrix presses the nonlinear wall, whose one stiffness a plug-in law does not declare
    assert main(["transparency", "teleop-pp", "--measure", "--set", f"environment.model={WALL}",
                 "--out", "unused"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "needs a linear wall" in err, err


def test_a_sweep_over_a_plugins_parameter(pair, tmp_path):
    _, plug, _, _ = pair
    path = tmp_path / "plug.toml"
    path.write_text(plug.to_toml())
    assert bl.Scenario.from_toml(plug.to_toml()) == plug
    assert main(["sweep", str(path), "--values", "grip.stiffness_n_per_m=300,600",
                 "--metrics", "tracking_error_rms_m", "--out", str(tmp_path / "out"), "--yes",
                 "--no-figures"]) == 0
    xr = pytest.importorskip("xarray")
    ds = xr.open_zarr(tmp_path / "out" / "sweep.zarr", consolidated=False)
    err = np.asarray(ds["tracking_error_rms_m"]).ravel()
    for j, k in enumerate((300.0, 600.0)):
        run = bl.simulate(plug.with_changes({"grip.stiffness_n_per_m": k}))
        assert err[j] == float(np.asarray(bl.metrics(run)["tracking_error_rms_m"]).ravel()[0])


def test_a_non_finite_wall_or_hand_force_in_a_run_names_the_plugins_law(pair):
    from bilateral.errors import SimulationUnstable

    _, plug, _, _ = pair
    refused = teleop_world._refused(SimulationUnstable("x_s", 0.25, 0, float("nan"), 1e6), [plug])
    assert str(refused).startswith(f"plug-in {WALL} (mylab.walls.spring_damper_force): non-finite x_s")
    refused = teleop_world._refused(SimulationUnstable("v_m", 0.25, 0, float("inf"), 1e6), [plug])
    assert str(refused).startswith(f"plug-in {HAND} (mylab.hands.grip_force): non-finite v_m")
    # a finite runaway is the loop's instability, not the law's fault
    assert teleop_world._refused(SimulationUnstable("x_s", 0.25, 0, 9.0, 1.0), [plug]) is None
