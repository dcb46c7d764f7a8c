"""Benchmark: does an open live view (``bilateral rt ... --view``) slow the 1 kHz loop?

Run from the repository root::

    python bench/view_lateness.py               # 10 s per case
    python bench/view_lateness.py --seconds 5   # quicker
    python bench/view_lateness.py --json out.json
    python bench/view_lateness.py --page python  # the server alone, no browser on the cores

Two cases, one after the other in this one invocation, on the same machine: the
``delay-step`` scenario (network world, 20 ms + U(0, 20) ms each way) on loopback with
``bilateral rt slave`` and ``bilateral rt master``,

* **no view** — the master without ``--view``;
* **page open** — the master with ``--view`` and a page taking every frame the server
  offers: the system's headless Chromium (Selenium) where it is installed, else a
  WebSocket client in this process that acknowledges each frame as the page does.

Each row is the master's summary: tick lateness p50/p99/p99.9/max and overruns (ticks
skipped because a wake-up was a whole period late), and in the second case the frames
per second the page took and its updates (frames that changed a chart), counted while the
loop ran (not the handshake before, nor the safe state and the closed view after). In
Chromium a last line gives the page's own figures (``window.bilateralView.perf``,
``view/static/view.js``): the time between frames, to decode and to draw one (p50/p99).
Both sides ask for SCHED_FIFO (``realtime.scheduling = auto``); the header line says
whether it was granted (root, or an rtprio limit) or why not: without it the lateness is
the machine's scheduling noise, not the loop's. The issue's targets: the page adds at most
10 µs to the p99 and no overruns; at least 30 updates a second.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"
TARGET_ADDED_P99_US = 10.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _launch(role, where, out, key, seconds, extra=()):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    # the master starts first and waits for the slave (the page is opened meanwhile)
    sets = {"sim.duration_s": seconds, "realtime.scheduling": "auto", "realtime.log_fsync": "false",
            "realtime.handshake_timeout_s": 300,
            # a loaded 2-core machine stalls both processes now and then: the run goes on
            # (the stalls stay in the lateness and the overruns), as in tests/test_rt_loopback.py
            "realtime.stale_margin_s": 0.5, "realtime.watchdog_timeout_s": 0.5,
            "realtime.stall_timeout_s": 0.5,
            "control_channel.constant_s": 0.02, "measurement_channel.constant_s": 0.02}
    cmd = [sys.executable, "-m", "bilateral", "rt", role, "delay-step", *where, "--key", str(key),
           "--out", str(out), *[a for k, v in sets.items() for a in ("--set", f"{k}={v}")], *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _page_chromium(url: str, stop: threading.Event, counted: dict) -> None:
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    from view_page import _cpu_s

    opts = Options()
    opts.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    profile = tempfile.mkdtemp(prefix="bilateral-bench-")
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={profile}", "--window-size=1200,1400"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver") or "/usr/bin/chromedriver"),
                              options=opts)
    try:
        driver.get(url)
        running = False
        while not stop.is_set():
            got = driver.execute_script(
                "const v = window.bilateralView; const s = v && v.last && v.last.head.state;"
                " return [v ? v.frames : 0, s ? s.mode : null]")
            if got[0]:
                counted.setdefault("frames", 0)  # the page took frames: the slave may start
            if got[1] == "run":
                if not running:
                    # the page's own figures (view.js, perf) over the loop's run only: not the
                    # handshake's empty frames before, nor the safe state and the closed view
                    # after
                    driver.execute_script("window.bilateralView.perf.reset()")
                    cpu0 = _cpu_s(driver.service.process.pid)
                    running = True
                perf = driver.execute_script("return window.bilateralView.perf.summary()")
                cpu = _cpu_s(driver.service.process.pid)
                # the browser's CPU time per frame (all its processes; bench/view_page.py)
                perf["browser_cpu_ms_per_frame"] = (None if cpu is None or not perf["frames"]
                                                    else (cpu - cpu0) * 1e3 / perf["frames"])
                counted.update(perf=perf, frames=perf["frames"], seconds=perf["seconds"])
            time.sleep(0.25)
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _page_python(url: str, stop: threading.Event, counted: dict) -> None:
    import aiohttp

    base, token = url.split("/?token=")

    async def main():
        async with aiohttp.ClientSession() as s, s.ws_connect(f"{base}/ws?token={token}") as ws:
            await ws.send_str(json.dumps({"width": 1140}))
            t0, n = None, 0
            while not stop.is_set():
                msg = await ws.receive()
                if msg.type != aiohttp.WSMsgType.BINARY:
                    return
                length = struct.unpack_from("<I", msg.data)[0]
                counted.setdefault("frames", 0)  # the slave may start
                if json.loads(msg.data[4:4 + length])["state"]["mode"] == "run":
                    # counted over the loop's run only, as the page's
                    t0 = time.monotonic() if t0 is None else t0
                    n += 1
                    counted["frames"], counted["seconds"] = n - 1, time.monotonic() - t0
                await ws.send_str('{"ack": 1}')

    asyncio.run(main())


def run_case(seconds: float, view: bool, page: str) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="bilateral-bench-view-"))
    key = tmp / "key"
    key.write_text("5a" * 32)
    key.chmod(0o600)
    addr = f"127.0.0.1:{_free_port()}"
    master = _launch("master", ["--peer", addr], tmp / "run", key, seconds, ["--view"] if view else [])
    err: list[str] = []
    threading.Thread(target=lambda: err.extend(master.stderr), daemon=True).start()
    stop, counted, pager = threading.Event(), {}, None
    if view:
        end = time.monotonic() + 300
        url = None
        while url is None and time.monotonic() < end and master.poll() is None:
            url = next((m.group(1) for line in list(err) if (m := re.search(r"live view at (\S+)", line))),
                       None)
            time.sleep(0.1)
        if url is not None:
            target = _page_chromium if page == "chromium" else _page_python
            pager = threading.Thread(target=target, args=(url, stop, counted), daemon=True)
            pager.start()
            # the whole run with the page open: the slave (and so the loop) starts once the
            # page has taken frames (the handshake's)
            while "frames" not in counted and time.monotonic() < end and pager.is_alive():
                time.sleep(0.1)
    else:
        while not any("handshake" in line for line in err) and master.poll() is None:
            time.sleep(0.1)
    slave = _launch("slave", ["--listen", addr], tmp / "run", key, seconds)
    threading.Thread(target=lambda: slave.stderr.read(), daemon=True).start()
    master.wait(seconds + 600)
    slave.wait(60)
    stop.set()
    if pager is not None:
        pager.join(30)
    summary = json.loads((tmp / "run" / "master.summary.json").read_text())
    shutil.rmtree(tmp, ignore_errors=True)
    row = {"case": "page open" if view else "no view", "scheduling": summary["scheduling"],
           "fifo": summary["fifo"], **summary["lateness"], "overruns": summary["overruns"],
           "ticks": summary["ticks"], "ended": ", ".join(summary["entry_causes"])}
    if view:
        row["page"] = page
        row["frames_per_s"] = counted.get("frames", 0) / max(counted.get("seconds", 0.0), 1e-9)
        if "perf" in counted:
            row["page_perf"] = counted["perf"]
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--page", choices=("auto", "chromium", "python"), default="auto",
                        help="what takes the frames: the system's Chromium (auto: where it is), or "
                             "a WebSocket client in this process (the server's cost without a "
                             "browser's on the same cores)")
    args = parser.parse_args(argv)
    chromium = bool(shutil.which("chromium") and shutil.which("chromedriver"))
    try:
        import selenium  # noqa: F401
    except ImportError:
        chromium = False
    if args.page == "chromium" and not chromium:
        print("no system Chromium, chromedriver and selenium: --page chromium cannot run")
        return 2
    page = "chromium" if (chromium and args.page != "python") else "python websocket client"
    rows = [run_case(args.seconds, False, page), run_case(args.seconds, True, page)]
    print(f"scheduling: {rows[0]['scheduling']}" + ("" if rows[0]["fifo"] else
          "  (SCHED_FIFO not granted: lateness is the machine's noise)"))
    print(f"{'case':<10} {'p50 µs':>8} {'p99 µs':>8} {'p99.9 µs':>9} {'max µs':>8} {'overruns':>9} "
          f"{'ticks':>7}  page")
    for r in rows:
        tail = f"{r['page']}: {r['frames_per_s']:.1f} frames/s" if "page" in r else ""
        if "page_perf" in r:
            tail += f", {r['page_perf']['updates_per_s']:.1f} updates/s"
        tail += f"  (ended: {r['ended']})"
        print(f"{r['case']:<10} {r['p50_us']:8.1f} {r['p99_us']:8.1f} {r['p99.9_us']:9.1f} "
              f"{r['max_us']:8.1f} {r['overruns']:9d} {r['ticks']:7d}  {tail}")
    if "page_perf" in rows[1]:
        from view_page import format_perf

        cpu = rows[1]["page_perf"].get("browser_cpu_ms_per_frame")
        print(f"the page's own figures (window.bilateralView.perf, over the run): "
              f"{format_perf(rows[1]['page_perf'])}"
              + ("" if cpu is None else f", browser CPU {cpu:.1f} ms per frame"))
    added = rows[1]["p99_us"] - rows[0]["p99_us"]
    more = rows[1]["overruns"] - rows[0]["overruns"]
    print(f"the page adds {added:+.1f} µs to the p99 (target <= {TARGET_ADDED_P99_US:g}) and "
          f"{more:+d} overruns (target 0)")
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows, "added_p99_us": added,
                                         "added_overruns": more}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
