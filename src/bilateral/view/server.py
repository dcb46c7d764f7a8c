"""The view's HTTP and WebSocket server (aiohttp), and what it refuses.

Routes::

    GET  /                  the page (static: it holds no secret)
    GET  /static/NAME       the page's script, uPlot and its stylesheet (an allow-list)
    GET  /ws?token=T        frames: binary, pushed at FRAME_HZ (live) or on the slider (recorded)
    GET  /api/meta?token=T  the charts, the tunable fields with their ranges, the run
    GET  /api/stats?token=T what was refused, by reason
    POST /api/tune          {"key": ..., "value": ...} with header X-Bilateral-Token
    POST /api/stop          the e-stop (cause operator_stop on every side)

Every request is checked, in this order, and counted in :attr:`ViewServer.refused` when
it fails: the ``Host`` header must name this server (a DNS-rebinding page reaches the
server under another name: 421), an ``Origin`` header must be this server's (a cross-site
page: 403), the token (``secrets.compare_digest``; 403), the body at most
:data:`MAX_BODY` bytes (413), JSON of the expected shape (400). A refused request changes
nothing. A frame is binary::

    uint32 n   n bytes of UTF-8 JSON (series names, state, window)   float32 (1 + m, c) rows

(the times, then each series: ``c`` points, two per pixel column). Each client has its
own sender, which sends a frame on each tick of a :data:`FRAME_HZ` grid while at most
:data:`IN_FLIGHT` frames are unacknowledged (``{"ack": 1}``, once the page drew one): one
frame travels and waits while the page draws the one before, so that the time a frame takes
to build and cross does not add to the page's, and a page that draws slower gets fewer
frames, never a backlog (it is never more than one frame behind). A client
that does not read gets no frame while its previous one is unsent (counted
``frames_skipped``) and is dropped after :data:`SEND_TIMEOUT_S`: nothing it does reaches
the others, and nothing here reaches the loop (:mod:`bilateral.view.feed`).
"""

from __future__ import annotations

import asyncio
import json
import secrets
import struct
from importlib import resources

import numpy as np
from aiohttp import WSMsgType, web

# the frames offered per second: a third above the 30 updates a second the page must show
# at least (issue 27), since a frame lost to a stall of the machine (the page or the server descheduled
# for longer than a frame period) is not made up afterwards (that would be a backlog): a
# page that draws within 25 ms still shows 30 a second while a quarter of them are lost
FRAME_HZ = 40.0
# frames sent and not yet acknowledged, at most: the one the page draws and the next
IN_FLIGHT = 2
MAX_BODY = 4096
SEND_TIMEOUT_S = 5.0
STATIC = {"index.html": "text/html", "view.js": "text/javascript",
          "uPlot.iife.min.js": "text/javascript", "uPlot.min.css": "text/css",
          "uPlot.LICENSE": "text/plain"}
REASONS = ("bad_host", "bad_origin", "bad_token", "too_large", "malformed", "refused_change",
           "busy", "frames_skipped", "slow_client_closed")


def encode_frame(head: dict, data: np.ndarray) -> bytes:
    """The binary frame of :mod:`bilateral.view.server`'s docstring."""
    text = json.dumps(head, allow_nan=False, default=_finite).encode()
    text += b" " * (-len(text) % 4)  # the float32 block starts 4-aligned
    return struct.pack("<I", len(text)) + text + np.ascontiguousarray(data, dtype="<f4").tobytes()


def _finite(value):
    return None if isinstance(value, float) else str(value)


