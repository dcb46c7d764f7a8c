"""Start the view: in a process of its own beside a real-time side, or here over a finished run.

:func:`start_live` creates the shared block (:mod:`bilateral.view.feed`), starts the server
process (``spawn``: a fresh interpreter, before the loop enters SCHED_FIFO, so it runs at
normal priority and never holds the loop's interpreter lock) and returns once the server
listens, with its URL. :func:`serve_recorded` serves a run folder until interrupted.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import signal
import sys
from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

from ..errors import ConfigError
from .feed import Feed, block_floats, peer_rows


def parse_view(text: str | None) -> tuple[str, int]:
    """``--view [HOST:PORT]``: loopback and a free port unless named (ConfigError ``--view``)."""
    if text in (None, "", "auto"):
        return "127.0.0.1", 0
    host, sep, port = str(text).rpartition(":")
    if not sep:
        host, port = str(text), "0"
    host = host.strip("[]") or "127.0.0.1"
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 <= number <= 65535:
        raise ConfigError("--view", f"{text!r} has no valid port", "HOST:PORT with a port 0 to 65535 "
                          "(0: a free one), e.g. 127.0.0.1:8765")
    return host, number


@dataclass
class LiveView:
    """The loop's handle on its view: the feed the side writes, the URL, the process."""

    feed: Feed
    url: str
    process: object
    memory: object
    conn: object
    where: str = ""

    def wait_url(self, timeout_s: float = 60.0) -> str:
        """Wait until the server listens; its URL (ConfigError ``--view`` if it cannot)."""
        answer = None
        if self.conn.poll(timeout_s):
            try:
                answer = self.conn.recv()
            except EOFError:
                answer = None
        if not isinstance(answer, dict) or "url" not in answer:
            self.close()
            why = answer.get("error") if isinstance(answer, dict) else "the view's process did not start"
            raise ConfigError("--view", f"cannot serve the view on {self.where}: {why}",
                              "a free port on an address of this machine (default 127.0.0.1, "
                              "a free port)")
        self.url = answer["url"]
        return self.url

    def close(self) -> None:
        try:
            self.conn.send("close")
        except (OSError, ValueError):
            pass
        self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5.0)
        self.memory.close()
        try:
            self.memory.unlink()
        except FileNotFoundError:
            pass


def live_meta(config, role: str) -> dict:
    """What the server process needs to know of the run (JSON-able)."""
    from ..realtime.tuning import tunables
    from ..realtime.worlds import world_sides

    sc = config.scenario
    return {"role": role, "scenario": sc.name, "world": sc.world, "period_s": config.period_s,
            "duration_s": sc.sim.duration_s, "axis_kind": getattr(sc.sim, "axis_kind", "linear"),
            "peers": list(world_sides(config.scenario)), "scenario_toml": sc.to_toml(comments=False),
            # an n-peer run: every other device's position and force, each in its own
            # channels of the ring (view/feed.py); two sides: the peer's x_peer, f_peer
            "extra_peers": _extra_peers(config, role),
            "round_trip_delay_s": config.control_channel.max_delay_s
            + config.measurement_channel.max_delay_s,
            "tunables": [t.to_json() for t in tunables(sc)]}


def _extra_peers(config, role: str) -> list[list]:
    """``[[name, position row, force row], ...]`` of the other devices of an n-peer run."""
    from ..realtime import packets
    from ..realtime.worlds import world_sides

    names = list(world_sides(config.scenario))
    if len(names) <= 2:
        return []
    return [[name, *peer_rows(config.scenario.world, name, packets.N_VALUES)]
            for name in names if name != role]


def make_feed(config, role: str, meta: dict, block: np.ndarray) -> Feed:
    """``role``'s end of the block (:func:`live_meta`'s ``meta``, ``block_floats`` long)."""
    from ..realtime import packets
    from ..realtime.worlds import world_sides

    names = tuple(world_sides(config.scenario))
    extra = meta["extra_peers"]
    # two sides: the peer's values in x_peer, f_peer; n peers: each in its own channels
    peer = next(x for x in names if x != role)
    rows = peer_rows(config.scenario.world, peer, packets.N_VALUES) if not extra else (-1, -1)
    return Feed(block, rows, names.index(role) + 1, extra)


