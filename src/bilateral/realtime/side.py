"""One side of the real-time system: what happens in one tick, the watchdog and the safe state.

For tick ``k`` (deadline ``start + k T``), :meth:`Side.tick` does, in this order::

    1. link       drain the socket, emulated network, replay window -> newest peer data
    2. safety     watchdog (time since the last new peer data), stale data (the newest
                  peer data older than the channel allows), reflected packets, e-stop,
                  peer's safe flag, peer's goodbye, end of run, faults, values beyond
                  physics from the peer (bad_value), this side's own stall (a tick later
                  than the stall limit after the one before), a log that failed or fell
                  behind -> causes; any
                  cause latches the safe state; gaps in the new data are recorded as outages
    3. device     read the encoders and currents of the n axes (an arm: of its joints, the
                  device's channels); the world's profiles of the tick; the operator's intent
                  at t_k into the world's intent rows (a master tracking it); the peer's
                  newest payload into the world's receive rows; the estimators on this
                  side's device band (velocity, DOB, RFOB: bilateral.devices.device_sense)
    4. control    RUN: the world's own step of this side (SideSteps.step: the function
                  the simulator's chunk loop calls, here on one column per axis) with
                  the soft-start ramp as its current gain (WAIT: the step runs, no
                  current is applied); SAFE_RAMP: slave holds position with damping,
                  master stops driving force back; the current ramps to zero, then the
                  device is disabled
    5. actuate    saturated to the device's own limit (read from the drive at start:
                  it may be below the scenario's); the applied current is what the DOB
                  sees next tick; write it
    6. send       the world's send rows of every axis, flags = its safe-state causes
    7. record     one fixed-size log record

Modes: WAIT (no peer data yet: zero current), RUN, SAFE_RAMP, SAFE (disabled;
the loop ends). The safe state latches: once entered, only a restart leaves it.
"""

from __future__ import annotations

import math

import numpy as np

from .. import devices as dev
from ..errors import ConfigError
from ..layout import span
from . import packets
from .causes import (  # noqa: F401 (re-exported: the causes are named from here too)
    CAUSE_BAD_VALUE,
    CAUSE_DEVICE,
    CAUSE_ESTOP_LOCAL,
    CAUSE_ESTOP_REMOTE,
    CAUSE_FAULT,
    CAUSE_LOG,
    CAUSE_NAMES,
    CAUSE_OPERATOR_STOP,
    CAUSE_PEER_BYE,
    CAUSE_PEER_SAFE,
    CAUSE_PEER_SHUTDOWN,
    CAUSE_REFLECTED,
    CAUSE_SHUTDOWN,
    CAUSE_STALE_DATA,
    CAUSE_STALL,
    CAUSE_START_TIMEOUT,
    CAUSE_WATCHDOG,
    NORMAL_END,
    Watchdog,
    cause_names,
    link_causes,
)
from .devices import operator_intent
from .log import COUNTER0, N_COMMON, F, log_fields
from .tuning import TuningSide
from .window import R_SEQ
from .worlds import (
    actuate_channels,
    apply_and_pack_channels,
    gather,
    receive_and_sense_channels,
    rows_from_values,
    scatter,
    signal_rows,
    world_arrays,
    world_sides,
    write_profile,
)

WAIT, RUN, SAFE_RAMP, SAFE = range(4)
# a live gain change takes effect this long after the tick that sends it, on every side: the
# TUNE crosses the wire (no emulated delay) and each side's tuner has built its P (1-3 ms)
TUNE_LEAD_S = 0.1
MODE_NAMES = ("wait", "run", "safe_ramp", "safe")

