"""Benchmark: how fast the live view's page draws, with no real-time side on the cores.

Run from the repository root::

    python bench/view_page.py                 # 10 s per variant, headless Chromium
    python bench/view_page.py --seconds 5 --repeat 3 --json out.json

The server of ``bilateral rt ... --view`` runs in this process over a shared block that a
thread fills as a 1 kHz loop would (a sine on the positions and forces, one sample spike
per second, the handshake's mode then ``run``); the page is the real one in the system's
headless Chromium (Selenium), at the window size of ``tests/test_view_browser.py``. It
prints what the page measures of itself (``window.bilateralView.perf``, see
``view/static/view.js``): frames per second, the time between frames, the time to decode a
frame and to draw the charts (p50/p99), and how many charts it redrew, and the CPU time
the browser's processes used per frame (Linux ``/proc``; unlike the wall-clock times it
hardly grows with the machine's load); for the page as it
is (lines 1 px wide) and with ``?line_px=1.5`` (as the page drew before), side by side.
The server offers :data:`bilateral.view.server.FRAME_HZ` frames a second; a page that
takes all of them draws at that rate. ``bench/view_lateness.py`` measures the same page beside the two
real-time sides (the loop's lateness without and with it).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))

PERF_JS = "return window.bilateralView && window.bilateralView.perf && window.bilateralView.perf.summary()"


def _feed(block, stop: threading.Event) -> None:
    """Rows at 1 kHz of wall time, as a loop writes them (batched per wake-up)."""
    from bilateral.view.feed import CH, CHANNELS, HEAD, RING0

    n_ch = len(CHANNELS)
    rows = (block.shape[0] - RING0) // n_ch
    ring = block[RING0:RING0 + rows * n_ch].reshape(rows, n_ch)
    t_start = time.monotonic()
    count = 0
    while not stop.is_set():
        due = int((time.monotonic() - t_start) * 1000.0)
        for k in range(count, due):
            t = k * 1e-3
            row = ring[k % rows]
            row[CH["t"]] = t
            row[CH["x"]] = 0.01 * math.sin(2 * math.pi * 0.5 * t) + (0.005 if k % 1000 == 500 else 0.0)
            row[CH["x_true"]] = 0.01 * math.sin(2 * math.pi * 0.5 * t)
            row[CH["x_peer"]] = 0.01 * math.sin(2 * math.pi * 0.5 * (t - 0.04))
            row[CH["f_hat"]] = 2.0 * math.sin(2 * math.pi * 0.3 * t)
            row[CH["f_true"]] = 2.0 * math.sin(2 * math.pi * 0.3 * t) + 0.1
            row[CH["f_peer"]] = 2.0 * math.sin(2 * math.pi * 0.3 * (t - 0.04))
            row[CH["age_s"]] = 0.02 + 0.02 * ((k * 7919) % 1000) / 1000.0
            row[CH["lateness_s"]] = 40e-6 + (1e-3 if k % 2000 == 0 else 0.0)
            row[CH["mode"]] = 1.0 if t > 0.5 else 0.0
            row[CH["rx_newest"]] = k
            block[HEAD] = k + 1
        count = max(count, due)
        time.sleep(0.002)


def _cpu_s(root: int) -> float | None:
    """CPU seconds (user + system) used so far by ``root``'s descendants (Linux ``/proc``):
    the browser's processes under chromedriver. None where there is no ``/proc``."""
    proc = Path("/proc")
    if not (proc / str(root)).exists():
        return None
    parent, ticks = {}, {}
    for each in proc.iterdir():
        if not each.name.isdigit():
            continue
        try:
            fields = (each / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # (gone meanwhile)
        parent[int(each.name)] = int(fields[1])
        ticks[int(each.name)] = int(fields[11]) + int(fields[12])  # utime, stime
    total, todo = 0, [root]
    while todo:
        pid = todo.pop()
        total += ticks.get(pid, 0)
        todo += [child for child, up in parent.items() if up == pid]
    return total / os.sysconf("SC_CLK_TCK")


def _browser(profile):
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    opts.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={profile}", "--window-size=1200,1400"):
        opts.add_argument(flag)
    return webdriver.Chrome(service=Service(shutil.which("chromedriver") or "/usr/bin/chromedriver"),
                            options=opts)


def measure(seconds: float, query: str = "") -> dict:
    """The page's own figures over ``seconds`` of frames, after 2 s of warm-up.

    ``query`` is appended to the page's URL (e.g. ``&line_px=1.5``).
    """
    import numpy as np

    import bilateral as bl
    from bilateral.realtime.config import RealtimeConfig
    from bilateral.view.feed import block_floats
    from bilateral.view.launch import live_meta
    from bilateral.view.server import ViewServer
    from bilateral.view.sources import LiveSource

    cfg = RealtimeConfig.build(bl.load_scenario("delay-step"))
    block = np.zeros(block_floats())
    source = LiveSource(block, live_meta(cfg, "master"), lambda key, value: {"accepted": False})
    stop = threading.Event()
    writer = threading.Thread(target=_feed, args=(block, stop), daemon=True)
    got: dict = {}
    ready = threading.Event()

    def serve():
        async def main():
            server = ViewServer(source)
            await server.start()
            got["url"], got["server"] = server.url, server
            ready.set()
            while not stop.is_set():
                await asyncio.sleep(0.1)
            await server.close()

        asyncio.run(main())

    threading.Thread(target=serve, daemon=True).start()
    writer.start()
    ready.wait(60)
    profile = Path(tempfile.mkdtemp(prefix="bilateral-bench-page-"))
    driver = _browser(profile)
    try:
        driver.get(got["url"] + query)
        end = time.monotonic() + 60
        while not (driver.execute_script(PERF_JS) or {}).get("frames") and time.monotonic() < end:
            time.sleep(0.2)
        time.sleep(2.0)  # the window fills, the JIT warms up
        driver.execute_script("window.bilateralView.perf.reset()")
        cpu0 = _cpu_s(driver.service.process.pid)
        time.sleep(seconds)
        out = driver.execute_script(PERF_JS)
        cpu1 = _cpu_s(driver.service.process.pid)
        # the browser's CPU time per frame: what a frame costs the cores, whatever else runs
        # on them (a wall-clock draw time grows with the load; this hardly does)
        out["browser_cpu_ms_per_frame"] = (None if cpu0 is None or not out["frames"]
                                           else (cpu1 - cpu0) * 1e3 / out["frames"])
        out["frames_sent"] = got["server"].frames_sent
    finally:
        driver.quit()
        stop.set()
        shutil.rmtree(profile, ignore_errors=True)
    return out


# the page as it draws (line width 1) beside its lines 1.5 px wide (the page before
# issue 27's frame-rate work): the same page, server and feed, one after the other
VARIANTS = {"line_px=1 (default)": "", "line_px=1.5": "&line_px=1.5"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=1, help="runs of each variant, interleaved")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if not (shutil.which("chromium") and shutil.which("chromedriver")):
        print("no system Chromium and chromedriver (apt-get install chromium chromium-driver)")
        return 2
    runs = {name: [] for name in VARIANTS}
    for _ in range(args.repeat):
        for name, query in VARIANTS.items():
            runs[name].append(measure(args.seconds, query))
            cpu = runs[name][-1]["browser_cpu_ms_per_frame"]
            print(f"{name:<20} {format_perf(runs[name][-1])}"
                  + ("" if cpu is None else f", browser CPU {cpu:.1f} ms per frame"), flush=True)
    names = list(VARIANTS)
    for what, key in (("draw time p50", lambda r: r["draw_ms"]["p50"]),
                      ("browser CPU per frame", lambda r: r["browser_cpu_ms_per_frame"])):
        got = {name: sorted(key(r) for r in rs)[len(rs) // 2] for name, rs in runs.items()
               if all(key(r) is not None for r in rs)}
        if len(got) == len(names):
            print(f"{what} (median of runs): {got[names[0]]:.2f} ms vs {got[names[1]]:.2f} ms, "
                  f"ratio {got[names[1]] / max(got[names[0]], 1e-9):.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps(runs, indent=2) + "\n")
    return 0


def format_perf(p: dict) -> str:
    """One line of the page's figures (``window.bilateralView.perf.summary()``)."""
    def ms(key: str, digits: int) -> str:
        return f"p50 {p[key]['p50']:.{digits}f} / p99 {p[key]['p99']:.{digits}f} ms"

    return (f"{p['updates_per_s']:.1f} updates/s ({p['frames_per_s']:.1f} frames/s), between frames "
            f"{ms('interval_ms', 1)}, decode {ms('decode_ms', 2)}, draw {ms('draw_ms', 2)}, ack to "
            f"next frame {ms('wait_ms', 1)}, {p['redraws_per_frame']:.2f} charts redrawn per frame")


if __name__ == "__main__":
    sys.exit(main())
