"""What ``bilateral rt master | slave | keygen`` and ``bilateral plot`` do (the CLI's thin layer)."""

from __future__ import annotations

import json
import os
import secrets
import sys
from pathlib import Path

from ..errors import ConfigError
from .worlds import RT_WORLDS  # worlds with a two-process form

RT_SECTIONS = ("realtime", "control_channel", "measurement_channel")


def split_changes(scenario_sections, changes: dict) -> tuple[dict, dict]:
    """Dotted changes for the scenario and for the real-time sections."""
    sc, rt = {}, {}
    for key, value in changes.items():
        section = key.partition(".")[0]
        if section in RT_SECTIONS and section not in scenario_sections:
            rt[key] = value
        else:
            sc[key] = value
    return sc, rt


def build_config(name: str, changes: dict, rt_file: Path | None):
    from ..scenarios import load_scenario
    from ..scenarios.schema import Scenario
    from .config import load_realtime_config

    base = load_scenario(name)
    if base.world not in RT_WORLDS:
        # before any compile: the grasp and fobs worlds have no master/slave split
        raise ConfigError("NAME", f"{base.name!r} is of world {base.world!r}, which has no "
                          "two-process form", "a scenario of world " + " or ".join(RT_WORLDS))
    sc_changes, rt_changes = split_changes(base.sections, changes)
    scenario: Scenario = base.with_changes(sc_changes) if sc_changes else base
    return load_realtime_config(scenario, rt_file, rt_changes)


def show(name: str, changes: dict, rt_file: Path | None) -> int:
    """Print the resolved real-time configuration (what both sides must agree on) and its hash."""
    config = build_config(name, changes, rt_file)
    sys.stdout.write(config.to_toml(comments=True))
    print(f"# configuration hash (compared by the handshake): {config.digest().hex()}")
    return 0


def keygen(path: Path, force: bool = False) -> int:
    """Write a new 32-byte key as hex, created readable by the owner only (0600), atomically.

    The key is written to a temporary file created with mode 0600 in the same
    folder, fsynced, and renamed over ``path``: the key is never readable by
    others, not even for an instant, and a reader never sees half a key. An
    existing file is kept unless ``force``.
    """
    path = Path(path)
    if path.exists() and not force:
        raise ConfigError("key_file", f"{str(path)!r} exists; not overwriting",
                          "a new file name, or --force to replace it")
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, (secrets.token_hex(32) + "\n").encode("ascii"))
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as err:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass  # a path under a file: there is no temporary file to remove
        raise ConfigError("key_file", f"cannot write {str(path)!r}: {err.strerror or err}",
                          "a writable folder") from None
    print(f"wrote a 32-byte key to {path}; copy it to the other machine over a secure channel")
    return 0


def run_rt(role: str, name: str, changes: dict, rt_file: Path | None, key_file: Path,
           listen: str | None, peer: str | None, out: Path | None, device: str,
           view: str | None = None) -> int:
    from ..hardware.registry import make_device  # issue 17: the hardware backends, then sim
    from .packets import load_key
    from .run import run_side
    from .transport import parse_address, resolve

    config = build_config(name, changes, rt_file)
    key = load_key(key_file)
    if role == "slave":
        if listen is None:
            raise ConfigError("--listen", "the slave needs an address to listen on", "HOST:PORT")
        local = resolve(parse_address(listen, "--listen"), "--listen", passive=True)
        remote = None
    else:
        if peer is None:
            raise ConfigError("--peer", "the master needs the slave's address", "HOST:PORT")
        remote = resolve(parse_address(peer, "--peer"), "--peer")
        local = resolve(parse_address(listen, "--listen"), "--listen", passive=True) if listen else (
            "::" if ":" in remote[0] else "0.0.0.0", 0)
    folder = Path(out) if out is not None else Path("bilateral-out") / f"rt-{config.scenario.name}"
    result = run_side(role, config, key, local, remote, folder, device, device_factory=make_device,
                      view=_view_address(view))
    return result.exit_code


def _view_address(text: str | None):
    """``--view``'s (host, port), None without it (checked before any compile)."""
    if text is None:
        return None
    try:
        import aiohttp  # noqa: F401
    except ImportError:
        raise ConfigError("--view", "the live view needs aiohttp",
                          "pip install 'bilateral[view]'") from None
    from ..view.launch import parse_view

    return parse_view(text)


