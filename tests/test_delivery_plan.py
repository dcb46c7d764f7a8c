"""The compiled delivery plan equals the plan built from the packet schedule, for every model."""

from __future__ import annotations

import numpy as np
import pytest

from bilateral.network.channel import PARALLEL_PLANS_FROM, delivery_plan, ring_length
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
}


@pytest.mark.parametrize("name", list(CASES))
def test_delivery_plan_equals_schedule_plan(name):
    params = CASES[name]
    seeds = [(7, 1), (8, 1), (7, 1)]  # the repeated seed shares one schedule
    plan, length = delivery_plan([params] * 3, N_TICKS, PERIOD, seeds)
    want_length = 1
    for b, seed in enumerate(seeds):
        sched = packet_schedule(params, N_TICKS, PERIOD, seed)
        np.testing.assert_array_equal(plan[b], newest_by_tick(sched, N_TICKS))
        want_length = max(want_length, ring_length(sched))
    assert length == want_length
    assert plan.shape == (3, N_TICKS) and plan.dtype == np.int64


def test_serial_and_parallel_plans_are_the_same():
    # a batch below PARALLEL_PLANS_FROM builds its plans in one thread, a larger one in
    # parallel: the same integers, row by row (shared schedules included)
    params = CASES["duplicates-reordering"]
    n = PARALLEL_PLANS_FROM
    seeds = [(b % 5, 1) for b in range(n)]
    big, big_length = delivery_plan([params] * n, N_TICKS, PERIOD, seeds)
    for lo in range(0, n, 8):
        small, small_length = delivery_plan([params] * 8, N_TICKS, PERIOD, seeds[lo:lo + 8])
        np.testing.assert_array_equal(big[lo:lo + 8], small)
        assert small_length <= big_length
    assert big_length == max(delivery_plan([params] * 5, N_TICKS, PERIOD, seeds[:5])[1], 1)
