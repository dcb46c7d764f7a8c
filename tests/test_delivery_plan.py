"""The compiled delivery plan equals the plan built from the packet schedule, for every model.

The schedules of the models made of uniform variates are drawn in compiled code
(:mod:`bilateral.network.pcg64`), the others by NumPy: either way the plan must be
the one of :func:`packet_schedule`, which draws with NumPy's own generators.
"""

from __future__ import annotations

import numpy as np
import pytest

from bilateral.network.channel import delivery_plan, drawn_in_plan, ring_length
from bilateral.network.delay import DelayParams, newest_by_tick, packet_schedule

PERIOD = 1e-3
N_TICKS = 3000

CASES = {
    "uniform-fifo": DelayParams(),
    "uniform-reordering": DelayParams(delivery="reorder", variable_s=0.05),
    "walk": DelayParams(variable="random_walk", variable_s=0.03, walk_step_s=0.002),
    "sine": DelayParams(variable="sine", variable_s=0.02, sine_frequency_hz=2.0),
    "exact-periods": DelayParams(constant_s=0.007, variable="none"),
    "zero-delay": DelayParams(constant_s=0.0, variable="none"),
    "independent-loss": DelayParams(loss="independent", loss_probability=0.2, delivery="reorder"),
    "gilbert-elliott": DelayParams(loss="gilbert_elliott", ge_good_to_bad=0.05, ge_loss_bad=0.9),
    "duplicates-fifo": DelayParams(duplicate_probability=0.3, duplicate_lag_s=0.004),
    "duplicates-reordering": DelayParams(duplicate_probability=0.5, duplicate_lag_s=0.03,
                                         delivery="reorder", loss="independent",
                                         loss_probability=0.1),
    "duplicates-loss-fifo": DelayParams(duplicate_probability=0.2, duplicate_lag_s=0.01,
                                        loss="independent", loss_probability=0.3, variable_s=0.04),
    "walk-of-zero-width": DelayParams(variable="random_walk", variable_s=0.0, constant_s=0.0105),
}
# the models that must take the compiled draws (the rest: NumPy's)
COMPILED = {"uniform-fifo", "uniform-reordering", "exact-periods", "zero-delay", "independent-loss",
            "duplicates-fifo", "duplicates-reordering", "duplicates-loss-fifo", "walk-of-zero-width"}


def test_which_models_are_drawn_in_compiled_code():
    assert {name for name, p in CASES.items() if drawn_in_plan(p)} == COMPILED


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
@pytest.mark.parametrize("name", list(CASES))
def test_delivery_plan_equals_schedule_plan(name, compiled):
    params = CASES[name]
    # the repeated seed shares one schedule; seeds of several words and plain integers too
    seeds = [(7, 1), (8, 1), (7, 1), (2**40 + 5, 2), 11, (0, 0, 0, 0, 3)]
    plan, length = delivery_plan([params] * len(seeds), N_TICKS, PERIOD, seeds, compiled=compiled)
    want_length = 1
    for b, seed in enumerate(seeds):
        sched = packet_schedule(params, N_TICKS, PERIOD, seed)
        np.testing.assert_array_equal(plan[b], newest_by_tick(sched, N_TICKS))
        want_length = max(want_length, ring_length(sched))
    assert length == want_length
    assert plan.shape == (len(seeds), N_TICKS) and plan.dtype == np.int32


def test_a_batch_equals_its_pieces_whatever_the_threads_get():
    # the schedules are spread over threads in blocks: any split gives the same integers,
    # shared schedules and schedules drawn by NumPy included
    params = [CASES["duplicates-reordering"], CASES["walk"]] * 20
    seeds = [(b % 5, 1) for b in range(len(params))]
    big, big_length = delivery_plan(params, N_TICKS, PERIOD, seeds, compiled=True)
    for lo in range(0, len(params), 8):
        small, small_length = delivery_plan(params[lo:lo + 8], N_TICKS, PERIOD, seeds[lo:lo + 8],
                                            compiled=True)
        np.testing.assert_array_equal(big[lo:lo + 8], small)
        assert small_length <= big_length
    # and NumPy's array functions give the same (the path of fewer than COMPILED_PLANS_FROM)
    by_numpy, numpy_length = delivery_plan(params, N_TICKS, PERIOD, seeds, compiled=False)
    np.testing.assert_array_equal(by_numpy, big)
    assert numpy_length == big_length


def test_the_path_follows_the_number_of_distinct_schedules(monkeypatch):
    import bilateral.network.channel as channel

    calls = []
    monkeypatch.setattr(channel, "_numpy_plans", lambda *a: calls.append(len(a[0])) or (None, 0))
    params = CASES["uniform-fifo"]
    n = channel.COMPILED_PLANS_FROM
    delivery_plan([params] * (n - 1), 10, PERIOD, [(b, 1) for b in range(n - 1)])
    # a batch of many elements that share few schedules is still built by NumPy
    delivery_plan([params] * 3 * n, 10, PERIOD, [(b % 3, 1) for b in range(3 * n)])
    assert calls == [n - 1, 3]
    plan, _ = delivery_plan([params] * n, 10, PERIOD, [(b, 1) for b in range(n)])
    assert calls == [n - 1, 3] and plan.shape == (n, 10)


def test_a_run_too_long_for_int32_plans_is_refused_before_anything_is_allocated():
    from bilateral.errors import ConfigError

    with pytest.raises(ConfigError, match="sim.duration_s"):
        delivery_plan([CASES["uniform-fifo"]], 2**31, PERIOD, [(1, 1)])
