"""Environment models (plants/environment.py): linear, Hunt-Crossley, layered; all push only.

The kernel tests check each model against its closed form; the world test checks that a
chunk running the contact models gives a linear wall's element the same bits as a chunk
of linear walls only (the fast path), so mixing models in one batch changes nobody.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bilateral as bl
from bilateral.errors import ConfigError
from bilateral.plants.environment import (
    MODEL_HUNT_CROSSLEY,
    MODEL_LAYERED,
    MODEL_LINEAR,
    WallParams,
    contact_force,
    wall_force,
)

FAST = settings(max_examples=40, deadline=None, derandomize=True, database=None)
X_W, K, D = 0.003, 5000.0, 20.0
N_HC, K_N, LAMBDA = 1.5, 3.1e3, 7.5e4
H, K2 = 0.001, 5.0e4


def force(model, x, v, exponent=N_HC, lam=LAMBDA):
    return contact_force(X_W, K, D, model, exponent, K_N, lam, H, K2, 0.0, x, v)


@FAST
@given(pen=st.floats(-0.01, 0.01), v=st.floats(-10.0, 10.0))
def test_linear_model_is_the_wall_force_bit_for_bit(pen, v):
    assert force(MODEL_LINEAR, X_W + pen, v) == wall_force(X_W, K, D, X_W + pen, v)


@FAST
@given(pen=st.floats(-0.01, 0.01), v=st.floats(-10.0, 10.0), n=st.floats(1.0, 3.0))
def test_hunt_crossley_is_its_law_in_contact_and_never_pulls(pen, v, n):
    f = force(MODEL_HUNT_CROSSLEY, X_W + pen, v, exponent=n)
    law = max(pen, 0.0) ** n * (K_N + LAMBDA * v)
    assert f >= 0.0
    if pen > 0.0 and law > 0.0:
        assert f == pytest.approx(law, rel=1e-12)
    else:
        # outside contact, or leaving faster than v = -k_n/λ, where the law would pull
        assert f == 0.0


def test_hunt_crossley_leaving_fast_does_not_pull_and_the_force_is_continuous_at_touch():
    pen = 1e-3
    v_pull = -2.0 * K_N / LAMBDA                 # k_n + λ v = -k_n < 0: the law would pull
    assert force(MODEL_HUNT_CROSSLEY, X_W + pen, v_pull) == 0.0
    # the damping term vanishes with the depth (unlike the linear wall's d v): at depth p the
    # force is at most p^n (k_n + λ |v|), whatever the approach speed
    for p in (1e-9, 1e-12):
        assert force(MODEL_HUNT_CROSSLEY, X_W + p, 1.0) <= p ** N_HC * (K_N + LAMBDA) * (1 + 1e-12)
    assert wall_force(X_W, K, D, X_W + 1e-12, 1.0) == pytest.approx(D * 1.0, rel=1e-6)


@FAST
@given(pen=st.floats(1e-6, 0.01))
def test_layered_slope_is_the_layer_then_the_substrate(pen):
    f = force(MODEL_LAYERED, X_W + pen, 0.0)
    expected = K * pen if pen <= H else K * H + K2 * (pen - H)
    assert f == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_hunt_crossley_without_damping_stores_and_returns_the_impact_energy():
    """A free mass m meets the surface at v0 (no damping): it stops at the depth where
    ½ m v0² = k_n p^(n+1)/(n+1), and leaves at v0. Semi-implicit Euler keeps a modified
    energy within a relative O(ω dt) of the true one (ω² the largest slope over m), so both
    are checked to that order."""
    m, v0, dt = 0.55, 0.05, 1e-6
    p_max = ((N_HC + 1) * m * v0 ** 2 / (2 * K_N)) ** (1 / (N_HC + 1))
    omega = math.sqrt(N_HC * K_N * p_max ** (N_HC - 1) / m)
    x, v, deepest = X_W, v0, X_W
    while x >= X_W or v > 0.0:
        f = force(MODEL_HUNT_CROSSLEY, x, v, lam=0.0)
        v -= f / m * dt
        x += v * dt
        deepest = max(deepest, x)
    assert deepest - X_W == pytest.approx(p_max, rel=omega * dt + 1e-9)
    assert -v == pytest.approx(v0, rel=omega * dt + 1e-9)
    # with damping the same impact loses energy: it leaves slower
    x, v = X_W, v0
    while x >= X_W or v > 0.0:
        v -= force(MODEL_HUNT_CROSSLEY, x, v) / m * dt
        x += v * dt
    assert 0.0 < -v < v0 * (1 - 10 * omega * dt)


def test_bad_environments_name_the_field_and_the_range():
    with pytest.raises(ConfigError, match="substrate_stiffness_n_per_m.*stiffer"):
        WallParams(model="layered", stiffness_n_per_m=1e4, substrate_stiffness_n_per_m=1e3)
    with pytest.raises(ConfigError, match="hc_exponent"):
        WallParams(model="hunt-crossley", hc_exponent=0.5)
    base = bl.load_scenario("delay-contact-sponge")
    # k_n so stiff that the slope at the drive limit's depth beats the sub-step
    with pytest.raises(ConfigError, match=r"environment.hc_stiffness_n_per_m_n.*<= "):
        base.with_changes({"environment.hc_stiffness_n_per_m_n": 1e10})
    with pytest.raises(ConfigError, match=r"environment.hc_damping_n_s_per_m_n1.*<= "):
        base.with_changes({"environment.hc_damping_n_s_per_m_n1": 1e12})
    with pytest.raises(ConfigError, match=r"environment.substrate_stiffness_n_per_m.*<= "):
        bl.load_scenario("delay-contact-stiff").with_changes(
            {"environment.substrate_stiffness_n_per_m": 1e8})


@pytest.fixture(scope="module")
def pressed():
    """The network world with the slave in contact from the start (short delays, 0.4 s)."""
    return bl.load_scenario("delay-force-adaptive").with_changes({
        "sim.duration_s": 0.4, "environment.position_m": -0.0005,
        "control_channel.constant_s": 0.01, "measurement_channel.constant_s": 0.01,
        "control_channel.variable": "none", "measurement_channel.variable": "none"})


def test_a_chunk_with_contact_models_keeps_a_linear_walls_bits(pressed):
    hc = pressed.with_changes({"environment.model": "hunt-crossley"})
    layered = pressed.with_changes({"environment.model": "layered",
                                    "environment.stiffness_n_per_m": 2000.0,
                                    "environment.layer_thickness_m": 0.0002})
    linear_only = bl.simulate([pressed, pressed, pressed, pressed])
    mixed = bl.simulate([pressed, hc, pressed, layered])
    assert np.all(linear_only["f_env"][0, 10:] > 0.0)    # the linear walls are pressed
    for name in linear_only.names:
        np.testing.assert_array_equal(mixed[name][[0, 2]], linear_only[name][[0, 2]], err_msg=name)
    # the other models act, push only, and differ from the linear wall
    for b in (1, 3):
        assert np.all(mixed["f_env"][b] >= 0.0)
        assert np.max(mixed["f_env"][b]) > 0.0
        assert not np.array_equal(mixed["f_env"][b], linear_only["f_env"][b])


def test_a_batch_runs_the_loop_without_contact_models_only_when_every_wall_is_linear(pressed):
    # the linear-only batch above runs that loop, the mixed one the whole loop: the test above
    # compares the two variants' bits (sim.loop.LoopSpec.variant)
    from bilateral.sim.loop import linear_walls_only, loop_of
    from bilateral.worlds import bilateral as bilateral_world
    from bilateral.worlds import network

    hc = pressed.with_changes({"environment.model": "hunt-crossley"})
    rls = pressed.with_changes({"estimation.kind": "rls"})
    assert loop_of(network, [pressed, pressed]) is network.LOOP_LINEAR
    assert loop_of(network, [pressed, hc]) is network.LOOP
    assert loop_of(network, [rls]) is network.LOOP  # an estimator: the whole loop
    free = bl.load_scenario("bilateral-free-contact")
    assert loop_of(bilateral_world, [free]) is bilateral_world.LOOP_LINEAR
    assert loop_of(bilateral_world, [free.with_changes({"environment.model": "layered"})]) \
        is bilateral_world.LOOP
    three = bl.load_scenario("multilateral-2m1s")
    assert linear_walls_only([three])
    assert not linear_walls_only([three.with_changes({"environment.1.model": "hunt-crossley"})])


def test_the_linear_analyses_refuse_a_nonlinear_surface_in_one_line(capsys):
    """The force loop's margin needs one stiffness: a Hunt-Crossley surface has none, and
    reading its unused ``stiffness_n_per_m`` would be a silent wrong answer."""
    from bilateral.cli import main

    assert main(["stability", "delay-contact-sponge"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "environment.model" in err and "'linear'" in err, err
