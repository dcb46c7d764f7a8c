"""Run one side in real time: warm up, handshake, the periodic loop, shut down, report.

The loop is periodic on absolute deadlines ``start + k T``: it waits for the
deadline (:class:`~bilateral.realtime.timing.Waiter`), runs :meth:`Side.tick`,
and goes on to ``k + 1``. A tick that wakes a whole period or more late is an
*overrun*: the missed ticks are skipped and counted, never caught up in a burst.
While the loop runs the garbage collector is frozen and disabled, every array
is preallocated, and nothing is printed; the log is written by a background
thread.
"""

from __future__ import annotations

import gc
import json
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..network.channel import CONTROL_STREAM, MEASUREMENT_STREAM
from . import packets
from .config import RealtimeConfig, receives_measurements
from .device_spec import make_device
from .handshake import master_handshake, slave_handshake
from .link import Link
from .log import LogWriter
from .report import format_summary, summary_of
from .side import SAFE, Side
from .timing import MonotonicClock, Waiter, enter_realtime, leave_realtime
from .transport import MockTransport, open_udp

EXIT_OK, EXIT_SAFE_STOP, EXIT_HANDSHAKE = 0, 4, 5
# how long the live view goes on serving after the loop ended (its page shows the end)
VIEW_LINGER_S = 1.0


@dataclass
class RunResult:
    """What a side reports at the end (also written to ``ROLE.summary.json``)."""

    role: str
    exit_code: int
    summary: dict = field(default_factory=dict)


def incoming_schedule(config: RealtimeConfig, role: str, sender: str | None = None):
    """The emulated delay schedule of the channel this side receives on (None: no emulation).

    ``sender``: the link's peer, for a world whose every link has its own draws (the
    multilateral world's ``[channel]``, :attr:`RealtimeForm.link_stream`): the schedule
    is then drawn from that link's stream of the simulator's seed, exactly its delivery
    plan.
    """
    from ..network.delay import packet_schedule
    from .worlds import realtime_form

    name = "measurement_channel" if receives_measurements(role) else "control_channel"
    channel = getattr(config, name)
    form = realtime_form(config.scenario.world)
    if sender is not None and form.link_channel is not None:
        # a link with its own delay model ([link.g]) takes it; the others the configured channel
        own = form.link_channel(config.scenario, sender, role)
        if own is not config.scenario.sections.get("channel"):
            channel = own
    if (channel.max_delay_s == 0.0 and channel.loss == "none"
            and channel.duplicate_probability == 0.0):
        return None
    sc = config.scenario
    period = sc.sim.period_s
    # the simulator's schedule exactly: as many packets as samples, the same seed streams
    # (sim.seed, 1) and (sim.seed, 2); ticks past the end (the shutdown ramp) wrap around
    n = int(round(sc.sim.duration_s / period)) + 1
    stream = CONTROL_STREAM if name == "control_channel" else MEASUREMENT_STREAM
    link_stream = realtime_form(sc.world).link_stream
    if sender is not None and link_stream is not None:
        stream = link_stream(sc, sender, role)
    return packet_schedule(channel, n, period, (sc.sim.seed, stream))


def log_header(role: str, config: RealtimeConfig, session: int, scheduling: str) -> dict:
    """What a side's log header records (see :mod:`bilateral.realtime.log`).

    Besides the run's identity: the axis count, the world signals this side's
    records hold per axis, and the world signal its data age is.
    """
    from .worlds import world_sides

    sc = config.scenario
    steps = world_sides(sc)[role]
    return {"role": role, "period_s": config.period_s, "config": config.to_toml(),
            "scenario": sc.to_toml(comments=False),
            "config_hash": config.digest().hex(), "session": session, "scheduling": scheduling,
            # (a device of joints logs per joint: its channels)
            "axes": steps.channels(sc.sim.axes), "signals": list(steps.signals),
            "age_name": steps.age_signal}


def open_log(path: Path, role: str, config: RealtimeConfig, session: int, scheduling: str,
             block_records: int, n_blocks: int = 16, fsync: bool = True) -> LogWriter:
    """A :class:`LogWriter` with the header and the fields of this side's records."""
    from .log import log_fields
    from .worlds import world_sides

    steps = world_sides(config.scenario)[role]
    return LogWriter(path, log_header(role, config, session, scheduling), block_records,
                     n_blocks=n_blocks, fsync=fsync,
                     fields=log_fields(steps.channels(config.scenario.sim.axes), steps.signals))


