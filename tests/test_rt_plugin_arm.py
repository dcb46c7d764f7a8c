"""A plug-in wall and hand in ``bilateral rt`` of the ``arm`` world: each simulated arm steps its
half of the plug-in variant's physics.

The plug-ins are ``examples/plugin/mylab``'s copies of the built-in loads (the package fixture
of ``test_plugin_kinds.py``): ``walls:spring_damper`` the arm's planar wall along its normal,
``hands:grip`` the spring-damper hand on each task axis. ``test_plugin_arm.py`` shows why their
arithmetic is the built-in's operation for operation (``d (-v_n) = -(d v_n)`` and
``a + (-b) = a - b`` are exact in IEEE 754) and that the plugged simulation is the built-in one
bit for bit. So with the plug-ins named:

* each side's simulated arm (:class:`~bilateral.realtime.joint_device.SimulatedJoints`, the
  variant's cached ``RT_PLANTS`` entry: the slave against the plug-in wall, the master held
  by the plug-in hand), fed the simulation's recorded joint currents tick by tick, moves as
  the simulation's arm *bit for bit* (as ``test_rt_arm.py`` checks the built-in slave);
* the two sides in lockstep are the built-in sides' lockstep bit for bit (that lockstep's
  one-tick lag against the simulation is ``test_rt_arm.py``'s bound, derived there).

The check is exact: no tolerance to choose. A broken plug-in is refused in one line before any
socket is opened (exit 2).

Cost: the built-in sides, the simulation and its plant are those ``test_rt_arm.py`` compiles
(shared in one process, cached across runs); this file adds the variant's two plant entries
for the 2-joint slave (cached with the variant's copy of ``worlds/arm.py``) and the variant's
side steps (compiled per process, as the built-in sides').
"""

from __future__ import annotations

import numpy as np
import pytest
import rt_helpers as h
from test_plugin_kinds import HAND, WALL, package  # noqa: F401  (the package fixture)
from test_rt_arm import PRESET, SECONDS, arm_pair, run_pair
from test_rt_loopback import KEY_HEX

import bilateral as bl
from bilateral.cli import main
from bilateral.realtime import side as sd
from bilateral.realtime.joint_device import SimulatedJoints
from bilateral.realtime.worlds import world_sides
from bilateral.worlds import arm

# the plug-ins' sections carry the preset's values (both differ from the plug-ins' defaults)
PLUGS = {"environment.model": WALL, "spring_damper.stiffness_n_per_m": 3000.0,
         "spring_damper.damping_n_s_per_m": 10.0, "operator.model": HAND,
         "grip.stiffness_n_per_m": 300.0, "grip.damping_n_s_per_m": 8.0}
# test_rt_arm.py's run: free motion from 0.5 s, the slave's tip meets the 45 deg wall at 1.3 s
CHANGES = {"sim.duration_s": SECONDS + 0.5}
RT = {"realtime.soft_start_s": 0.0}


@pytest.fixture(scope="module")
def runs(package):  # noqa: F811
    base = h.config(CHANGES, RT, scenario=PRESET)
    plug = h.config({**CHANGES, **PLUGS}, RT, scenario=PRESET)
    p_base, p_plug = arm_pair(base), arm_pair(plug)
    return base, plug, p_plug, run_pair(p_base, SECONDS), run_pair(p_plug, SECONDS)


def test_the_plugged_sides_step_the_variants_plants(runs):
    _, plug, _, _, _ = runs
    sides = world_sides(plug.scenario)
    builtin = arm.RT_PLANTS[plug.scenario.slave.joints]
    # each arm's plant is the variant's entry (its law compiled in), not the package's own
    assert sides["master"].plant is not builtin[0] and sides["slave"].plant is not builtin[1]
    assert sides["master"].plant.__module__.startswith("bilateral.worlds._arm_plugins_")


def _replay(cfg, traj, role: str):
    """The side's simulated arm fed ``traj``'s joint currents tick by tick: per tick its true
    joint angles and the tip's external force (the mean over the tick's sub-steps)."""
    tag = role[0]
    dev = SimulatedJoints(cfg, role)
    dev.enable()
    n = int(round(SECONDS / cfg.period_s))
    q, f_ext = np.zeros((n, dev.axes)), np.zeros((n, 2))
    for k in range(n):
        dev.write_current(np.array([traj[f"i_{tag}{a}"][0][k] for a in range(dev.axes)]))
        dev.read(k + 1)
        q[k] = dev.truth()[0]
        f_ext[k] = dev.truth()[2][:2]
    return q, f_ext


