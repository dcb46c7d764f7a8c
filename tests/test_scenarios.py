"""Scenarios: presets, TOML round trip, validation with clear errors."""

from __future__ import annotations

import pytest

import bilateral as bl
from bilateral import ConfigError


def test_presets_load_and_round_trip_through_toml():
    for sc in bl.list_scenarios():
        again = bl.Scenario.from_toml(sc.to_toml())
        assert again == sc
        assert sc.summary and sc.figure


def test_resolved_toml_documents_every_default_with_its_source(base):
    text = base.to_toml()
    assert "static_n = 0.5" in text and "0.5 N" in text  # thesis §2.1.4
    assert "max_force_n = 12.0" in text and "12 N" in text
    assert "period_s = 0.001" in text


def test_a_boolean_field_allows_true_and_false_not_a_range(base):
    line = next(ln for ln in base.to_toml().splitlines() if ln.startswith("enabled = "))
    assert line.rstrip().endswith("allowed true, false") or "allowed true, false;" in line
    assert "inf" not in line
    with pytest.raises(ConfigError) as err:
        base.with_changes({"environment.enabled": 1})
    assert err.value.allowed == "true, false"
    for sc in bl.list_scenarios():  # no flag of any world reads as a number range
        for ln in sc.to_toml().splitlines():
            if ln.split("#")[0].strip().endswith(("= true", "= false")):
                assert "allowed true, false" in ln, ln


def test_with_changes_validates_and_coerces(base):
    sc = base.with_changes({"controller.force_gain": 2})
    assert sc.controller.force_gain == 2.0 and isinstance(sc.controller.force_gain, float)


@pytest.mark.parametrize("key, value, allowed", [
    ("controller.force_gain", -1.0, "[0, 1000]"),
    ("controller.decay_rate_rad_s", 0.0, "(0, 10000]"),
    ("sim.substeps", 5, "[10, 10000]"),
    ("sim.substeps", 10.5, "[10, 10000]"),
    ("estimators.velocity_source", "magic", "'pseudo_derivative', 'exact'"),
    ("environment.enabled", "yes", "true, false"),
    ("master.mass_kg", float("nan"), "(0, 1000] kg"),
])
def test_bad_values_name_the_key_and_the_allowed_range(base, key, value, allowed):
    with pytest.raises(ConfigError) as info:
        base.with_changes({key: value})
    assert info.value.key == key
    assert allowed in str(info.value)


def test_unknown_keys_are_refused_with_the_known_ones(base):
    with pytest.raises(ConfigError) as info:
        base.with_changes({"controller.gain": 1.0})
    assert info.value.key == "controller.gain"
    assert "force_gain" in str(info.value)
    with pytest.raises(ConfigError):
        bl.Scenario.from_toml("[controler]\nforce_gain = 1.0\n")


def test_stiffness_too_high_for_the_substep_is_refused(base):
    with pytest.raises(ConfigError) as info:
        base.with_changes({"environment.stiffness_n_per_m": 1e7})
    assert info.value.key == "environment.stiffness_n_per_m"
    assert "sim.substeps" in str(info.value)
    base.with_changes({"environment.stiffness_n_per_m": 1e7, "sim.substeps": 200})


def test_batch_with_different_structure_is_refused(base):
    with pytest.raises(ConfigError) as info:
        bl.simulate([base, base.with_changes({"sim.duration_s": 1.0})])
    assert info.value.key == "sim.duration_s"


def test_load_scenario_from_a_file(tmp_path, base):
    path = tmp_path / "mine.toml"
    path.write_text(base.with_changes({"controller.force_gain": 2.0}).to_toml())
    assert bl.load_scenario(path).controller.force_gain == 2.0
    with pytest.raises(ConfigError):
        bl.load_scenario(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("[sim\n")
    with pytest.raises(ConfigError):
        bl.load_scenario(tmp_path / "bad.toml")


def test_waypoints_must_match(base):
    with pytest.raises(ConfigError) as info:
        bl.simulate(base.with_changes({"operator.waypoint_times_s": [0.0, 1.0]}))
    assert info.value.key == "operator.waypoint_times_s"


def test_unknown_world_names_the_key_and_the_worlds():
    with pytest.raises(ConfigError) as info:
        bl.Scenario.from_dict({"world": "moon"})
    assert info.value.key == "world" and "bilateral" in info.value.allowed


def test_section_of_another_world_is_refused(base):
    data = base.to_dict()
    data["grasp_object"] = {}
    with pytest.raises(ConfigError) as info:
        bl.Scenario.from_dict(data)
    assert info.value.key == "grasp_object" and "controller" in info.value.allowed


def test_resolved_toml_names_its_world(base):
    assert base.to_toml().startswith('world = "bilateral"')
    assert bl.Scenario.from_toml(base.to_toml()).world == "bilateral"
