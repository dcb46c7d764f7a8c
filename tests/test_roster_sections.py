"""Scenario sections that follow a roster: ``[master.1]``, ``[master.2]`` for several of a role.

A world whose roster has several devices of a role names their sections by the
devices' names (``bilateral.sim.roster.Device.name``); TOML reads ``[master.1]`` as a
nested table, the scenario flattens it back, dotted keys (``master.2.mass_kg``) reach
its fields, and every error is the usual one line. Checked on a world registered for
the test (two masters and a slave; no shipped world has several of a role yet).
"""

from __future__ import annotations

import pytest

from bilateral.devices import EstimatorParams
from bilateral.errors import ConfigError
from bilateral.plants.motor import EncoderParams, MotorParams
from bilateral.scenarios import schema
from bilateral.scenarios.worlds import WORLDS, World
from bilateral.sim.params import SimParams
from bilateral.sim.roster import Device, Roster

TRIO = Roster(Device("master", 1, "hand"), Device("master", 2, "hand"), Device("slave", load="wall"))


@pytest.fixture
def trio_world(monkeypatch):
    sections = {"sim": SimParams, **{name: MotorParams for name in TRIO.names},
                "encoder": EncoderParams, "estimators": EstimatorParams}
    world = World("trio-test", "two masters and a slave (test only)", sections,
                  simulate=None, metrics=None, metrics_module=None, figures=None)
    monkeypatch.setitem(WORLDS, "trio-test", world)
    return world


TEXT = """
world = "trio-test"
[master.1]
mass_kg = 0.7
[master.2]
mass_kg = 0.9
initial_position_m = 0.01
[slave]
mass_kg = 0.6
"""


def test_sections_named_by_the_roster_load_from_toml(trio_world):
    sc = schema.Scenario.from_toml(TEXT)
    assert list(sc.sections)[:4] == ["sim", "master.1", "master.2", "slave"]
    assert sc.get("master.1.mass_kg") == 0.7
    assert sc.get("master.2.initial_position_m") == 0.01
    assert sc.sections["slave"].mass_kg == 0.6


def test_they_write_and_load_back_equal(trio_world):
    sc = schema.Scenario.from_toml(TEXT)
    text = sc.to_toml()
    assert "[master.1]" in text and "[master.2]" in text
    assert schema.Scenario.from_toml(text) == sc
    assert schema.Scenario.from_dict(sc.to_dict()) == sc


def test_a_dotted_key_changes_one_device(trio_world):
    sc = schema.Scenario.from_toml(TEXT)
    new = sc.with_changes({"master.2.mass_kg": 1.2})
    assert new.get("master.2.mass_kg") == 1.2 and new.get("master.1.mass_kg") == 0.7
    assert new.sections["master.1"] is sc.sections["master.1"]


def test_errors_name_the_device_section(trio_world):
    sc = schema.Scenario.from_toml(TEXT)
    with pytest.raises(ConfigError, match=r"^master\.1\.mass_kg: -1\.0 is out of range"):
        sc.with_changes({"master.1.mass_kg": -1.0})
    with pytest.raises(ConfigError, match=r"master\.3\.mass_kg: unknown key.*master\.1, master\.2"):
        sc.get("master.3.mass_kg")
    with pytest.raises(ConfigError, match=r"^master\.2\.weight: unknown key"):
        schema.Scenario.from_toml(TEXT.replace("initial_position_m = 0.01", "weight = 1"))
    with pytest.raises(ConfigError, match=r"^master: unknown key for world 'trio-test'"):
        schema.Scenario.from_toml(TEXT + "\n[master.3]\nmass_kg = 1.0\n")


def test_split_key_only_takes_a_section_that_exists():
    assert schema.split_key("master.1.mass_kg", {"master.1": 0}) == ("master.1", "mass_kg")
    assert schema.split_key("master.mass_kg", {"master": 0}) == ("master", "mass_kg")
    assert schema.split_key("controller.force_gain", {"controller": 0}) == ("controller", "force_gain")
