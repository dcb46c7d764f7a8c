"""``stability`` and ``transparency`` with plug-in blocks and with a measured table wall.

The plug-ins are ``examples/plugin/mylab`` copied into a temporary folder (the fixture of
``tests/test_plugin_kinds.py``): ``walls:spring_damper``, ``hands:grip`` and ``net:observer_pd``
are the built-in linear wall, hand and network controller written again. The network world's
margins of a plugged scenario come from the Jacobians of the compiled sample of its variant
(``analysis/network_loop.py``); those of the copies must be the built-in's. Bit for bit where
the state layout is the same; to rounding where the controller's copy adds its own state band
(the built-in's rows keep running beside it, unobserved), so the linear algebra runs on other
matrices: measured 1e-14 relative, asserted at 1e-10 (the margin is a smooth function of the
Jacobians' entries, each exact to a few ulps). One variant, with all three plug-ins (the one
``test_plugin_kinds.py`` compiles), serves the file.

A table wall is linearised at the contact operating point, 1 cm deep, with the slope of the
segment holding it (``analysis/local_wall.py``). On the linear wall's line at dyadic points its
slopes are the stiffness exactly, so every figure is the linear wall's bit for bit; a curve of
two slopes gives the figures of the linear wall with the second slope, exactly (its slope is a
quotient of dyadic numbers).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_plugin_kinds import HAND, NET, WALL, _base, package  # noqa: F401  (the package fixture)

import bilateral as bl
from bilateral.cli import main
from bilateral.errors import ConfigError

RTOL = 1e-10  # the module docstring: a copy with its own state band, to rounding
# a coarser frequency grid than the CLI's 20001 points: each crossing is refined by bisection
# to 2^-40 of a grid step, so the margins do not depend on it (only that the crossings are seen)
GRID = 2001
# delayed force feedback (eq 78) into a soft wall: a finite margin in contact (45 ms)
SOFT = {"force.feedback": "delayed", "environment.stiffness_n_per_m": 100.0}


def _plug(base, stiffness):
    return base.with_changes({"environment.model": WALL, "spring_damper.stiffness_n_per_m": stiffness,
                              "spring_damper.damping_n_s_per_m": base.environment.damping_n_s_per_m,
                              "operator.model": HAND, "controller.law": NET})


@pytest.fixture(scope="module")
def soft(package):  # noqa: F811
    base = _base().with_changes(SOFT)
    return base, _plug(base, 100.0)


def _same(mine: dict, theirs: dict) -> None:
    assert mine.keys() == theirs.keys()
    for key, value in theirs.items():
        if isinstance(value, float):
            assert mine[key] == pytest.approx(value, rel=RTOL, abs=0.0), key
        elif isinstance(value, list):
            np.testing.assert_allclose(mine[key], value, rtol=RTOL, atol=0.0, err_msg=key)
        else:
            assert mine[key] == value, key


def test_the_compiled_loop_is_the_discrete_loop_of_the_builtin_kernels():
    """On the built-in blocks the compiled sample's loop gain is discrete_loop's ``L0``.

    Both are exact Jacobians of the same arithmetic (the compiled sample, and its kernels
    called by name); they differ by rounding only once the motors' stick band is gone (below
    ``stick_velocity_m_s`` a motor drops its viscous term, which discrete_loop's unit
    perturbations never reach and a 0.1 mm/s one would) and the master does not depend on
    the slave (no force feedback: discrete_loop holds the master at rest). Gains raised to
    3000 A/m, 0.5 A s/m so that the margin is finite (0.46 ms) and its crossings are checked.
    """
    from bilateral.analysis.discrete_loop import discrete_margin
    from bilateral.analysis.network_loop import network_margin

    sc = _base().with_changes({"slave.stick_velocity_m_s": 1e-12, "master.stick_velocity_m_s": 1e-12,
                               "controller.position_gain_a_per_m": 3000.0,
                               "controller.velocity_gain_a_s_per_m": 0.5})
    # (discrete_margin's own grid: sup |L| is the grid's largest value)
    mine, theirs = network_margin(sc, contact=False, n_grid=20001), discrete_margin(sc, n_grid=20001)
    assert math.isfinite(theirs["margin_s"]) and theirs["margin_s"] > 0
    for key in ("margin_s", "sup_loop_gain"):
        assert mine[key] == pytest.approx(theirs[key], rel=1e-9), key
    np.testing.assert_allclose(mine["crossing_rad_s"], theirs["crossing_rad_s"], rtol=1e-9)
    assert mine["open_loop_spectral_radius"] == pytest.approx(
        max(theirs["slave_spectral_radius"], theirs["master_spectral_radius"]), rel=1e-9)


@pytest.mark.parametrize("contact", [False, True])
def test_plugin_copies_give_the_builtin_margins(soft, contact):
    from bilateral.analysis.network_loop import network_margin

    base, plug = soft
    theirs = network_margin(base, contact, n_grid=GRID)
    _same(network_margin(plug, contact, n_grid=GRID), theirs)
    if contact:
        # the hand, the wall and the master's force loop are in it: a finite margin
        assert 0 < theirs["margin_s"] < math.inf
    else:
        assert theirs["delay_independent"]


def test_a_plugin_walls_own_stiffness_moves_the_margin_as_the_builtins(soft):
    from bilateral.analysis.network_loop import network_margin

    base, plug = soft
    stiff = network_margin(_plug(base, 300.0), True, n_grid=GRID)
    _same(stiff, network_margin(base.with_changes({"environment.stiffness_n_per_m": 300.0}), True,
                                n_grid=GRID))
    assert stiff["margin_s"] < network_margin(plug, True, n_grid=GRID)["margin_s"]


def test_stability_of_a_plugged_scenario_says_what_it_does_not_analyse(soft, tmp_path, capsys):
    from bilateral.analysis.stability import COMPILED_TESTS, TESTS, not_applicable, stability_report

    _base_sc, plug = soft
    verdicts = stability_report(plug)
    assert [v.test for v in verdicts] == list(COMPILED_TESTS)
    skipped = not_applicable(plug)
    assert set(skipped) == set(TESTS)
    assert all("not the plug-in" in why and NET in why for why in skipped.values())
    # without a wall there is no contact to linearise
    free = plug.with_changes({"environment.enabled": False})
    assert [v.test for v in stability_report(free)] == ["compiled_loop_free"]
    assert "environment.enabled" in not_applicable(free)["compiled_loop_contact"]
    # a closed-form model of the built-in blocks is refused in one line, not run on them
    with pytest.raises(ConfigError, match="thesis_lmi") as err:
        stability_report(plug, ["thesis_lmi"])
    assert "\n" not in str(err.value)
    path = tmp_path / "plug.toml"
    path.write_text(free.to_toml())
    assert main(["stability", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [t["test"] for t in out["tests"]] == ["compiled_loop_free"]
    assert set(out["not_applicable"]) == {*TESTS, "compiled_loop_contact"}
    assert main(["stability", str(path)]) == 0
    text = capsys.readouterr().out
    assert "not analysed: thesis_lmi" in text and f"controller.law {NET}" in text


def test_the_compiled_loops_map_of_the_copies_is_the_builtins(soft, tmp_path, capsys):
    # the map of a plugged scenario is the compiled loop's margin at each point (one sample's
    # Jacobian each): over the plug-in controller's own gains, the built-in's map over its own
    from bilateral.analysis.stability_map import stability_map
    from bilateral.plugins.registry import KINDS_LOADED

    base, plug = soft
    section = KINDS_LOADED[NET].name
    ranges = ((1000.0, 4000.0), (0.3, 3.0))  # finite margins where K_Pc is high and K_Dc low
    keys = ("position_gain_a_per_m", "velocity_gain_a_s_per_m")
    mine = stability_map(plug, f"{section}.{keys[0]}", ranges[0], f"{section}.{keys[1]}", ranges[1],
                         n=3, model="compiled_loop")
    theirs = stability_map(base, f"controller.{keys[0]}", ranges[0], f"controller.{keys[1]}",
                           ranges[1], n=3, model="compiled_loop")
    np.testing.assert_allclose(mine["margin_s"], theirs["margin_s"], rtol=RTOL, atol=0.0)
    np.testing.assert_array_equal(mine["stable"], theirs["stable"])
    assert np.unique(theirs["margin_s"]).size > 1  # the gains move the margin over the map
    # the closed-form models are the built-in blocks': refused for it in one line, naming the way
    with pytest.raises(ConfigError, match="compiled_loop"):
        stability_map(plug, f"{section}.{keys[0]}", ranges[0], f"{section}.{keys[1]}", ranges[1], n=3)
    path = tmp_path / "plug.toml"
    path.write_text(plug.to_toml())
    argv = ["stability", str(path), "--map", f"{section}.{keys[0]}=1000:4000",
            f"{section}.{keys[1]}=0.3:3", "--n", "3", "--model", "compiled_loop", "--out",
            str(tmp_path / "map"), "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["map"]["model"] == "compiled_loop" and (tmp_path / "map" / "stability_map.png").exists()


def test_a_sweeps_stability_of_a_plugged_point_is_the_compiled_loops(soft):
    # a sweep's stability columns (sweeps/chunk.py) take the built loop's closed form for the
    # built-in blocks and the compiled loop's exact margin where a point names a plug-in
    from bilateral.analysis.network_loop import network_margin
    from bilateral.analysis.stability_map import point_stability
    from bilateral.sweeps.chunk import _stability

    base, plug = soft
    stiff = {"controller.position_gain_a_per_m": 4000.0, "controller.velocity_gain_a_s_per_m": 0.3}
    from bilateral.plugins.registry import KINDS_LOADED

    section = KINDS_LOADED[NET].name
    stiff_plug = plug.with_changes({f"{section}.{k.partition('.')[2]}": v for k, v in stiff.items()})
    got = _stability({0: base.with_changes(stiff), 1: stiff_plug}, 2)
    assert got["delay_margin_s"][0] == point_stability([base.with_changes(stiff)], "real_loop")["margin_s"][0]
    compiled = network_margin(stiff_plug, contact=False)
    assert math.isfinite(compiled["margin_s"])
    assert got["delay_margin_s"][1] == pytest.approx(compiled["margin_s"], rel=1e-12)


@pytest.mark.parametrize("argv", [
    ["stability", "{path}", "--map", "controller.position_gain_a_per_m=100:2000",
     "controller.velocity_gain_a_s_per_m=1:4", "--out", "{out}"],
    ["transparency", "{path}", "--measure", "--out", "{out}"],
])
def test_the_refusals_that_stay_are_one_line(soft, tmp_path, capsys, argv):
    # the map's closed-form models are the built-in blocks'; the identified matrix presses the wall
    _base_sc, plug = soft
    path = tmp_path / "plug.toml"
    path.write_text(plug.to_toml())
    assert main([a.format(path=path, out=tmp_path / "out") for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and ("is a plug-in" in err or "needs a linear wall" in err), repr(err)


# -- a measured table wall, linearised at its local slope 1 cm deep ---------------------------
LINE_P = np.arange(5) * 2.0**-10  # dyadic knots: every product and quotient below is exact
TWO_SLOPE = (np.array([0.0, 2.0**-8, 2.0**-6]), (100.0, 300.0))  # 1 cm is on the second (300 N/m)
FEW_HZ = np.array([0.5, 2.0, 10.0])


def _table(tmp_path, name, p, f):
    path = tmp_path / f"{name}.csv"
    rows = "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(p, f, strict=True))
    path.write_text("p [m],f [N]\n" + rows)  # (repr: the floats round-trip)
    return {"environment.model": "table", "environment.curve_file": str(path)}


def _line(tmp_path, k):
    return _table(tmp_path, f"line{k:g}", LINE_P, k * LINE_P)


def _two_slopes(tmp_path):
    p, (s1, s2) = TWO_SLOPE
    return _table(tmp_path, "two", p, np.array([0.0, s1 * p[1], s1 * p[1] + s2 * (p[2] - p[1])]))


def test_a_table_gives_the_force_loops_margin_of_its_local_slope(tmp_path):
    from bilateral.analysis.stability import FORCE_TESTS, stability_report

    sc = bl.load_scenario("delay-force-local")  # the hand's force loop (eq 78) on a 100 N/m wall
    k = sc.environment.stiffness_n_per_m

    def verdicts(s):
        return [v.to_json() for v in stability_report(s, list(FORCE_TESTS))]

    assert verdicts(sc.with_changes(_line(tmp_path, k))) == verdicts(sc)
    two = verdicts(sc.with_changes(_two_slopes(tmp_path)))
    assert two == verdicts(sc.with_changes({"environment.stiffness_n_per_m": TWO_SLOPE[1][1]}))
    assert two != verdicts(sc)  # (the slope at the operating point, not the first one)


def test_a_table_on_the_line_is_the_linear_wall_in_the_compiled_loop(tmp_path):
    from bilateral.analysis.teleop_loop import loop_model

    base = bl.load_scenario("teleop-pp")
    table = base.with_changes(_line(tmp_path, base.environment.stiffness_n_per_m))
    for mine, theirs in zip(loop_model(table, True), loop_model(base, True), strict=True):
        np.testing.assert_array_equal(mine, theirs)


def test_transparency_against_a_table_is_against_its_local_slope(tmp_path):
    from bilateral.analysis.transparency import transparency_report

    def report(s, point="rest"):
        return transparency_report(s, FEW_HZ, table_hz=(1.0,), operating_point=point)

    # teleop: the wall is a termination; Z_t against it takes the slope 1 cm deep
    base = bl.load_scenario("teleop-pp")
    k = base.environment.stiffness_n_per_m
    mine, theirs = report(base.with_changes(_line(tmp_path, k))), report(base)
    assert mine["environments"]["scenario_wall"] == theirs["environments"]["scenario_wall"]
    np.testing.assert_array_equal(mine["z_t"]["scenario_wall"], theirs["z_t"]["scenario_wall"])
    assert mine["perceived"] == theirs["perceived"]
    two = report(base.with_changes(_two_slopes(tmp_path)))
    assert two["environments"]["scenario_wall"] == (TWO_SLOPE[1][1], base.environment.damping_n_s_per_m)
    # network, eq 79 in contact: K̂ converges to the slope there (the two-port changes with it)
    net = bl.load_scenario("delay-force-adaptive")
    k = net.environment.stiffness_n_per_m
    np.testing.assert_array_equal(report(net.with_changes(_line(tmp_path, k)), "contact")["h"],
                                  report(net, "contact")["h"])
    np.testing.assert_array_equal(
        report(net.with_changes(_two_slopes(tmp_path)), "contact")["h"],
        report(net.with_changes({"environment.stiffness_n_per_m": TWO_SLOPE[1][1]}), "contact")["h"])


def test_transparency_with_a_plugin_wall_and_hand_is_the_builtins(package):  # noqa: F811
    from bilateral.analysis.transparency import entry_deviation, transparency_report

    def report(s, point="rest"):
        return transparency_report(s, FEW_HZ, table_hz=(1.0,), operating_point=point)

    # the law's central differences, exact to rounding for an affine law: F(p ± h) of ~k p0 =
    # 100 N (teleop-pp's 10 kN/m at 1 cm), each within an ulp (1.4e-14 N), over 2h = 2e-4 m:
    # 1.4e-10 N/m of k = 1e4 and N s/m of d = 20, 7e-12 of d; asserted at 1e-9
    for name, point in (("teleop-pp", "rest"), ("delay-force-adaptive", "contact")):
        base = bl.load_scenario(name)
        env = base.environment
        plug = base.with_changes({"environment.model": WALL,
                                  "spring_damper.stiffness_n_per_m": env.stiffness_n_per_m,
                                  "spring_damper.damping_n_s_per_m": env.damping_n_s_per_m,
                                  "operator.model": HAND})
        mine, theirs = report(plug, point), report(base, point)
        np.testing.assert_allclose(mine["environments"]["scenario_wall"],
                                   theirs["environments"]["scenario_wall"], rtol=1e-9)
        # the hand and the wall are the terminations: the same two-port, but for eq 79's K̂ = the
        # slope (1e-14 off) in contact; compared as the report compares measured with model
        # (entry_deviation: h12, h21 against their ideal magnitude 1; they are 1e-6 here, so
        # their own relative error would weigh the slope's rounding by 1e6)
        assert entry_deviation(mine["h"], theirs["h"]).max() < 1e-9
        np.testing.assert_allclose(mine["z_t"]["scenario_wall"], theirs["z_t"]["scenario_wall"],
                                   rtol=1e-9)


def test_the_network_two_port_with_a_plugin_controller_is_the_builtins(package):  # noqa: F811
    from bilateral.analysis.transparency import entry_deviation, transparency_report

    # the copy's law runs through the variant's hooks with its own state band beside the
    # built-in's (unobserved): the same matrix to rounding, compared as entry_deviation does
    for name, point in (("delay-sine", "rest"), ("delay-force-adaptive", "contact")):
        base = bl.load_scenario(name)
        mine = transparency_report(base.with_changes({"controller.law": NET}), FEW_HZ,
                                   table_hz=(1.0,), operating_point=point)
        theirs = transparency_report(base, FEW_HZ, table_hz=(1.0,), operating_point=point)
        assert entry_deviation(mine["h"], theirs["h"]).max() < 1e-9
    # the plug-in's own gain changes the matrix as the built-in's does
    gain = {"observer_pd.position_gain_a_per_m": 500.0}
    mine = transparency_report(base.with_changes({"controller.law": NET, **gain}), FEW_HZ,
                               table_hz=(1.0,), operating_point=point)
    theirs = transparency_report(base.with_changes({"controller.position_gain_a_per_m": 500.0}),
                                 FEW_HZ, table_hz=(1.0,), operating_point=point)
    assert entry_deviation(mine["h"], theirs["h"]).max() < 1e-9
    assert entry_deviation(mine["h"], transparency_report(base, FEW_HZ, table_hz=(1.0,),
                                                          operating_point=point)["h"]).max() > 1e-3


# two laws finite at rest (the loader's check) whose slopes are not: sqrt(p) is NaN just
# outside the wall (p = -h), and 1/(p - 1 cm) is infinite at the contact analyses' depth
SINGULAR = '''
import math
from dataclasses import dataclass

from numba import njit

from bilateral.parameters import Params, param
from bilateral.plugins import EnvironmentPlugin, rows


@dataclass(frozen=True)
class SingularParams(Params):
    """A gain."""

    gain_n: float = param(1.0, lo=0.0, hi=1e3, unit="N", doc="c", source="a test")


(C,) = rows(SingularParams)


@njit(inline="always")
def root_force(p, c, i, penetration_m, velocity_m_s):
    return p[c + C, i] * math.sqrt(penetration_m)


@njit(inline="always")
def pole_force(p, c, i, penetration_m, velocity_m_s):
    return p[c + C, i] / (penetration_m - 0.01) + velocity_m_s


root = EnvironmentPlugin(name="root", title="a root law", params=SingularParams, law=root_force)
pole = EnvironmentPlugin(name="pole", title="a pole law", params=SingularParams, law=pole_force)
'''


def test_a_plugin_wall_whose_slopes_are_not_finite_is_refused_in_one_line(package):  # noqa: F811
    """Both slope users (the arm's at first contact, the contact analyses' 1 cm deep) share one
    central difference (``plugins/law_slopes.wall_law_slopes``), which refuses a non-finite
    slope naming the law and the point, instead of a NaN stiffness in a report."""
    from bilateral.analysis.local_wall import CONTACT_DEPTH_M, local_wall
    from bilateral.plugins.law_slopes import wall_coefficients

    (package / "mylab" / "singular.py").write_text(SINGULAR)
    base = _base()
    root = base.with_changes({"environment.model": "mylab.singular:root"})
    with pytest.raises(ConfigError) as refused:
        wall_coefficients(root)
    assert str(refused.value).startswith("plug-in mylab.singular:root (mylab.singular.root_force): "
                                         "non-finite slopes k = nan")
    assert "at first contact" in str(refused.value)
    # 1 cm deep the root law has finite slopes: c / (2 sqrt(p)), to the central difference's
    # truncation error h² F'''(p) / 6, relative to F'(p): h² / (8 p²) = 1.25e-5 (h = 0.1 mm, p = 1 cm)
    k, d = local_wall(root, "transparency")
    assert k == pytest.approx(1.0 / (2.0 * math.sqrt(CONTACT_DEPTH_M)), rel=2e-5) and d == 0.0
    pole = base.with_changes({"environment.model": "mylab.singular:pole"})
    with pytest.raises(ConfigError) as refused:
        local_wall(pole, "transparency")
    assert str(refused.value).startswith("plug-in mylab.singular:pole (mylab.singular.pole_force): "
                                         "non-finite slopes")
    assert f"at p = {CONTACT_DEPTH_M} m" in str(refused.value)
