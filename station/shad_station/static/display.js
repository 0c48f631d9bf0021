// The operator display of Fig. 9a: the handle (dark green circle) and the two targets (pink circles, green
// while the handle is inside), the trial timer top left, the task-space coordinates bottom left, and the
// current instruction with the time left in its phase. Frames arrive as server-sent events (/events).
//
// Screen axes follow the paper's set-up: the subject faces +x, so +x points up the screen (the lower target
// is at the bottom, the upper one at the top) and +y points left. Drawing is to scale (metres -> pixels).
//
// Display-only: nothing here sends data to the server. window.shadDisplay exposes what is drawn (for the
// browser tests and for a person debugging in the console).
"use strict";

(function () {
  const HANDLE_DIAMETER_M = 0.024;   // the marker is drawn to scale: 24 mm, so it fits inside a 60 mm target
  const VIEW_MARGIN_M = 0.15;        // space beyond the targets, along x
  const COLOURS = { handle: "#006400", target: "#ffb6d9", targetEdge: "#e0569b", targetIn: "#3cb44b",
                    targetInEdge: "#1e7b2c", axis: "#d8d8d8" };
  const STALE_AFTER_MS = 1500;       // no frame for this long while connected: say so
  const RECONNECT_MS = 1000;         // after the stream closes for good (e.g. a 503), open a new one

  const canvas = document.getElementById("view");
  const ctx = canvas.getContext("2d");
  const timerEl = document.getElementById("timer");
  const instrEl = document.getElementById("instruction");
  const statusEl = document.getElementById("status");
  const coordsEl = document.getElementById("coords");

  const state = {
    connection: "connecting",   // connecting | live | reconnecting | stale
    frame: null,                // the last frame received (as sent)
    frames: 0,                  // frames received since the page loaded
    opens: 0,                   // successful (re)connections
    lastFrameMs: 0,
    view: null,                 // { cx_m, cy_m, px_per_m, width, height }: how metres map to CSS pixels
    marker: null,               // { px, py, x_mm, y_mm } of the handle marker as drawn
    targets: [],                // [{ px, py, r_px, inside, fill }] as drawn
    timerText: "", instructionText: "",
  };
  window.shadDisplay = state;

  // task space (m) -> CSS pixels: +x up, +y left, centred between the targets
  function toScreen(x, y) {
    const v = state.view;
    return [v.width / 2 - (y - v.cy_m) * v.px_per_m, v.height / 2 - (x - v.cx_m) * v.px_per_m];
  }
  state.toScreen = toScreen;

  // RGBA of the drawn canvas at CSS pixel (px, py): lets a test check what is really on screen
  state.pixel = function (px, py) {
    const dpr = window.devicePixelRatio || 1;
    return Array.from(ctx.getImageData(Math.round(px * dpr), Math.round(py * dpr), 1, 1).data);
  };

  function layout(f) {
    const width = canvas.clientWidth, height = canvas.clientHeight;
    const dpr = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(width * dpr) || canvas.height !== Math.round(height * dpr)) {
      canvas.width = Math.round(width * dpr);
      canvas.height = Math.round(height * dpr);
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const [t0, t1] = f.targets;
    const spanX = Math.abs(t1[0] - t0[0]) + f.target_diameter + 2 * VIEW_MARGIN_M;
    const pxPerM = Math.min(height / spanX, width / spanX);
    state.view = { cx_m: (t0[0] + t1[0]) / 2, cy_m: (t0[1] + t1[1]) / 2, px_per_m: pxPerM, width, height };
  }

  function circle(px, py, r, fill, edge, lineWidth) {
    ctx.beginPath();
    ctx.arc(px, py, r, 0, 2 * Math.PI);
    ctx.fillStyle = fill;
    ctx.fill();
    if (edge) { ctx.lineWidth = lineWidth; ctx.strokeStyle = edge; ctx.stroke(); }
  }

  function draw() {
    const f = state.frame;
    if (!f) return;
    layout(f);
    const v = state.view;
    ctx.clearRect(0, 0, v.width, v.height);
    // the x axis through both targets, faint, to show the direction of motion
    const [ax0, ay0] = toScreen(f.targets[0][0] - VIEW_MARGIN_M, f.targets[0][1]);
    const [ax1, ay1] = toScreen(f.targets[1][0] + VIEW_MARGIN_M, f.targets[1][1]);
    ctx.beginPath(); ctx.moveTo(ax0, ay0); ctx.lineTo(ax1, ay1);
    ctx.lineWidth = 1; ctx.strokeStyle = COLOURS.axis; ctx.stroke();
    state.targets = f.targets.map(function (c, i) {
      const [px, py] = toScreen(c[0], c[1]);
      const r = Math.max(4, (f.target_diameter / 2) * v.px_per_m);
      const inside = f.inside === i;
      const fill = inside ? COLOURS.targetIn : COLOURS.target;
      circle(px, py, r, fill, inside ? COLOURS.targetInEdge : COLOURS.targetEdge, 2);
      return { px: px, py: py, r_px: r, inside: inside, fill: fill };
    });
    const [hx, hy] = toScreen(f.x, f.y);
    circle(hx, hy, Math.max(4, (HANDLE_DIAMETER_M / 2) * v.px_per_m), COLOURS.handle, null, 0);
    state.marker = { px: hx, py: hy, x_mm: f.x * 1e3, y_mm: f.y * 1e3 };
    canvas.dataset.handlePx = hx.toFixed(2);
    canvas.dataset.handlePy = hy.toFixed(2);
  }

  function mm(v) {  // metres -> "1300.0" (mm, one decimal), never "-0.0"
    const s = (v * 1e3).toFixed(1);
    return s === "-0.0" ? "0.0" : s;
  }

  function showText(f) {
    state.timerText = f.timer_s.toFixed(1) + " s";
    timerEl.textContent = state.timerText;
    timerEl.classList.toggle("stopped", !f.timer_running);
    state.instructionText = f.instruction
      ? (f.instruction === "done" ? "done" : f.instruction + " \u2014 " + f.time_left.toFixed(1) + " s")
      : "";
    instrEl.textContent = state.instructionText;
    coordsEl.textContent = "x " + mm(f.x) + " mm   y " + mm(f.y) + " mm";
  }

  function setConnection(name) {
    state.connection = name;
    statusEl.textContent = name === "reconnecting" ? "reconnecting\u2026" : name === "stale" ? "no data" : name;
    statusEl.className = "overlay top-right " + name;
  }

  let source = null;
  function connect() {
    source = new EventSource("/events");
    source.onopen = function () { state.opens += 1; setConnection("live"); };
    source.onmessage = function (ev) {
      let f;
      try { f = JSON.parse(ev.data); } catch (e) { return; }  // a bad frame is skipped, never drawn
      if (!f || !Array.isArray(f.targets) || f.targets.length !== 2) return;
      state.frame = f;
      state.frames += 1;
      state.lastFrameMs = performance.now();
      if (state.connection !== "live") setConnection("live");
      showText(f);
      draw();
    };
    source.onerror = function () {
      setConnection("reconnecting");
      if (source.readyState === EventSource.CLOSED) {  // the browser gave up (e.g. 503): retry ourselves
        source.close();
        setTimeout(connect, RECONNECT_MS);
      }
    };
  }

  setInterval(function () {
    if (state.connection === "live" && state.frames && performance.now() - state.lastFrameMs > STALE_AFTER_MS) {
      setConnection("stale");
    }
  }, 250);
  window.addEventListener("resize", draw);
  connect();
})();
