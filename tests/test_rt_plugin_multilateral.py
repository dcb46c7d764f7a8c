"""A plug-in hand and wall in ``bilateral rt`` of the ``multilateral`` world: its sides in lockstep.

The plug-ins are ``examples/plugin/mylab``'s copies of the built-in blocks (the package fixture
of ``test_plugin_kinds.py``), named per device (``operator.1.model``, ``environment.1.model``);
``test_plugin_multilateral.py`` shows the plugged simulation to be the built-in one bit for
bit. In real time the sides are those of the variant's shape (``worlds/multilateral_rt.py``):
the device whose hand or wall has a plug-in's law steps its half of the variant's physics
phase (``sim/plant_halves.py``). With one period of delay on every link each packet is used at
the tick its plan gives (``test_rt_multilateral.py``), so the sides, ticked in turn on loopback
sockets, must reproduce the simulation *bit for bit* (the check is exact: no tolerance).

Cost: the one-master shape of the variant ``test_plugin_multilateral.py`` compiles (its
simulated loop, the same key), and the sides' steps and plugged halves, compiled per process
(a shape's rows are built at run time, so those entries cannot be cached with a file).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_plugin_kinds import HAND, WALL, package  # noqa: F401  (the package fixture)
from test_rt_loopback import KEY_HEX
from test_rt_multilateral import ONE_TICK, PERIOD_S, lockstep  # noqa: F401  (the fixture)

import bilateral as bl
from bilateral.cli import main
from bilateral.realtime.side import RUN
from bilateral.realtime.trajectory import device_tag

# test_plugin_multilateral.py's run: multilateral-2m1s with its first master alone, 1 s, the
# slave's wall moved to 1 mm so that the slave presses it within the run (the intent starts at
# 0.5 s); the master's hand and the slave's wall plugged, their sections the preset's values
CHANGES = {"devices.masters": 1, "sim.duration_s": 1.0, "environment.1.position_m": 0.001}
PLUGS = {"environment.1.model": WALL, "spring_damper.stiffness_n_per_m": 5000.0,
         "spring_damper.damping_n_s_per_m": 20.0, "operator.1.model": HAND}


def test_the_sides_run_a_plugin_hand_and_wall_as_the_simulation_bit_for_bit(package, lockstep):  # noqa: F811
    import rt_helpers as h

    from bilateral.realtime.worlds import world_sides

    cfg = h.config({**CHANGES, **ONE_TICK, **PLUGS}, {"realtime.soft_start_s": 0.0},
                   scenario="multilateral-2m1s")
    run = lockstep(cfg)
    # both devices step the variant's own halves (the plug-ins' laws), not the shared ones
    own = world_sides(bl.load_scenario("multilateral-2m1s").with_changes(CHANGES))
    for name, side in run.sides.items():
        steps = world_sides(cfg.scenario)[name]
        assert steps.plant is not own[name].plant and side.device._advance is steps.advance
    got = run.step(int(round(cfg.scenario.sim.duration_s / PERIOD_S)) - 1)
    for name, side in run.sides.items():
        assert side.mode == RUN and side.causes == 0, (name, side.causes)
    sim = bl.simulate(cfg.scenario)
    n = got["slave.1"].size
    # a device's position at tick k (its plant advanced to the tick's start) is the simulation's
    for name in run.names:
        np.testing.assert_array_equal(got[name], sim[f"x_{device_tag(name)}"][0][:n], err_msg=name)
    # both blocks acted: the wall pushed back, the hand moved its master past the wall's 1 mm
    assert np.abs(sim["f_env_s1"][0][:n]).max() > 0.5 and np.abs(sim["f_op_m1"][0][:n]).max() > 0.3
    assert got["slave.1"].max() > CHANGES["environment.1.position_m"]


@pytest.mark.parametrize("field", ["environment.1.model", "operator.1.model"])
def test_a_broken_plugin_is_refused_in_one_line_before_any_socket(
        package, tmp_path, capsys, monkeypatch, field):  # noqa: F811
    from bilateral.realtime import run

    opened = []
    monkeypatch.setattr(run, "open_udp", lambda *a, **k: opened.append(a))
    key = tmp_path / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    ref = "mylab.broken:non_finite" if field.startswith("environment") else "mylab.broken:tuple_hand"
    assert main(["rt", "slave.1", "multilateral-2m1s", "--listen", "127.0.0.1:9", "--key", str(key),
                 "--out", str(tmp_path / "o"), "--set", f"{field}={ref}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and ref in err, err
    assert not opened and not (tmp_path / "o").exists()
