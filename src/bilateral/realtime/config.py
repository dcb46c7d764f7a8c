"""Configuration of a real-time run: the scenario, the real-time settings and the emulated channels.

Both processes load the same :class:`RealtimeConfig`; the handshake compares
:meth:`RealtimeConfig.digest` (SHA-256 of the resolved TOML) and refuses to start
on a mismatch. The file form is::

    [realtime]            # RealtimeParams
    [control_channel]     # DelayParams, master -> slave (emulated on the slave's receive side)
    [measurement_channel] # DelayParams, slave -> master (emulated on the master's receive side)

next to the scenario (a preset name or TOML file, with ``--set`` changes). A
scenario whose world has its own ``control_channel`` / ``measurement_channel``
sections (the network world) supplies them; the real-time file must then not
repeat them. A scenario whose every link takes one ``[channel]`` (the multilateral
world) supplies it for both (each link draws its own delays: ``run.incoming_schedule``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..network.delay import DelayParams
from ..parameters import Params, allowed_text, param

SCHEDULING = ("auto", "fifo", "normal")
OPERATOR_SOURCES = ("hand", "script", "file")
CHANNELS = ("control_channel", "measurement_channel")


@dataclass(frozen=True)
class RealtimeParams(Params):
    """How the two processes run, talk and stay safe."""

    watchdog_timeout_s: float = param(
        0.1, lo=1e-3, hi=10.0, unit="s",
        doc="a side goes safe when no new peer data arrived for this long",
        source="field notes: EtherCAT 100 ms; must exceed the gaps of the emulated jitter "
               "(checked: > variable delay + 10 periods)")
    startup_timeout_s: float = param(
        2.0, lo=0.01, hi=600.0, unit="s",
        doc="the first peer data must arrive within this time after the start, "
            "plus the emulated constant delay",
        source="assumption: generous for a LAN; the loop is already running")
    soft_start_s: float = param(0.5, lo=0.0, hi=60.0, unit="s",
                                doc="currents ramp in linearly over this time after the first data",
                                source="assumption: no jerk when the peers' states differ")
    safe_ramp_s: float = param(0.2, lo=0.0, hi=60.0, unit="s",
                               doc="in the safe state the current ramps to zero over this time, "
                                   "then the device is disabled",
                               source="field notes: EtherCAT outputs to zero/ramp/hold")
    hold_bandwidth_rad_s: float = param(
        20.0, lo=0.0, hi=1e4, unit="rad/s",
        doc="slave safe hold: a_ref = -w^2 (x - x_hold) - 2 zeta w v (checked against "
            "max_hold_bandwidth_rad_s: the sampled hold must be stable and not ring)",
        source="assumption: half the differential-mode poles (40 rad/s), no overshoot")
    hold_damping_ratio: float = param(1.0, lo=0.0, hi=10.0, unit="1",
                                      doc="zeta of the safe hold", source="assumption: critical")
    stale_margin_s: float = param(
        0.01, lo=0.0, hi=60.0, unit="s",
        doc="stale_data when the newest peer data is older than the incoming channel's "
            "worst-case delay + one period + this margin (+ the watchdog time on a lossy channel)",
        source="assumption: ten periods of scheduling slack at 1 kHz")
    max_packet_age_s: float = param(
        1.5, lo=1e-3, hi=600.0, unit="s",
        doc="older packets are dropped (replay window in time; must exceed the emulated delay)",
        source="assumption: 500 ms + 50 ms delays with a margin (checked)")
    stall_timeout_s: float = param(
        0.1, lo=1e-3, hi=10.0, unit="s",
        doc="a side whose own tick comes later than this after its previous one (the process "
            "or the machine stalled; the device held its current unsupervised) goes safe "
            "naming 'stall'; the smaller of this and watchdog_timeout_s applies",
        source="assumption: the default watchdog time; a raised watchdog must not hide a stall")
    bad_value_limit: int = param(
        3, lo=1, hi=10**6, unit="packets",
        doc="authenticated DATA packets with a value outside what the scenario makes physically "
            "possible (or non-finite) are dropped; this many latch 'bad_value'",
        source="assumption: an authentic peer never sends one; a few rule out a counting slip")
    clock_tolerance_s: float = param(0.05, lo=0.0, hi=10.0, unit="s",
                                     doc="packets stamped further than this in the future are dropped",
                                     source="assumption: the handshake offset error is below RTT/2")
    sequence_window: int = param(1024, lo=16, hi=2**20, unit="packets",
                                 doc="sequence numbers further behind the newest are dropped",
                                 source="assumption: > 50 ms of reordering at 1 kHz with margin")
    max_datagrams_per_tick: int = param(64, lo=1, hi=10**5, unit="packets",
                                        doc="at most this many datagrams are read per tick "
                                            "(a flood cannot stall the loop)",
                                        source="assumption: 1 expected, duplicates and bursts fit")
    emulator_capacity: int = param(8192, lo=16, hi=10**7, unit="packets",
                                   doc="packets the emulated network can hold in flight",
                                   source="assumption: > (max delay / period) x 2 copies (checked)")
    handshake_timeout_s: float = param(10.0, lo=0.1, hi=3600.0, unit="s",
                                       doc="give up if the peer has not answered within this time")
    start_delay_s: float = param(0.3, lo=0.01, hi=60.0, unit="s",
                                 doc="the loops start this long after the handshake completes",
                                 source="assumption: room for the START exchange to be repeated")
    scheduling: str = param("auto", choices=SCHEDULING,
                            doc="'auto': SCHED_FIFO and locked memory if permitted, else normal "
                                "(said at start); 'fifo': refuse to run without; 'normal'")
    fifo_priority: int = param(80, lo=1, hi=99, unit="", doc="SCHED_FIFO priority",
                               source="assumption: above kernel threads' default 50")
    spin_margin_s: float = param(3e-4, lo=0.0, hi=0.01, unit="s",
                                 doc="normal scheduling: sleep until this long before the deadline, "
                                     "then spin (never under FIFO)",
                                 source="field notes: 170 µs-1 ms p99 wake-up lateness here")
    log_flush_s: float = param(0.1, lo=1e-3, hi=10.0, unit="s",
                               doc="the log is written and flushed in blocks of this duration",
                               source="issue: a killed process loses at most a fraction of a second")
    log_fsync: bool = param(True, doc="fsync each log block (durable against power loss too)")
    operator_source: str = param("hand", choices=OPERATOR_SOURCES,
                                 doc="master operator: 'hand' (simulated hand and intent), "
                                     "'script' (handle moved exactly along the intent), "
                                     "'file' (recorded intent through the simulated hand)")
    operator_file: str = param("", doc="recorded intent for operator_source = 'file': the "
                                       "simulator's formats (a .csv with a header 't [s], "
                                       "x_int [mm]', an .npz or .mat with t, the column and their "
                                       "units; bilateral.plants.recorded), piecewise-linear "
                                       "between its samples")
    operator_column: str = param("x_int", doc="the column of operator_file that holds the "
                                              "position (axis a of sim.axes > 1: 'x_int[a]')")
    estop_at_s: float = param(math.inf, lo=0.0, unit="s",
                              doc="the master raises an e-stop at this time (scripted tests; "
                                  "inf = never)")


def max_hold_bandwidth_rad_s(estimators, period_s: float, damping_ratio: float) -> float:
    """The largest safe-hold bandwidth whose sampled loop is stable and does not ring.

    The hold ``a = -w^2 (x - x_hold) - 2 zeta w v_hat`` acts through the DOB on the
    nominal double integrator, sampled at ``period_s`` with a zero-order hold; ``v_hat``
    is the scenario's pseudo-derivative ``v[k] = p v[k-1] + c (x[k] - x[k-1])`` (or the
    exact velocity). State ``(x, v, v_hat[k-1], x[k-1])``; the bound is the largest ``w``
    for which every closed-loop pole lies inside the unit circle with a damping ratio
    (of ``s = ln z / T``) of at least ``min(0.5, zeta)``. The velocity filter's lag, not
    the sample rate alone, sets it: 60 rad/s for g = 200 rad/s at 1 kHz, zeta = 1; beyond
    about 400 rad/s the hold is unstable and chatters at the current limit.
    """
    import numpy as np

    from ..filters import pseudo_derivative_coefficients

    T = float(period_s)
    if estimators.velocity_source == "exact":
        p, c, exact = 0.0, 0.0, True
    else:
        p, c = pseudo_derivative_coefficients(estimators.velocity_cutoff_rad_s, T,
                                              estimators.velocity_discretisation)
        exact = False
    need = min(0.5, damping_ratio)

    def ok(w: float) -> bool:
        kp, kd = w * w, 2.0 * damping_ratio * w
        vel = np.array([0.0, 1.0, 0.0, 0.0]) if exact else np.array([c, 0.0, p, -c])
        acc = -kp * np.array([1.0, 0.0, 0.0, 0.0]) - kd * vel
        A = np.array([np.array([1.0, T, 0.0, 0.0]) + 0.5 * T * T * acc,
                      np.array([0.0, 1.0, 0.0, 0.0]) + T * acc, vel, [1.0, 0.0, 0.0, 0.0]])
        z = np.linalg.eigvals(A)
        z = z[np.abs(z) > 1e-9]  # the structural pole at 0
        if np.any(np.abs(z) >= 1.0):
            return False
        s = np.log(z.astype(complex)) / T
        return bool(np.all(-s.real >= need * np.abs(s) - 1e-12))

    lo, hi = 0.0, 1.0
    while ok(hi) and hi < 1e6:
        lo, hi = hi, 2.0 * hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _default_channel() -> DelayParams:
    # no emulated delay unless asked for: a plain real-time run over the real network
    return DelayParams(constant_s=0.0, variable="none", variable_s=0.0)


def _section(cls: type, name: str, values: Any):
    if not isinstance(values, dict):
        raise ConfigError(name, "expected a table", f"[{name}] with keys")
    names = {f.name for f in dataclasses.fields(cls)}
    base = dataclasses.asdict(_default_channel()) if cls is DelayParams else {}
    for key in values:
        if key not in names:
            raise ConfigError(f"{name}.{key}", "unknown key", "one of " + ", ".join(sorted(names)))
    try:
        return cls(**{**base, **values})
    except ConfigError as err:
        raise ConfigError(f"{name}.{err.key}", err.message, err.allowed) from None


@dataclass(frozen=True)
class RealtimeConfig:
    """A scenario plus what the real-time run needs; identical on both sides.

    Parameters
    ----------
    scenario : Scenario
    realtime : RealtimeParams
    control_channel, measurement_channel : DelayParams
        Emulated delay master → slave and slave → master.
    """

    scenario: Any
    realtime: RealtimeParams
    control_channel: DelayParams
    measurement_channel: DelayParams

    def __post_init__(self) -> None:
        self.check()

    @classmethod
    def build(cls, scenario, data: dict[str, Any] | None = None) -> RealtimeConfig:
        """From a scenario and the parsed real-time TOML (sections realtime and the channels)."""
        data = dict(data or {})
        for key in data:
            if key not in ("realtime", *CHANNELS):
                raise ConfigError(key, "unknown section of the real-time configuration",
                                  "realtime, control_channel, measurement_channel")
        rt = _section(RealtimeParams, "realtime", data.get("realtime", {}))
        channels = {}
        for name in CHANNELS:
            supplied = _scenario_channel(scenario, name)
            if supplied is not None and name in data:
                raise ConfigError(name, f"given twice (the scenario of world {scenario.world!r} "
                                  "has it)", "set it in the scenario")
            if supplied is not None:
                channels[name] = supplied
            else:
                channels[name] = _section(DelayParams, name, data.get(name, {}))
        return cls(scenario, rt, channels["control_channel"], channels["measurement_channel"])

    @classmethod
    def from_toml(cls, scenario, text: str) -> RealtimeConfig:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ConfigError("realtime", f"not valid TOML: {err}") from None
        return cls.build(scenario, data)

    def with_changes(self, changes: dict[str, Any]) -> RealtimeConfig:
        """Change dotted keys of the real-time sections (``realtime.watchdog_timeout_s``, ...)."""
        data = self.to_dict()
        for key, value in changes.items():
            section, _, name = key.partition(".")
            if section in CHANNELS and _scenario_channel(self.scenario, section) is not None:
                raise ConfigError(key, f"the scenario of world {self.scenario.world!r} gives "
                                  "this channel", "set it in the scenario (its channel section)")
            if section not in data or not name:
                raise ConfigError(key, "unknown key", "realtime.*, control_channel.*, "
                                  "measurement_channel.*")
            data[section][name] = value
        return RealtimeConfig.build(self.scenario, data)

    def to_dict(self) -> dict[str, Any]:
        out = {"realtime": dataclasses.asdict(self.realtime)}
        for name in CHANNELS:
            if _scenario_channel(self.scenario, name) is None:
                out[name] = dataclasses.asdict(getattr(self, name))
        return out

    def to_toml(self, comments: bool = False) -> str:
        """The scenario and the real-time sections, fully resolved (with units and ranges if asked)."""
        from ..scenarios.schema import _toml_value

        lines = [self.scenario.to_toml(comments=comments).rstrip("\n")]
        for section in self.to_dict():
            obj = getattr(self, section)
            lines += ["", f"[{section}]"]
            for f in dataclasses.fields(obj):
                text = f"{f.name} = {_toml_value(getattr(obj, f.name))}"
                if comments:
                    meta = f.metadata
                    note = f"{meta.get('doc', '')}; allowed {allowed_text(meta)}"
                    if meta.get("source"):
                        note += f"; source: {meta['source']}"
                    text = f"{text:<44} # {note}"
                lines.append(text)
        return "\n".join(lines) + "\n"

    def digest(self) -> bytes:
        """SHA-256 of :meth:`to_toml` (without comments): what the handshake compares (32 bytes)."""
        return hashlib.sha256(self.to_toml().encode("utf-8")).digest()

    @property
    def period_s(self) -> float:
        return self.scenario.sim.period_s

    def incoming(self, role: str) -> DelayParams:
        """The emulated channel ``role`` receives on: a master (``master``, or one of several,
        ``master.1``, ...) the measurement channel, every other device the control channel."""
        return self.measurement_channel if receives_measurements(role) else self.control_channel

    def stale_after_s(self, role: str) -> float:
        """Newest peer data older than this is a fault (``stale_data``), s.

        Without loss the newest packet at tick ``k`` was sent no earlier than
        ``k - ceil(max_delay / T)``: its age is at most the worst-case delay plus
        one period, plus scheduling lateness, which ``stale_margin_s`` covers. A
        lossy channel (loss model or duplication does not matter, loss does) may
        lose a run of packets: there, the watchdog time is added.
        """
        ch = self.incoming(role)
        rt = self.realtime
        lossy = ch.loss != "none"
        return (ch.max_delay_s + self.period_s + rt.stale_margin_s
                + (rt.watchdog_timeout_s if lossy else 0.0))

    def outage_gap_s(self, role: str) -> float:
        """A gap in new peer data longer than this is an outage (recorded), s.

        The newest packet advances at least every ``jitter + T`` on a lossless
        channel (the gaps of a jittery channel reach its jitter width); five more
        periods of slack keep ordinary scheduling noise out.
        """
        ch = self.incoming(role)
        spread = max(ch.max_delay_s - ch.constant_s,
                     ch.duplicate_lag_s if ch.duplicate_probability > 0 else 0.0)
        return spread + 6 * self.period_s

    def check(self) -> None:
        """Constraints between sections: watchdog vs jitter, packet age vs delay, store size."""
        rt = self.realtime
        period = self.period_s
        for name in CHANNELS:
            ch = getattr(self, name)
            jitter = ch.max_delay_s - ch.constant_s
            spread = max(jitter, ch.duplicate_lag_s if ch.duplicate_probability > 0 else 0.0)
            need = spread + 10 * period
            if rt.watchdog_timeout_s <= need:
                raise ConfigError(
                    "realtime.watchdog_timeout_s",
                    f"{rt.watchdog_timeout_s:g} s does not tolerate the {name} jitter "
                    f"({jitter:g} s): newest-packet gaps reach the jitter width",
                    f"> {need:g} s (jitter + 10 periods)")
            worst = ch.max_delay_s + (ch.duplicate_lag_s if ch.duplicate_probability > 0 else 0.0)
            if rt.max_packet_age_s <= worst + rt.clock_tolerance_s:
                raise ConfigError("realtime.max_packet_age_s",
                                  f"{rt.max_packet_age_s:g} s would drop every packet of the "
                                  f"{name} (delay up to {worst:g} s)",
                                  f"> {worst + rt.clock_tolerance_s:g} s")
            in_flight = 2 * (worst / period + 1) + rt.max_datagrams_per_tick
            if rt.emulator_capacity < in_flight:
                raise ConfigError("realtime.emulator_capacity",
                                  f"{rt.emulator_capacity} cannot hold the {name}'s packets in flight",
                                  f">= {math.ceil(in_flight)}")
        est = self.scenario.estimators
        if hasattr(est, "for_joint"):
            # an arm: the hold is per joint, through each joint's DOB; every joint shares the
            # velocity filter the bound depends on
            est = est.for_joint(self.scenario.slave, 0)
        w_max = max_hold_bandwidth_rad_s(est, period, rt.hold_damping_ratio)
        if rt.hold_bandwidth_rad_s > w_max:
            raise ConfigError("realtime.hold_bandwidth_rad_s",
                              f"{rt.hold_bandwidth_rad_s:g} rad/s: the sampled safe hold rings or "
                              f"is unstable at period {period:g} s with this velocity filter",
                              f"0 to {w_max:.4g} rad/s")
        if rt.operator_source == "file" and not rt.operator_file:
            raise ConfigError("realtime.operator_file", "empty", "a path, for operator_source = 'file'")


def _scenario_channel(scenario, name: str):
    """The scenario's own section for the channel ``name`` (None: the real-time file's).

    Its ``[control_channel]`` / ``[measurement_channel]`` (the network world's), else the
    ``[channel]`` every link of its world takes (the multilateral world's), for both.
    """
    sections = scenario.sections
    if name in sections:
        return sections[name]
    if "channel" in sections and not any(ch in sections for ch in CHANNELS):
        return sections["channel"]
    return None


def receives_measurements(role: str) -> bool:
    """Whether the device ``role`` is a master (``master``, ``master.N``): it receives the
    measurement channel (slave -> master), every other device the control channel."""
    return role.partition(".")[0] == "master"


def load_realtime_config(scenario, path: str | Path | None = None,
                         changes: dict[str, Any] | None = None) -> RealtimeConfig:
    """Scenario + optional real-time TOML file + dotted changes → :class:`RealtimeConfig`."""
    text = ""
    if path is not None:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as err:
            raise ConfigError("realtime", f"cannot read {str(path)!r}: {err.strerror}",
                              "a readable TOML file") from None
    cfg = RealtimeConfig.from_toml(scenario, text)
    return cfg.with_changes(changes) if changes else cfg
