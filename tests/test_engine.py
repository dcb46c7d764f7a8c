"""The sample loop: batching, recording, instability detection."""

from __future__ import annotations

import numpy as np
import pytest

import bilateral as bl
from bilateral.sim._shared import LANES, MIN_REAL_LANES
from bilateral.worlds import bilateral as bilateral_world


def test_batch_of_b_equals_b_single_runs_bit_for_bit(base):
    gains = [0.5, 1.0, 1.5, 2.0]
    sc = base.with_changes({"sim.duration_s": 2.0})
    batch = bl.simulate(sc, sweep={"controller.force_gain": gains})
    assert batch.batch_size == 4
    for b, kf in enumerate(gains):
        changes = {"controller.force_gain": kf, "sim.seed": sc.sim.seed + b}
        single = bl.simulate(sc.with_changes(changes))
        for name in single.names:
            np.testing.assert_array_equal(batch[name][b], single[name][0], err_msg=name)


@pytest.mark.parametrize("batch", [LANES + 1, 2 * LANES + MIN_REAL_LANES])
def test_vector_chunks_and_remainders_equal_single_runs(base, batch):
    # LANES + 1: a vector chunk, then one element on its own; 2 LANES + MIN_REAL_LANES:
    # two full chunks and a padded one. Each element must not notice which kind ran it.
    sc = base.with_changes({"sim.duration_s": 0.3, "operator.intent": "random"})
    out = bl.simulate(sc, batch=batch)
    for b in sorted({0, LANES - 1, LANES, batch - 1}):
        single = bl.simulate(sc.with_changes({"sim.seed": b}))
        for name in single.names:
            np.testing.assert_array_equal(out[name][b], single[name][0], err_msg=f"{name}[{b}]")
    # random intents differ by seed
    assert not np.array_equal(out["x_int"][0], out["x_int"][1])


def test_record_every_subsamples_the_same_run(base):
    sc = base.with_changes({"sim.duration_s": 2.0})
    full = bl.simulate(sc)
    decimated = bl.simulate(sc.with_changes({"sim.record_every": 7}))
    np.testing.assert_array_equal(decimated.t, full.t[::7])
    for name in ("x_m", "x_s", "f_m_hat", "i_s"):
        np.testing.assert_array_equal(decimated[name][0], full[name][0, ::7])


def test_progress_segments_do_not_change_the_result(base):
    sc = base.with_changes({"sim.duration_s": 2.5})
    a = bl.simulate(sc, progress=True)
    b = bl.simulate(sc)
    np.testing.assert_array_equal(a["x_s"], b["x_s"])


def test_signals_are_named_and_shaped(base):
    traj = bl.simulate(base.with_changes({"sim.duration_s": 1.0}), batch=2)
    for name in ("x_m", "x_s", "v_m", "v_s", "f_m_hat", "f_s_hat", "f_op", "f_env",
                 "i_m", "i_s", "d_m_hat", "d_s_hat"):
        assert traj[name].shape == (2, 1001)
    assert traj.t[-1] == pytest.approx(1.0)
    assert np.isfinite(np.stack([traj[n] for n in traj.names])).all()


def test_instability_stops_and_names_signal_and_time(base):
    sc = base.with_changes({"controller.force_gain": 30.0, "master.max_force_n": 1e6,
                            "slave.max_force_n": 1e6})
    with pytest.raises(bl.SimulationUnstable) as info:
        bl.simulate(sc)
    err = info.value
    assert err.signal in bilateral_world.HEALTH_SIGNALS
    assert 0.5 < err.time_s < 10.0
    assert str(err.time_s)[:4] in str(err) or f"{err.time_s:.4f}" in str(err)
    # the partial trajectory is kept, and stops where the run was stopped
    t = err.trajectory.t
    x = err.trajectory["x_m"][0]
    assert np.isfinite(x[t < err.time_s]).all()
    assert np.isnan(x[t > err.time_s + 0.01]).all()


def test_nan_in_the_loop_is_detected_not_propagated(base):
    # a runaway position limit below the motion stops the run at once, naming x_m or x_s
    sc = base.with_changes({"sim.runaway_position_m": 0.001})
    with pytest.raises(bl.SimulationUnstable) as info:
        bl.simulate(sc)
    assert info.value.signal in ("x_m", "x_s")
    assert "ran away" in str(info.value)


def test_saturation_is_applied_and_fed_back(base):
    sc = base.with_changes({"master.max_force_n": 0.6, "slave.max_force_n": 0.6})
    traj = bl.simulate(sc)
    i_max = 0.6 / sc.estimators.nominal_force_constant_n_per_a
    assert np.abs(traj["i_m"]).max() <= i_max + 1e-15
    assert np.abs(traj["i_s"]).max() == pytest.approx(i_max)
    assert np.isfinite(traj["d_s_hat"]).all()


def test_unstable_element_of_a_batch_is_named_and_the_rest_kept(base):
    sc = base.with_changes({"master.max_force_n": 1e6, "slave.max_force_n": 1e6,
                            "sim.duration_s": 4.0})
    with pytest.raises(bl.SimulationUnstable) as info:
        bl.simulate(sc, sweep={"controller.force_gain": [1.0, 30.0]})
    err = info.value
    assert err.batch_index == 1
    t = err.trajectory.t
    for name in err.trajectory.names:
        assert np.isfinite(err.trajectory[name][0][t < err.time_s]).all(), name
        assert np.isnan(err.trajectory[name][1][t > err.time_s + 0.01]).all(), name


def test_chunks_mixing_functional_observer_and_pseudo_derivative_equal_single_runs(base):
    # the engine runs the functional observer only in chunks where some element selects it;
    # an element that does not must not notice whether its chunk ran it
    sc = base.with_changes({"sim.duration_s": 1.3})  # the master breaks away at about 1.02 s
    n = LANES + 2
    sources = ["functional_observer" if b in (1, LANES) else "pseudo_derivative"
               for b in range(n)]
    out = bl.simulate(sc, sweep={"estimators.velocity_source": sources})
    for b in (0, 1, LANES, n - 1):
        single = bl.simulate(sc.with_changes({"estimators.velocity_source": sources[b],
                                              "sim.seed": sc.sim.seed + b}))
        for name in single.names:
            np.testing.assert_array_equal(out[name][b], single[name][0], err_msg=f"{name}[{b}]")
    assert not np.array_equal(out["v_s_hat"][0], out["v_s_hat"][1])