def start_live(config, role: str, host: str, port: int, token: str | None = None,
               timeout_s: float | None = 60.0) -> LiveView:
    """Start the server process for ``role``'s side; ConfigError (``--view``) if it cannot listen.

    ``timeout_s`` None: return at once (the process imports and starts meanwhile; call
    :meth:`LiveView.wait_url`).
    """
    meta = live_meta(config, role)
    n = block_floats(extra_peers=len(meta["extra_peers"]))
    memory = shared_memory.SharedMemory(create=True, size=8 * n)
    block = np.ndarray((n,), dtype=np.float64, buffer=memory.buf)
    block[:] = 0.0
    feed = make_feed(config, role, meta, block)
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe()
    # not a daemon: it starts the process of the stability checks; it ends with its parent
    process = ctx.Process(target=_serve_live, name="bilateral-view", daemon=False,
                          args=(memory.name, n, meta, host, port, token, child, os.getpid()))
    process.start()
    child.close()
    view = LiveView(feed, "", process, memory, parent)
    view.where = f"{host}:{port}"
    if timeout_s is not None:
        view.wait_url(timeout_s)
    return view


def _serve_live(name, n, meta, host, port, token, conn, parent_pid) -> None:
    """The server process: attach the block, serve until told to close or the parent is gone."""
    from concurrent.futures import ProcessPoolExecutor

    from .server import ViewServer
    from .sources import LiveSource

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the side's Ctrl-C is the side's
    memory = shared_memory.SharedMemory(name=name)
    # the stability test compiles and computes for up to seconds, holding the interpreter
    # lock: in a process of its own, or the server would send no frame meanwhile
    checks = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_exit_with_parent, initargs=(os.getpid(),))
    block = None
    try:
        block = np.ndarray((n,), dtype=np.float64, buffer=memory.buf)
        state = {"scenario_toml": meta["scenario_toml"]}

        def checker(key, value):
            out, changed = checks.submit(_decide, state["scenario_toml"], key, value).result()
            if out["accepted"]:
                state["scenario_toml"] = changed
            return out

        source = LiveSource(block, meta, checker)
        server = ViewServer(source, host, port, token)
        asyncio.run(_live_main(server, conn, parent_pid, checks, meta["scenario_toml"]))
    finally:
        checks.shutdown(wait=False, cancel_futures=True)
        del block
        memory.close()


def _exit_with_parent(parent_pid: int) -> None:
    """In the checking process: end it once the server process is gone.

    ``shutdown(wait=False)`` leaves a worker that is still busy (the first stability test
    compiles for seconds) running, and once it is done it waits on its dead parent's queue
    for ever: one orphaned interpreter of ~200 MB per view (seen after the browser tests and
    ``bench/view_lateness.py``). A daemon thread watches the parent instead.
    """
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.2)
        os._exit(0)

    threading.Thread(target=watch, name="bilateral-view-check-parent", daemon=True).start()


def _decide(scenario_toml: str, key: str, value) -> tuple[dict, str]:
    """The checking process: the decision on ``key = value`` and the changed scenario's TOML."""
    from ..realtime.tuning import check_change
    from ..scenarios.schema import Scenario

    decision = check_change(Scenario.from_toml(scenario_toml), key, value)
    changed = decision.scenario.to_toml(comments=False) if decision.accepted else scenario_toml
    return decision.to_json(), changed


def _warm(scenario_toml: str) -> None:
    from ..realtime.tuning import stability_verdicts
    from ..scenarios.schema import Scenario

    stability_verdicts(Scenario.from_toml(scenario_toml))


async def _live_main(server, conn, parent_pid, checks, scenario_toml) -> None:
    try:
        await server.start()
    except OSError as err:
        conn.send({"error": err.strerror or str(err)})
        return
    conn.send({"url": server.url})
    # the first stability test compiles its kernels: done now, not at the first change
    checks.submit(_warm, scenario_toml)
    try:
        while os.getppid() == parent_pid:
            if conn.poll():
                try:
                    if conn.recv() == "close":
                        break
                except EOFError:
                    break
            await asyncio.sleep(0.1)
    finally:
        await server.close()


def serve_recorded(folder, host: str, port: int, token: str | None = None, ready=None) -> int:
    """``bilateral view RUN_DIR``: serve the run in this process until Ctrl-C."""
    from .server import ViewServer
    from .sources import RecordedSource

    try:
        source = RecordedSource(folder)
    except (FileNotFoundError, ValueError) as err:
        raise ConfigError("RUN_DIR", str(err), "a simulation output folder or a real-time run "
                          "folder") from None
    server = ViewServer(source, host, port, token)

    async def main() -> None:
        try:
            await server.start()
        except OSError as err:
            raise ConfigError("--view", f"cannot serve on {host}:{port}: {err.strerror or err}",
                              "a free port on an address of this machine") from None
        print(f"view: {server.url}", flush=True)
        if ready is not None:
            ready(server)
        try:
            await asyncio.Event().wait()
        finally:
            await server.close()

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        print("view: stopped", file=sys.stderr)
    return 0
