"""The live view in a real browser, over a real-time session on loopback (issue 27).

One session for the module: ``bilateral rt slave`` and ``bilateral rt master --view`` as
subprocesses (the network world, 20 ms + 20 ms delay each way), and the system's Chromium
driven headless by Selenium. In the page, in this order: the charts fill, the position
gain is changed (accepted), a destabilising value is refused with its reason, STOP is
pressed. Then the logs are judged: the change at one tick on both sides and in the
master's control current, the stop's cause on both sides.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("aiohttp", reason="the live view needs aiohttp (pip install '.[view]')")
webdriver = pytest.importorskip("selenium.webdriver", reason="no selenium (pip install '.[test]')")

import bilateral  # noqa: E402
from bilateral.realtime.log import column, read_log  # noqa: E402

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
if not (os.path.exists(CHROMIUM) and os.path.exists(DRIVER)):
    pytest.skip("no system Chromium and chromedriver (apt-get install chromium chromium-driver)",
                allow_module_level=True)

SRC = str(Path(bilateral.__file__).resolve().parents[1])
KEY_HEX = "5a" * 32
# as tests/test_rt_loopback.py: the stalls of a loaded 2-core machine are not this test's
COMMON = ["--set", "realtime.scheduling=auto", "--set", "realtime.log_fsync=false",
          "--set", "realtime.stale_margin_s=0.5", "--set", "realtime.watchdog_timeout_s=0.5",
          "--set", "realtime.stall_timeout_s=0.5", "--set", "sim.duration_s=60",
          "--set", "realtime.handshake_timeout_s=120",
          "--set", "control_channel.constant_s=0.02", "--set", "measurement_channel.constant_s=0.02"]
GAIN = "controller.position_gain_a_per_m"
OLD_GAIN, NEW_GAIN, UNSTABLE_GAIN = 980.0, 1200.0, 1e6


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _launch(role, where, out, key, extra=()):
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, "-m", "bilateral", "rt", role, "delay-step", *where, "--key", str(key),
           "--out", str(out), *COMMON, *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _browser(profile):
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={profile}", "--window-size=1200,1400"):
        opts.add_argument(flag)
    return webdriver.Chrome(service=Service(DRIVER), options=opts)


def _until(what, timeout_s, every_s=0.1):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = what()
        if got:
            return got
        time.sleep(every_s)
    raise AssertionError(f"timed out after {timeout_s} s")


def _coloured_columns(png: bytes) -> tuple[int, int]:
    """Columns of a screenshot holding a saturated pixel (a series, not the grey grid or axes)."""
    import matplotlib.image as mpimg

    rgb = mpimg.imread(io.BytesIO(png), format="png")[:, :, :3]
    spread = rgb.max(axis=2) - rgb.min(axis=2)
    return int((spread > 0.25).any(axis=0).sum()), rgb.shape[1]


@pytest.fixture(scope="module")
def session():
    tmp = Path(tempfile.mkdtemp(prefix="bilateral-view-"))
    key = tmp / "key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    out = tmp / "run"
    addr = f"127.0.0.1:{_free_port()}"
    slave = _launch("slave", ["--listen", addr], out, key)
    master = _launch("master", ["--peer", addr], out, key, ["--view"])
    errs = {"master": [], "slave": []}
    for name, proc in (("master", master), ("slave", slave)):
        threading.Thread(target=lambda p=proc, n=name: errs[n].extend(p.stderr), daemon=True).start()
    got = {"errs": errs, "out": out}
    driver = None
    try:
        url = _until(lambda: next((m.group(1) for line in list(errs["master"])
                                   if (m := re.search(r"live view at (\S+)", line))), None), 240)
        driver = _browser(tmp / "profile")
        driver.get(url)
        got["title"] = _until(lambda: "(live)" in driver.find_element("id", "title").text
                              and driver.find_element("id", "title").text, 30)
        state = "return window.bilateralView.last && window.bilateralView.last.head.state"
        _until(lambda: (s := driver.execute_script(state)) and s["mode"] == "run"
               and s["t"] > 1.5, 120)
        frames = "return [window.bilateralView.frames, performance.now()]"
        f0, ms0 = driver.execute_script(frames)
        time.sleep(2.0)
        f1, ms1 = driver.execute_script(frames)
        got["frame_rate"] = (f1 - f0) / ((ms1 - ms0) / 1e3)
        got["perf"] = driver.execute_script("return window.bilateralView.perf.summary()")
        # the newest frame again: its rows are those drawn, so no chart is redrawn (one
        # script: no frame of the server's comes between)
        got["replay"] = driver.execute_script(
            "const v = window.bilateralView; const before = [v.perf.redraws, v.frames];"
            "v.onFrame(v.lastFrame); return [before, [v.perf.redraws, v.frames]];")
        got["columns"] = driver.execute_script(
            "const v = window.bilateralView;"
            "return [v.last.points, v.charts.position.plot.over.clientWidth];")
        got["page_data"] = driver.execute_script(
            "const c = window.bilateralView.charts; const out = {};"
            "for (const id in c) out[id] = c[id].plot.data.map((s) => s.filter((v) => v !== null).length);"
            "return out;")
        chart = driver.find_element("css selector", "#chart-position .u-over")
        got["screenshot"] = chart.screenshot_as_png
        got["t_at_screenshot"] = driver.execute_script(state)["t"]
        row = driver.find_element("css selector", f'tr[data-key="{GAIN}"]')
        box = row.find_element("tag name", "input")

        def press(value):
            before = len(driver.execute_script("return window.bilateralView.tuneReplies"))
            box.clear()
            box.send_keys(repr(value))
            row.find_element("tag name", "button").click()
            _until(lambda: len(driver.execute_script("return window.bilateralView.tuneReplies"))
                   > before, 120)
            return driver.find_element("id", "tune-msg").text

        got["accepted"] = press(NEW_GAIN)
        got["refused"] = press(UNSTABLE_GAIN)
        time.sleep(0.5)  # the accepted change is applied 0.1 s after the press
        driver.find_element("id", "stop").click()
        got["stopped"] = _until(lambda: "operator_stop" in driver.find_element("id", "causes").text
                                and (driver.find_element("id", "state").text,
                                     driver.find_element("id", "causes").text), 30)
        got["rc"] = (master.wait(60), slave.wait(60))
    except AssertionError as err:
        raise AssertionError(f"{err}; master said {errs['master'][-6:]}, slave {errs['slave'][-6:]}"
                             ) from None
    finally:
        if driver is not None:
            driver.quit()
        for proc in (master, slave):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    yield got
    shutil.rmtree(tmp, ignore_errors=True)


def test_the_page_loads_and_its_charts_fill(session):
    assert session["title"].startswith("delay-step: master")
    # the server offers 40 frames a second, at most two unacknowledged:
    # a page on a loaded 2-core machine takes fewer (bench/view_lateness.py measures the
    # rate); here only that it goes on updating
    assert session["frame_rate"] >= 2.0, session["frame_rate"]
    data = session["page_data"]
    # the 10 s window of 2 points per column: at least one column per 100 ms of data
    for chart in ("position", "force", "timing", "state"):
        assert min(data[chart]) >= 2 * 10, (chart, data[chart])
    coloured, width = _coloured_columns(session["screenshot"])
    # every series is a line over the data's span: each column of it holds a coloured pixel
    span = min(1.0, session["t_at_screenshot"] / 10.0)
    assert coloured >= 0.8 * span * width, (coloured, width, span)


def test_the_page_reports_its_draw_time_and_redraws_only_what_changed(session):
    perf = session["perf"]
    # one decode and one draw time per frame (of the last `keep`), one time per chart
    # redrawn (view.js, perf)
    kept = min(perf["frames"], perf["keep"])
    assert perf["frames"] >= 1 and perf["draw_ms"]["n"] == perf["decode_ms"]["n"] == kept
    assert 0.0 <= perf["draw_ms"]["p50"] <= perf["draw_ms"]["p99"] <= perf["draw_ms"]["max"]
    assert set(perf["charts"]) == {"position", "force", "timing", "state"}
    assert perf["redraws"] == sum(c["redraws"] for c in perf["charts"].values())
    assert all(1 <= c["redraws"] <= perf["frames"] for c in perf["charts"].values())
    assert perf["updates"] <= perf["frames"]
    (redraws0, frames0), (redraws1, frames1) = session["replay"]
    assert frames1 == frames0 + 1 and redraws1 == redraws0  # the same rows: nothing redrawn
    points, plot_px = session["columns"]
    # decimated to the plot area's pixel columns, two points (min, max) each: no more
    assert 0 < points <= 2 * plot_px, (points, plot_px)


def test_a_change_in_the_page_is_applied_at_one_tick_on_both_sides(session):
    assert session["accepted"].startswith("accepted"), session["accepted"]
    out = session["out"]
    sums = {r: json.loads((out / f"{r}.summary.json").read_text()) for r in ("master", "slave")}
    changes = {r: [(c["key"], c["value"], c["tick"], c["tick_planned"]) for c in s["tunings"]]
               for r, s in sums.items()}
    assert changes["master"] == changes["slave"] and len(changes["master"]) == 1, changes
    key, value, tick, planned = changes["master"][0]
    assert tick == planned  # the TUNE crossed loopback well within the 0.1 s lead
    assert (key, value) == (GAIN, NEW_GAIN)
    header, rec = read_log(out / "master.log")
    k = column(header, rec, "k")
    count = column(header, rec, "tunings")
    assert count[k == tick - 1] == 0 and count[k == tick] == 1
    # in the trajectory: the master's control current of eq 65, i_c = K_Pc (x_m - x_hat) +
    # K_Dc (v_m - v_hat), from the logged values of each tick, holds with 980 A/m before the
    # change's tick and with 1200 A/m from it on, to rounding
    run = column(header, rec, "mode") == 1
    dx = column(header, rec, "x_enc") - column(header, rec, "world.x_hat")
    dv = column(header, rec, "v_hat") - column(header, rec, "world.v_hat")
    i_c = column(header, rec, "world.i_c")
    gain = np.where(k >= tick, NEW_GAIN, OLD_GAIN)
    residual = np.abs(i_c - gain * dx - 2.1 * dv)[run]
    assert residual.max() <= 1e-9 * max(1.0, np.abs(i_c).max()), residual.max()
    after = run & (k >= tick)
    assert np.abs((NEW_GAIN - OLD_GAIN) * dx[after]).max() > 1e-6  # the change did change i_c


def test_a_refused_value_shows_its_reason(session):
    refused = session["refused"]
    assert refused.startswith("refused:") and "unstable" in refused and "discrete_loop" in refused


def test_stop_from_the_page_stops_both_sides_with_its_cause(session):
    state, causes = session["stopped"]
    assert state in ("safe_ramp", "safe") and "operator_stop" in causes
    assert session["rc"] == (4, 4)
    out = session["out"]
    for role in ("master", "slave"):
        summary = json.loads((out / f"{role}.summary.json").read_text())
        assert "operator_stop" in summary["entry_causes"], (role, summary["entry_causes"])
