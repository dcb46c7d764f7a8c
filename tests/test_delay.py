"""Delay models (``bilateral.network.delay``): shifts, ordering, loss, statistics.

Statistical tolerances: with ``n`` independent draws the sample mean of U(0, V) has
standard deviation ``V / sqrt(12 n)``; the bounds are 5 of those. Loss and
duplication rates are binomial, bound ``5 sqrt(p (1 - p) / n)``. The random walk
is correlated over about ``(V / step)^2`` packets, so its mean is checked over
``n / (V/step)^2`` effective samples with the same 5-sigma rule.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.errors import ConfigError
from bilateral.network.delay import (
    NEVER,
    DelayParams,
    arrival_ticks,
    gilbert_elliott_states,
    newest_by_tick,
    packet_schedule,
    stale_arrivals,
)

FAST = settings(max_examples=30, deadline=None, derandomize=True, database=None)

any_params = st.builds(
    DelayParams,
    constant_s=st.floats(0.0, 0.05),
    variable=st.sampled_from(["none", "uniform", "random_walk", "sine"]),
    variable_s=st.floats(0.0, 0.03),
    walk_step_s=st.floats(0.0, 0.005),
    sine_frequency_hz=st.floats(0.0, 20.0),
    delivery=st.sampled_from(["order_preserving", "reorder"]),
    loss=st.sampled_from(["none", "independent", "gilbert_elliott"]),
    loss_probability=st.floats(0.0, 0.5),
    ge_good_to_bad=st.floats(0.0, 0.5),
    ge_bad_to_good=st.floats(0.05, 1.0),
    ge_loss_bad=st.floats(0.0, 1.0),
    duplicate_probability=st.floats(0.0, 0.5),
    duplicate_lag_s=st.floats(0.0, 0.01),
)


@FAST
@given(n_delay=st.integers(0, 600), period=st.sampled_from([1e-3, 1e-4, 2e-3, 5e-4]),
       seed=st.integers(0, 2**32))
def test_constant_delay_shifts_by_exactly_n_samples(n_delay, period, seed):
    # the delay is computed as N * T in floating point, as a user would write it
    params = DelayParams(constant_s=n_delay * period, variable="none")
    n = 900
    sched = packet_schedule(params, n, period, seed)
    newest = newest_by_tick(sched, n)
    signal = np.sin(0.01 * np.arange(n)) + np.arange(n)
    j = np.arange(n)
    assert np.all(newest[j < n_delay] == -1)
    assert np.array_equal(newest[n_delay:], j[n_delay:] - n_delay)
    assert np.array_equal(signal[newest[n_delay:]], signal[: n - n_delay])


@FAST
@given(params=any_params, seed=st.integers(0, 2**32))
def test_order_preserving_never_reorders(params, seed):
    params = params.replace(delivery="order_preserving")
    period = 1e-3
    sched = packet_schedule(params, 2000, period, seed)
    send = np.arange(2000) * period
    copies = np.empty(4000)
    copies[0::2] = send + sched.delay_s
    copies[1::2] = send + sched.duplicate_delay_s
    delivered = copies[np.isfinite(copies)]
    # delay = arrival - send, so send + delay is the arrival to rounding (1e-12 s)
    assert np.all(np.diff(delivered) >= -1e-12)
    # and so at the receiver the ticks of use never decrease either
    orig, dup = arrival_ticks(sched)
    ticks = np.empty(4000, dtype=np.int64)
    ticks[0::2], ticks[1::2] = orig, dup
    assert np.all(np.diff(ticks[ticks != NEVER]) >= 0)


@FAST
@given(params=any_params, seed=st.integers(0, 2**32))
def test_fifo_only_lengthens_delays_and_is_the_running_maximum(params, seed):
    reorder = packet_schedule(params.replace(delivery="reorder"), 1500, 1e-3, seed)
    fifo = packet_schedule(params.replace(delivery="order_preserving"), 1500, 1e-3, seed)
    assert np.array_equal(np.isfinite(fifo.delay_s), np.isfinite(reorder.delay_s))
    ok = np.isfinite(reorder.delay_s)
    assert np.all(fifo.delay_s[ok] >= reorder.delay_s[ok] - 1e-12)
    # without duplicates FIFO arrival = running max of the reorder arrivals; checked on
    # every example, with the duplicates switched off (the draw above may have none)
    single = params.replace(duplicate_probability=0.0)
    reorder = packet_schedule(single.replace(delivery="reorder"), 1500, 1e-3, seed)
    fifo = packet_schedule(single.replace(delivery="order_preserving"), 1500, 1e-3, seed)
    assert not np.isfinite(reorder.duplicate_delay_s).any()
    ok = np.isfinite(reorder.delay_s)
    a = reorder.arrival_s()[ok]
    assert np.allclose(fifo.arrival_s()[ok], np.maximum.accumulate(a), rtol=0, atol=1e-12)


@FAST
@given(params=any_params, seed=st.integers(0, 2**32))
def test_delays_stay_within_their_stated_bounds(params, seed):
    sched = packet_schedule(params, 2000, 1e-3, seed)
    ok = np.isfinite(sched.delay_s)
    assert np.all(sched.delay_s[ok] >= params.constant_s - 1e-12)
    assert np.all(sched.delay_s[ok] <= params.max_delay_s + 1e-12)


def test_reorder_mode_does_reorder():
    params = DelayParams(constant_s=0.5, variable="uniform", variable_s=0.02, delivery="reorder")
    sched = packet_schedule(params, 5000, 1e-3, 1)
    assert np.any(np.diff(sched.arrival_s()) < 0)
    assert stale_arrivals(sched, 6000).sum() > 0


@FAST
@given(params=any_params, seed=st.integers(0, 2**32))
def test_a_lost_packet_is_never_invented(params, seed):
    n = 3000
    sched = packet_schedule(params, n, 1e-3, seed)
    newest = newest_by_tick(sched, n + 2000)
    held = np.unique(newest[newest >= 0])
    assert not np.any(sched.lost[held])
    assert np.all(np.isinf(sched.duplicate_delay_s[sched.lost]))
    orig, dup = arrival_ticks(sched)
    assert np.all(orig[sched.lost] == NEVER) and np.all(dup[sched.lost] == NEVER)
    # the receiver never goes back to older data, and its data is never from the future
    assert np.all(np.diff(newest) >= 0)
    j = np.arange(newest.shape[0])
    assert np.all(newest <= j)
    if params.loss == "none":
        assert not sched.lost.any()


def test_uniform_statistics_match_parameters():
    v, c, n = 0.02, 0.5, 40000
    sched = packet_schedule(DelayParams(constant_s=c, variable="uniform", variable_s=v,
                                        delivery="reorder"), n, 1e-3, 3)
    w = sched.delay_s - c
    assert w.min() >= 0.0 and w.max() <= v
    assert abs(w.mean() - v / 2) < 5 * v / math.sqrt(12 * n)
    # variance of U(0, V) is V^2/12; the sample variance has std ~ V^2 sqrt(1/(180 n))
    assert abs(w.var() - v**2 / 12) < 5 * v**2 / math.sqrt(180 * n)


def test_random_walk_is_bounded_uniform_and_steps_with_its_std():
    v, step, n = 0.02, 0.001, 200000
    sched = packet_schedule(DelayParams(constant_s=0.0, variable="random_walk", variable_s=v,
                                        walk_step_s=step, delivery="reorder"), n, 1e-3, 5)
    w = sched.delay_s
    assert w.min() >= 0.0 and w.max() <= v
    n_eff = n / (v / step) ** 2
    assert abs(w.mean() - v / 2) < 5 * v / math.sqrt(12 * n_eff)
    # away from the walls an increment is a plain Gaussian step
    inner = (w[:-1] > 5 * step) & (w[:-1] < v - 5 * step)
    dw = np.diff(w)[inner]
    assert abs(dw.std() / step - 1.0) < 5 / math.sqrt(2 * dw.size) + 0.01
    assert abs(dw.mean()) < 5 * step / math.sqrt(dw.size) * math.sqrt(v / step)


def test_sine_variable_part_is_the_formula():
    p = DelayParams(constant_s=0.5, variable="sine", variable_s=0.02, sine_frequency_hz=2.0,
                    sine_phase_rad=0.3, delivery="reorder")
    sched = packet_schedule(p, 3000, 1e-3, 0)
    t = np.arange(3000) * 1e-3
    expected = 0.5 + 0.01 * (1 + np.sin(2 * np.pi * 2.0 * t + 0.3))
    assert np.allclose(sched.delay_s, expected, rtol=0, atol=1e-15)


def test_independent_loss_rate():
    p, n = 0.1, 50000
    sched = packet_schedule(DelayParams(loss="independent", loss_probability=p), n, 1e-3, 11)
    assert abs(sched.lost.mean() - p) < 5 * math.sqrt(p * (1 - p) / n)


def test_gilbert_elliott_loss_rate_and_burst_length():
    g2b, b2g, n = 0.02, 0.25, 400000
    params = DelayParams(loss="gilbert_elliott", ge_good_to_bad=g2b, ge_bad_to_good=b2g,
                         ge_loss_good=0.0, ge_loss_bad=1.0)
    lost = packet_schedule(params, n, 1e-3, 13).lost
    pi_bad = g2b / (g2b + b2g)
    # bursts of ~1/b2g packets make the rate's std larger than binomial: runs are the unit
    n_runs = n * g2b * b2g / (g2b + b2g)
    assert abs(lost.mean() - pi_bad) < 5 * pi_bad / math.sqrt(n_runs)
    # lengths of loss bursts are geometric with mean 1 / b2g
    edges = np.diff(np.concatenate([[0], lost.astype(np.int8), [0]]))
    lengths = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    mean, std = 1 / b2g, math.sqrt(1 - b2g) / b2g
    assert abs(lengths.mean() - mean) < 5 * std / math.sqrt(lengths.size)
    # far more clustered than independent loss at the same rate
    assert np.mean(lost[1:] & lost[:-1]) > 3 * pi_bad**2


def test_gilbert_elliott_chain_starts_stationary():
    params = DelayParams(ge_good_to_bad=0.3, ge_bad_to_good=0.1)
    first = np.array([gilbert_elliott_states(params, 1, np.random.default_rng(s))[0]
                      for s in range(4000)])
    pi_bad = 0.3 / 0.4
    assert abs(first.mean() - pi_bad) < 5 * math.sqrt(pi_bad * (1 - pi_bad) / 4000)


def test_duplication_rate_and_lag():
    p, lag, n = 0.2, 0.004, 50000
    sched = packet_schedule(DelayParams(duplicate_probability=p, duplicate_lag_s=lag,
                                        loss="independent", loss_probability=0.1,
                                        delivery="reorder"), n, 1e-3, 17)
    has_dup = np.isfinite(sched.duplicate_delay_s)
    rate = p * 0.9
    assert abs(has_dup.mean() - rate) < 5 * math.sqrt(rate * (1 - rate) / n)
    extra = sched.duplicate_delay_s[has_dup] - sched.delay_s[has_dup]
    assert extra.min() >= 0 and extra.max() <= lag


def test_reproducible_and_streams_independent():
    p = DelayParams(variable="uniform", delivery="reorder")
    a = packet_schedule(p, 1000, 1e-3, 42)
    b = packet_schedule(p, 1000, 1e-3, 42)
    c = packet_schedule(p, 1000, 1e-3, 43)
    assert np.array_equal(a.delay_s, b.delay_s)
    assert not np.array_equal(a.delay_s, c.delay_s)
    lossy = packet_schedule(p.replace(loss="independent", loss_probability=0.3), 1000, 1e-3, 42)
    ok = ~lossy.lost
    assert np.array_equal(lossy.delay_s[ok], a.delay_s[ok])


@pytest.mark.parametrize("field,value", [
    ("constant_s", -0.1), ("variable", "gauss"), ("variable_s", -1.0), ("delivery", "tcp"),
    ("loss_probability", 1.0), ("ge_bad_to_good", 0.0), ("duplicate_probability", 1.5),
])
def test_bad_parameters_name_the_field(field, value):
    with pytest.raises(ConfigError) as err:
        DelayParams(**{field: value})
    assert err.value.key == field and err.value.allowed


def test_bad_schedule_arguments():
    with pytest.raises(ConfigError, match="n_packets"):
        packet_schedule(DelayParams(), -1, 1e-3, 0)
    with pytest.raises(ConfigError, match="period_s"):
        packet_schedule(DelayParams(), 10, 0.0, 0)
