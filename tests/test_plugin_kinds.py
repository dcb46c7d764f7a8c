"""Plug-in environment laws, operator models and network controllers, from outside the tree.

The package is ``examples/plugin/mylab`` copied into a temporary folder (plus a module of
broken laws for the refusals). Its three blocks of the ``network`` world are the built-in
ones written again: ``walls:spring_damper`` the linear wall (plants/environment.py),
``hands:grip`` the operator's spring-damper hand (plants/operator.py), ``net:observer_pd``
the thesis's network DOB and PD (controllers/network_position.py, eqs 56-65). Each is the
same arithmetic in the same order, inlined into the same compiled loop (a variant of the
network world with the plug-ins' bands, plugins/network_world.py), so every result must be
the built-in's *bit for bit*: the check is exact, with no tolerance to choose. One variant is
compiled for the file (module-scoped), on the single-run path every check here uses.
"""

from __future__ import annotations

import dataclasses
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

import bilateral as bl
from bilateral.cli import main
from bilateral.errors import ConfigError, SimulationUnstable
from bilateral.plugins import kinds, network_world, registry

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "plugin"
WALL, HAND, NET = "mylab.walls:spring_damper", "mylab.hands:grip", "mylab.net:observer_pd"

BAD = '''
from dataclasses import dataclass

from numba import njit

from bilateral.parameters import Params, param
from bilateral.plugins import EnvironmentPlugin, NetworkControllerPlugin, OperatorPlugin


@dataclass(frozen=True)
class Gain(Params):
    gain: float = param(1.0, lo=0.0, hi=10.0, unit="N/m", doc="a gain", source="test")


@njit(inline="always")
def two_args(p, c):
    return 0.0


@njit(inline="always")
def nan_wall(p, c, i, penetration_m, velocity_m_s):
    return penetration_m / velocity_m_s


@njit(inline="always")
def pair_hand(p, c, i, x_int, v_int, x, v):
    return 0.0, 0.0


def plain_hand(p, c, i, x_int, v_int, x, v):
    return 0.0


@njit(inline="always")
def two_outputs(p, c, s, st, i, x_m, v_m, x_d, v_d, period_s, mass_n_kg, force_constant_n_per_a):
    return 0.0, 0.0


@njit(inline="always")
def slave(p, c, i, i_rx, x, v, mass_n_kg, force_constant_n_per_a):
    return 0.0


wrong_signature = EnvironmentPlugin("wrong_signature", "", Gain, two_args)
non_finite = EnvironmentPlugin("non_finite", "", Gain, nan_wall)
tuple_hand = OperatorPlugin("tuple_hand", "", Gain, pair_hand)
not_numba = OperatorPlugin("not_numba", "", Gain, plain_hand)
short_master = NetworkControllerPlugin("short_master", "", Gain, two_outputs, slave)
wrong_kind = OperatorPlugin("wrong_kind", "", Gain, pair_hand)
'''


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    """The plug-in package in a temporary folder on ``sys.path`` (outside the source tree)."""
    root = tmp_path_factory.mktemp("lab")
    shutil.copytree(EXAMPLE / "mylab", root / "mylab")
    (root / "mylab" / "broken.py").write_text(BAD)
    sys.path.insert(0, str(root))
    yield root
    sys.path.remove(str(root))
    for name in [m for m in sys.modules if m == "mylab" or m.startswith("mylab.")]:
        del sys.modules[name]


def plugged_pair(preset: str, changes: dict, plugs: dict) -> tuple:
    """``preset`` with ``changes``, the same with the plug-ins ``plugs``, and the run of each
    (the pair the plug-in tests of every world compare bit for bit)."""
    base = bl.load_scenario(preset).with_changes(changes)
    plug = base.with_changes(plugs)
    return base, plug, bl.simulate(base), bl.simulate(plug)


def assert_same_signals(a: bl.Trajectory, b: bl.Trajectory) -> None:
    """The two runs record the same signals with the same bits."""
    assert a.names == b.names
    for name in a.names:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


CHANGES = {
    "sim.duration_s": 1.5, "master_drive.mode": "hand",
    "operator.waypoint_times_s": [0.0, 0.2, 0.7], "operator.waypoint_positions_m": [0.0, 0.0, 0.005],
    **{f"{ch}.{k}": v for ch in ("control_channel", "measurement_channel")
       for k, v in (("constant_s", 0.01), ("variable_s", 0.002))}}


def _base():
    """delay-contact with the hand on the master and 10 ms channels: the slave meets the
    2 kN/m wall within 1.5 s (f_env about 5 N), so every plugged block acts in the run."""
    return bl.load_scenario("delay-contact").with_changes(CHANGES)


