"""Plug-in environment laws and operator models in the ``bilateral`` world, from outside the tree.

The package is ``examples/plugin/mylab`` copied into a temporary folder (the fixture of
``test_plugin_kinds.py``). ``walls:spring_damper`` is the built-in linear wall written again
and ``hands:grip`` the built-in spring-damper hand (plants/environment.py, plants/operator.py):
the same arithmetic in the same order, inlined into the same compiled sample (a variant of the
bilateral world with their bands, plugins/bilateral_world.py), so a run, a batch and a sweep
must be the built-in's *bit for bit*: no tolerance to choose. One variant is compiled for the
file, on the single-run path every check here uses (a batch of fewer than ``MIN_REAL_LANES``
elements runs one lane at a time, sim/loop.py: chunk_plan).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_plugin_kinds import HAND, WALL, assert_same_signals, package, plugged_pair  # noqa: F401  (the package fixture)

import bilateral as bl
from bilateral.cli import main
from bilateral.errors import ConfigError, SimulationUnstable
from bilateral.plugins import bilateral_world

# bilateral-free-contact in 1 s: the hand's intent reaches 5 mm at 0.6 s and the 5 kN/m wall is
# moved to 2 mm, so the slave presses it from 0.38 s on (f_env about 2.6 N): both plugged blocks act
CHANGES = {"sim.duration_s": 1.0, "environment.position_m": 0.002,
           "operator.waypoint_times_s": [0.0, 0.1, 0.6],
           "operator.waypoint_positions_m": [0.0, 0.0, 0.005]}
# the plug-ins' own sections at their defaults, which are the built-in wall's and hand's
PLUGS = {"environment.model": WALL, "operator.model": HAND}


@pytest.fixture(scope="module")
def pair(package):  # noqa: F811
    return plugged_pair("bilateral-free-contact", CHANGES, PLUGS)



def test_a_plugged_wall_and_hand_run_as_the_builtins_bit_for_bit(pair):
    base, plug, a, b = pair
    assert (plug.environment.model, plug.operator.model) == (WALL, HAND)
    assert (plug.sections["spring_damper"].stiffness_n_per_m, plug.sections["grip"].stiffness_n_per_m) \
        == (base.environment.stiffness_n_per_m, base.operator.hand_stiffness_n_per_m)
    assert_same_signals(a, b)
    # both blocks acted: the wall pushed back, the hand moved the master
    assert a["f_env"].max() > 1.0 and np.abs(a["f_op"]).max() > 0.5
    module = bilateral_world.world_for([plug])
    # a selection band (2 rows) and each plug-in's 2 fields; the state layout is the world's
    assert module.N_P == bilateral_world.base.N_P + 2 + 2 + 2
    assert module.N_S == bilateral_world.base.N_S
    assert bilateral_world.world_for([base]) is bilateral_world.base


@pytest.mark.parametrize("key, builtin, value", [
    ("spring_damper.stiffness_n_per_m", "environment.stiffness_n_per_m", 12000.0),
    ("grip.stiffness_n_per_m", "operator.hand_stiffness_n_per_m", 900.0)])
def test_each_plugins_own_parameter_changes_the_run_as_the_builtins_does(pair, key, builtin, value):
    base, plug, a, _ = pair
    mine = bl.simulate(plug.with_changes({key: value}))
    theirs = bl.simulate(base.with_changes({builtin: value}))
    assert_same_signals(mine, theirs)
    assert np.abs(mine["x_s"] - a["x_s"]).max() > 1e-6


def test_a_batch_of_plugged_and_builtin_elements_is_each_its_own_run(pair):
    base, plug, a, b = pair
    # a built-in hunt-crossley element too: the variant's contact body selects per element
    hc = base.with_changes({"environment.model": "hunt-crossley"})
    traj = bl.simulate([plug, base, hc])
    # hc alone in the same variant's loop (the package's own contact loop is another compile)
    alone = bilateral_world.world_for([plug]).simulate_bilateral([hc])
    assert np.abs(alone["x_s"] - a["x_s"]).max() > 1e-6  # a different wall, a different run
    for j, single in ((0, b), (1, a), (2, alone)):
        for name in traj.names:
            np.testing.assert_array_equal(traj[name][j], single[name][0], err_msg=f"{j} {name}")


def test_a_sweep_over_a_plugins_parameter_and_the_toml_round_trip(pair, tmp_path):
    base, plug, _, _ = pair
    assert bl.Scenario.from_toml(plug.to_toml()) == plug
    path = tmp_path / "plug.toml"
    path.write_text(plug.to_toml())
    assert main(["sweep", str(path), "--values", "spring_damper.stiffness_n_per_m=3000,8000",
                 "--metrics", "peak_environment_force_n", "--out", str(tmp_path / "out"), "--yes",
                 "--no-figures"]) == 0
    xr = pytest.importorskip("xarray")
    ds = xr.open_zarr(tmp_path / "out" / "sweep.zarr", consolidated=False)
    peak = np.asarray(ds["peak_environment_force_n"]).ravel()
    for j, k in enumerate((3000.0, 8000.0)):
        run = bl.simulate(base.with_changes({"environment.stiffness_n_per_m": k}))
        assert peak[j] == float(np.asarray(bl.metrics(run)["peak_environment_force_n"]).ravel()[0])
    assert peak[0] != peak[1]


def test_bilateral_run_of_a_plugged_toml_writes_the_builtins_results(pair, tmp_path):
    import json

    base, plug, _, _ = pair
    out = {}
    for key, sc in (("base", base), ("plug", plug)):
        path = tmp_path / f"{key}.toml"
        path.write_text(sc.to_toml())
        assert main(["run", str(path), "--out", str(tmp_path / key), "--no-figures",
                     "--formats", "npz", "--quiet"]) == 0
        out[key] = tmp_path / key
    metrics = [json.loads((out[k] / "metrics.json").read_text()) for k in ("base", "plug")]
    assert metrics[0]["metrics"] == metrics[1]["metrics"]
    npz = [np.load(next(out[k].glob("*.npz"))) for k in ("base", "plug")]
    assert sorted(npz[0].files) == sorted(npz[1].files)
    for name in npz[0].files:
        if name == "_scenario":  # the scenario's TOML: the plugged one names its plug-ins
            assert WALL in str(npz[1][name]) and HAND in str(npz[1][name])
            continue
        np.testing.assert_array_equal(npz[0][name], npz[1][name], err_msg=name)


def test_transparency_takes_a_plugged_hand_out_and_a_plugged_walls_local_slope(pair):
    from bilateral.analysis.transparency import transparency_report

    # the hand terminates the two-port (its port is in the hand's place): its law cannot matter
    base = bl.load_scenario("bilateral-free-contact")
    grip = base.with_changes({"operator.model": HAND, "grip.stiffness_n_per_m": 123.0})
    mine, theirs = transparency_report(grip), transparency_report(base)
    for key in ("h", "z_width"):
        np.testing.assert_equal(mine[key], theirs[key])
    # against the wall, a plug-in law enters by its local slope (analysis/local_wall.py): the
    # linear wall's copy (its defaults are this preset's 5 kN/m, 20 N s/m) gives its figures
    wall = base.with_changes({"environment.model": WALL})
    plugged, builtin = transparency_report(wall), transparency_report(base)
    assert set(plugged) == set(builtin)
    for key, value in builtin.items():
        if isinstance(value, np.ndarray) and value.dtype.kind in "fc":
            np.testing.assert_allclose(plugged[key], value, rtol=1e-9, atol=0, err_msg=key)


def test_stability_refuses_as_for_the_builtin_blocks(pair, capsys):
    # the delay-free world has no delay-stability analysis, with or without plug-ins: one line
    lines = []
    for extra in ([], ["--set", f"environment.model={WALL}", "--set", f"operator.model={HAND}"]):
        assert main(["stability", "bilateral-free-contact", *extra]) == 2
        lines.append(capsys.readouterr().err.strip())
    assert lines[0] == lines[1] and "\n" not in lines[0] and "no delay-stability analysis" in lines[0]


def test_a_non_finite_wall_or_hand_force_in_a_run_names_the_plugins_law(pair, monkeypatch):
    _, plug, _, _ = pair
    module = bilateral_world.world_for([plug])
    for signal, law in (("x_s", "mylab.walls.spring_damper_force"), ("v_m", "mylab.hands.grip_force")):
        def unstable(scenarios, progress=False, signals=None, signal=signal):
            raise SimulationUnstable(signal, 0.25, 0, float("nan"), 1e6)

        monkeypatch.setattr(module, "simulate_bilateral", unstable)
        with pytest.raises(ConfigError) as err:
            bilateral_world.simulate_bilateral([plug])
        ref = WALL if signal == "x_s" else HAND
        assert str(err.value).startswith(f"plug-in {ref} ({law}): non-finite {signal} = nan at t = 0.25 s")
        assert "\n" not in str(err.value)
    # a finite runaway is the loop's instability, not the law's fault
    monkeypatch.setattr(module, "simulate_bilateral", lambda *a, **k: (_ for _ in ()).throw(
        SimulationUnstable("x_s", 0.25, 0, 9.0, 1.0)))
    with pytest.raises(SimulationUnstable):
        bilateral_world.simulate_bilateral([plug])


def test_a_wrong_plugin_in_the_bilateral_world_is_refused_in_one_line(pair, capsys):
    for value, expected in ((f"{HAND}", "is OperatorPlugin, not a bilateral.plugins.EnvironmentPlugin"),
                            ("mylab.walls:nothing", "has no attribute 'nothing'")):
        assert main(["run", "bilateral-free-contact", "--set", f"environment.model={value}",
                     "--out", "unused"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and expected in err, err
