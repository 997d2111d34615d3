// The flight page: draws the payload of flightview.payload as SVG, with no library and no
// request. A 3D path (orthographic, mouse-rotated), time panels sharing one time axis (drag
// to zoom, double-click to zoom out, a cursor read out in every panel and in 3D), supervisor
// modes as lanes and as bands behind the panels, and a log table whose names hide or show a log.
(function () {
  "use strict";
  const data = JSON.parse(document.getElementById("flight-data").textContent);
  const NS = "http://www.w3.org/2000/svg";
  const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b",
                   "#e377c2", "#7f7f7f", "#bcbd22"];
  const DASH = { solid: "", dashed: "7 4", dotted: "2 3" };
  const KNOWN_MODES = ["DISARMED", "ARMED", "FLYING", "FAILSAFE", "TERMINATED"];
  const MARGIN = { left: 62, right: 26, top: 20, bottom: 22 };
  const PANEL_HEIGHT = 150;
  const state = { hidden: new Set(), range: null, cursor: null };

  const color = (k) => PALETTE[k % PALETTE.length];
  const modeClass = (name) => "mode-" + (KNOWN_MODES.includes(name) ? name : "other");
  const visible = (k) => !state.hidden.has(k);

  function el(tag, attrs, parent, text) {
    const node = document.createElementNS(NS, tag);
    for (const [key, value] of Object.entries(attrs || {})) node.setAttribute(key, value);
    if (text !== undefined) node.textContent = text;
    if (parent) parent.appendChild(node);
    return node;
  }

  function html(tag, attrs, parent, text) {
    const node = document.createElement(tag);
    for (const [key, value] of Object.entries(attrs || {})) node.setAttribute(key, value);
    if (text !== undefined) node.textContent = text;
    if (parent) parent.appendChild(node);
    return node;
  }

  function fmt(v) {
    if (v === null || v === undefined || !isFinite(v)) return "–";
    const a = Math.abs(v);
    if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(2);
    return v.toFixed(a >= 100 ? 1 : a >= 10 ? 2 : 3);
  }

  function niceTicks(lo, hi, count) {
    // round values between lo and hi, about `count` of them, each with the label its step needs
    const span = hi - lo;
    if (!(span > 0)) return [{ value: lo, label: fmt(lo) }];
    const raw = span / count;
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= raw) || 10 * mag;
    let decimals = 0;
    while (decimals < 6 && Math.abs(step * Math.pow(10, decimals) - Math.round(step * Math.pow(10, decimals))) > 1e-6) decimals++;
    const ticks = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) {
      const value = Math.abs(v) < step * 1e-9 ? 0 : v;
      ticks.push({ value, label: Math.abs(value) >= 1e5 ? value.toExponential(1) : value.toFixed(decimals) });
    }
    return ticks;
  }

  // -- time arrays: the finite times and where they sit in the array (nulls are line breaks)
  const clocks = data.times.map((times) => {
    const at = [], values = [];
    times.forEach((t, i) => { if (t !== null) { at.push(i); values.push(t); } });
    return { times, at, values };
  });

  function lowerBound(values, t) {
    let lo = 0, hi = values.length;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (values[mid] < t) lo = mid + 1; else hi = mid; }
    return lo;
  }

  function nearest(clock, t) {
    // index into the time array of the finite time nearest t, or -1 outside the clock's span
    const v = clock.values;
    if (!v.length || t < v[0] - 1e-9 || t > v[v.length - 1] + 1e-9) return -1;
    const j = lowerBound(v, t);
    if (j === 0) return clock.at[0];
    if (j >= v.length) return clock.at[v.length - 1];
    return clock.at[t - v[j - 1] <= v[j] - t ? j - 1 : j];
  }

  function span(keys) {
    let lo = Infinity, hi = -Infinity;
    for (const key of keys) {
      const v = clocks[key].values;
      if (v.length) { lo = Math.min(lo, v[0]); hi = Math.max(hi, v[v.length - 1]); }
    }
    return isFinite(lo) ? [lo, hi > lo ? hi : lo + 1] : [0, 1];
  }
  const fullRange = span(data.logs.map((log) => log.time));
  const timeRange = () => state.range || fullRange;

  // -- the log table -------------------------------------------------------------------------
  function buildTable() {
    const body = document.querySelector("#logs tbody");
    data.logs.forEach((log, k) => {
      const row = html("tr", { "data-log": log.name }, body);
      const name = html("td", { class: "log-name", title: "click to hide or show this log" }, row);
      html("span", { class: "swatch", style: "background:" + color(k) }, name);
      name.appendChild(document.createTextNode(log.name));
      name.addEventListener("click", () => {
        if (state.hidden.has(k)) state.hidden.delete(k); else state.hidden.add(k);
        row.classList.toggle("hidden-log", state.hidden.has(k));
        renderAll();
      });
      const source = html("td", {}, row, log.description);
      html("div", { class: "file" }, source, log.file);
      html("td", { class: "num" }, row, String(log.rows));
      html("td", { class: "num" }, row, log.duration_s.toFixed(2) + " s");
      html("td", { class: "num drawn" }, row, log.stride === 1 ? "every row"
        : "1 row in " + log.stride + " (" + log.shown + " of " + log.rows + ")");
      html("td", { class: "num" }, row, log.gaps === 0 ? "none"
        : log.gaps + " (longest " + fmt(log.longest_gap_s) + " s); lines break above " + fmt(log.break_above_s) + " s");
      const truth = html("td", {}, row, log.truth ? "estimate against " : "–");
      if (log.truth) html("div", { class: "file" }, truth, log.truth);
    });
    const drawn = data.logs.filter((log) => log.stride > 1);
    if (drawn.length) {
      html("p", { class: "hint downsampled" }, document.querySelector("header"),
        "Downsampled: " + drawn.map((log) => log.name).join(", ") + " drawn at most " + data.max_points
        + " points per log (every k-th row, the last row kept); supervisor modes are taken from every row.");
    }
  }

  // -- time panels ---------------------------------------------------------------------------
  const panels = [];   // {kind: "lines"|"modes", svg, readout, spec}

  function legendFor(group, parent) {
    const legend = html("div", { class: "legend" }, parent);
    const styles = new Map();
    group.panels.forEach((p) => p.traces.forEach((tr) => { if (!styles.has(tr.label)) styles.set(tr.label, tr.style); }));
    for (const [label, style] of styles) {
      const item = html("span", {}, legend);
      const s = el("svg", { width: 26, height: 10 }, item);
      el("line", { x1: 1, y1: 5, x2: 25, y2: 5, stroke: "#333", "stroke-width": 1.6, "stroke-dasharray": DASH[style] }, s);
      item.appendChild(document.createTextNode(" " + label));
    }
  }

  function buildPanels() {
    const root = document.getElementById("panels");
    for (const group of data.groups) {
      const section = html("section", { class: "group", "data-group": group.title }, root);
      html("h2", {}, section, group.title);
      legendFor(group, section);
      for (const spec of group.panels) addPanel(section, "lines", spec);
    }
  }

  function buildModes() {
    const lanes = data.logs.map((log, k) => ({ log, k })).filter((x) => x.log.modes.length);
    if (!lanes.length) return;
    const section = document.getElementById("modes");
    html("h2", {}, section, "Supervisor modes");
    const legend = html("div", { class: "legend" }, section);
    const names = new Set();
    lanes.forEach((x) => x.log.modes.forEach((m) => names.add(m[2])));
    for (const name of names) {
      const item = html("span", {}, legend);
      html("i", { class: modeClass(name) }, item);
      item.appendChild(document.createTextNode(name));
    }
    addPanel(section, "modes", { id: "modes", label: "mode", lanes });
  }

  function addPanel(parent, kind, spec) {
    const div = html("div", { class: "panel", "data-panel": spec.id }, parent);
    const height = kind === "modes" ? MARGIN.top + MARGIN.bottom + 22 * spec.lanes.length : PANEL_HEIGHT;
    const svg = el("svg", { class: "time-panel", "data-panel": spec.id, height }, div);
    svg.style.height = height + "px";
    const readout = html("div", { class: "readout" }, div);
    const panel = { kind, spec, svg, readout, height, div, geometry: null, drag: null };
    panels.push(panel);
    attachTimeEvents(panel);
  }

  function geometry(panel) {
    const width = Math.max(panel.div.clientWidth, 320);
    const [t0, t1] = timeRange();
    const x0 = MARGIN.left, x1 = width - MARGIN.right;
    return { width, x0, x1, t0, t1, y0: MARGIN.top, y1: panel.height - MARGIN.bottom,
             x: (t) => x0 + (t - t0) / (t1 - t0) * (x1 - x0), t: (x) => t0 + (x - x0) / (x1 - x0) * (t1 - t0) };
  }

  function visibleExtent(spec, g) {
    let lo = Infinity, hi = -Infinity;
    for (const trace of spec.traces) {
      if (!visible(trace.log)) continue;
      const clock = clocks[trace.time];
      const a = Math.max(0, lowerBound(clock.values, g.t0) - 1), b = Math.min(clock.values.length, lowerBound(clock.values, g.t1) + 1);
      for (let j = a; j < b; j++) {
        const v = trace.values[clock.at[j]];
        if (v !== null) { if (v < lo) lo = v; if (v > hi) hi = v; }
      }
    }
    if (!isFinite(lo)) return [0, 1];
    if (hi - lo < 1e-9) { const pad = Math.max(Math.abs(lo) * 0.1, 1e-3); return [lo - pad, hi + pad]; }
    const pad = (hi - lo) * 0.06;
    return [lo - pad, hi + pad];
  }

  function pathData(trace, g, y) {
    const clock = clocks[trace.time];
    const v = clock.values;
    const a = Math.max(0, lowerBound(v, g.t0) - 1), b = Math.min(v.length - 1, lowerBound(v, g.t1));
    if (!v.length || a > b) return "";
    let d = "", pen = false;
    for (let i = clock.at[a]; i <= clock.at[b]; i++) {
      const t = clock.times[i], value = trace.values[i];
      if (t === null || value === null) { pen = false; continue; }
      d += (pen ? "L" : "M") + g.x(t).toFixed(1) + "," + y(value).toFixed(1);
      pen = true;
    }
    return d;
  }

  function drawFrame(panel, g, label) {
    const svg = panel.svg;
    svg.setAttribute("viewBox", "0 0 " + g.width + " " + panel.height);
    const id = "clip-" + panel.spec.id;
    const clip = el("clipPath", { id }, el("defs", {}, svg));
    el("rect", { x: g.x0, y: g.y0, width: g.x1 - g.x0, height: g.y1 - g.y0 }, clip);
    for (const tick of niceTicks(g.t0, g.t1, Math.max(3, Math.round((g.x1 - g.x0) / 110)))) {
      const x = g.x(tick.value);
      el("line", { class: "gridline", x1: x, x2: x, y1: g.y0, y2: g.y1 }, svg);
      el("text", { class: "tick", x, y: g.y1 + 15, "text-anchor": "middle" }, svg, tick.label + (panel.kind === "modes" ? " s" : ""));
    }
    el("text", { class: "panel-label", x: g.x0 + 4, y: g.y0 - 6 }, svg, label);
    return "url(#" + id + ")";
  }

  function modeBands(parent, g, y0, y1, logs, cls) {
    for (const { log, k } of logs) {
      for (const [a, b, name] of log.modes) {
        if (b < g.t0 || a > g.t1) continue;
        const xa = Math.max(g.x(a), g.x0), xb = Math.min(g.x(b), g.x1);
        el("rect", { class: cls + " " + modeClass(name), "data-log": log.name, "data-mode": name,
                     x: xa, y: y0, width: Math.max(xb - xa, 1), height: y1 - y0 }, parent);
      }
    }
  }

  function renderLines(panel) {
    const g = geometry(panel), spec = panel.spec, svg = panel.svg;
    svg.replaceChildren();
    const clip = drawFrame(panel, g, spec.label);
    const [lo, hi] = visibleExtent(spec, g);
    const y = (v) => g.y1 - (v - lo) / (hi - lo) * (g.y1 - g.y0);
    for (const tick of niceTicks(lo, hi, 4)) {
      el("line", { class: "gridline", x1: g.x0, x2: g.x1, y1: y(tick.value), y2: y(tick.value) }, svg);
      el("text", { class: "tick", x: g.x0 - 6, y: y(tick.value) + 4, "text-anchor": "end" }, svg, tick.label);
    }
    const bands = el("g", { "clip-path": clip }, svg);
    modeBands(bands, g, g.y0, g.y1, data.logs.map((log, k) => ({ log, k })).filter((x) => visible(x.k)), "mode-band");
    const lines = el("g", { "clip-path": clip }, svg);
    for (const trace of spec.traces) {
      if (!visible(trace.log)) continue;
      el("path", { class: "series", "data-log": data.logs[trace.log].name, "data-panel": spec.id, "data-label": trace.label,
                   d: pathData(trace, g, y), stroke: color(trace.log), "stroke-dasharray": DASH[trace.style] }, lines);
    }
    el("rect", { class: "frame", x: g.x0, y: g.y0, width: g.x1 - g.x0, height: g.y1 - g.y0 }, svg);
    panel.geometry = g;
    panel.y = y;
    finishPanel(panel);
  }

  function renderModes(panel) {
    const g = geometry(panel), svg = panel.svg;
    svg.replaceChildren();
    const clip = drawFrame(panel, g, "supervisor mode");
    const lanes = el("g", { "clip-path": clip }, svg);
    panel.spec.lanes.forEach((lane, i) => {
      const y0 = g.y0 + 22 * i + 2, y1 = y0 + 18;
      el("text", { class: "tick", x: g.x0 - 6, y: y0 + 13, "text-anchor": "end", fill: color(lane.k) }, svg,
         lane.log.name.length > 9 ? lane.log.name.slice(0, 8) + "…" : lane.log.name);
      if (!visible(lane.k)) return;
      modeBands(lanes, g, y0, y1, [lane], "mode-lane");
      for (const [a, b, name] of lane.log.modes) {
        const xa = Math.max(g.x(a), g.x0), xb = Math.min(g.x(b), g.x1);
        if (xb - xa > 8 * name.length) el("text", { class: "mode-text", x: xa + 4, y: y0 + 13 }, lanes, name);
      }
    });
    el("rect", { class: "frame", x: g.x0, y: g.y0, width: g.x1 - g.x0, height: g.y1 - g.y0 }, svg);
    panel.geometry = g;
    finishPanel(panel);
  }

  function finishPanel(panel) {
    const g = panel.geometry;
    panel.cursorLine = el("line", { class: "cursor", y1: g.y0, y2: g.y1, x1: -10, x2: -10, visibility: "hidden" }, panel.svg);
    panel.selection = el("rect", { class: "selection", y: g.y0, height: g.y1 - g.y0, x: 0, width: 0, visibility: "hidden" }, panel.svg);
    showCursor(panel);
  }

  function showCursor(panel) {
    const g = panel.geometry, t = state.cursor;
    if (t === null || t < g.t0 || t > g.t1) {
      panel.cursorLine.setAttribute("visibility", "hidden");
      panel.readout.style.display = "none";
      return;
    }
    panel.cursorLine.setAttribute("x1", g.x(t));
    panel.cursorLine.setAttribute("x2", g.x(t));
    panel.cursorLine.setAttribute("visibility", "visible");
    const lines = ["t = " + fmt(t) + " s"];
    if (panel.kind === "lines") {
      for (const trace of panel.spec.traces) {
        if (!visible(trace.log)) continue;
        const i = nearest(clocks[trace.time], t);
        lines.push(data.logs[trace.log].name + " " + trace.label + ": " + fmt(i < 0 ? null : trace.values[i]));
      }
    } else {
      for (const lane of panel.spec.lanes) {
        if (!visible(lane.k)) continue;
        const run = lane.log.modes.find((m) => t >= m[0] && t < m[1]) || null;
        lines.push(lane.log.name + ": " + (run ? run[2] : "–"));
      }
    }
    panel.readout.textContent = lines.join("\n");
    panel.readout.style.display = "block";
  }

  function svgX(panel, event) {
    const box = panel.svg.getBoundingClientRect();
    return (event.clientX - box.left) * panel.geometry.width / box.width;
  }

  function attachTimeEvents(panel) {
    const svg = panel.svg;
    svg.addEventListener("mousemove", (event) => {
      const g = panel.geometry, x = Math.min(Math.max(svgX(panel, event), g.x0), g.x1);
      if (panel.drag !== null) {
        panel.selection.setAttribute("x", Math.min(panel.drag, x));
        panel.selection.setAttribute("width", Math.abs(x - panel.drag));
        panel.selection.setAttribute("visibility", "visible");
      }
      setCursor(g.t(x));
    });
    svg.addEventListener("mouseleave", () => { panel.drag = null; setCursor(null); });
    svg.addEventListener("mousedown", (event) => {
      event.preventDefault();
      const g = panel.geometry;
      panel.drag = Math.min(Math.max(svgX(panel, event), g.x0), g.x1);
    });
    svg.addEventListener("mouseup", (event) => {
      if (panel.drag === null) return;
      const g = panel.geometry, x = Math.min(Math.max(svgX(panel, event), g.x0), g.x1), start = panel.drag;
      panel.drag = null;
      panel.selection.setAttribute("visibility", "hidden");
      if (Math.abs(x - start) > 4) setRange([g.t(Math.min(start, x)), g.t(Math.max(start, x))]);
    });
    svg.addEventListener("dblclick", () => setRange(null));
  }

  function setRange(range) {
    state.range = range;
    document.documentElement.setAttribute("data-range", range ? range.map((t) => t.toFixed(3)).join(",") : "full");
    renderPanels();
  }

  function setCursor(t) {
    state.cursor = t;
    panels.forEach(showCursor);
    space.markers();
  }

  function renderPanels() {
    for (const panel of panels) (panel.kind === "modes" ? renderModes : renderLines)(panel);
  }

  // -- the 3D path ---------------------------------------------------------------------------
  const space = (function () {
    const svg = document.getElementById("view3d");
    const W = 640, H = 480;
    const HOME = { az: -0.6, el: 0.45, zoom: 1 };
    const view = Object.assign({}, HOME);
    const logs = data.logs;
    let lo = [Infinity, Infinity, 0], hi = [-Infinity, -Infinity, 0];   // north, east, up; the floor always in view
    for (const log of logs) {
      const p = log.path;
      for (let i = 0; i < p.north.length; i++) {
        if (p.north[i] === null) continue;
        const q = [p.north[i], p.east[i], p.up[i]];
        for (let a = 0; a < 3; a++) { lo[a] = Math.min(lo[a], q[a]); hi[a] = Math.max(hi[a], q[a]); }
      }
      for (const w of log.waypoints) for (let a = 0; a < 3; a++) { lo[a] = Math.min(lo[a], w[a]); hi[a] = Math.max(hi[a], w[a]); }
    }
    if (!isFinite(lo[0])) { lo = [-1, -1, 0]; hi = [1, 1, 1]; }
    const centre = lo.map((v, a) => (v + hi[a]) / 2);
    const size = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 0.2);

    function project(n, e, u) {
      // east right, north ahead, up up (ENU), turned by the azimuth, tilted by the elevation
      const X = e - centre[1], Y = n - centre[0], Z = u - centre[2];
      const ca = Math.cos(view.az), sa = Math.sin(view.az), ce = Math.cos(view.el), se = Math.sin(view.el);
      const x1 = X * ca - Y * sa, depth = X * sa + Y * ca;
      const s = view.zoom * 0.62 * Math.min(W, H) / size;
      return [W / 2 + s * x1, H / 2 - s * (Z * ce + depth * se)];
    }
    const pt = (n, e, u) => project(n, e, u).map((v) => v.toFixed(1)).join(",");

    function floor(parent) {
      const ticks = niceTicks(0, Math.max(hi[0] - lo[0], hi[1] - lo[1], 0.5), 6);
      const d = ticks.length > 1 ? ticks[1].value - ticks[0].value : 0.5;
      const n0 = Math.floor(lo[0] / d) * d, n1 = Math.ceil(hi[0] / d) * d;
      const e0 = Math.floor(lo[1] / d) * d, e1 = Math.ceil(hi[1] / d) * d;
      let path = "";
      for (let n = n0; n <= n1 + d * 1e-6; n += d) path += "M" + pt(n, e0, 0) + "L" + pt(n, e1, 0);
      for (let e = e0; e <= e1 + d * 1e-6; e += d) path += "M" + pt(n0, e, 0) + "L" + pt(n1, e, 0);
      el("path", { class: "floor", d: path }, parent);
      const arm = Math.max(d, size * 0.15);
      for (const [name, end] of [["N", [n0 + arm, e0, 0]], ["E", [n0, e0 + arm, 0]], ["up", [n0, e0, arm]]]) {
        const [x1, y1] = project(n0, e0, 0), [x2, y2] = project(end[0], end[1], end[2]);
        el("line", { class: "axis3d", x1, y1, x2, y2 }, parent);
        el("text", { class: "axis3d-label", x: x2 + 3, y: y2 - 3 }, parent, name);
      }
      el("text", { class: "axis3d-label", x: 10, y: H - 10 }, parent, "floor grid " + +d.toPrecision(3) + " m");
    }

    function render() {
      svg.replaceChildren();
      floor(svg);
      logs.forEach((log, k) => {
        if (!visible(k)) return;
        const p = log.path;
        let d = "", pen = false;
        for (let i = 0; i < p.north.length; i++) {
          if (p.north[i] === null) { pen = false; continue; }
          d += (pen ? "L" : "M") + pt(p.north[i], p.east[i], p.up[i]);
          pen = true;
        }
        el("path", { class: "path3d", "data-log": log.name, d, stroke: color(k) }, svg);
        const first = p.north.findIndex((v) => v !== null);
        if (first >= 0) {
          const [x, y] = project(p.north[first], p.east[first], p.up[first]);
          el("circle", { class: "start3d", "data-log": log.name, cx: x, cy: y, r: 3.5, fill: color(k) }, svg);
        }
        log.waypoints.forEach((w, i) => {
          const [x, y] = project(w[0], w[1], w[2]);
          el("circle", { class: "waypoint", "data-log": log.name, "data-index": i + 1, cx: x, cy: y, r: 6, stroke: color(k) }, svg);
          el("text", { class: "waypoint-label", x: x + 8, y: y - 6 }, svg, String(i + 1));
        });
      });
      markers();
    }

    function markers() {
      svg.querySelectorAll(".marker3d").forEach((m) => m.remove());
      if (state.cursor === null) return;
      logs.forEach((log, k) => {
        if (!visible(k)) return;
        const i = nearest(clocks[log.time], state.cursor);
        if (i < 0 || log.path.north[i] === null) return;
        const [x, y] = project(log.path.north[i], log.path.east[i], log.path.up[i]);
        el("circle", { class: "marker3d", "data-log": log.name, cx: x, cy: y, r: 5, fill: color(k) }, svg);
      });
    }

    let drag = null;
    svg.addEventListener("pointerdown", (event) => { drag = [event.clientX, event.clientY]; svg.setPointerCapture(event.pointerId); });
    svg.addEventListener("pointermove", (event) => {
      if (drag === null) return;
      view.az += (event.clientX - drag[0]) * 0.01;
      view.el = Math.min(Math.max(view.el + (event.clientY - drag[1]) * 0.01, -1.55), 1.55);
      drag = [event.clientX, event.clientY];
      render();
    });
    svg.addEventListener("pointerup", () => { drag = null; });
    svg.addEventListener("wheel", (event) => {
      event.preventDefault();
      view.zoom = Math.min(Math.max(view.zoom * Math.exp(-event.deltaY * 0.001), 0.2), 20);
      render();
    }, { passive: false });
    svg.addEventListener("dblclick", () => { Object.assign(view, HOME); render(); });
    return { render, markers, view };
  })();

  function renderAll() {
    space.render();
    renderPanels();
  }

  buildTable();
  buildModes();
  buildPanels();
  renderAll();
  let resize = null;
  window.addEventListener("resize", () => { clearTimeout(resize); resize = setTimeout(renderPanels, 100); });
  window.flightView = { data, state, setRange, setCursor, space };
  document.documentElement.setAttribute("data-ready", "true");
})();
