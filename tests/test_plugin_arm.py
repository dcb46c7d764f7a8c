"""Plug-in environment laws and operator models in the ``arm`` world, from outside the tree.

The package is ``examples/plugin/mylab`` copied into a temporary folder (the fixture of
``test_plugin_kinds.py``). ``walls:spring_damper`` is the linear wall ``k p + d ṗ`` and
``hands:grip`` the spring-damper hand ``k_h (x_int - x) + d_h (v_int - v)``; the arm's
planar wall is exactly that 1-D wall along its normal ``n`` (``F = max(0, k delta - d v_n) n``,
plants/tip_loads.py) and its hand that spring-damper on each task axis, so with the plug-in
fed ``p = delta``, ``ṗ = -v_n`` (and each axis's intent and tip) the arithmetic is the
built-in's operation for operation: ``d (-v_n) = -(d v_n)`` and ``a + (-b) = a - b`` are exact
in IEEE 754. Runs, batches, a sweep, the stability margin's Jacobians and the transparency
figures are therefore the built-in's *bit for bit*: no tolerance to choose.

Cost: one variant of the arm world is compiled for the file (its single-run path, the one
every run here takes: a batch below ``MIN_REAL_LANES`` runs one lane at a time), about the
world's own cold compile (``arm.COMPILE_S``); the runs are 1.6 s of the preset (first contact
at 1.28 s).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_plugin_kinds import HAND, WALL, assert_same_signals, package, plugged_pair  # noqa: F401  (the package fixture)

import bilateral as bl
from bilateral.cli import main
from bilateral.errors import SimulationUnstable
from bilateral.plugins import arm_world, law_slopes

# arm-free-contact cut to 1.6 s: the slave's tip meets the 45 deg wall at 1.28 s and the hand
# pushes (about 2 N by then), so both plugged loads act
CHANGES = {"sim.duration_s": 1.6}
# the plug-ins' own sections carry the preset's values (both differ from the plug-ins' defaults)
PLUGS = {"environment.model": WALL, "spring_damper.stiffness_n_per_m": 3000.0,
         "spring_damper.damping_n_s_per_m": 10.0, "operator.model": HAND,
         "grip.stiffness_n_per_m": 300.0, "grip.damping_n_s_per_m": 8.0}


@pytest.fixture(scope="module")
def pair(package):  # noqa: F811
    return plugged_pair("arm-free-contact", CHANGES, PLUGS)



def test_a_plugged_wall_and_hand_run_as_the_builtins_bit_for_bit(pair):
    base, plug, a, b = pair
    assert (plug.environment.model, plug.operator.model) == (WALL, HAND)
    assert_same_signals(a, b)
    # both loads acted: the wall pushed the slave's tip, the hand moved the master's
    assert np.hypot(a["f_env_x"], a["f_env_y"]).max() > 0.5
    assert np.hypot(a["f_op_x"], a["f_op_y"]).max() > 0.5
    module = arm_world.world_for([plug])
    for ns in (2, 3):  # a selection band (2 rows) and each plug-in's 2 fields, after every own row
        assert module.VARIANTS[ns].p_layout.size == arm_world.base.VARIANTS[ns].p_layout.size + 6
        assert module.VARIANTS[ns].s_layout.size == arm_world.base.VARIANTS[ns].s_layout.size
    assert arm_world.world_for([base]) is arm_world.base


@pytest.mark.parametrize("key, builtin, value", [
    ("spring_damper.stiffness_n_per_m", "environment.stiffness_n_per_m", 6000.0),
    ("grip.stiffness_n_per_m", "operator.hand_stiffness_n_per_m", 500.0)])
def test_each_plugins_own_parameter_changes_the_run_as_the_builtins_does(pair, key, builtin, value):
    base, plug, a, _ = pair
    mine = bl.simulate(plug.with_changes({key: value}))
    theirs = bl.simulate(base.with_changes({builtin: value}))
    for name in ("x_s", "y_s", "f_env_x", "f_op_y"):
        np.testing.assert_array_equal(mine[name], theirs[name], err_msg=name)
    assert np.abs(mine["x_s"] - a["x_s"]).max() > 1e-6


def test_a_batch_of_plugged_and_builtin_elements_is_each_its_own_run(pair):
    base, plug, a, b = pair
    # the hand alone plugged (its wall the built-in): the variant selects per element and load
    hand_only = base.with_changes({"operator.model": HAND, "grip.stiffness_n_per_m": 300.0})
    # three elements: fewer than MIN_REAL_LANES, so one lane at a time (the compiled path above)
    traj = bl.simulate([plug, base, hand_only])
    for j, single in ((0, b), (1, a), (2, a)):
        for name in traj.names:
            np.testing.assert_array_equal(traj[name][j], single[name][0], err_msg=f"{j} {name}")
    # the wall disabled: a plugged wall is selected only where it exists (it never pushes)
    no_wall = bl.simulate(plug.with_changes({"environment.enabled": False}))
    assert not np.any(no_wall["f_env_x"]) and not np.any(no_wall["f_env_y"])


def test_a_sweep_over_a_plugins_parameter(pair, tmp_path):
    _, plug, _, _ = pair
    path = tmp_path / "plug.toml"
    path.write_text(plug.to_toml())
    assert bl.Scenario.from_toml(plug.to_toml()) == plug
    assert main(["sweep", str(path), "--values", "spring_damper.stiffness_n_per_m=3000,6000",
                 "--metrics", "peak_wall_force_n", "--out", str(tmp_path / "out"), "--yes",
                 "--no-figures"]) == 0
    xr = pytest.importorskip("xarray")
    ds = xr.open_zarr(tmp_path / "out" / "sweep.zarr", consolidated=False)
    got = np.asarray(ds["peak_wall_force_n"]).ravel()
    for j, k in enumerate((3000.0, 6000.0)):
        run = bl.simulate(plug.with_changes({"spring_damper.stiffness_n_per_m": k}))
        assert got[j] == float(np.asarray(bl.metrics(run)["peak_wall_force_n"]).ravel()[0])
    assert got[0] != got[1]


def test_the_exact_margin_is_the_builtins(pair):
    from bilateral.analysis.arm_loop import arm_margin, sample_jacobian

    base, plug, _, _ = pair
    # the plugged hand's law is linearised in the variant's compiled sample (the wall is out
    # of the linear part, as the built-in's): the Jacobian is the built-in's entry for entry,
    # so every figure of the bisection is (6 halvings: the equality does not depend on them)
    mine, theirs = sample_jacobian(plug), sample_jacobian(base)
    np.testing.assert_array_equal(mine["a"], theirs["a"])
    assert mine["rows"] == theirs["rows"]
    assert arm_margin(plug, bisections=6) == arm_margin(base, bisections=6)
    # the hand's stiffness enters the margin through the plug-in's own field as the built-in's
    stiff = arm_margin(plug.with_changes({"grip.stiffness_n_per_m": 3000.0}), bisections=6)
    assert stiff == arm_margin(base.with_changes({"operator.hand_stiffness_n_per_m": 3000.0}),
                               bisections=6)


def test_transparency_against_a_plugged_wall_is_the_builtins(pair):
    from bilateral.analysis.arm_transparency import arm_transparency_report

    base, plug, _, _ = pair
    # the local slopes of a law linear in p and ṗ are its coefficients exactly (step 2^-20)
    assert law_slopes.wall_coefficients(plug) == (3000.0, 10.0)
    assert law_slopes.wall_coefficients(plug.with_changes(
        {"spring_damper.stiffness_n_per_m": 1234.5})) == (1234.5, 10.0)
    freq = np.array([0.5, 5.0])
    mine, theirs = arm_transparency_report(plug, freq_hz=freq), arm_transparency_report(base, freq_hz=freq)
    # every figure (H, per axis, perceived in free motion and against the wall, along its
    # normal), entry for entry
    np.testing.assert_equal(mine, theirs)
    assert mine["wall"]["stiffness_n_per_m"] == 3000.0


def test_real_time_assembles_the_plugged_arms_in_the_variant(pair):
    # the real-time sides' arrays are the variant's packing (its P has the plug-ins' bands after
    # every row of the package's own, the state layout is the same); the sides running them
    # are tests/test_rt_plugin_arm.py's
    from bilateral.scenarios.worlds import WORLDS

    base, plug, _, _ = pair
    got = WORLDS["arm"].realtime.assemble([plug])
    want = arm_world.world_for([plug]).assemble_arm([plug])
    np.testing.assert_array_equal(got["P"], want["P"])
    np.testing.assert_array_equal(got["S"], want["S"])
    assert got["P"].shape[0] == WORLDS["arm"].realtime.assemble([base])["P"].shape[0] + 6


def test_a_non_finite_force_names_the_plugins_law(pair):
    _, plug, _, _ = pair
    refused = arm_world.kinds.nonfinite_refusal(
        SimulationUnstable("qd_s1", 1.3, 0, float("nan"), 1e6), [plug], arm_world._SIGNALS)
    assert str(refused).startswith(f"plug-in {WALL} (mylab.walls.spring_damper_force): "
                                   "non-finite qd_s1")
    refused = arm_world.kinds.nonfinite_refusal(
        SimulationUnstable("x_m", 1.3, 0, float("inf"), 1e6), [plug], arm_world._SIGNALS)
    assert str(refused).startswith(f"plug-in {HAND} (mylab.hands.grip_force): non-finite x_m")
    # a finite runaway is the loop's instability, not the law's fault
    assert arm_world.kinds.nonfinite_refusal(
        SimulationUnstable("x_s", 1.3, 0, 9.0, 1.0), [plug], arm_world._SIGNALS) is None


def test_the_sub_step_check_reads_a_plugins_stiffness(pair, capsys):
    base, plug, _, _ = pair
    # the laws' local slopes at rest (step 2^-20: exact for the linear copies)
    assert law_slopes.tip_stiffnesses(plug) == (("environment.model", 3000.0), ("operator.model", 300.0))
    assert law_slopes.tip_stiffnesses(base) == (("environment.stiffness_n_per_m", 3000.0),
                                               ("operator.hand_stiffness_n_per_m", 300.0))
    # dt sqrt(k / m) <= 0.2 on the lightest link (worlds/arm.py: check_arm): a plugged hand of
    # 1e7 N/m is past it at the preset's 0.1 ms sub-step, refused before any run
    assert main(["run", "arm-free-contact", "--set", f"operator.model={HAND}", "--set",
                 "grip.stiffness_n_per_m=1e7", "--out", "unused"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("bilateral: error: operator.model: 1e+07 N/m is too stiff"), err


@pytest.mark.parametrize("setting, says", [
    ("environment.model=mylab.broken:wrong_signature", "signature (p, c); expected"),
    ("operator.model=mylab.walls:spring_damper", "is EnvironmentPlugin, not a bilateral.plugins.Operator"),
    ("environment.model=elastic", "environment.model"),
])
def test_a_bad_plugin_in_the_arm_world_is_one_line_exit_2(package, capsys, setting, says):  # noqa: F811
    assert main(["run", "arm-free-contact", "--set", setting, "--set", "sim.duration_s=0.01",
                 "--out", "unused"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and says in err, err