def _check_replay(cfg, traj, role: str) -> np.ndarray:
    """The replay's joints and tip force equal ``traj``'s bit for bit; the force, ``(n, 2)``."""
    q, f_ext = _replay(cfg, traj, role)
    n, tag = q.shape[0], role[0]
    for a in range(q.shape[1]):
        np.testing.assert_array_equal(q[:, a], traj[f"q_{tag}{a}"][0][1:n + 1], err_msg=f"joint {a}")
    # the force after a tick is that sample's mean over its sub-steps, as the simulation records it
    load = ("f_op_x", "f_op_y") if role == "master" else ("f_env_x", "f_env_y")
    np.testing.assert_array_equal(f_ext, np.stack([traj[name][0][:n] for name in load], axis=1))
    return f_ext


@pytest.mark.parametrize("role", ["master", "slave"])
def test_a_plugged_simulated_arm_moves_as_the_simulation_bit_for_bit(runs, role):
    # the simulation's recorded currents replayed: the plugged device's joints are the
    # simulation's (the built-in run, which the plugged run equals bit for bit:
    # test_plugin_arm.py), through the contact (the wall from 1.3 s, the hand pushing all along)
    base, plug, _, _, _ = runs
    f_ext = _check_replay(plug, bl.simulate(base.scenario), role)
    assert np.hypot(f_ext[:, 0], f_ext[:, 1]).max() > 0.1  # the plug-in load acted


# the plug-in's own parameters doubled, and the built-in load's to match
DOUBLED = {"slave": ({"spring_damper.stiffness_n_per_m": 6000.0, "spring_damper.damping_n_s_per_m": 20.0},
                     {"environment.stiffness_n_per_m": 6000.0, "environment.damping_n_s_per_m": 20.0}),
           "master": ({"grip.stiffness_n_per_m": 600.0, "grip.damping_n_s_per_m": 16.0},
                      {"operator.hand_stiffness_n_per_m": 600.0, "operator.hand_damping_n_s_per_m": 16.0})}


@pytest.mark.parametrize("role", ["master", "slave"])
def test_the_plugins_own_parameters_reach_the_simulated_arm(runs, role):
    # a plug-in section's values are the device's (its band of the variant's P), not the
    # built-in load's: the plugged arm with its law's parameters doubled moves as the built-in
    # simulation with its load's doubled, and not as the preset's
    base, _, _, _, _ = runs
    plug_changes, builtin_changes = DOUBLED[role]
    cfg = h.config({**CHANGES, **PLUGS, **plug_changes}, RT, scenario=PRESET)
    traj = bl.simulate(base.scenario.with_changes(builtin_changes))
    _check_replay(cfg, traj, role)
    preset = bl.simulate(base.scenario)
    tag = role[0]
    assert not np.array_equal(traj[f"q_{tag}0"], preset[f"q_{tag}0"])


def test_the_plugged_sides_in_lockstep_are_the_builtin_sides_bit_for_bit(runs):
    _, _, p_plug, r_base, r_plug = runs
    for name in r_base:
        np.testing.assert_array_equal(r_plug[name], r_base[name], err_msg=name)
    for side in (p_plug.master, p_plug.slave):
        assert side.mode == sd.RUN and side.causes == 0


@pytest.mark.parametrize("role", ["master", "slave"])
def test_a_broken_plugin_is_refused_in_one_line_before_any_socket(
        package, tmp_path, capsys, monkeypatch, role):  # noqa: F811
    from bilateral.realtime import run

    opened = []
    monkeypatch.setattr(run, "open_udp", lambda *a, **k: opened.append(a))
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    where = ["--listen", "127.0.0.1:9"] if role == "slave" else ["--peer", "127.0.0.1:9"]
    ref = "mylab.broken:non_finite"
    assert main(["rt", role, PRESET, *where, "--key", str(key), "--out", str(tmp_path / "o"),
                 "--set", f"environment.model={ref}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and ref in err and "returns nan at rest" in err, err
    assert not opened and not (tmp_path / "o").exists()
