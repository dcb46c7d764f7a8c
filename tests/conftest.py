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


# -- running the suite on two workers (the README's command: ``pytest -n 2 --dist loadgroup``) --
#
# Tests that run loops against the wall clock (real-time sides, hardware emulators' threads,
# the live view and its browser) all go to one worker, one after another, as in a serial run:
# two of them side by side would each be the other's load (SCHED_FIFO sides starve the other
# worker's emulator threads). The other worker runs everything else (simulations, analyses,
# compiles), which is only CPU load to them: the load these tests are written to bear (they
# passed under two busy-looping hogs). The split is by file: every test of these files is in
# the group, whatever its own kind.
WALL_CLOCK_FILES = ("test_rt_", "test_hw_", "test_view_")
WALL_CLOCK_ALSO = {"test_cli_out_errors.py"}


def pytest_collection_modifyitems(config, items):
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        name = item.path.name
        if name.startswith(WALL_CLOCK_FILES) or name in WALL_CLOCK_ALSO:
            item.add_marker(pytest.mark.xdist_group("wall_clock"))
