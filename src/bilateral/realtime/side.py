"""One side of the real-time system: what happens in one tick, the watchdog and the safe state.

For tick ``k`` (deadline ``start + k T``), :meth:`Side.tick` does, in this order::

    1. link       drain the socket, emulated network, replay window -> newest peer data
    2. safety     watchdog (time since the last new peer data), stale data (the newest
                  peer data older than the channel allows), reflected packets, e-stop,
                  peer's safe flag, peer's goodbye, end of run, faults -> causes; any
                  cause latches the safe state; gaps in the new data are recorded as outages
    3. device     read encoder and current; the estimators (velocity, DOB, RFOB: the
                  simulator's kernels, bilateral.devices.Device)
    4. control    RUN: controller(tick, own state, peer's newest data), soft-start ramp
                  (WAIT: the controller runs but no current is applied);
                  SAFE_RAMP: slave holds position with damping, master stops driving
                  force back; the current ramps to zero, then the device is disabled
    5. actuate    DOB compensation and saturation (device_actuate), the applied
                  current is what the DOB sees next tick; write it to the device
    6. send       this side's payload, flags = its safe-state causes
    7. record     one fixed-size log record

Modes: WAIT (no peer data yet: zero current), RUN, SAFE_RAMP, SAFE (disabled;
the loop ends). The safe state latches: once entered, only a restart leaves it.
"""

from __future__ import annotations

import math

import numpy as np

from .. import devices as dev
from . import packets
from .link import R_FLAGS, R_SEQ
from .log import COUNTER0, F

WAIT, RUN, SAFE_RAMP, SAFE = range(4)
MODE_NAMES = ("wait", "run", "safe_ramp", "safe")

CAUSE_WATCHDOG = 1 << 0
CAUSE_ESTOP_LOCAL = 1 << 1
CAUSE_ESTOP_REMOTE = 1 << 2
CAUSE_PEER_SAFE = 1 << 3
CAUSE_PEER_BYE = 1 << 4
CAUSE_SHUTDOWN = 1 << 5
CAUSE_FAULT = 1 << 6
CAUSE_START_TIMEOUT = 1 << 7
CAUSE_PEER_SHUTDOWN = 1 << 8
CAUSE_STALE_DATA = 1 << 9
CAUSE_REFLECTED = 1 << 10
CAUSE_DEVICE = 1 << 11  # the device latched a fault of its own (bilateral.hardware.causes names it)
CAUSE_NAMES = {CAUSE_WATCHDOG: "watchdog", CAUSE_ESTOP_LOCAL: "estop_local",
               CAUSE_ESTOP_REMOTE: "estop_remote", CAUSE_PEER_SAFE: "peer_safe",
               CAUSE_PEER_BYE: "peer_bye", CAUSE_SHUTDOWN: "shutdown", CAUSE_FAULT: "fault",
               CAUSE_START_TIMEOUT: "start_timeout", CAUSE_PEER_SHUTDOWN: "peer_shutdown",
               CAUSE_STALE_DATA: "stale_data", CAUSE_REFLECTED: "reflected",
               CAUSE_DEVICE: "device"}
# outages kept for the summary (later ones are counted only)
MAX_OUTAGES = 64
OUTAGE_FIELDS = ("start_s", "length_s", "missed", "recovered")
# the end of a run or a requested stop, on either side: not a fault
NORMAL_END = CAUSE_SHUTDOWN | CAUSE_PEER_SHUTDOWN


def cause_names(mask: int) -> list[str]:
    return [name for bit, name in CAUSE_NAMES.items() if mask & bit]


class Watchdog:
    """Time-based watchdog: expires when no new peer data arrived for ``timeout_s``.

    Time-based, not tick-counting: a jittery channel delivers the newest packet
    in bursts and gaps (500 ms + U(20, 50) ms reorders half the packets; gaps
    reach the jitter width), and a loop that skipped ticks must not see a
    shorter timeout. Until the first data it allows ``first_data_s`` instead.

    Parameters
    ----------
    timeout_s, first_data_s : float
    start_s : float
        Clock time from which ``first_data_s`` runs.
    """

    def __init__(self, timeout_s: float, first_data_s: float, start_s: float) -> None:
        self.timeout_s = float(timeout_s)
        self.deadline_s = float(start_s) + float(first_data_s)
        self.fed = False

    def feed(self, now: float) -> None:
        self.deadline_s = now + self.timeout_s
        self.fed = True

    def expired(self, now: float) -> bool:
        return now > self.deadline_s


