"""Rotary axes: ``sim.axis_kind = "rotary"`` changes the units printed and recorded, never a value."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rt_helpers import config

import bilateral as bl
from bilateral.cli import run_scenario
from bilateral.errors import ConfigError
from bilateral.parameters import ROTARY_UNITS, unit_for

SHORT = {"sim.duration_s": 0.3}


def _line(toml: str, section: str, key: str) -> str:
    block = toml.split(f"[{section}]\n", 1)[1]
    return next(ln for ln in block.splitlines() if ln.startswith(f"{key} ="))


@pytest.mark.parametrize("name", ["rotary-bilateral", "rotary-network"])
def test_a_rotary_preset_is_its_linear_twin_with_the_same_numbers_bit_for_bit(name):
    rotary = bl.load_scenario(name).with_changes(SHORT)
    linear = rotary.with_changes({"sim.axis_kind": "linear"})
    assert rotary.sim.axis_kind == "rotary"
    a, b = bl.simulate(rotary), bl.simulate(linear)
    assert a.names == b.names
    for signal in ["t", *a.names]:
        np.testing.assert_array_equal(a[signal], b[signal], err_msg=signal)
    # ... and only the units differ
    assert a.units["x_m"] == "rad" and b.units["x_m"] == "m"
    assert a.units["f_op"] == "N·m" and a.units["i_m"] == "A" and a.units["t"] == "s"


def test_show_prints_rotary_units_for_the_fields_that_have_them():
    rotary = bl.load_scenario("rotary-bilateral")
    text, lin = rotary.to_toml(), rotary.with_changes({"sim.axis_kind": "linear"}).to_toml()
    expect = {("master", "mass_kg"): ("kg·m²", "kg"),
              ("master", "force_constant_n_per_a"): ("N·m/A", "N/A"),
              ("master", "coulomb_n"): ("N·m", "N"),
              ("master", "viscous_n_s_per_m"): ("N·m·s/rad", "N s/m"),
              ("sim", "runaway_position_m"): ("rad", "m"),
              ("sim", "runaway_velocity_m_s"): ("rad/s", "m/s"),
              ("sim", "period_s"): ("s", "s")}
    for (section, key), (rot, linear) in expect.items():
        assert _line(text, section, key).split("; allowed ")[1].split(";")[0].endswith(f" {rot}")
        assert _line(lin, section, key).split("; allowed ")[1].split(";")[0].endswith(f" {linear}")
    # the values are the same text: only comments differ
    strip = [ln.split("#")[0].rstrip() for ln in text.splitlines()]
    assert [ln.split("#")[0].rstrip() for ln in lin.splitlines()] == [
        s.replace('axis_kind = "rotary"', 'axis_kind = "linear"') for s in strip]
    # a filter's pole stays rad/s, a length's unit becomes rad; nothing else is renamed
    assert unit_for("rad/s", "rotary") == "rad/s" and unit_for("m", "rotary") == "rad"
    assert all(unit_for(u) == u for u in ROTARY_UNITS)


def test_metrics_json_and_trajectory_metadata_are_rotary(tmp_path, capsys):
    folder = run_scenario("rotary-bilateral", SHORT, tmp_path / "r", figures=False, quiet=False)
    table = capsys.readouterr().out
    payload = json.loads((folder / "metrics.json").read_text())
    assert payload["units"]["position_error_rms_m"] == "rad"
    assert payload["units"]["peak_operator_force_n"] == "N·m"
    assert "position_error_rms_m" in table and " rad" in table and "N·m" in table
    with np.load(folder / "trajectory.npz") as data:
        units = json.loads(str(data["_units"]))
    assert units["x_m"] == "rad" and units["v_m"] == "rad/s" and units["f_env"] == "N·m"
    head = (folder / "trajectory.csv").read_text().splitlines()[0]
    assert "x_m [rad]" in head and "f_op [N·m]" in head
    # the linear preset's stay linear
    lin = run_scenario("bilateral-free-contact", SHORT, tmp_path / "l", figures=False, quiet=True)
    assert json.loads((lin / "metrics.json").read_text())["units"]["position_error_rms_m"] == "m"


def test_axis_kind_is_a_choice_and_shared_by_all_axes():
    with pytest.raises(ConfigError) as err:
        bl.load_scenario("rotary-bilateral").with_changes({"sim.axis_kind": "helical"})
    assert err.value.key == "sim.axis_kind" and "'linear', 'rotary'" in str(err.value)


@pytest.mark.parametrize(("scenario", "query", "want"), [
    ("rotary-bilateral", "axis_kind=linear", "'linear'"),
    ("bilateral-free-contact", "", "'rotary'"),  # the spec's default: a servo is rotary
])
def test_a_device_of_the_other_axis_kind_is_refused_in_one_line(scenario, query, want):
    from bilateral.hardware.registry import make_device

    cfg = config({"environment.enabled": False}, scenario=scenario)
    spec = f"can:kind?interface=virtual&emulate=1&ids=1&{query}".rstrip("&")
    with pytest.raises(ConfigError) as err:
        make_device(spec, cfg, "slave")
    text = str(err.value)
    assert err.value.key == "device.axis_kind" and "\n" not in text
    assert want in text and f"sim.axis_kind = {cfg.scenario.sim.axis_kind!r}" in text


def _labels_of_saved_figures(monkeypatch) -> list[str]:
    """Every axis label and title of the figures saved from now on (a spy on ``savefig``)."""
    from matplotlib.figure import Figure

    seen: list[str] = []
    original = Figure.savefig

    def spy(fig, *args, **kwargs):
        for ax in fig.get_axes():
            seen.extend([ax.get_xlabel(), ax.get_ylabel(), ax.get_title()])
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    return seen


@pytest.mark.parametrize(("name", "linear_twin", "want"), [
    ("rotary-bilateral", "bilateral-free-contact", ("[mrad]", "[µrad]", "[N·m]")),
    ("rotary-network", "delay-step", ("position (mrad)", "error (mrad)")),   # no force panel
])
def test_a_rotary_run_labels_its_figures_in_rad_and_newton_metres(name, linear_twin, want, tmp_path,
                                                                  monkeypatch):
    seen = _labels_of_saved_figures(monkeypatch)
    run_scenario(name, SHORT, tmp_path / "r", figures=True, quiet=True)
    rotary = " ".join(seen)
    assert all(w in rotary for w in want), rotary
    # no linear unit left in a bracket: [mm], (mm), [µm], [N], (N), ...
    for unit in ("mm", "µm", "m", "N", "mm/s", "m/s"):
        assert f"[{unit}]" not in rotary and f"({unit})" not in rotary, (unit, rotary)
    seen.clear()
    run_scenario(linear_twin, SHORT, tmp_path / "l", figures=True, quiet=True)
    linear = " ".join(seen)
    assert "mm" in linear and "rad" not in linear.replace("rad/s", "") and "N·m" not in linear


def test_label_units_map_only_bracketed_linear_units():
    from bilateral.plot.units import label_in_units

    assert label_in_units("position [mm]", "rotary") == "position [mrad]"
    assert label_in_units("operator force $f_{op}$ (N)", "rotary") == "operator force $f_{op}$ (N·m)"
    assert label_in_units(r"$x_m - \alpha x_s$ [µm]", "rotary") == r"$x_m - \alpha x_s$ [µrad]"
    assert label_in_units("|Z_t| (N s/m)", "rotary") == "|Z_t| (N·m·s/rad)"
    assert label_in_units("h22 (m/(N s))", "rotary") == "h22 (rad/(N·m·s))"
    # time, frequency and dimensionless labels, and linear axes, are unchanged
    for text in ("time [s]", "frequency (Hz)", "age (ms)", "Nominal [N] mass"):
        assert label_in_units(text, "rotary") == text.replace("[N]", "[N·m]")
    assert label_in_units("position [mm]", "linear") == "position [mm]"


@pytest.mark.parametrize(("key", "value", "unit"), [
    ("master.coulomb_n", -1.0, "N·m"), ("master.viscous_n_s_per_m", -1.0, "N·m·s/rad"),
    ("master.mass_kg", [0.01, -1.0], "kg·m²"), ("encoder.resolution_m", 1.0, "rad"),
    ("sim.runaway_position_m", "far", "rad"),
])
def test_a_bad_value_in_a_rotary_scenario_names_the_rotary_unit(key, value, unit, capsys):
    from bilateral.cli import main

    rotary = bl.load_scenario("rotary-bilateral")
    with pytest.raises(ConfigError) as err:
        rotary.with_changes({key: value})
    text = str(err.value)
    assert text.startswith(key) and "\n" not in text and text.endswith(f" {unit})"), text
    # the same key in a linear scenario keeps the linear unit; TOML files and --set agree
    with pytest.raises(ConfigError) as lin:
        rotary.with_changes({"sim.axis_kind": "linear", key: value})
    assert f" {unit})" not in str(lin.value) and str(lin.value).startswith(key)
    data = rotary.to_dict()
    section, field = key.split(".")
    data[section][field] = value
    with pytest.raises(ConfigError) as from_file:
        bl.Scenario.from_dict(data)
    assert str(from_file.value) == text
    arg = json.dumps(value) if not isinstance(value, str) else value
    assert main(["show", "rotary-bilateral", "--set", f"{key}={arg}"]) == 2
    assert f" {unit})" in capsys.readouterr().err
