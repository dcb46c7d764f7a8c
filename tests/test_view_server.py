"""The view's server under attack: what it refuses changes nothing and is counted (issue 27).

The server runs here in-process over a shared block filled as a loop would fill it (no
real-time side): each attack is a request a hostile page or client can make; after each, the
mailbox the loop reads (:mod:`bilateral.view.feed`) must be untouched.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import struct

import numpy as np
import pytest

aiohttp = pytest.importorskip("aiohttp", reason="the live view needs aiohttp (pip install '.[view]')")

import bilateral as bl  # noqa: E402
from bilateral.realtime.config import RealtimeConfig  # noqa: E402
from bilateral.realtime.tuning import check_change  # noqa: E402
from bilateral.view.feed import CH, CHANNELS, HEAD, MAIL, RING0, TUNE, block_floats  # noqa: E402
from bilateral.view.launch import live_meta  # noqa: E402
from bilateral.view.server import ViewServer  # noqa: E402
from bilateral.view.sources import LiveSource  # noqa: E402


def _source():
    cfg = RealtimeConfig.build(bl.load_scenario("bilateral-free-contact"))
    block = np.zeros(block_floats())
    ring = block[RING0:].reshape(-1, len(CHANNELS))
    n = 10_000  # 10 s at 1 kHz, running
    ring[:n, CH["t"]] = np.arange(n) * 1e-3
    ring[:n, CH["x"]] = np.sin(np.arange(n) * 1e-3)
    ring[:n, CH["mode"]] = 1
    block[HEAD] = n
    state = {"scenario": cfg.scenario}

    def checker(key, value):
        return check_change(state["scenario"], key, value).to_json()

    return block, LiveSource(block, live_meta(cfg, "master"), checker)


async def _attacks():
    block, source = _source()
    server = ViewServer(source)
    server.send_timeout_s = 1.0
    await server.start()
    base = f"http://127.0.0.1:{server.port}"
    good = {"X-Bilateral-Token": server.token}
    seen = {}
    async with aiohttp.ClientSession() as s:
        async def status(method, path, **kw):
            async with s.request(method, base + path, **kw) as r:
                return r.status

        tune = {"key": "controller.force_gain", "value": 2.0}
        seen["wrong token"] = await status("POST", "/api/tune", json=tune,
                                           headers={"X-Bilateral-Token": "x" * 22})
        seen["no token"] = await status("POST", "/api/stop", json={})
        seen["no token ws"] = await status("GET", "/ws")
        seen["wrong host"] = await status("POST", "/api/tune", json=tune,
                                          headers={**good, "Host": f"evil.example:{server.port}"})
        seen["cross origin"] = await status("POST", "/api/stop", json={},
                                            headers={**good, "Origin": "http://evil.example"})
        seen["malformed json"] = await status("POST", "/api/tune", data=b"{key: 1",
                                              headers=good)
        seen["wrong shape"] = await status("POST", "/api/tune", json={"key": 3, "value": "x"},
                                           headers=good)
        seen["huge body"] = await status("POST", "/api/tune", data=b"{" + b" " * 1_000_000 + b"}",
                                         headers=good)
        seen["out of range"] = await status("POST", "/api/tune", headers=good,
                                            json={"key": "controller.force_gain", "value": 1e9})
        untouched = block[MAIL:MAIL + 4].copy()
        async with s.ws_connect(f"{base}/ws?token={server.token}") as ws:
            await ws.send_str("x" * 10_000)  # over the 4 kB a message may be
            for _ in range(100):  # (the frames sent before it, then the close)
                msg = await asyncio.wait_for(ws.receive(), 5.0)
                if msg.type != aiohttp.WSMsgType.BINARY:
                    break
            seen["huge ws message"] = msg.type
        # a client that never reads, beside one that does: the other gets its frames, the
        # silent one is dropped after the send timeout
        reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
        writer.transport.get_extra_info("socket").setsockopt(
            __import__("socket").SOL_SOCKET, __import__("socket").SO_RCVBUF, 4096)
        key = base64.b64encode(os.urandom(16)).decode()
        writer.write((f"GET /ws?token={server.token} HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
                      f"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                      "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        def ws_text(text: bytes) -> bytes:
            mask = os.urandom(4)
            return (bytes([0x81, 0x80 | len(text)]) + mask
                    + bytes(b ^ mask[i % 4] for i, b in enumerate(text)))

        # big frames (the buffers fill at once), and acknowledgements of frames it never
        # reads: the worst a client can do to its sender
        writer.write(ws_text(json.dumps({"width": 4000}).encode()))

        async def ack_forever():
            while True:
                writer.write(ws_text(b'{"ack": 1}'))
                await asyncio.sleep(0.01)

        acks = asyncio.create_task(ack_forever())
        frames = 0
        async with s.ws_connect(f"{base}/ws?token={server.token}") as ws:
            await ws.send_str(json.dumps({"width": 300}))
            for _ in range(200):
                msg = await asyncio.wait_for(ws.receive(), 5.0)
                n = struct.unpack_from("<I", msg.data)[0]
                head = json.loads(msg.data[4:4 + n])
                frames += 1
                await ws.send_str('{"ack": 1}')
                if server.refused["slow_client_closed"]:
                    break
        acks.cancel()
        writer.close()
        seen["frames to the reader meanwhile"] = frames
        seen["head"] = head
        async with s.get(base + "/api/stats", headers=good) as r:
            stats = await r.json()
        seen["good change"] = await status("POST", "/api/tune", json=tune, headers=good)
    await server.close()
    return seen, stats, untouched, block[MAIL:MAIL + 4].copy()


@pytest.fixture(scope="module")
def attacked():
    return asyncio.run(asyncio.wait_for(_attacks(), 120.0))


def test_refused_requests_change_nothing_and_are_counted(attacked):
    seen, stats, untouched, after = attacked
    assert seen["wrong token"] == seen["no token"] == seen["no token ws"] == 403
    assert seen["wrong host"] == 421  # DNS rebinding: the page's name is not this server's
    assert seen["cross origin"] == 403
    assert seen["malformed json"] == seen["wrong shape"] == 400
    assert seen["huge body"] == 413
    assert seen["out of range"] == 422
    assert seen["huge ws message"] in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED,
                                       aiohttp.WSMsgType.CLOSING, aiohttp.WSMsgType.ERROR)
    np.testing.assert_array_equal(untouched, 0.0)  # the loop's mailbox: nothing came through
    r = stats["refused"]
    assert r["bad_token"] == 3 and r["bad_host"] == 1 and r["bad_origin"] == 1
    assert r["malformed"] == 2 and r["too_large"] >= 2 and r["refused_change"] == 1


def test_a_client_that_never_reads_is_dropped_and_blocks_no_one(attacked):
    seen, stats, _, _ = attacked
    assert stats["refused"]["slow_client_closed"] == 1
    # the other client was served meanwhile (a send timeout of 1 s at 40 frames a second)
    assert seen["frames to the reader meanwhile"] >= 10
    assert seen["head"]["state"]["mode"] == "run"


def test_a_good_change_reaches_the_mailbox(attacked):
    seen, _, _, after = attacked
    assert seen["good change"] == 200
    seq, kind, index, value = after
    assert seq == 1 and kind == TUNE and value == 2.0
    assert index == [t["key"] for t in live_meta(RealtimeConfig.build(
        bl.load_scenario("bilateral-free-contact")), "master")["tunables"]].index("controller.force_gain")


def test_a_finished_run_is_served_with_a_slider(tmp_path):
    from bilateral import cli
    from bilateral.sim.trajectory import Trajectory
    from bilateral.view.sources import RecordedSource

    t = np.arange(20_001) * 1e-3  # 20 s
    signals = {"x_m": np.sin(t)[None], "x_s": np.cos(t)[None], "f_m_hat": t[None] * 0.0}
    Trajectory(t, signals, [""]).save(tmp_path, formats=("npz",))
    source = RecordedSource(tmp_path)
    assert source.meta["mode"] == "recorded" and source.meta["duration_s"] == pytest.approx(20.0)
    head, data = source.frame(200, t_end=12.5)  # the slider at 12.5 s: the window 2.5 .. 12.5 s
    assert head["t0"] == pytest.approx(2.5) and head["t1"] == pytest.approx(12.5)
    assert data.shape[1] <= 400 and data[0].min() >= 2.5 and data[0].max() <= 12.5
    x_m = data[1 + head["series"].index("x_m")]
    window = np.sin(t[(t >= 2.5) & (t <= 12.5)])
    assert x_m.max() == window.max() and x_m.min() == window.min()  # min/max kept

    async def refused():
        server = ViewServer(source)
        await server.start()
        async with aiohttp.ClientSession() as s, s.post(
                f"http://127.0.0.1:{server.port}/api/tune", json={"key": "a.b", "value": 1},
                headers={"X-Bilateral-Token": server.token}) as r:
            status = r.status
        await server.close()
        return status

    assert asyncio.run(refused()) == 409  # a recorded run is not changed
    assert cli.main(["view", str(tmp_path / "nothing-here")]) == 2
    assert cli.main(["view", str(tmp_path), "--listen", "127.0.0.1:99999"]) == 2


async def _slow_page():
    """A page that acknowledges late, and one that never acknowledges."""
    from bilateral.view.server import IN_FLIGHT

    _, source = _source()
    server = ViewServer(source)
    await server.start()
    url = f"http://127.0.0.1:{server.port}/ws?token={server.token}"
    seen = {"in_flight": IN_FLIGHT}
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(url) as ws:
            await ws.send_str(json.dumps({"width": 200}))
            received, acks, worst = 0, 0, 0
            for _ in range(12):
                msg = await asyncio.wait_for(ws.receive(), 30.0)
                assert msg.type == aiohttp.WSMsgType.BINARY
                received += 1
                # frames this page got beyond those it acknowledged: a backlog if it grew
                worst = max(worst, received - acks)
                await asyncio.sleep(0.1)  # draws in 100 ms: slower than FRAME_HZ
                await ws.send_str('{"ack": 1}')
                acks += 1
            seen["slow"] = worst
        async with s.ws_connect(url) as ws:
            await ws.send_str(json.dumps({"width": 200}))
            first = await asyncio.wait_for(ws.receive(), 30.0)
            assert first.type == aiohttp.WSMsgType.BINARY
            received = 1
            try:
                while True:  # never acknowledged: the server stops at IN_FLIGHT
                    msg = await asyncio.wait_for(ws.receive(), 1.0)
                    if msg.type != aiohttp.WSMsgType.BINARY:
                        break
                    received += 1
            except TimeoutError:
                pass
            seen["unacked"] = received
    await server.close()
    return seen


def test_a_slow_page_gets_fewer_frames_never_a_backlog():
    seen = asyncio.run(asyncio.wait_for(_slow_page(), 120.0))
    # the server sends while fewer than IN_FLIGHT frames are unacknowledged: a page is at
    # most IN_FLIGHT - 1 frames behind the one it draws, however slowly it draws (a client
    # that acknowledges what it does not read is dropped: the test above)
    assert seen["slow"] <= seen["in_flight"], seen
    assert seen["unacked"] == seen["in_flight"], seen