def peer_bounds(config: RealtimeConfig, role: str, peer: str | None = None) -> np.ndarray:
    """What each value ``peer`` (default: the other of two) sends ``role`` can physically be
    (:func:`payload_bounds`)."""
    from .worlds import payload_bounds

    if peer is None:
        peer = "slave" if role == "master" else "master"
    return payload_bounds(config.scenario, peer, packets.N_VALUES)


def roster(config: RealtimeConfig) -> tuple[str, ...]:
    """The session's peers: the device names of the world's ``RT_SIDES``, in roster order."""
    from .worlds import world_sides

    return tuple(world_sides(config.scenario))


def session_links(transport, key: bytes, role: str, config: RealtimeConfig, session,
                  addresses: dict | None = None):
    """This side's :class:`Link` (two peers) or :class:`~bilateral.realtime.peers.LinkGroup`.

    ``session``: the handshake's :class:`~bilateral.realtime.handshake.Session` (each
    link's clock offset and round trip); ``addresses``: ``{peer name: (host, port)}``
    where each link sends (None: the transport's one peer).
    """
    from .peers import LinkGroup

    names = roster(config)
    axes = config.scenario.sim.axes
    rt, period = config.realtime, config.period_s
    links = []
    for name in names:
        if name == role:
            continue
        schedule = incoming_schedule(config, role, name)
        offset, rtt = session.clock_of(names.index(name) + 1)
        link = Link(transport, packets.Codec(key, role, axes, name, names), session.session,
                    offset, session.start_local_s, period, rt, schedule, rtt,
                    bounds=peer_bounds(config, role, name),
                    address=None if addresses is None else addresses.get(name))
        if name == names[0]:
            link.start_ids = session.ids  # the coordinator repeats START until acknowledged
        links.append(link)
    if len(names) == 2:
        return links[0]
    return LinkGroup(transport, links, rt.max_datagrams_per_tick)


def warm_up(config: RealtimeConfig, role: str, ticks: int = 50) -> None:
    """Compile every kernel the loop calls before the loop starts (numba compiles on first call)."""
    from .handshake import Session
    from .timing import FakeClock

    clock = FakeClock()
    end = MockTransport()
    axes = config.scenario.sim.axes
    names = roster(config)
    key = b"w" * 32
    link = session_links(end, key, role, config, Session(1, 0.0, 0.0, 0.0, (0, 0),
                                                         clocks=((0.0, 0.0),) * len(names)))
    peers = [packets.Codec(key, name, axes, role, names) for name in names if name != role]
    device = make_device("sim", config, role)
    side = Side(role, config, device, link, clock, 0.0)
    buf = bytearray(packets.MAX_PACKET_SIZE)
    for k in range(ticks):
        for peer in peers:
            n = peer.encode_values(buf, packets.DATA, 0, 1, k, clock.now(), 0.0,
                                   (0.0,) * peer.n_values)
            end.inject(bytes(buf[:n]))
        side.tick(k, clock.now())
        clock.advance(config.period_s)
    side.request_shutdown()
    k = ticks
    while not side.finished and k < ticks + 10_000:
        side.tick(k, clock.now())
        clock.advance(config.period_s)
        k += 1