class Side:
    """The per-tick logic of the master or the slave (see the module docstring).

    Parameters
    ----------
    role : {'master', 'slave'}
    config : RealtimeConfig
    device : DeviceInterface
    controller : side controller (see :mod:`bilateral.realtime.controllers`)
    link : Link
    clock : object with ``now() -> float``
    start_s : float
        Local clock time of tick 0.
    log : LogWriter, optional
    """

    def __init__(self, role: str, config, device, controller, link, clock, start_s: float,
                 log=None) -> None:
        sc = config.scenario
        rt = config.realtime
        self.role = role
        self.is_master = role == "master"
        self.rt = rt
        self.period_s = sc.sim.period_s
        self.duration_s = sc.sim.duration_s
        self.device = device
        self.controller = controller
        self.link = link
        self.clock = clock
        self.start_s = float(start_s)
        self.log = log
        motor = sc.master if self.is_master else sc.slave
        x0, _ = device.read(0)
        self.estimator = dev.Device(sc.estimators, motor.max_force_n, sc.encoder.resolution_m,
                                    self.period_s, initial_position_m=x0)
        self._S = self.estimator.state
        incoming = config.measurement_channel if self.is_master else config.control_channel
        self.watchdog = Watchdog(rt.watchdog_timeout_s, rt.startup_timeout_s + incoming.max_delay_s,
                                 self.start_s)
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
        self.x_hold = x0
        self.i_at_safe = 0.0
        self.current_a = 0.0
        self.estop_requested = False
        self.shutdown_requested = False
        self._estop_sends = 0
        self.overruns = 0
        self.last_compute_s = math.nan
        self.tx_values = np.zeros(packets.N_VALUES)
        self.remote = link.current
        self.last_k = -1
        device.enable()

    # -- requests (signal handlers, tests) ---------------------------------------------------
    def request_estop(self) -> None:
        self.estop_requested = True

    def request_shutdown(self) -> None:
        self.shutdown_requested = True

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
        fresh = link.poll(now, k) > 0
        if fresh:
            self.watchdog.feed(now)
            gap = now - self.t_last_new
            if gap > self.outage_gap_s and self.mode < SAFE_RAMP:  # NaN before the first data
                self._record_outage(gap, int(link.newest[R_SEQ]) - self._seq_last_new - 1, 1.0)
            self.t_last_new = now
            self._seq_last_new = int(link.newest[R_SEQ])
        causes = self._causes(now)
        if link.has_data and link.age_s(now) > self.stale_after_s:
            causes |= CAUSE_STALE_DATA

        x_enc, _i_measured = self.device.read(k)
        if getattr(self.device, "faulted", False):
            causes |= CAUSE_DEVICE
        x_true, v_true, f_ext, x_int = self.device.truth()
        t0 = self.clock.now()
        x, v, d_hat, f_hat = self.estimator.sense(x_enc, v_true)
        if not (math.isfinite(x) and math.isfinite(v) and math.isfinite(f_hat)
                and math.isfinite(d_hat)):
            causes |= CAUSE_FAULT
        self.causes |= causes
        if causes and self.mode < SAFE_RAMP:
            self._enter_safe(now, x)
            if now - self.t_last_new > self.outage_gap_s:
                # an outage that did not recover (its missed packets are not known yet)
                self._record_outage(now - self.t_last_new, -1, 0.0)
        controller = self.controller
        has_remote = link.has_data
        if self.mode == WAIT and (has_remote or not controller.needs_peer):
            self.mode = RUN
            self.t_first_data = now

        a_ref = 0.0
        ramp = 0.0
        current = 0.0
        if self.mode == RUN:
            soft = self.rt.soft_start_s
            ramp = 1.0 if soft <= 0.0 else min(1.0, (now - self.t_first_data) / soft)
            a_ref = controller.acceleration(k, x, v, f_hat, self.remote, has_remote, fresh)
            current = self.estimator.actuate(a_ref) * ramp if controller.powered else 0.0
            if not math.isfinite(current):
                current = 0.0
            controller.commit(current, d_hat)
        elif self.mode == WAIT:
            # no current yet, but a controller with state keeps it current (and may have
            # something to send)
            controller.acceleration(k, x, v, f_hat, self.remote, has_remote, fresh)
            controller.commit(0.0, d_hat)
        elif self.mode == SAFE_RAMP:
            span = self.rt.safe_ramp_s
            ramp = 0.0 if span <= 0.0 else max(0.0, 1.0 - (now - self.t_safe) / span)
            if self.is_master or not controller.powered:
                # stop driving force back to the operator: the last current fades out
                current = self.i_at_safe * ramp
            else:
                # hold where the safe state began, damped, through the DOB
                a_ref = -self.hold_kp * (x - self.x_hold) - self.hold_kd * v
                current = self.estimator.actuate(a_ref) * ramp
            if ramp <= 0.0:
                current = 0.0
                self.mode = SAFE
                self.device.disable()
        if not math.isfinite(current):
            current = 0.0
        # the DOB must see the current actually applied (after the ramps), not the request
        self._S[dev.S_I_PREV, 0] = current
        self.current_a = current
        self.device.write_current(current)
        compute = self.clock.now() - t0
        self.last_compute_s = compute

        self.controller.payload(self.tx_values, x, v, f_hat)
        link.send_data(k, self.causes, now, self.tx_values)
        if self._estop_sends > 0:
            # an e-stop is repeated for a few ticks: one lost datagram must not lose it
            link.send_control(packets.ESTOP, self.causes, now)
            self._estop_sends -= 1
        self.last_k = k

        log = self.log
        if log is not None:
            row = log.row()
            if row is not None:
                row[0:F["remote_seq"]] = (
                    k, now - self.start_s, lateness_s, compute, 0.0, self.mode, self.causes,
                    self.overruns, log.dropped, x_true, v_true, f_ext, x_int,
                    x, v, d_hat, f_hat, a_ref, current, ramp)
                row[F["remote_seq"]] = link.newest[R_SEQ]
                row[F["remote_age_s"]] = link.age_s(now)
                row[F["rtt_s"]] = link.rtt_s
                row[F["r0"]:F["aux0"]] = self.remote
                row[F["aux0"]:F["gap_s"]] = self.controller.aux
                row[F["gap_s"]] = now - self.t_last_new
                row[F["outages"]] = self.n_outages
                row[COUNTER0:] = link.counters
                # the tick's work so far: everything but this record's commit
                row[F["work_s"]] = self.clock.now() - now
                log.commit()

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
        link = self.link
        causes = 0
        if link.reflected:
            causes |= CAUSE_REFLECTED
        if self.watchdog.expired(now):
            causes |= CAUSE_WATCHDOG if self.watchdog.fed else CAUSE_START_TIMEOUT
        if link.estop:
            causes |= CAUSE_ESTOP_REMOTE
        if link.bye:
            causes |= CAUSE_PEER_SHUTDOWN if not (link.bye_flags & ~NORMAL_END) else CAUSE_PEER_BYE
        peer_flags = int(link.newest[R_FLAGS])
        if peer_flags:
            causes |= CAUSE_PEER_SHUTDOWN if not (peer_flags & ~NORMAL_END) else CAUSE_PEER_SAFE
        t_run = now - self.start_s
        if self.estop_requested or (self.is_master and t_run >= self.rt.estop_at_s):
            if not self.causes & CAUSE_ESTOP_LOCAL:
                self._estop_sends = 10
            causes |= CAUSE_ESTOP_LOCAL
        if self.shutdown_requested or t_run >= self.duration_s:
            causes |= CAUSE_SHUTDOWN
        return causes

    def _enter_safe(self, now: float, x: float) -> None:
        self.mode = SAFE_RAMP
        self.t_safe = now
        self.x_hold = x
        self.i_at_safe = self.current_a
        self.entry_causes = self.causes

    def say_goodbye(self, now: float, repeats: int = 3) -> None:
        """Tell the peer this side has stopped (repeated: datagrams may be lost)."""
        for _ in range(repeats):
            self.link.send_control(packets.BYE, self.causes, now)

    def emergency_stop_device(self) -> None:
        """Cut the current and disable the device at once (exceptions, end of process)."""
        try:
            self.device.write_current(0.0)
        finally:
            self.device.disable()
