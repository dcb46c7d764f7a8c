"""The receive side: replay window, emulated network, every bad datagram dropped and counted."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rt_helpers import KEY, SESSION, config

from bilateral.network.delay import DelayParams, newest_by_tick, packet_schedule
from bilateral.realtime import packets as pk
from bilateral.realtime.link import C, Link
from bilateral.realtime.transport import MockTransport

PERIOD = 0.001
START = 50.0


def _link(schedule=None, **rt):
    wire = MockTransport()
    cfg = config(rt={f"realtime.{k}": v for k, v in rt.items()})
    return Link(wire, pk.Codec(KEY, "slave"), SESSION, 0.0, START, PERIOD, cfg.realtime, schedule), wire


def _data(seq, t_send=None, values=(1.0, 2.0, 3.0, 0.0, 0.0, 0.0), key=KEY, session=SESSION,
          flags=0) -> bytes:
    buf = bytearray(pk.PACKET_SIZE)
    t = START + seq * PERIOD if t_send is None else t_send
    pk.Codec(key, "master").encode_values(buf, pk.DATA, flags, session, seq, t, 0.0, values)
    return bytes(buf)


def _now(seq):
    return START + seq * PERIOD + 1e-9


def test_newest_packet_is_used_and_older_ones_are_not():
    link, wire = _link()
    for seq in (0, 1, 2):
        wire.inject(_data(seq, values=(float(seq),) + (0.0,) * 5))
    assert link.poll(_now(2)) >= 1
    assert link.newest[0] == 2 and link.current[0] == 2.0
    wire.inject(_data(1, values=(-1.0,) + (0.0,) * 5))  # replayed
    wire.inject(_data(2))  # duplicate
    assert link.poll(_now(3)) == 0
    assert link.current[0] == 2.0
    assert link.counters[C["rx_repeated"]] == 2


def test_reordered_packet_is_late_not_used():
    link, wire = _link()
    wire.inject(_data(5))
    link.poll(_now(5))
    wire.inject(_data(3))  # overtaken, first time seen
    link.poll(_now(6))
    assert link.newest[0] == 5
    assert link.counters[C["rx_late"]] == 1 and link.counters[C["rx_repeated"]] == 0


def test_of_packets_arriving_in_one_tick_only_the_newest_is_used():
    link, wire = _link()
    for seq in (4, 6, 5):  # in any order
        wire.inject(_data(seq, values=(float(seq),) + (0.0,) * 5))
    assert link.poll(_now(6)) == 1
    assert link.newest[0] == 6 and link.current[0] == 6.0
    assert link.counters[C["rx_superseded"]] == 2 and link.counters[C["rx_late"]] == 0
    assert link.counters[C["rx_newest"]] == 1


def test_replays_outside_the_windows_are_dropped():
    link, wire = _link(max_packet_age_s=0.5, sequence_window=64)
    wire.inject(_data(1000))
    link.poll(_now(1000))
    # far behind in sequence (inside the age window): outside the sequence window
    wire.inject(_data(1000 - 65, t_send=START + 1000 * PERIOD))
    # old timestamp: outside the age window
    wire.inject(_data(1001, t_send=START + 1000 * PERIOD - 0.6))
    # from the future beyond the clock tolerance
    wire.inject(_data(1002, t_send=START + 1000 * PERIOD + 1.0))
    assert link.poll(_now(1001)) == 0
    assert link.counters[C["rx_outside_window"]] == 3
    assert link.newest[0] == 1000


def test_bad_datagrams_are_each_counted_and_never_used():
    link, wire = _link()
    good = _data(7)
    wire.inject(good[:50])                                   # truncated
    wire.inject(b"\x00" * pk.PACKET_SIZE)                    # garbage
    wrong_version = bytearray(good)
    wrong_version[4] = pk.VERSION + 1
    wire.inject(bytes(wrong_version))
    wire.inject(_data(8, key=bytes(32)))                     # wrong key
    wire.inject(_data(9, session=SESSION + 1))               # another session
    wire.inject(_data(10, values=(math.nan,) + (0.0,) * 5))  # non-finite payload
    wire.inject(_data(11, values=(math.inf,) + (0.0,) * 5))
    assert link.poll(_now(12)) == 0
    expect = {"rx_truncated": 1, "rx_garbage": 1, "rx_bad_version": 1, "rx_bad_mac": 1,
              "rx_wrong_session": 1, "rx_bad_value": 2, "rx_newest": 0}
    assert {k: int(link.counters[C[k]]) for k in expect} == expect
    assert not link.has_data


def test_a_flood_is_bounded_per_tick():
    link, wire = _link(max_datagrams_per_tick=16)
    for _ in range(100):
        wire.inject(b"junk")
    link.poll(_now(0))
    assert link.counters[C["rx_datagrams"]] == 16 and len(wire.inbox) == 84
    assert link.counters[C["rx_flood_ticks"]] == 1


def test_control_packets_need_increasing_sequence():
    link, wire = _link()
    buf = bytearray(pk.PACKET_SIZE)
    pk.Codec(KEY, "master").encode_values(buf, pk.ESTOP, 0, SESSION, 1, START, 0.0, (0.0,) * 6)
    wire.inject(bytes(buf))
    wire.inject(bytes(buf))  # replayed e-stop: counted, harmless
    link.poll(_now(1))
    assert link.estop
    assert link.counters[C["rx_control"]] == 1 and link.counters[C["rx_repeated"]] == 1


CHANNELS = st.builds(
    DelayParams,
    constant_s=st.sampled_from([0.0, 0.0031, 0.05]),
    variable=st.sampled_from(["none", "uniform", "random_walk", "sine"]),
    variable_s=st.sampled_from([0.0, 0.004, 0.02]),
    delivery=st.sampled_from(["order_preserving", "reorder"]),
    loss=st.sampled_from(["none", "independent", "gilbert_elliott"]),
    loss_probability=st.sampled_from([0.0, 0.1, 0.5]),
    duplicate_probability=st.sampled_from([0.0, 0.2]),
)


@settings(max_examples=25, deadline=None)
@given(CHANNELS, st.integers(0, 2**32))
def test_emulated_network_holds_what_the_simulator_channel_holds(channel, seed):
    # the real-time receiver, fed one packet per tick and polled once per tick, holds at
    # every tick exactly the packet the simulator's newest-packet receiver holds
    n = 400
    sched = packet_schedule(channel, n, PERIOD, seed)
    link, wire = _link(sched)
    held = np.empty(n, dtype=np.int64)
    for k in range(n):
        wire.inject(_data(k, values=(float(k),) + (0.0,) * 5))
        link.poll(_now(k))
        held[k] = link.newest[0]
        if held[k] >= 0:
            assert link.current[0] == held[k]  # never invented, never mixed
    np.testing.assert_array_equal(held, newest_by_tick(sched, n))
    lost = int(np.sum(~np.isfinite(sched.delay_s)))
    assert link.counters[C["emu_lost"]] == lost
    assert link.counters[C["emu_duplicated"]] == int(np.sum(np.isfinite(sched.duplicate_delay_s)))


def test_emulated_500_ms_delay_reorders_but_the_data_age_stays_in_its_band():
    channel = DelayParams(constant_s=0.5, variable="uniform", variable_s=0.03, delivery="reorder")
    n = 2000
    sched = packet_schedule(channel, n, PERIOD, 3)
    link, wire = _link(sched)
    ages = []
    for k in range(n):
        wire.inject(_data(k))
        link.poll(_now(k))
        if link.has_data:
            ages.append(link.age_s(_now(k)))
    ages = np.array(ages)
    # the newest packet is never older than the largest delay nor younger than the smallest
    assert ages.min() >= 0.5 - 1e-9 and ages.max() <= 0.53 + PERIOD
    assert link.counters[C["rx_late"]] > 0.2 * n  # a 30 ms jitter reorders a lot


@pytest.mark.parametrize("capacity", [16])
def test_emulator_overflow_is_counted_not_fatal(capacity):
    channel = DelayParams(constant_s=0.1, variable="none", variable_s=0.0)
    sched = packet_schedule(channel, 200, PERIOD, 0)
    wire = MockTransport()
    cfg = config()
    rt = cfg.realtime.replace(emulator_capacity=capacity)
    link = Link(wire, pk.Codec(KEY, "slave"), SESSION, 0.0, START, PERIOD, rt, sched)
    for k in range(50):
        wire.inject(_data(k))
        link.poll(_now(k))
    assert link.counters[C["emu_overflow"]] == 50 - capacity