def run_side(role: str, config: RealtimeConfig, key: bytes, listen: tuple[str, int],
             peer: tuple[str, int] | None, out_dir: Path | None, device_spec: str = "sim",
             quiet: bool = False, device_factory=None, peers: dict | None = None,
             view: tuple[str, int] | None = None) -> RunResult:
    """Run one peer (the master or the slave of two) until the end of the scenario, a stop or
    a fault.

    ``peer``: the two-peer form, the slave's address at the master (the slave learns
    the master's). ``peers``: a session of more than two, ``{device name: (host, port)}``
    of every other peer of the world's roster; the roster's first device coordinates
    the handshake (:func:`~bilateral.realtime.handshake.master_handshake`).

    ``view``: ``(host, port)`` where the live view serves (``--view``,
    :mod:`bilateral.view`): a process of its own fed once per tick; its URL (with the
    token) is printed. Every side, viewed or not, can take a live gain change
    (:mod:`bilateral.realtime.tuning`).

    ``device_factory(device_spec, config, role)`` opens the side's device; the command
    layer passes the hardware registry's (``hardware.registry.make_device``), so that
    this layer, below ``hardware/``, never imports it. Default: the simulated device or a
    ``module:Class`` (:func:`bilateral.realtime.device_spec.make_device`).

    Returns a :class:`RunResult` whose ``exit_code`` is 0 for a normal end (the
    scenario's duration, SIGINT/SIGTERM, or the peer's normal end), 4 for a stop
    in the safe state for any other cause (watchdog, e-stop, fault), 5 when the
    handshake timed out. A configuration mismatch raises ConfigError.
    """
    from .handshake import HandshakeTimeout

    def say(text: str) -> None:
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    rt = config.realtime
    period = config.period_s
    names = roster(config)
    coordinator = names[0]
    if role not in names:
        from ..errors import ConfigError

        raise ConfigError("DEVICE", f"{role!r} is not a device of world "
                          f"{config.scenario.world!r}", ", ".join(names))
    if len(names) > 2:
        peers = _check_peers(names, role, peers)
    codec = packets.Codec(key, role, config.scenario.sim.axes,
                          None if role == coordinator else coordinator, names)
    digest = config.digest()
    # what an operator can get wrong is refused before the compile and the handshake
    if out_dir is not None:
        out_dir = prepare_out_dir(Path(out_dir), config)
    ids = packets.roster_ids(names)
    transport = open_udp(listen, peer, peers={ids[n]: a for n, a in (peers or {}).items()})
    try:
        # a device that cannot be opened is refused before the compile (torque stays off)
        device = (device_factory or make_device)(device_spec, config, role)
    except BaseException:
        transport.close()
        raise
    live = tuner = None
    try:
        if view is not None:
            from ..view.launch import start_live

            # started now, before SCHED_FIFO (the server's process runs at normal priority);
            # it imports and starts while this side compiles
            live = start_live(config, role, *view, timeout_s=None)
        say(f"{role}: configuration {digest.hex()[:16]}…, period {period * 1e3:g} ms, "
            f"duration {config.scenario.sim.duration_s:g} s; compiling…")
        warm_up(config, role)
        from .tuning import Tuner

        tuner = Tuner(config.scenario)
        if live is not None:
            print(f"{role}: live view at {live.wait_url()}", file=sys.stderr, flush=True)
    except BaseException:
        if live is not None:
            live.close()
        transport.close()
        getattr(device, "close", device.disable)()
        raise
    clock = MonotonicClock()
    status = enter_realtime(rt.scheduling, rt.fifo_priority)
    say(f"{role}: {status.message}")
    stop = {"shutdown": False, "estop": False}

    def interrupt(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt

    def on_stop(signum, frame):  # noqa: ARG001
        stop["shutdown"] = True

    def on_estop(signum, frame):  # noqa: ARG001
        stop["estop"] = True

    # until the loop runs, SIGINT/SIGTERM abort the handshake; then they request a shutdown
    old = {s: signal.signal(s, interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, on_estop)
    log = None
    try:
        from .handshake import discard_queued

        # what queued while this side compiled is stale (whichever side started first)
        discard_queued(transport)
        say(f"{role}: listening on {transport.address[0]}:{transport.address[1]}"
            + (f", peer {peer[0]}:{peer[1]}" if peer else "") + "; handshake…")
        try:
            if role == coordinator:
                session = master_handshake(transport, codec, clock, digest, period, rt,
                                           None if len(names) == 2 else transport.peers)
            else:
                session = slave_handshake(transport, codec, clock, digest, period, rt)
        except (HandshakeTimeout, KeyboardInterrupt) as err:
            why = str(err) or "interrupted"
            say(f"{role}: handshake failed: {why}")
            return RunResult(role, EXIT_HANDSHAKE, {"error": why})
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, on_stop)
        say(f"{role}: session {session.session:08x}, peer clock offset "
            f"{session.peer_offset_s * 1e6:.1f} µs; running")
        log_path = None
        if out_dir is not None:
            log_path = out_dir / f"{role}.log"
            block = max(1, int(round(rt.log_flush_s / period)))
            log = open_log(log_path, role, config, session.session, status.message, block,
                           fsync=rt.log_fsync)
        link = session_links(transport, key, role, config, session,
                             None if len(names) == 2 else peers)
        side = Side(role, config, device, link, clock, session.start_local_s, log)
        side.tuner = tuner
        side.feed = live.feed if live is not None else None
        n_max = int(math.ceil((config.scenario.sim.duration_s + rt.safe_ramp_s
                               + rt.startup_timeout_s + 1.0) / period))
        lateness = np.full(n_max, np.nan)
        compute = np.full(n_max, np.nan)
        work = np.full(n_max, np.nan)
        waiter = Waiter(0.0 if status.fifo else rt.spin_margin_s)
        n_ticks = _loop(side, waiter, clock, session.start_local_s, period, stop, lateness, compute,
                        work, follow=role != coordinator)
        side.say_goodbye(clock.now())
        summary = summary_of(side, status, lateness, compute, work, n_ticks, session, log_path)
        summary["tunings"] = side.tunings
        if side.tunings:
            # what each change's build cost the loop, once, at its arrival (not at its tick)
            summary["tuning_build_s"] = list(tuner.build_s)
        if tuner is not None and tuner.errors:
            summary["tuning_errors"] = list(tuner.errors)
        if hasattr(device, "summary"):  # a hardware device: its causes, bus time (issue 17)
            device.disable()
            summary["device"] = device.summary()
            if out_dir is not None:
                try:
                    device.save_log(Path(out_dir) / f"{role}.device.npz")
                except OSError as err:
                    say(f"{role}: cannot write {role}.device.npz: {err.strerror or err}")
    except BaseException:
        device.write_current(np.zeros(device.axes))
        device.disable()
        raise
    finally:
        device.disable()
        if hasattr(device, "close"):
            device.close()
        for s, handler in old.items():
            signal.signal(s, handler)
        if status.fifo or status.locked_memory:
            leave_realtime()
        transport.close()
        if log is not None:
            log.close()
        if tuner is not None:
            tuner.close()
        if live is not None:
            # the page's last frames show the end (mode safe, the cause) before it goes
            time.sleep(VIEW_LINGER_S)
            live.close()
    if out_dir is not None:
        summary["log_records"] = int(log.records)
        summary["log_error"] = log.error
        try:
            (Path(out_dir) / f"{role}.summary.json").write_text(
                json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        except OSError as err:
            # a full disk: the run still ends in its safe state and says so (one line)
            say(f"{role}: cannot write {role}.summary.json: {err.strerror or err}")
    say(format_summary(summary))
    code = EXIT_SAFE_STOP if side.faulted else EXIT_OK
    return RunResult(role, code, summary)


def _check_peers(names: tuple[str, ...], role: str, peers: dict | None) -> dict:
    """Every other peer's address, no more: one line naming ``--peer`` otherwise."""
    from ..errors import ConfigError

    peers = dict(peers or {})
    others = [n for n in names if n != role]
    missing = [n for n in others if n not in peers]
    unknown = [n for n in peers if n not in others]
    if missing or unknown:
        what = (f"no address for {', '.join(missing)}" if missing
                else f"{', '.join(unknown)} is not another peer of this session")
        raise ConfigError("--peer", what, "NAME=HOST:PORT for each of " + ", ".join(others))
    return peers


def prepare_out_dir(out_dir: Path, config: RealtimeConfig) -> Path:
    """Create the run folder and write ``config.toml``; one line (``--out``) if it cannot be written."""
    from ..errors import ConfigError

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "config.toml").write_text(config.to_toml(), encoding="utf-8")
    except OSError as err:
        raise ConfigError("--out", f"cannot write the run folder {str(out_dir)!r}: "
                          f"{err.strerror or err}", "a folder this user can create and write") from None
    return out_dir


def _loop(side: Side, waiter: Waiter, clock, start_s: float, period_s: float, stop: dict,
          lateness: np.ndarray, compute: np.ndarray, work: np.ndarray, follow: bool = False) -> int:
    """The periodic loop; returns the number of ticks run. Nothing here allocates arrays or prints.

    ``follow`` (every peer but the coordinator: the slave of two): tick ``k``'s deadline
    follows the coordinator's clock as tracked by the link with it
    (:meth:`Link.grid_shift_s`), so the grids stay
    together however the clocks drift.
    """
    n_max = lateness.shape[0]
    k = 0
    ticks = 0
    shift = 0.0
    link = side.link if side.group is None else side.group.links[0]  # the coordinator's
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        while side.mode != SAFE:
            deadline = start_s + k * period_s - shift
            waiter.wait(deadline)
            now = clock.now()
            if follow:
                shift = link.grid_shift_s(now)
            late = now - deadline
            if late >= period_s:
                # overrun: skip to the current period, never a burst of catch-up ticks
                missed = int(late // period_s)
                k += missed
                side.overruns += missed
                late -= missed * period_s
            if stop["shutdown"]:
                side.request_shutdown()
            if stop["estop"]:
                side.request_estop()
            side.tick(k, now, late)
            j = ticks % n_max
            lateness[j] = late
            compute[j] = side.last_compute_s
            work[j] = clock.now() - now
            ticks += 1
            k += 1
    finally:
        gc.enable()
        gc.unfreeze()
    return ticks