def _plugged(base):
    # the plug-ins' own sections carry the built-in's values (the wall's differ from its default)
    return base.with_changes({"environment.model": WALL, "spring_damper.stiffness_n_per_m": 2000.0,
                              "operator.model": HAND, "controller.law": NET})


@pytest.fixture(scope="module")
def pair(package):
    base = _base()
    plug = _plugged(base)
    return base, plug, bl.simulate(base), bl.simulate(plug)


def test_the_three_plugins_run_in_the_same_compiled_loop_bit_for_bit(pair):
    base, plug, a, b = pair
    assert (plug.environment.model, plug.operator.model, plug.controller.law) == (WALL, HAND, NET)
    assert_same_signals(a, b)
    # the blocks acted: the wall pushed, the hand moved the master, the controller sent current
    assert np.abs(a["f_env"]).max() > 1.0 and np.abs(a["x_m"]).max() > 3e-3
    assert np.abs(a["i_c"]).max() > 0.1
    module = network_world.world_for([plug])
    assert module is not network_world.base
    # a selection band (2 rows) and each plug-in's fields: 2 + 2 + 5 more rows
    assert module.N_P == network_world.base.N_P + 2 + 2 + 2 + 5
    assert module.N_S == network_world.base.N_S + 5
    assert network_world.world_for([base]) is network_world.base


@pytest.mark.parametrize("key, value", [("spring_damper.stiffness_n_per_m", 8000.0),
                                        ("grip.stiffness_n_per_m", 900.0),
                                        ("observer_pd.position_gain_a_per_m", 500.0)])
def test_each_plugins_own_parameter_changes_the_run_as_the_builtins_does(pair, key, value):
    base, plug, _, _ = pair
    builtin = {"spring_damper.stiffness_n_per_m": "environment.stiffness_n_per_m",
               "grip.stiffness_n_per_m": "operator.hand_stiffness_n_per_m",
               "observer_pd.position_gain_a_per_m": "controller.position_gain_a_per_m"}[key]
    mine = bl.simulate(plug.with_changes({key: value}))
    theirs = bl.simulate(base.with_changes({builtin: value}))
    np.testing.assert_array_equal(mine["x_s"], theirs["x_s"])
    assert np.abs(mine["x_s"] - pair[2]["x_s"]).max() > 1e-6


def test_a_batch_of_plugin_and_builtin_elements_is_each_its_own_run(pair):
    base, plug, a, b = pair
    traj = bl.simulate([plug, base, plug.with_changes({"sim.seed": 3})])
    for j, single in ((0, b), (1, a)):
        np.testing.assert_array_equal(traj["x_s"][j], single["x_s"][0])
        np.testing.assert_array_equal(traj["f_op"][j], single["f_op"][0])


def test_toml_round_trip_and_sections_of_the_scenarios_that_choose_them(pair):
    base, plug, _, _ = pair
    text = plug.to_toml()
    assert all(f"[{s}]" in text for s in ("spring_damper", "grip", "observer_pd"))
    assert bl.Scenario.from_toml(text) == plug
    assert "[grip]" not in base.to_toml() and bl.Scenario.from_toml(base.to_toml()) == base
    with pytest.raises(ConfigError, match=r"^grip: is the section of the plug-in operator"):
        plug.with_changes({"operator.model": "impedance", "grip.stiffness_n_per_m": 10.0})


def test_a_sweep_over_a_plugins_parameter(pair, tmp_path):
    _, plug, _, _ = pair
    path = tmp_path / "plug.toml"
    path.write_text(plug.to_toml())
    assert main(["sweep", str(path), "--values", "spring_damper.stiffness_n_per_m=1000,4000",
                 "--metrics", "tracking_error_rms_m", "--out", str(tmp_path / "out"), "--yes",
                 "--no-figures"]) == 0
    xr = pytest.importorskip("xarray")
    ds = xr.open_zarr(tmp_path / "out" / "sweep.zarr", consolidated=False)
    err = np.asarray(ds["tracking_error_rms_m"]).ravel()
    for j, k in enumerate((1000.0, 4000.0)):
        run = bl.simulate(plug.with_changes({"spring_damper.stiffness_n_per_m": k}))
        assert err[j] == float(np.asarray(bl.metrics(run)["tracking_error_rms_m"]).ravel()[0])


