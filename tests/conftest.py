"""Shared fixtures: scenario variants used by several tests."""

from __future__ import annotations

import pytest

import bilateral as bl

FRICTIONLESS = {
    "master.coulomb_n": 0.0, "master.static_n": 0.0,
    "slave.coulomb_n": 0.0, "slave.static_n": 0.0,
    "estimators.known_coulomb_n": 0.0,
}

# both devices free, no hand, slave 1 mm behind: only the differential mode moves
FREE_OFFSET = {
    **FRICTIONLESS,
    "environment.enabled": False,
    "operator.hand_mass_kg": 0.0,
    "operator.hand_stiffness_n_per_m": 0.0,
    "operator.hand_damping_n_s_per_m": 0.0,
    "operator.intent": "hold",
    "slave.initial_position_m": 0.001,
    "sim.duration_s": 0.5,
}


@pytest.fixture(scope="session")
def base() -> bl.Scenario:
    return bl.load_scenario("bilateral-free-contact")


# -- the wall-clock tests: a marker, so that they run alone (the README's command) ----------------
#
# Tests that run loops against the wall clock (real-time sides, hardware emulators' threads,
# the live view and its browser) are marked ``wall_clock``. The README's test command runs
# everything else on two workers (``pytest -n 2 -m "not wall_clock"``) and then these in one
# process with nothing beside them (``pytest -m wall_clock``), as a serial run does: beside a
# second worker they met its load. Grouped on one worker of two (``--dist loadgroup``), the
# 500 ms loopback run skipped ticks while the other worker compiled, and its static ratio left
# the loaded-machine band (1 run in 3). The split is by file: every test of these files is
# marked, whatever its own kind. A plain ``pytest`` runs all of them, in one process.
WALL_CLOCK_FILES = ("test_rt_", "test_hw_", "test_view_")
WALL_CLOCK_ALSO = {"test_cli_out_errors.py"}


def pytest_configure(config):
    config.addinivalue_line("markers", "wall_clock: runs loops against the wall clock (run alone)")


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.path.name
        if name.startswith(WALL_CLOCK_FILES) or name in WALL_CLOCK_ALSO:
            item.add_marker(pytest.mark.wall_clock)
