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