# outages kept for the summary (later ones are counted only)
MAX_OUTAGES = 64
OUTAGE_FIELDS = ("start_s", "length_s", "missed", "recovered")
class Side(TuningSide):
    """The per-tick logic of the master or the slave (see the module docstring).

    Parameters
    ----------
    role : str
        The side's device name in the world's roster (a key of its ``RT_SIDES``:
        ``master``, ``slave``).
    config : RealtimeConfig
    device : DeviceInterface
        With the scenario's ``sim.axes`` axes.
    link : Link or LinkGroup
        The link with the peer (two peers), or this side's links with every other
        peer of the session (:class:`~bilateral.realtime.peers.LinkGroup`): the first
        of ``SideSteps.recv_from`` is the primary link (``self.link``), whose payload
        goes to ``recv_rows``; every link has its own watchdog and stale-data check,
        and each link's causes are named with its peer (:attr:`entry_peers`).
    clock : object with ``now() -> float``
    start_s : float
        Local clock time of tick 0.
    log : LogWriter, optional
        With the fields of :meth:`log_fields`.

    Notes
    -----
    The side holds its world's ``P``/``S`` (the simulator's assembly, one column per
    axis: :func:`~bilateral.realtime.worlds.world_arrays`) and runs the world's
    steps for its role (:class:`~bilateral.sim._shared.SideSteps`) on them.
    """

    def __init__(self, role: str, config, device, link, clock, start_s: float,
                 log=None) -> None:
        sc = config.scenario
        rt = config.realtime
        self.role = role
        self.rt = rt
        self.period_s = sc.sim.period_s
        self.duration_s = sc.sim.duration_s
        self.device = device
        self.clock = clock
        self.start_s = float(start_s)
        self.log = log
        self.steps = steps = world_sides(sc)[role]
        link = self._links(link, steps)
        # what this side does follows from its steps, not its name: the side the operator
        # holds fades its current out in the safe state and requests the scripted e-stop
        self.holds_operator = steps.holds_operator
        self.p, self.s = world_arrays(sc)
        n = self.axes = self.s.shape[1]
        # the device's channels (encoders, currents): one per axis column, or one per joint of
        # a device of several joints in one column (an arm)
        ch = self.channels = steps.channels(n)
        if log is not None and tuple(log.fields) != self.log_fields():
            raise ValueError(f"the {role} log's fields are not this side's (see Side.log_fields)")
        if int(getattr(device, "axes", 1)) != ch:
            what = f"the {role} has {ch} joints" if steps.joints else f"the scenario sim.axes = {n}"
            raise ConfigError("--device", f"the device has {device.axes} axes, {what}",
                              f"a device with {ch} axes")
        if link.codec.axes != n:
            raise ConfigError("sim.axes", f"the link carries {link.codec.axes} axes, the scenario "
                              f"{n}", "the same axis count")
        self._channel_rows(steps, n)
        x0, _ = device.read(0)
        # the estimators at rest at the device's reading (a real device starts where it is)
        if steps.joints:
            for c, joint in enumerate(steps.joints):
                self.s[span(joint.dev_s)] = dev.initial_device_state(self.p[span(joint.dev_p)],
                                                                     np.full(n, float(x0[c])))
        else:
            self.s[span(steps.dev_s)] = dev.initial_device_state(self.p[span(steps.dev_p)],
                                                                 np.array(x0, dtype=float))
        # the world's inputs of each sample beyond the intent (the arm's clutch, joint reference)
        self._profile = None
        if steps.profiles is not None:
            ticks = int(round(sc.sim.duration_s / sc.sim.period_s)) + 2
            self._profile = np.ascontiguousarray(steps.profiles(sc, np.arange(ticks) * sc.sim.period_s))
            self._profile_rows = np.array(steps.profile_rows, dtype=np.int64)
        self.safety_cause = ""
        self.intent_x = self.intent_v = None
        if steps.intent_rows:
            self.intent_x, self.intent_v = operator_intent(config, role)
        self._send_rows = np.array(steps.send_rows, dtype=np.int64)
        self._recv_rows = np.array(steps.recv_from[0][1] if steps.recv_from else steps.recv_rows,
                                   dtype=np.int64)
        # (channel 0's rows: the live view reads them)
        self._i_row, self._x_row, self._v_row = steps.dev_s.i_prev, steps.dev_s.x_prev, steps.dev_s.v_prev
        # what each record holds per channel beyond the device's truth and the current
        # (x_enc, v_hat, d_hat, f_hat, a_ref), value-major, then the world's signals per column
        bands = [j.dev_s for j in steps.joints] if steps.joints else [steps.dev_s] * n
        dev_rows = [[ds.x_prev for ds in bands], [ds.v_prev for ds in bands], [ds.d_hat for ds in bands],
                    [ds.f_hat for ds in bands], list(self._ch_aref)]
        if steps.joints and steps.signals:
            raise ValueError(f"the {role} side of joints logs no world signals (one column)")
        sig = [(row, a) for row in signal_rows(sc.world, steps.signals) for a in range(n)]
        self._log_r = np.array([r for rows in dev_rows for r in rows] + [r for r, _ in sig], dtype=np.int64)
        self._log_c = np.array([int(c) for _ in dev_rows for c in self._ch_col] + [a for _, a in sig],
                               dtype=np.int64)
        self._log_values = np.zeros(self._log_r.shape[0])
        incoming = config.measurement_channel if self.holds_operator else config.control_channel
        self.watchdog = Watchdog(rt.watchdog_timeout_s, rt.startup_timeout_s + incoming.max_delay_s,
                                 self.start_s)
        self._other_watchdogs = [Watchdog(rt.watchdog_timeout_s, rt.startup_timeout_s
                                          + incoming.max_delay_s, self.start_s)
                                 for _ in self._others]
        # each link's causes of the last tick (primary first), named with its peer at entry
        self._link_masks = [0] * (1 + len(self._others))
        self.entry_peers: dict[str, list[str]] = {}
        self.stale_after_s = config.stale_after_s(self.role)
        self.outage_gap_s = config.outage_gap_s(self.role)
        self.outages = np.full((MAX_OUTAGES, len(OUTAGE_FIELDS)), np.nan)
        self.n_outages = 0
        self.t_last_new = math.nan
        self._seq_last_new = -1
        w = rt.hold_bandwidth_rad_s
        self.hold_kp = w * w
        self.hold_kd = 2.0 * rt.hold_damping_ratio * w
        self.mode = WAIT
        self.causes = 0
        self.entry_causes = 0
        self.t_first_data = math.nan
        self.t_safe = math.nan
        self.x_hold = np.zeros(ch)
        gather(self.x_hold, self.s, self._ch_x, self._ch_col)
        self._x_now, self._v_now = np.zeros(ch), np.zeros(ch)
        self.i_at_safe = np.zeros(ch)
        self.current_a = np.zeros(ch)
        self._zeros = np.zeros(ch)
        self._hold_a = np.zeros(ch)
        self.estop_requested = False
        self.shutdown_requested = False
        self._estop_sends = 0
        self.overruns = 0
        self.last_compute_s = math.nan
        self.tx_values = np.zeros(link.codec.n_values)
        self.remote = link.current
        self.last_k = -1
        # the drive's own limit (a servo's Current Limit may be below the scenario's): the
        # current is saturated to it here, so the DOB sees what the wire carries
        self.limit_a = np.array(np.broadcast_to(
            np.asarray(getattr(device, "max_current_a", np.inf), dtype=float), (ch,)))
        self._neg_limit_a = -self.limit_a  # (preallocated: the loop allocates nothing)
        self.stall_after_s = min(rt.stall_timeout_s, rt.watchdog_timeout_s)
        self.bad_value_limit = int(rt.bad_value_limit)
        self.t_last_tick = math.nan
        # the gaps between this side's ticks over the last 0.2 s: how long it stalled just
        # before a cause
        self._tick_gaps_s = np.zeros(max(1, int(round(0.2 / self.period_s))))
        self.late_before_safe_s = math.nan
        # the live view (bilateral rt --view, realtime.view.feed): fed once per tick, its
        # commands read once per tick; live tuning: the tuner thread, the changes applied
        self.feed = None
        self.tuner = None
        self.tunings: list[dict] = []
        self.tune_lead_ticks = max(1, int(round(TUNE_LEAD_S / self.period_s)))
        self._tune_sends: list = []
        self.operator_stop_requested = False
        device.enable()

    def log_fields(self) -> tuple[str, ...]:
        """The fields of this side's log records (:func:`bilateral.realtime.log.log_fields`)."""
        return log_fields(self.channels, self.steps.signals)

    def _channel_rows(self, steps, n: int) -> None:
        """Each channel's bands, column and rows (current, encoder, velocity, acceleration ref)."""
        if steps.joints:
            bands = [(j.dev_p, j.dev_s) for j in steps.joints]
            cols, arefs = [0] * len(bands), list(steps.joint_a_ref_rows)
        else:
            bands = [(steps.dev_p, steps.dev_s)] * n
            cols, arefs = list(range(n)), [steps.a_ref_row] * n

        def rows(values):
            return np.array(values, dtype=np.int64)

        self._ch_p0 = rows([dp.start for dp, _ in bands])
        self._ch_s0 = rows([ds.start for _, ds in bands])
        self._ch_col = rows(cols)
        self._ch_i = rows([ds.i_prev for _, ds in bands])
        self._ch_x = rows([ds.x_prev for _, ds in bands])
        self._ch_v = rows([ds.v_prev for _, ds in bands])
        self._ch_aref = rows(arefs)

    # -- requests (signal handlers, tests) ---------------------------------------------------
    def request_estop(self) -> None:
        self.estop_requested = True

    def request_shutdown(self) -> None:
        self.shutdown_requested = True

    def request_operator_stop(self) -> None:
        """The stop of the live view: an e-stop named ``operator_stop`` on every side."""
        self.operator_stop_requested = True
        self.estop_requested = True

    @property
    def finished(self) -> bool:
        return self.mode == SAFE

    @property
    def faulted(self) -> bool:
        """The safe state was entered for another reason than the end of the run."""
        return bool(self.entry_causes & ~NORMAL_END)

    # -- one tick ------------------------------------------------------------------------------
    def tick(self, k: int, now: float, lateness_s: float = 0.0) -> None:
        """Run tick ``k`` woken at ``now`` (local clock, s), ``lateness_s`` after its deadline."""
        link = self.link
        if self.feed is not None:
            self.feed.commands(self, k)
        if self.tuner is not None:
            self._tune(k, now)
        # this side's own stall: the time since its previous tick (whatever skipped it)
        tick_gap = now - self.t_last_tick  # NaN on the first tick
        self.t_last_tick = now
        self._tick_gaps_s[k % self._tick_gaps_s.shape[0]] = tick_gap if tick_gap > 0.0 else 0.0
        group = self.group
        if group is None:
            fresh = link.poll(now, k) > 0
        else:
            group.poll(now, k)
            fresh = group.fresh[self._primary_j] > 0
            for j, wd in zip(self._other_j, self._other_watchdogs, strict=True):
                if group.fresh[j]:
                    wd.feed(now)
        if fresh:
            self.watchdog.feed(now)
            gap = now - self.t_last_new
            if gap > self.outage_gap_s and self.mode < SAFE_RAMP:  # NaN before the first data
                self._record_outage(gap, int(link.newest[R_SEQ]) - self._seq_last_new - 1, 1.0)
            self.t_last_new = now
            self._seq_last_new = int(link.newest[R_SEQ])
        causes = self._causes(now)
        if tick_gap > self.stall_after_s:
            causes |= CAUSE_STALL

        x_enc, _i_measured = self.device.read(k)
        if getattr(self.device, "faulted", False):
            causes |= CAUSE_DEVICE
        x_true, v_true, f_ext, x_int = self.device.truth()
        t0 = self.clock.now()
        steps, p, s = self.steps, self.p, self.s
        # the world's inputs of this sample: the intent at t_k, the peer's newest payload
        if self.intent_x is not None:
            j = min(k, self.intent_x.shape[1] - 1)
            s[steps.intent_rows[0]] = self.intent_x[:, j]
            s[steps.intent_rows[1]] = self.intent_v[:, j]
        if self._profile is not None:
            write_profile(s, self._profile_rows, self._profile, k)
        has_remote = ready = link.has_data
        for other, rows in self._other_rows:
            # the payload of every other peer this side uses, into its rows
            ready = ready and other.has_data
            if other.has_data:
                rows_from_values(s, rows, other.current, packets.N_VALUES)
        if not receive_and_sense_channels(p, self._ch_p0, s, self._ch_s0, self._ch_col, x_enc, v_true,
                                          self._recv_rows, self.remote, has_remote, steps.fresh_row,
                                          fresh, packets.N_VALUES):
            causes |= CAUSE_FAULT
        if steps.safety is not None and not steps.safety(p, s) <= 1.0:
            # past a safety limit of the device (the arm's joint limits, on the encoder angles)
            causes |= CAUSE_DEVICE
            self.safety_cause = self.safety_cause or steps.safety_name
        self.causes |= causes
        if causes and self.mode < SAFE_RAMP:
            self._enter_safe(now)
            if now - self.t_last_new > self.outage_gap_s:
                # an outage that did not recover (its missed packets are not known yet)
                self._record_outage(now - self.t_last_new, -1, 0.0)
        if self.mode == WAIT and (ready or not steps.needs_peer):
            self.mode = RUN
            self.t_first_data = now

        ramp = 0.0
        current = self.current_a
        if self.mode == RUN:
            soft = self.rt.soft_start_s
            ramp = 1.0 if soft <= 0.0 else min(1.0, (now - self.t_first_data) / soft)
            steps.step(p, s, self.axes, ramp)
            gather(current, s, self._ch_i, self._ch_col)
        elif self.mode == WAIT:
            # no current yet, but the world's step keeps its state current (and may have
            # something to send)
            steps.step(p, s, self.axes, 0.0)
            current[:] = 0.0
        elif self.mode == SAFE_RAMP:
            # (the safe ramp fades what was applied: no new saturation needed)
            span = self.rt.safe_ramp_s
            ramp = 0.0 if span <= 0.0 else max(0.0, 1.0 - (now - self.t_safe) / span)
            a_hold = self._hold_a
            if self.holds_operator:
                # stop driving force back to the operator: the last current fades out
                np.multiply(self.i_at_safe, ramp, out=current)
                a_hold[:] = 0.0
            else:
                # hold where the safe state began, damped, through the DOB
                gather(self._x_now, s, self._ch_x, self._ch_col)
                gather(self._v_now, s, self._ch_v, self._ch_col)
                np.subtract(self._x_now, self.x_hold, out=a_hold)
                a_hold *= -self.hold_kp
                a_hold -= self.hold_kd * self._v_now
                actuate_channels(p, self._ch_p0, s, self._ch_s0, self._ch_col, a_hold, ramp, current)
            scatter(s, self._ch_aref, self._ch_col, a_hold)
            if ramp <= 0.0:
                current[:] = 0.0
                self.mode = SAFE
                self.device.disable()
        else:
            current[:] = 0.0
        # the drive clips to its own limit: the DOB must see that, not the request
        np.clip(current, self._neg_limit_a, self.limit_a, out=current)
        # the DOB must see the current actually applied (after the ramps), not the request
        if not apply_and_pack_channels(s, self._ch_i, self._ch_col, current, self.tx_values,
                                       self._send_rows, packets.N_VALUES):
            self.causes |= CAUSE_FAULT
        self.device.write_current(current)
        compute = self.clock.now() - t0
        self.last_compute_s = compute

        link.send_data(k, self.causes, now, self.tx_values)
        for other in self._others:
            other.send_data(k, self.causes, now, self.tx_values)
        if self._estop_sends > 0:
            # an e-stop is repeated for a few ticks: one lost datagram must not lose it
            for each in self.links:
                each.send_control(packets.ESTOP, self.causes, now)
            self._estop_sends -= 1
        if self._tune_sends:
            self._send_tunes(now)
        self.last_k = k

        log = self.log
        if log is not None:
            row = log.row()
            if row is not None:
                row[0:F["remote_seq"]] = (k, now - self.start_s, lateness_s, compute, 0.0, self.mode,
                                          self.causes, self.overruns, log.dropped, ramp)
                row[F["remote_seq"]] = link.newest[R_SEQ]
                row[F["remote_age_s"]] = link.age_s(now)
                row[F["rtt_s"]] = link.rtt_s
                row[F["gap_s"]] = now - self.t_last_new
                row[F["outages"]] = self.n_outages
                row[F["tunings"]] = len(self.tunings)
                row[COUNTER0:N_COMMON] = link.counters
                n = self.channels
                o = N_COMMON
                for values in (x_true, v_true, f_ext, x_int):
                    row[o:o + n] = values
                    o += n
                gather(self._log_values, s, self._log_r, self._log_c)
                m = self._log_values.shape[0]
                # x_enc, v_hat, d_hat, f_hat, a_ref, then i_cmd, then the world's signals
                row[o:o + 5 * n] = self._log_values[:5 * n]
                row[o + 5 * n:o + 6 * n] = current
                row[o + 6 * n:o + n + m] = self._log_values[5 * n:]
                # the tick's work so far: everything but this record's commit
                row[F["work_s"]] = self.clock.now() - now
                log.commit()
        if self.feed is not None:
            self.feed.write(self, k, now, lateness_s, x_true, f_ext)

    def _record_outage(self, length_s: float, missed: int, recovered: float) -> None:
        j = self.n_outages
        if j < MAX_OUTAGES:
            row = self.outages[j]
            row[0] = self.t_last_new - self.start_s
            row[1] = length_s
            row[2] = missed
            row[3] = recovered
        self.n_outages = j + 1

    def outage_list(self) -> list[dict]:
        """The recorded outages: start (run time, s), length (s), packets missed, recovered."""
        out = []
        for row in self.outages[:min(self.n_outages, MAX_OUTAGES)]:
            out.append({"start_s": float(row[0]), "length_s": float(row[1]),
                        "missed": int(row[2]) if row[2] >= 0 else None,
                        "recovered": bool(row[3])})
        return out

    def _causes(self, now: float) -> int:
        causes = self.causes & CAUSE_FAULT  # a non-finite current last tick
        log = self.log
        if log is not None and (log.error or log.dropped):
            causes |= CAUSE_LOG
        masks = self._link_masks
        masks[0] = link_causes(self.link, self.watchdog, now, self.stale_after_s,
                               self.bad_value_limit)
        causes |= masks[0]
        for j, other in enumerate(self._others):
            masks[j + 1] = link_causes(other, self._other_watchdogs[j], now, self.stale_after_s,
                                       self.bad_value_limit)
            causes |= masks[j + 1]
        t_run = now - self.start_s
        if self.estop_requested or (self.holds_operator and t_run >= self.rt.estop_at_s):
            if not self.causes & CAUSE_ESTOP_LOCAL:
                self._estop_sends = 10
            causes |= CAUSE_ESTOP_LOCAL
            if self.operator_stop_requested:
                causes |= CAUSE_OPERATOR_STOP
        if self.shutdown_requested or t_run >= self.duration_s:
            causes |= CAUSE_SHUTDOWN
        return causes

    def _links(self, link, steps):
        """Take the link or the group of links; set the primary link and the others."""
        from .peers import LinkGroup

        self.group = link if isinstance(link, LinkGroup) else None
        self._others: list = []
        self._other_rows: list = []
        self._other_j: list[int] = []
        self._primary_j = 0
        if self.group is None:
            self.link = link
            self.links = [link]
            return link
        links = self.group.links
        names = [each.codec.peer for each in links]
        uses = dict(steps.recv_from)
        first = steps.recv_from[0][0] if steps.recv_from else names[0]
        self._primary_j = names.index(first)
        self.link = links[self._primary_j]
        self.links = [self.link] + [each for j, each in enumerate(links) if j != self._primary_j]
        for j, each in enumerate(links):
            if j == self._primary_j:
                continue
            self._others.append(each)
            self._other_j.append(j)
            if each.codec.peer in uses:
                self._other_rows.append((each, np.array(uses[each.codec.peer], dtype=np.int64)))
        return self.link

    def _enter_safe(self, now: float) -> None:
        self.mode = SAFE_RAMP
        self.t_safe = now
        gather(self.x_hold, self.s, self._ch_x, self._ch_col)
        self.i_at_safe[:] = self.current_a
        self.entry_causes = self.causes
        self.entry_peers = {each.codec.peer: cause_names(mask)
                            for each, mask in zip(self.links, self._link_masks, strict=True) if mask}
        # the longest gap between this side's ticks just before: a stall of this process
        # (or of the whole machine, which stalls the peer and the network alike)
        self.late_before_safe_s = float(np.max(self._tick_gaps_s))

    def say_goodbye(self, now: float, repeats: int = 3) -> None:
        """Tell the peer this side has stopped (repeated: datagrams may be lost)."""
        for _ in range(repeats):
            for link in self.links:
                link.send_control(packets.BYE, self.causes, now)

    def emergency_stop_device(self) -> None:
        """Cut the current and disable the device at once (exceptions, end of process)."""
        try:
            self.device.write_current(self._zeros)
        finally:
            self.device.disable()
