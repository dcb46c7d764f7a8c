// The page of bilateral's live view (bilateral/view/server.py): frames over a WebSocket,
// one uPlot chart per quantity, live tuning and the e-stop over POST with the token.
"use strict";
(function () {
  const query = new URLSearchParams(location.search);
  const token = query.get("token") || "";
  // ?line_px=W: the charts' line width in CSS pixels, 0.5 to 4 (default 1: see makeCharts)
  const linePx = Math.min(4, Math.max(0.5, Number(query.get("line_px")) || 1));
  const view = window.bilateralView = { frames: 0, last: null, meta: null, charts: {},
                                        tuneReplies: [], perf: makePerf() };
  const $ = (id) => document.getElementById(id);
  const esc = (v) => String(v).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;",
                                                            '"': "&quot;", "'": "&#39;" })[c]);

  function api(path, body) {
    return fetch(path, { method: body === undefined ? "GET" : "POST",
      headers: { "X-Bilateral-Token": token, "Content-Type": "application/json" },
      body: body === undefined ? undefined : JSON.stringify(body) })
      .then((r) => r.json().then((j) => ({ status: r.status, body: j })));
  }

  // what the page measures of itself, per frame (bench/view_page.py, bench/view_lateness.py
  // and tests/test_view_browser.py read it): the time between two frames' arrivals, to
  // decode one, to draw the charts (uPlot's batch: the redraw runs inside it, not in a
  // later microtask; the draw hook reads a pixel, so the canvas is rasterised inside it
  // too), and how many charts were redrawn; the times of the last KEEP frames
  function makePerf() {
    const KEEP = 4096;
    const perf = { frames: 0, updates: 0, redraws: 0, since: performance.now(), lastAt: null,
                   interval_ms: [], decode_ms: [], draw_ms: [], wait_ms: [], chart_ms: {},
                   chart_redraws: {}, ackAt: null };
    const push = (a, v) => { if (a.length >= KEEP) a.shift(); a.push(v); };
    perf.push = push;
    perf.reset = () => {
      perf.frames = 0; perf.updates = 0; perf.redraws = 0; perf.since = performance.now(); perf.lastAt = null;
      perf.interval_ms = []; perf.decode_ms = []; perf.draw_ms = []; perf.wait_ms = []; perf.chart_ms = {};
      perf.ackAt = null;
      perf.chart_redraws = {};
    };
    const pct = (a) => {
      const s = a.slice().sort((x, y) => x - y);
      const at = (q) => (s.length ? s[Math.min(s.length - 1, Math.floor(q * s.length))] : null);
      return { p50: at(0.5), p99: at(0.99), max: s.length ? s[s.length - 1] : null, n: s.length };
    };
    perf.summary = () => {
      const seconds = (performance.now() - perf.since) / 1e3;
      const charts = {};
      for (const id in perf.chart_ms) charts[id] = { ...pct(perf.chart_ms[id]), redraws: perf.chart_redraws[id] };
      // updates: the frames that changed a chart (a frame of the same rows is no update)
      return { frames: perf.frames, seconds, frames_per_s: perf.frames / Math.max(seconds, 1e-9),
               updates: perf.updates, updates_per_s: perf.updates / Math.max(seconds, 1e-9),
               interval_ms: pct(perf.interval_ms), decode_ms: pct(perf.decode_ms),
               draw_ms: pct(perf.draw_ms), wait_ms: pct(perf.wait_ms), charts, redraws: perf.redraws,
               redraws_per_frame: perf.redraws / Math.max(perf.frames, 1), keep: KEEP,
               pixel_ratio: window.devicePixelRatio };
    };
    return perf;
  }

  function width() { return Math.max(300, Math.min(1600, window.innerWidth - 60)); }

  function makeCharts(meta) {
    const box = $("charts");
    for (const chart of meta.charts) {
      const div = document.createElement("div");
      div.id = "chart-" + chart.id;
      box.appendChild(div);
      // width 1: a hairline, which the canvas strokes on its fast path; a wider line is
      // stroked as a filled outline, several times slower to rasterise in software for the
      // 9 series of 2 points per column of a frame (bench/view_page.py compares 1 and 1.5)
      const series = [{ label: "t [s]" }].concat(chart.series.map((s) => ({
        label: s.label, stroke: s.color, width: linePx, dash: s.dash ? [4, 3] : undefined,
        spanGaps: false })));
      const ch = { id: chart.id, names: chart.series.map((s) => s.name), scale: chart.scale || 1, t0: null, t1: null,
                   prev: null, data: null };
      // the x scale is the server's 10 s window, not the data's span: the columns the server
      // decimated to then fall one on each pixel of the plot (see columns())
      const xRange = (u, lo, hi) => (ch.t0 !== null ? [ch.t0, ch.t1] : [lo, hi]);
      const opts = { width: width(), height: chart.id === "state" ? 150 : 180, series,
        scales: { x: { time: false, range: xRange } },
        // fixed axis sizes: uPlot then lays the axes out once, not again on each frame
        axes: [{ label: "time [s]", size: 50 }, { label: chart.label, size: 70 }],
        legend: { live: false },
        // the canvas is drawn to the end here (read one pixel), not later when the browser
        // paints: the time measured is the whole draw, and the ack goes once it is drawn
        hooks: { draw: [(u) => { u.ctx.getImageData(0, 0, 1, 1); }] } };
      const data = [[]].concat(chart.series.map(() => []));
      ch.plot = new uPlot(opts, data, div);
      view.charts[chart.id] = ch;
    }
  }

  // the plot area's width in CSS pixels: the columns the server decimates to (two points
  // each); from uPlot's layout (its bbox is in canvas pixels), not the DOM's (no reflow)
  function columns() {
    const first = Object.values(view.charts)[0];
    const w = first && first.plot.bbox.width / (uPlot.pxRatio || 1);
    return w > 0 ? Math.max(50, Math.round(w)) : width();
  }

  // this chart's rows of the frame, bit for bit the same as those it drew last?
  function unchanged(prev, rows) {
    if (prev === null || prev.length !== rows.length) return false;
    for (let j = 0; j < rows.length; j++) {
      const a = prev[j], b = rows[j];
      if (a.length !== b.length) return false;
      for (let i = 0; i < a.length; i++) if (a[i] !== b[i]) return false;
    }
    return true;
  }

  function toSeries(bits, scale) {
    // float32 -> the numbers uPlot draws, NaN (no data) -> null (a gap)
    const f = new Float32Array(bits.buffer, bits.byteOffset, bits.length);
    const out = new Array(f.length);
    for (let i = 0; i < f.length; i++) out[i] = Number.isNaN(f[i]) ? null : f[i] * scale;
    return out;
  }

  function onFrame(buf) {
    const perf = view.perf;
    const began = performance.now();
    if (perf.lastAt !== null) perf.push(perf.interval_ms, began - perf.lastAt);
    perf.lastAt = began;
    if (perf.ackAt !== null) perf.push(perf.wait_ms, began - perf.ackAt);
    const n = new DataView(buf).getUint32(0, true);
    const head = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
    const bits = new Uint32Array(buf, 4 + n);  // the float32 rows, compared as bits (NaN too)
    const c = bits.length / (head.series.length + 1);
    const row = (j) => bits.subarray(j * c, (j + 1) * c);
    const todo = [];
    let tSeries = null;
    for (const id in view.charts) {
      const ch = view.charts[id];
      const rows = [row(0)].concat(ch.names.map((name) => row(1 + head.series.indexOf(name))));
      const t0 = head.t0 === undefined ? null : head.t0, t1 = head.t1 === undefined ? null : head.t1;
      if (t0 === ch.t0 && t1 === ch.t1 && unchanged(ch.prev, rows)) continue;  // drawn already
      ch.t0 = t0; ch.t1 = t1; ch.prev = rows;
      tSeries = tSeries || toSeries(row(0), 1);
      todo.push([ch, [tSeries].concat(rows.slice(1).map((r) => toSeries(r, ch.scale)))]);
    }
    const drawAt = performance.now();
    perf.push(perf.decode_ms, drawAt - began);
    for (const [ch, data] of todo) {
      const at = performance.now();
      ch.plot.batch(() => ch.plot.setData(data));  // drawn inside the batch, not in a microtask
      const id = ch.id;
      perf.push(perf.chart_ms[id] = perf.chart_ms[id] || [], performance.now() - at);
      perf.chart_redraws[id] = (perf.chart_redraws[id] || 0) + 1;
      perf.redraws += 1;
    }
    perf.push(perf.draw_ms, performance.now() - drawAt);
    perf.frames += 1;
    if (todo.length) perf.updates += 1;
    view.frames += 1;
    view.last = { head, points: c };
    view.lastFrame = buf;
    showState(head.state);
  }
  view.onFrame = onFrame;  // (tests/test_view_browser.py replays a frame: nothing is redrawn)

  // each element's text or rows, set only when they changed (no layout of the page per frame)
  const shown = {};
  function show(id, prop, value) {
    const key = id + "." + prop;
    if (shown[key] !== value) { $(id)[prop] = value; shown[key] = value; }
  }

  function showState(st) {
    if (!st) return;
    show("state", "textContent", st.mode);
    show("state", "className", (st.mode === "safe" || st.mode === "safe_ramp") ? "safe" : "");
    show("causes", "textContent", (st.causes && st.causes.length) ? st.causes.join(", ") : "none");
    show("time", "textContent", st.t === null || st.t === undefined ? "-" : st.t.toFixed(2));
    const rows = Object.entries(st.counters || {}).map(([k, v]) => `<tr><td>${esc(k)}</td><td>${esc(v)}</td></tr>`);
    show("counters", "innerHTML", rows.join(""));
    const changes = (st.changes || st.tunings || []).map((c) =>
      `<tr><td>${esc(c.key)}</td><td>${esc(c.value)}</td><td>${c.accepted === undefined
        ? esc((c.role || "") + " tick " + c.tick) : (c.accepted ? "accepted" : "refused")}</td></tr>`);
    show("changes", "innerHTML", changes.join(""));
  }

  function makeTuning(meta) {
    const table = $("tunables");
    for (const t of meta.tunables) {
      const tr = document.createElement("tr");
      const lo = t.lo === null ? "-inf" : t.lo, hi = t.hi === null ? "inf" : t.hi;
      tr.innerHTML = `<td>${esc(t.key)}</td><td class="now">${esc(t.value)}</td>` +
        `<td>${t.lo_open ? "(" : "["}${esc(lo)}, ${esc(hi)}${t.hi_open ? ")" : "]"} ${esc(t.unit || "")}</td>` +
        `<td><input size="8" value="${esc(t.value)}"></td><td><button type="button">apply</button></td>`;
      tr.dataset.key = t.key;
      tr.querySelector("button").addEventListener("click", () => {
        const value = Number(tr.querySelector("input").value);
        api("/api/tune", { key: t.key, value }).then((r) => {
          view.tuneReplies.push(r);
          const msg = $("tune-msg");
          msg.className = r.body.accepted ? "accepted" : "refused";
          msg.textContent = (r.body.accepted ? "accepted: " : "refused: ") + (r.body.reason || r.body.error);
          if (r.body.accepted) tr.querySelector(".now").textContent = value;
        });
      });
      table.appendChild(tr);
    }
    if (!meta.tunables.length) $("tuning").style.display = "none";
  }

  function connect(meta) {
    const ws = new WebSocket(`ws://${location.host}/ws?token=${encodeURIComponent(token)}`);
    ws.binaryType = "arraybuffer";
    // the columns the server decimates to: the plot area's width, sent again once uPlot's
    // first layout has settled it (at open it may not have yet), with the slider's window end
    let sent = null, tEnd;
    const ask = () => {
      sent = columns();
      ws.send(JSON.stringify(tEnd === undefined ? { width: sent } : { width: sent, t_end: tEnd }));
    };
    ws.onopen = ask;
    ws.onmessage = (ev) => {
      onFrame(ev.data);
      // taken (drawn): the server may send another (at most two are unacknowledged: the
      // next travels while this one is drawn); not requestAnimationFrame, which a background
      // tab or a headless browser may slow down
      if (ws.readyState !== 1) return;
      ws.send('{"ack": 1}');
      view.perf.ackAt = performance.now();
      if (columns() !== sent) ask();
    };
    ws.onclose = () => { show("state", "textContent", $("state").textContent + " (view closed)"); };
    view.ws = ws;
    if (meta.mode === "recorded") {
      const s = $("slider");
      $("slider-box").style.display = "block";
      s.min = meta.t_start; s.max = meta.t_start + meta.duration_s; s.value = s.max;
      s.addEventListener("input", () => {
        $("slider-t").textContent = Number(s.value).toFixed(2);
        tEnd = Number(s.value);
        ask();
      });
    }
  }

  $("stop").addEventListener("click", () => api("/api/stop", {}).then((r) => { view.stopReply = r; }));
  api("/api/meta").then((r) => {
    if (r.status !== 200) { $("state").textContent = "refused: " + r.body.reason; return; }
    const meta = view.meta = r.body;
    $("title").textContent = meta.mode === "live"
      ? `${meta.scenario}: ${meta.role} (live)` : `${meta.folder} (${meta.kind})`;
    if (meta.mode !== "live") $("stop").style.display = "none";
    makeCharts(meta);
    makeTuning(meta);
    connect(meta);
  });
})();