class ViewServer:
    """Serve one source (:class:`~bilateral.view.sources.LiveSource` or ``RecordedSource``).

    Parameters
    ----------
    source : LiveSource or RecordedSource
    host : str
        The address to bind (loopback unless named).
    port : int
        0: a free port (:attr:`port` after :meth:`start`).
    token : str, optional
        Default: 128 random bits, URL-safe.
    """

    def __init__(self, source, host: str = "127.0.0.1", port: int = 0, token: str | None = None) -> None:
        self.source = source
        self.host = host
        self.port = int(port)
        self.token = token or secrets.token_urlsafe(16)
        self.refused = dict.fromkeys(REASONS, 0)
        self.frames_sent = 0
        self.send_timeout_s = SEND_TIMEOUT_S
        self._clients: set = set()
        self._runner = None
        self._tuning = asyncio.Lock()

    # -- checks ---------------------------------------------------------------------------
    def _host_ok(self, host: str) -> bool:
        if host in self._hosts():
            return True
        if self.host in ("0.0.0.0", "::"):
            # bound to every address: any address literal of this port, never a name (a name
            # is what DNS rebinding points at this server)
            import ipaddress

            name, _, port = host.rpartition(":")
            try:
                ipaddress.ip_address(name.strip("[]"))
            except ValueError:
                return False
            return port == str(self.port)
        return False

    def _hosts(self) -> set[str]:
        names = {self.host, f"[{self.host}]"}
        if self.host in ("127.0.0.1", "::1", "localhost"):
            names |= {"127.0.0.1", "localhost", "[::1]"}
        return {f"{n}:{self.port}" for n in names}

    def _refuse(self, reason: str, status: int, text: str) -> web.Response:
        self.refused[reason] += 1
        return web.json_response({"error": reason, "reason": text}, status=status)

    @web.middleware
    async def _guard(self, request, handler):
        if not self._host_ok(request.host):
            return self._refuse("bad_host", 421, f"Host {request.host!r} is not this server")
        origin = request.headers.get("Origin")
        if origin is not None and not (origin.startswith("http://")
                                       and self._host_ok(origin.removeprefix("http://"))):
            return self._refuse("bad_origin", 403, f"Origin {origin!r} is not this server")
        if request.path.startswith(("/api/", "/ws")):
            given = request.headers.get("X-Bilateral-Token") or request.query.get("token", "")
            if not secrets.compare_digest(given.encode(), self.token.encode()):
                return self._refuse("bad_token", 403, "a missing or wrong token")
        return await handler(request)

    # -- routes ---------------------------------------------------------------------------
    async def _static(self, request):
        name = request.match_info.get("name", "index.html")
        if name not in STATIC:
            raise web.HTTPNotFound()
        body = resources.files("bilateral.view").joinpath("static", name).read_bytes()
        return web.Response(body=body, content_type=STATIC[name],
                            headers={"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff",
                                     "Content-Security-Policy": "default-src 'self'; "
                                     "connect-src 'self'; style-src 'self' 'unsafe-inline'"})

    async def _meta(self, request):
        return web.json_response({**self.source.meta, "frame_hz": FRAME_HZ})

    async def _stats(self, request):
        return web.json_response({"refused": self.refused, "frames_sent": self.frames_sent,
                                  "clients": len(self._clients)})

    async def _body(self, request):
        """The JSON object of a POST, or a refusal (too large, malformed)."""
        if request.content_length is not None and request.content_length > MAX_BODY:
            return None, self._refuse("too_large", 413, f"a body over {MAX_BODY} bytes")
        try:
            raw = await request.content.read(MAX_BODY + 1)
        except (asyncio.CancelledError, ConnectionError):
            raise
        if len(raw) > MAX_BODY:
            return None, self._refuse("too_large", 413, f"a body over {MAX_BODY} bytes")
        try:
            data = json.loads(raw.decode("utf-8")) if raw else {}
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            return None, self._refuse("malformed", 400, f"not JSON: {err}")
        if not isinstance(data, dict):
            return None, self._refuse("malformed", 400, "expected a JSON object")
        return data, None

    async def _tune(self, request):
        if not self.source.live:
            return self._refuse("refused_change", 409, "a recorded run cannot be changed")
        data, refusal = await self._body(request)
        if refusal is not None:
            return refusal
        key, value = data.get("key"), data.get("value")
        if not isinstance(key, str) or isinstance(value, bool) or not isinstance(value, int | float):
            return self._refuse("malformed", 400, 'expected {"key": "section.field", "value": number}')
        if self._tuning.locked() or self.source.busy():
            return self._refuse("busy", 409, "the previous change is not taken yet; try again")
        async with self._tuning:
            # the stability test takes up to a few tenths of a second: off the event loop
            out = await asyncio.get_running_loop().run_in_executor(None, self.source.tune, key, value)
        if not out["accepted"]:
            self.refused["refused_change"] += 1
            return web.json_response(out, status=422)
        return web.json_response(out)

    async def _stop(self, request):
        if not self.source.live:
            return self._refuse("refused_change", 409, "a recorded run cannot be stopped")
        data, refusal = await self._body(request)
        if refusal is not None:
            return refusal
        del data
        return web.json_response(self.source.stop())

    async def _ws(self, request):
        # no permessage-deflate: float32 samples hardly compress, and deflating 40 frames a
        # second of ~80 kB each costs the server's core (beside the loops) and the page's
        ws = web.WebSocketResponse(max_msg_size=MAX_BODY, heartbeat=10.0, compress=False)
        await ws.prepare(request)
        client = {"ws": ws, "width": 600, "t_end": None, "dirty": True, "unacked": 0,
                  "transport": request.transport, "acked": asyncio.Event()}
        self._clients.add(id(client))
        sender = asyncio.create_task(self._send_loop(client))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    try:
                        data = json.loads(msg.data)
                        if data.get("ack"):
                            # the page drew a frame: another may go (no backlog builds up
                            # in a page that draws slower than FRAME_HZ; an ack of nothing
                            # grants nothing)
                            client["unacked"] = max(0, client["unacked"] - 1)
                            client["acked"].set()
                            continue
                        width = int(data.get("width", client["width"]))
                        t_end = data.get("t_end")
                        if t_end is not None:
                            t_end = float(t_end)
                    except (ValueError, TypeError, AttributeError):
                        self.refused["malformed"] += 1
                        continue
                    client["width"] = min(max(width, 50), 4000)
                    client["t_end"] = t_end
                    client["dirty"] = True
                elif msg.type == WSMsgType.ERROR:
                    self.refused["too_large"] += 1
                    break
                else:
                    self.refused["malformed"] += 1
        finally:
            sender.cancel()
            self._clients.discard(id(client))
        return ws

    async def _send_loop(self, client) -> None:
        ws = client["ws"]
        period = 1.0 / FRAME_HZ
        loop = asyncio.get_running_loop()
        next_at = loop.time()
        while not ws.closed:
            if client["unacked"] >= IN_FLIGHT:
                client["acked"].clear()
                try:
                    await asyncio.wait_for(client["acked"].wait(), 1.0)
                except TimeoutError:
                    pass
                continue
            if self.source.live or client["dirty"]:
                client["dirty"] = False
                client["unacked"] += 1
                # the newest rows for each frame (the updater alone may not have run
                # since the last: the frame would repeat the last one)
                self.source.update()
                head, data = self.source.frame(client["width"], client["t_end"])
                began = loop.time()
                try:
                    await asyncio.wait_for(ws.send_bytes(encode_frame(head, data)),
                                           self.send_timeout_s)
                    self.frames_sent += 1
                    # the frames this client missed while its send waited on it
                    self.refused["frames_skipped"] += int((loop.time() - began) / period)
                except (TimeoutError, ConnectionError):
                    # a client that never reads: dropped at once (a closing handshake would
                    # wait on it again); the others go on
                    self.refused["slow_client_closed"] += 1
                    if client["transport"] is not None:
                        client["transport"].abort()
                    return
            # on a grid of deadlines: the time a frame took does not lower the rate
            next_at = max(next_at + period, loop.time())
            await asyncio.sleep(next_at - loop.time())

    async def _updater(self) -> None:
        while True:
            self.source.update()
            await asyncio.sleep(1.0 / FRAME_HZ)

    def app(self) -> web.Application:
        app = web.Application(middlewares=[self._guard], client_max_size=MAX_BODY)
        app.add_routes([web.get("/", self._static), web.get("/static/{name}", self._static),
                        web.get("/ws", self._ws), web.get("/api/meta", self._meta),
                        web.get("/api/stats", self._stats), web.post("/api/tune", self._tune),
                        web.post("/api/stop", self._stop)])
        return app

    async def start(self) -> None:
        self._runner = web.AppRunner(self.app(), access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        self.port = site._server.sockets[0].getsockname()[1]
        self._update_task = asyncio.create_task(self._updater())

    async def close(self) -> None:
        self._update_task.cancel()
        await self._runner.cleanup()

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/?token={self.token}"
