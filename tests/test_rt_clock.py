"""Clock drift: the offset tracked from echoed timestamps, the slave's grid following the master's,
and emulated delivery on the tick grid measured on the real clock."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rt_helpers import KEY, config

from bilateral.network.delay import DelayParams, newest_by_tick, packet_schedule
from bilateral.realtime import packets as pk
from bilateral.realtime.clock import ClockTracker
from bilateral.realtime.link import C, Link
from bilateral.realtime.timing import MonotonicClock, Waiter
from bilateral.realtime.transport import UdpTransport, mock_pair

SESSION = 0x5EED


@pytest.mark.parametrize("drift_ppm", [50.0, -50.0])
def test_tracked_offset_stays_within_its_derived_bound_over_two_hours_of_drift(drift_ppm):
    # the peer's clock runs drift_ppm fast (or slow) against ours; exchanges every 10 ms
    # for two hours, one-way delays 50-500 µs each way independently (asymmetric), the
    # peer holding our echo 0-1 ms; the handshake measured the offset with 20 µs error
    rng = np.random.default_rng(3)
    rho = drift_ppm * 1e-6
    n = 720_000
    tau = 5.0 + 0.01 * np.arange(n)               # our send times, true time
    d_f, d_b = rng.uniform(50e-6, 500e-6, (2, n))
    held = rng.uniform(0.0, 1e-3, n)
    peer = lambda t: 1234.5 + (1.0 + rho) * t     # noqa: E731 - the peer's clock
    ours = lambda t: 17.25 + t                    # noqa: E731
    t1 = ours(tau)
    t2 = peer(tau + d_f)
    t3 = peer(tau + d_f + held)
    t4 = ours(tau + d_f + held + d_b)
    truth = lambda t_ours: peer(t_ours - 17.25) - t_ours  # noqa: E731 - peer minus ours
    e0 = 20e-6
    tracker = ClockTracker(truth(t1[0]) + e0, t1[0], e0)
    err = np.empty(n // 100)
    bound = np.empty(n // 100)
    for i in range(n):
        tracker.sample(t1[i], t3[i], t3[i] - t2[i], t4[i])
        if i % 100 == 0:
            err[i // 100] = tracker.offset(t4[i]) - truth(t4[i])
            bound[i // 100] = tracker.error_bound(t4[i])
    assert np.all(np.abs(err) <= bound)
    print(f"drift {drift_ppm:+g} ppm: largest error {np.max(np.abs(err)) * 1e6:.2f} µs, "
          f"bound at the end {bound[-1] * 1e6:.1f} µs, slope {tracker.slope * 1e6:+.4f} ppm")
    # the bound does not grow with the run (module docstring: e0 + sqrt(12) max(delta) / 2)
    max_delta = 2 * 500e-6 + 1e-3
    assert bound[-1] <= e0 + math.sqrt(12) * max_delta / 2 * 1.01
    assert tracker.slope == pytest.approx(rho, abs=1e-8)
    # so no packet leaves the age window (default tolerance 50 ms, age 1.5 s): its age
    # as the receiver computes it is the true one-way delay within the bound
    tol, max_age = 0.05, 1.5
    offsets = np.interp(t4, t4[::100], tracker.offset0_s + tracker.slope * (t4[::100] - t1[0]))
    age = t4 - (t3 - offsets)
    assert np.all((-tol <= age) & (age <= max_age))
    # while with the handshake's offset alone the ages drift by |rho| t: 0.36 s after two
    # hours; a fast peer's packets leave the window after tol / |rho| = 1000 s, a slow
    # peer's data looks 0.36 s old (stale_data in a delay-free world)
    age_fixed = t4 - (t3 - truth(t1[0]))
    assert np.max(np.abs(age_fixed - d_b)) > 0.35
    if rho > 0:
        assert np.mean(age_fixed < -tol) > 0.8


def test_the_link_tracks_drift_and_the_slaves_grid_follows_the_masters():
    # two links on two drifting fake clocks at 1 kHz for 60 s; 1000 ppm (exaggerated: the
    # 50 ms tolerance is exhausted after 50 s) between them
    cfg = config()
    rt, T = cfg.realtime, cfg.period_s
    rho_m, rho_s = 600e-6, -400e-6
    clock_m = lambda t: 300.0 + (1 + rho_m) * t   # noqa: E731
    clock_s = lambda t: 40.0 + (1 + rho_s) * t    # noqa: E731
    wire_m, wire_s = mock_pair()
    t0 = 1.0
    start_m, start_s = clock_m(t0), clock_s(t0)
    offset0 = start_m - start_s  # the handshake, exact here
    link_m = Link(wire_m, pk.Codec(KEY, "master"), SESSION, -offset0, start_m, T, rt)
    link_s = Link(wire_s, pk.Codec(KEY, "slave"), SESSION, offset0, start_s, T, rt)
    vals = (0.0,) * pk.N_VALUES
    n = 60_000
    shift = 0.0
    skew = np.empty(n)
    km = ks = 0
    while ks < n:
        # true times of the next master tick (its own grid) and the next slave tick (the
        # master's grid as the slave tracks it)
        tm = (start_m + km * T - 300.0) / (1 + rho_m)
        ts = (start_s + ks * T - shift - 40.0) / (1 + rho_s)
        if tm <= ts:
            now = clock_m(tm)
            link_m.poll(now, km)
            link_m.send_data(km, 0, now, vals)
            km += 1
        else:
            now = clock_s(ts)
            link_s.poll(now, ks)
            link_s.send_data(ks, 0, now, vals)
            shift = link_s.grid_shift_s(now)
            skew[ks] = ts - (start_m + ks * T - 300.0) / (1 + rho_m)
            ks += 1
    for link in (link_m, link_s):
        assert link.counters[C["rx_outside_window"]] == 0
        assert link.counters[C["rx_newest"]] > 0.99 * n
    # tick k runs at the same true instant on both sides, within the tracking bound
    t_end = clock_s(ts)
    truth = clock_m(ts) - t_end
    assert abs(link_s.clock.offset(t_end) - truth) <= link_s.clock.error_bound(t_end)
    assert np.max(np.abs(skew[5000:])) <= link_s.clock.error_bound(t_end) + 1e-9
    # where the uncorrected grids would be 60 ms apart
    assert abs((rho_m - rho_s) * 60.0) > 0.05


def test_emulated_delivery_on_the_real_clock_holds_the_simulators_packet():
    # one process, two UDP sockets on loopback, the real clock at 1 kHz: a jittery channel
    # whose packets fall due anywhere inside a period, including inside the wake-up
    # lateness. A tick holds exactly the packet the simulator's receiver holds, late
    # wake-ups and skipped ticks notwithstanding (skipped ticks' packets are sent late, in
    # a burst the receiver drains at once: a stall of the loaded machine must not leave a
    # due packet in the socket).
    cfg = config(rt={"realtime.max_datagrams_per_tick": 4096})
    rt, T = cfg.realtime, cfg.period_s
    channel = DelayParams(constant_s=0.003, variable="uniform", variable_s=0.008, delivery="reorder")
    n = 1500
    sched = packet_schedule(channel, n, T, 11)
    rx_end = UdpTransport(("127.0.0.1", 0))
    tx_end = UdpTransport(("127.0.0.1", 0), rx_end.address)
    clock = MonotonicClock()
    start = clock.now() + 0.05
    sender = Link(tx_end, pk.Codec(KEY, "master"), SESSION, 0.0, start, T, rt)
    receiver = Link(rx_end, pk.Codec(KEY, "slave"), SESSION, 0.0, start, T, rt, sched)
    waiter = Waiter(rt.spin_margin_s)
    held = np.full(n, -2)
    late = np.full(n, np.nan)
    sent = 0
    k = 0
    try:
        while k < n:
            deadline = start + k * T
            waiter.wait(deadline)
            now = clock.now()
            if now - deadline >= T:
                k = min(n - 1, k + int((now - deadline) // T))  # skip, as the loop does
            while sent <= k:
                sender.send_data(sent, 0, now, (float(sent),) + (0.0,) * 5)
                sent += 1
            receiver.poll(now, k)
            held[k] = receiver.newest[0]
            late[k] = now - (start + k * T)
            k += 1
    finally:
        rx_end.close()
        tx_end.close()
    ran = held > -2
    want = newest_by_tick(sched, n)
    np.testing.assert_array_equal(held[ran], want[ran])
    assert np.sum(ran) >= 0.1 * n  # (half the ticks were skipped on this machine at load 7)
    # the packets a release against the wake-up time would have used a tick early: due
    # after the tick's deadline but before its (late) wake-up
    due = np.arange(n) + sched.delay_s / T
    early = sum(np.any((due > j) & (due <= j + late[j] / T) & np.isfinite(due)) for j in
                np.flatnonzero(ran))
    print(f"{np.sum(ran)} ticks run, {n - np.sum(ran)} skipped; lateness p50 "
          f"{np.nanmedian(late) * 1e6:.1f} µs; {early} ticks where a wake-up-time release "
          "would have differed")