def test_the_real_time_sides_run_a_plugin_controller_as_the_simulator(pair):
    import rt_helpers as h

    from bilateral.realtime.run import incoming_schedule

    _, _, a, _ = pair
    # the built-in run of `pair` is the reference: the plug-in is the thesis's controller
    # written again, so the sides running it must reproduce the built-in simulation
    cfg = h.config({**CHANGES, "controller.law": NET}, {"realtime.soft_start_s": 0.0},
                   scenario="delay-contact")
    p = h.pair(cfg, incoming_schedule(cfg, "slave"), incoming_schedule(cfg, "master"))
    r = h.record(p, CHANGES["sim.duration_s"] - cfg.period_s)
    n = r["x_s"].size
    for name in ("x_m", "x_s", "i_m", "i_s"):
        np.testing.assert_array_equal(r[name], a[name][0][:n], err_msg=name)
    assert np.abs(r["x_s"]).max() > 3e-3
    # (a plug-in wall and hand in real time: tests/test_rt_plugin_walls.py)


@pytest.mark.parametrize("key, attr, says", [
    ("environment.model", "wrong_signature", "signature (p, c); expected (p, c, i, penetration_m"),
    ("environment.model", "non_finite", "returns nan at rest; expected a float, finite"),
    ("operator.model", "tuple_hand", "returns tuple; expected a float"),
    ("operator.model", "not_numba", "not a numba function"),
    ("controller.law", "short_master", "returns tuple; expected a tuple of 3 floats"),
    ("controller.law", "wrong_kind", "is OperatorPlugin, not a bilateral.plugins.NetworkControllerPlugin"),
    ("operator.model", "nothing", "module 'mylab.broken' has no attribute 'nothing'"),
])
def test_a_broken_plugin_is_refused_in_one_line_naming_it(package, capsys, key, attr, says):
    ref = f"mylab.broken:{attr}"
    with pytest.raises(ConfigError) as err:
        kinds.LOADERS[key](ref)
    text = str(err.value)
    assert "\n" not in text and ref in text and says in text, text
    assert ref not in registry.KINDS_LOADED
    assert main(["run", "delay-contact", "--set", f"{key}={ref}", "--out", "unused"]) == 2
    assert says in capsys.readouterr().err


def test_the_law_that_failed_is_named_with_its_function(package):
    with pytest.raises(ConfigError, match=r"\(mylab\.broken\.nan_wall\)"):
        kinds.load_environment("mylab.broken:non_finite")
    with pytest.raises(ConfigError, match=r"environment.model: 'nope' is not allowed"):
        _base().with_changes({"environment.model": "nope"})


def test_a_non_finite_value_in_a_run_names_the_plugins_law(pair):
    _, plug, _, _ = pair
    refused = network_world._refused(SimulationUnstable("x_s", 0.25, 0, float("nan"), 1e6), [plug])
    assert str(refused).startswith(f"plug-in {WALL} (mylab.walls.spring_damper_force): non-finite x_s")
    refused = network_world._refused(SimulationUnstable("x_hat", 0.25, 0, float("inf"), 1e6), [plug])
    assert "mylab.net.observer_pd_master, mylab.net.observer_pd_slave" in str(refused)
    assert network_world._refused(SimulationUnstable("x_s", 0.25, 0, 9.0, 1.0), [plug]) is None


def test_the_compile_key_follows_the_plugins_source(package, pair):
    import importlib

    plugin = registry.KINDS_LOADED[HAND]
    path = package / "mylab" / "hands.py"
    text = path.read_text()
    module = importlib.import_module("mylab.hands")
    try:
        path.write_text(text + "\n# edited\n")
        assert registry._source_digest(plugin, module, [plugin.law]) != plugin.source_digest
    finally:
        path.write_text(text)
    assert registry._source_digest(plugin, module, [plugin.law]) == plugin.source_digest


def test_a_plugin_passed_from_python_is_the_one_named_by_its_reference(package, pair):
    import importlib

    walls = importlib.import_module("mylab.walls")
    assert bl.plugins.load(walls.spring_damper) is registry.KINDS_LOADED[WALL]
    with pytest.raises(ConfigError, match="module-level name of an importable module"):
        bl.plugins.load(dataclasses.replace(walls.spring_damper, name="local_copy"))


def test_the_examples_network_scenario_is_the_plugged_run(pair):
    example = bl.load_scenario(str(EXAMPLE / "network.toml"))
    assert (example.environment.model, example.operator.model, example.controller.law) == (WALL, HAND, NET)
    traj = bl.simulate(example)
    for name in ("x_m", "x_s", "f_op", "f_env", "i_c"):
        np.testing.assert_array_equal(traj[name], pair[3][name], err_msg=name)
