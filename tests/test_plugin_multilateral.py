"""Plug-in hands and walls in the ``multilateral`` world, from a package outside the tree.

The package is ``examples/plugin/mylab`` copied into a temporary folder (the fixture of
``test_plugin_kinds.py``). ``walls:spring_damper`` is the built-in linear wall written again
and ``hands:grip`` the built-in spring-damper hand: the same arithmetic in the same order,
inlined into the same compiled sample (a variant of the world with their bands,
plugins/multilateral_world.py), so a run, a batch and the exact margin must be the built-in's
*bit for bit*: no tolerance to choose. A plug-in is named per device, as the built-in hand and
wall are (``operator.1.model``, ``environment.1.model``). One variant is compiled for the file,
of the smallest shape (one master, one slave: the multilateral world compiles slowly, and the
suite compiles the built-in one-master shape anyway, tests/test_multilateral.py), on the
single-run path every run here takes (fewer than ``MIN_REAL_LANES`` elements run one lane at a
time); the per-device selection among two masters is checked on the packed codes of the
variant's two-master shape, which the same physics phase reads per device.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_plugin_kinds import HAND, WALL, assert_same_signals, package, plugged_pair  # noqa: F401  (the package fixture)

import bilateral as bl
from bilateral.cli import main
from bilateral.errors import SimulationUnstable
from bilateral.plugins import multilateral_world

# multilateral-2m1s with its first master alone, for 1 s, the slave's wall moved to 1 mm so that
# the slave presses it within the run (the intent starts at 0.5 s): both plugged blocks act
CHANGES = {"devices.masters": 1, "sim.duration_s": 1.0, "environment.1.position_m": 0.001}
# the master's hand and the slave's wall plugged (their sections carry the preset's values)
PLUGS = {"environment.1.model": WALL, "spring_damper.stiffness_n_per_m": 5000.0,
         "spring_damper.damping_n_s_per_m": 20.0, "operator.1.model": HAND}


@pytest.fixture(scope="module")
def pair(package):  # noqa: F811
    return plugged_pair("multilateral-2m1s", CHANGES, PLUGS)



def test_a_plugged_wall_and_hand_run_as_the_builtins_bit_for_bit(pair):
    base, plug, a, b = pair
    assert plug.sections["environment.1"].model == WALL
    assert plug.sections["operator.1"].model == HAND
    assert_same_signals(a, b)
    # both blocks acted: the wall pushed back, the hand moved its master
    assert np.abs(a["f_env_s1"]).max() > 0.5 and np.abs(a["f_op_m1"]).max() > 0.3
    module = multilateral_world.world_for([plug])
    sh, own = module.shape_of(plug), multilateral_world.base.shape_of(base)
    # a selection band (a row per master) and each plug-in's 2 fields; the state layout is the world's
    assert sh.n_p == own.n_p + 1 + 2 + 2
    assert sh.n_s == own.n_s
    assert multilateral_world.world_for([base]) is multilateral_world.base


@pytest.mark.parametrize("key, builtin, value, signal", [
    ("spring_damper.stiffness_n_per_m", "environment.1.stiffness_n_per_m", 4000.0, "x_s1"),
    ("grip.stiffness_n_per_m", "operator.1.hand_stiffness_n_per_m", 900.0, "x_m1")])
def test_each_plugins_own_parameter_changes_the_run_as_the_builtins_does(pair, key, builtin, value,
                                                                          signal):
    base, plug, a, _ = pair
    mine = bl.simulate(plug.with_changes({key: value}))
    theirs = bl.simulate(base.with_changes({builtin: value}))
    assert_same_signals(mine, theirs)
    assert np.abs(mine[signal] - a[signal]).max() > 1e-6


def test_a_batch_of_plugged_and_builtin_devices_is_each_its_own_run(pair):
    base, plug, a, b = pair
    # the wall plugged alone: the same variant (the batch's plug-ins), another selection
    other = base.with_changes({"environment.1.model": WALL})
    traj = bl.simulate([plug, base, other])
    for j, single in ((0, b), (1, a), (2, a)):
        for name in ("x_m1", "x_s1", "f_env_s1", "f_op_m1", "i_m1", "i_s1"):
            np.testing.assert_array_equal(traj[name][j], single[name][0], err_msg=name)


def test_each_device_selects_its_own_law(pair):
    base, plug, _, _ = pair
    # two masters, the second's hand plugged, the first's built in, the slave's wall plugged
    sc = bl.load_scenario("multilateral-2m1s").with_changes({"operator.2.model": HAND,
                                                             "environment.1.model": WALL})
    sh = multilateral_world.world_for([plug]).shape_of(sc)
    col = sh.param_column(sc)
    select = sh.plugins.select
    assert (col[select.operator_1], col[select.operator_2]) == (0.0, 1.0)
    # the wall's code follows the built-in models' in its model row; its rows are the linear wall's
    from bilateral.plants.environment import ENVIRONMENT_MODELS
    from bilateral.sim._shared import W_MODEL

    wall = sh.wall_p[0]
    assert col[wall.start + W_MODEL] == len(ENVIRONMENT_MODELS)
    np.testing.assert_array_equal(np.delete(col[wall.start:wall.stop], W_MODEL),
                                  np.delete(multilateral_world.base.shape_of(sc).param_column(
                                      bl.load_scenario("multilateral-2m1s"))[wall.start:wall.stop],
                                      W_MODEL))
    # each device's physics reads its own row: master 2's hand, the slave's wall, master 1's none
    hand_rows = [[law[0] for law in load.laws] for load in sh.loads[:2]]
    assert hand_rows == [[select.operator_1], [select.operator_2]]
    assert [law[0] for law in sh.loads[2].laws] == [wall.start + W_MODEL]


def test_the_exact_margin_is_the_builtins_and_transparency_too(pair):
    from bilateral.analysis.multilateral_loop import multilateral_margin, multilateral_nport

    # the loaded operating point moves every wall behind its slave; the loaded loop's Jacobians
    # come from the variant's sub-steps (plug-in laws selected), the built-in's from the
    # world's: equal operations, so equal dicts
    base, plug, _, _ = pair
    mine, theirs = multilateral_margin(plug), multilateral_margin(base)
    assert mine == theirs
    assert theirs["stable_without_delay"]
    # the n-port of the free devices has its ports in the hands' and walls' places: the same
    freq = np.array([1.0, 10.0])
    np.testing.assert_array_equal(multilateral_nport(plug, freq).admittance,
                                  multilateral_nport(base, freq).admittance)


def test_the_toml_round_trip_and_a_sweep_over_a_plugins_parameter(pair, tmp_path):
    _, plug, _, _ = pair
    assert bl.Scenario.from_toml(plug.to_toml()) == plug
    path = tmp_path / "plug.toml"
    path.write_text(plug.to_toml())
    assert main(["sweep", str(path), "--values", "grip.stiffness_n_per_m=300,600",
                 "--metrics", "slave_tracking_rms_m", "--out", str(tmp_path / "out"), "--yes",
                 "--no-figures"]) == 0
    xr = pytest.importorskip("xarray")
    ds = xr.open_zarr(tmp_path / "out" / "sweep.zarr", consolidated=False)
    got = np.asarray(ds["slave_tracking_rms_m"]).ravel()
    for j, k in enumerate((300.0, 600.0)):
        run = bl.simulate(plug.with_changes({"grip.stiffness_n_per_m": k}))
        assert got[j] == float(np.asarray(bl.metrics(run)["slave_tracking_rms_m"]).ravel()[0])
    assert got[0] != got[1]


def test_refusals_in_one_line(pair, capsys):
    _, plug, _, _ = pair
    # (real time runs them: tests/test_rt_plugin_multilateral.py)
    # a non-finite wall or hand force later in a run names the law of the device's plug-in
    refused = multilateral_world._refused(SimulationUnstable("x_s1", 0.25, 0, float("nan"), 1e6), [plug])
    assert str(refused).startswith(f"plug-in {WALL} (mylab.walls.spring_damper_force): non-finite x_s1")
    refused = multilateral_world._refused(SimulationUnstable("v_m1", 0.25, 0, float("inf"), 1e6), [plug])
    assert str(refused).startswith(f"plug-in {HAND} (mylab.hands.grip_force): non-finite v_m1")
    # a device whose law is built in; a finite runaway is the loop's instability, not the law's
    wall_only = pair[0].with_changes({"environment.1.model": WALL})
    assert multilateral_world._refused(SimulationUnstable("x_m1", 0.25, 0, float("nan"), 1e6),
                                       [wall_only]) is None
    assert multilateral_world._refused(SimulationUnstable("x_s1", 0.25, 0, 9.0, 1.0), [plug]) is None
    # on the command line: a law non-finite at rest
    for argv, words in (
            (["run", "multilateral-2m1s", "--set", "environment.1.model=mylab.broken:non_finite"],
             "returns nan at rest"),):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and words in err, err


def test_the_held_objects_margin_with_a_plugged_hand_is_the_builtins(pair):
    # the held object's loop (analysis/multilateral_held.py) holds the master's hand still in it:
    # a plug-in copy of the built-in hand runs the variant's own sub-step there, the same values
    from bilateral.analysis.multilateral_loop import multilateral_margin

    held = bl.load_scenario("multilateral-1m2s-grasp")
    op = held.sections["operator.1"]
    plug = held.with_changes({"operator.1.model": HAND, "grip.stiffness_n_per_m": op.hand_stiffness_n_per_m,
                              "grip.damping_n_s_per_m": op.hand_damping_n_s_per_m})
    mine, theirs = multilateral_margin(plug), multilateral_margin(held)
    assert mine.keys() == theirs.keys()
    for key, value in theirs.items():
        if isinstance(value, float):
            assert mine[key] == pytest.approx(value, rel=1e-12, abs=0), key
        elif not isinstance(value, np.ndarray | list | dict):
            assert mine[key] == value, key
    # its own stiffness is the hand's: a stiffer plugged hand moves the margin as the built-in's
    stiff = 3.0 * op.hand_stiffness_n_per_m
    moved = multilateral_margin(plug.with_changes({"grip.stiffness_n_per_m": stiff}))
    builtin = multilateral_margin(held.with_changes({"operator.1.hand_stiffness_n_per_m": stiff}))
    assert moved["margin_samples"] == pytest.approx(builtin["margin_samples"], rel=1e-12)
    assert moved["margin_samples"] != theirs["margin_samples"]  # the hand is in this loop
