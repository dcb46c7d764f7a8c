"""A plug-in wall and hand in ``bilateral rt`` of the ``bilateral`` world: its sides in lockstep.

The plug-ins are ``examples/plugin/mylab``'s copies of the built-in blocks (the package fixture
of ``test_plugin_kinds.py``): ``walls:spring_damper`` the linear wall, ``hands:grip`` the
operator's spring-damper hand, the same arithmetic in the same order; ``test_plugin_bilateral.py``
shows the plugged simulation to be the built-in one bit for bit. In real time each side's
simulated device steps its half of the plug-in variant's physics phase
(``sim/plant_halves.py``: the slave against the plug-in wall, the master held by the plug-in
hand, their laws compiled in), and the sides run the variant's steps.

The reference is the world's own real-time pair (the package's sides and arrays), not its
simulation: this world has no channel, so its master uses the slave's data of the tick before
(the slave ticks after it), a one-sample lag the simulated loop does not have
(``test_rt_side.py``, ``test_without_delay_the_pair_reproduces_the_simulator``, bounds it).
Every other operation is the same, so the plugged pair must be the built-in pair *bit for bit*
(the check is exact: no tolerance to choose), and a plug-in's own parameter must move it
exactly as the built-in field does. A broken plug-in is refused in one line before any socket.

Cost: one compile of the variant's steps and plant halves (no simulated loop is run), then
four 1 s pairs (1000 ticks each).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_plugin_kinds import HAND, WALL, package  # noqa: F401  (the package fixture)
from test_rt_loopback import KEY_HEX

import bilateral as bl
from bilateral.cli import main

# test_plugin_bilateral.py's run: bilateral-free-contact in 1 s, the hand's intent reaches 5 mm
# at 0.6 s and the 5 kN/m wall is moved to 2 mm, so the slave presses it from 0.38 s on
# (f_env about 2.6 N): both plugged blocks act
CHANGES = {"sim.duration_s": 1.0, "environment.position_m": 0.002,
           "operator.waypoint_times_s": [0.0, 0.1, 0.6],
           "operator.waypoint_positions_m": [0.0, 0.0, 0.005]}
# the plug-ins' own sections at their defaults, which are the built-in wall's and hand's
PLUGS = {"environment.model": WALL, "operator.model": HAND}
SIGNALS = ("x_m", "x_s", "i_m", "i_s", "f_op", "f_env")


def _lockstep(changes: dict, own: bool = False) -> dict[str, np.ndarray]:
    """The two sides of ``changes`` in lockstep (no soft start) over the run: per tick the true
    positions, the currents, and each device's external force (its mean over the tick before).

    ``own``: the package's own sides and arrays, as in a process that loaded no plug-in (real
    time runs the variant of every loaded wall and hand, so once a test of the process loaded
    the package's copies a built-in scenario runs in that variant too, its built-in laws selected).
    """
    from bilateral.plugins import bilateral_world

    with pytest.MonkeyPatch.context() as mp:
        if own:
            mp.setattr(bilateral_world, "variant", lambda refs: bilateral_world.base)
        return _run_pair({**CHANGES, **changes})


def _run_pair(changes: dict) -> dict[str, np.ndarray]:
    import rt_helpers as h

    cfg = h.config(changes, {"realtime.soft_start_s": 0.0})
    p = h.pair(cfg)
    n = int(round(cfg.scenario.sim.duration_s / cfg.period_s)) - 1
    out = {name: np.empty(n) for name in SIGNALS}
    for j in range(n):
        p.step(1)
        m, s = p.master.device.truth(), p.slave.device.truth()
        out["x_m"][j], out["x_s"][j], out["f_op"][j], out["f_env"][j] = m[0][0], s[0][0], m[2][0], s[2][0]
        out["i_m"][j], out["i_s"][j] = p.master.current_a[0], p.slave.current_a[0]
    out["sides"] = (p.master.device, p.slave.device)
    return out


@pytest.fixture(scope="module")
def pairs(package):  # noqa: F811
    return _lockstep({}, own=True), _lockstep(PLUGS)


def _equal(a: dict, b: dict) -> None:
    for name in SIGNALS:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_the_sides_run_a_plugin_wall_and_hand_as_the_builtin_sides_bit_for_bit(pairs):
    from bilateral.plugins import bilateral_world
    from bilateral.realtime.devices import advance_world_plant

    builtin, plugged = pairs
    _equal(builtin, plugged)
    # the plugged devices stepped the variant's own halves (the plug-ins' laws), not the shared ones
    sides = bilateral_world._realtime_variant().RT_SIDES
    own = bilateral_world.base.RT_SIDES
    for role, device in zip(("master", "slave"), plugged["sides"], strict=True):
        assert sides[role].plant is not own[role].plant
        assert device._advance is sides[role].advance
    assert all(d._advance is advance_world_plant for d in builtin["sides"])
    # both blocks acted: the wall pushed back on the slave, the hand moved the master
    # (the first tick has none: no physics stepped before it)
    assert np.nanmax(plugged["f_env"]) > 1.0 and np.nanmax(np.abs(plugged["f_op"])) > 0.5
    # the hand moved the master past the wall's 2 mm (the slave follows it into the wall)
    assert plugged["x_m"].max() > CHANGES["environment.position_m"] < plugged["x_s"].max()


def test_each_plugins_own_parameter_moves_the_sides_as_the_builtins_does(pairs):
    builtin, _ = pairs
    mine = _lockstep({**PLUGS, "spring_damper.stiffness_n_per_m": 12000.0,
                      "grip.stiffness_n_per_m": 900.0})
    theirs = _lockstep({"environment.stiffness_n_per_m": 12000.0,
                        "operator.hand_stiffness_n_per_m": 900.0}, own=True)
    _equal(mine, theirs)
    # (and they did change the run: the stiffer wall and softer hand move the slave otherwise)
    assert np.abs(mine["x_s"] - builtin["x_s"]).max() > 1e-6


def test_real_time_assembles_the_variants_arrays(pairs):
    from bilateral.plugins import bilateral_world
    from bilateral.scenarios.worlds import WORLDS

    plug = bl.load_scenario("bilateral-free-contact").with_changes({**CHANGES, **PLUGS})
    got = WORLDS["bilateral"].realtime.assemble([plug])
    want = bilateral_world.world_for([plug]).assemble([plug])
    # the selection band (2 rows) and each plug-in's 2 fields after the world's own rows
    assert got["P"].shape == (bilateral_world.base.N_P + 6, 1)
    np.testing.assert_array_equal(got["P"], want["P"])
    np.testing.assert_array_equal(got["S"], want["S"])


@pytest.mark.parametrize("role, field, ref, says", [
    ("master", "environment.model", "mylab.broken:non_finite", "returns nan at rest"),
    ("slave", "environment.model", "mylab.broken:non_finite", "returns nan at rest"),
    ("slave", "operator.model", WALL, "is EnvironmentPlugin, not a bilateral.plugins.OperatorPlugin")])
def test_a_broken_plugin_is_refused_in_one_line_before_any_socket(
        package, tmp_path, capsys, monkeypatch, role, field, ref, says):  # noqa: F811
    from bilateral.realtime import run

    opened = []
    monkeypatch.setattr(run, "open_udp", lambda *a, **k: opened.append(a))
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    where = ["--listen", "127.0.0.1:9"] if role == "slave" else ["--peer", "127.0.0.1:9"]
    assert main(["rt", role, "bilateral-free-contact", *where, "--key", str(key),
                 "--out", str(tmp_path / "o"), "--set", f"{field}={ref}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and ref in err and says in err, err
    assert not opened and not (tmp_path / "o").exists()