def run_peer(device: str, name: str, changes: dict, rt_file: Path | None, key_file: Path,
             listen: str, peers: list[str], out: Path | None, device_spec: str,
             view: str | None = None) -> int:
    """One peer of a session (``bilateral rt peer DEVICE NAME``): the device ``device`` of
    the world's roster, the address of every other peer as ``NAME=HOST:PORT``.

    A world of two devices runs as the two-peer form (``rt master`` / ``rt slave``:
    the other device's address is needed only by the roster's first).
    """
    from ..hardware.registry import make_device
    from .packets import load_key
    from .run import roster, run_side
    from .transport import parse_address, resolve

    config = build_config(name, changes, rt_file)
    names = roster(config)
    if device not in names:
        raise ConfigError("DEVICE", f"{device!r} is not a device of world "
                          f"{config.scenario.world!r}", ", ".join(names))
    key = load_key(key_file)
    local = resolve(parse_address(listen, "--listen"), "--listen", passive=True)
    addresses = {}
    for text in peers:
        peer, sep, address = str(text).partition("=")
        if not sep or not peer:
            raise ConfigError("--peer", f"{text!r} is not NAME=HOST:PORT",
                              "e.g. slave=127.0.0.1:9002, one per other peer")
        addresses[peer] = resolve(parse_address(address, "--peer"), "--peer")
    folder = Path(out) if out is not None else Path("bilateral-out") / f"rt-{config.scenario.name}"
    if len(names) == 2:
        other = names[1] if device == names[0] else names[0]
        remote = addresses.get(other) if device == names[0] else None
        if device == names[0] and remote is None:
            raise ConfigError("--peer", f"no address for {other}", f"{other}=HOST:PORT")
        result = run_side(device, config, key, local, remote, folder, device_spec,
                          device_factory=make_device, view=_view_address(view))
    else:
        result = run_side(device, config, key, local, None, folder, device_spec,
                          device_factory=make_device, peers=addresses, view=_view_address(view))
    return result.exit_code


def _roster_of_logs(scenario, headers: dict) -> bool:
    """Whether the logs are of the devices of the scenario's roster (all of them or, for
    two peers, one of them: a lone master or slave log)."""
    from .worlds import world_sides

    try:
        names = set(world_sides(scenario))
    except ConfigError:
        return False  # a world without a real-time form
    return set(headers) == names or (len(names) == 2 and set(headers) <= names)


def plot(path: Path, quiet: bool = False) -> int:
    """Convert a run's logs to trajectory.npz/.csv, print the metrics and timing, write figures."""
    from ..plot.realtime import realtime_figures
    from ..scenarios.schema import Scenario
    from .trajectory import logs_to_trajectory

    path = Path(path)
    try:
        traj, headers = logs_to_trajectory(path)
    except (FileNotFoundError, ValueError) as err:
        raise ConfigError("path", str(err), "a real-time run folder or one of its .log files") from None
    folder = path if path.is_dir() else path.parent
    # the whole run (waiting, ramps) is saved; the world's metrics and figures see the
    # scenario's own grid, 0 .. duration, as a simulation of it would
    written = traj.save(folder, formats=("npz", "csv"))
    scenario = Scenario.from_toml(traj.scenario_toml[0]) if traj.scenario_toml[0] else None
    metrics = {}
    if scenario is not None and not _roster_of_logs(scenario, headers):
        # logs of another roster than the world's (a test's registry, an edited header):
        # the world's metrics and figures would read devices it does not have
        print(f"the logs' devices ({', '.join(headers)}) are not world "
              f"{scenario.world!r}'s roster: its metrics and figures are not computed",
              file=sys.stderr)
        scenario = None
    if scenario is not None and any(int(h.get("axes", 1)) != scenario.sim.axes for h in headers.values()):
        # a device of joints (an arm) logs per joint: the world's task-space metrics and figures
        # read signals (x_m, y_m, engaged, ...) that its logs do not hold
        print(f"the logs record each device's joints, not world {scenario.world!r}'s signals: "
              "its metrics and figures are not computed (the real-time figures are)", file=sys.stderr)
        scenario = None
    if scenario is not None and traj.t.size > 1:
        n_ticks = int(round(scenario.sim.duration_s / scenario.sim.period_s)) + 1
        run, _ = logs_to_trajectory(path, n_ticks)
        metrics = scenario.spec.entry("metrics")(run, [scenario])
        written += scenario.spec.entry("figures")(run, folder, scenario)
    written += realtime_figures(traj, folder)
    if not quiet:
        from ..tables import format_metrics_table

        for role, header in headers.items():
            print(f"{role}: {header.get('scheduling', '')}")
        if metrics:
            units, descriptions = scenario.spec.metric_docs(scenario)
            print(format_metrics_table(metrics, units, descriptions))
        print(f"{traj.t.size} common ticks; written: " + ", ".join(p.name for p in written))
        summaries = [folder / f"{role}.summary.json" for role in headers]
        for s in summaries:
            if s.is_file():
                from .run import format_summary

                summary = json.loads(s.read_text(encoding="utf-8"))
                print(format_summary(summary))
                for each in summary.get("tunings", []):
                    # (realtime_timing.png marks the same ticks)
                    print(f"  live change: {each['key']} = {each['value']:g} at tick {each['tick']} "
                          f"(t = {each['t_s']:.3f} s; planned {each['tick_planned']})")
    sys.stdout.flush()
    return 0
