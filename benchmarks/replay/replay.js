// report.html's replay: plain JS, no library, no request. Every string from the data is
// written with textContent (names, outcomes and messages may be hostile); numbers go to the
// canvas. window.replay exposes the state and what was drawn (read by the browser test).
"use strict";
(function () {
  const data = JSON.parse(document.getElementById("replay-data").textContent);
  const SPEEDS = [0.25, 0.5, 1, 2, 4, 8, 16];
  const MARGIN_M = 2.5; // around the trajectories, spawn and target in the view
  const state = { scenario: 0, t: 0, playing: false, speed: 1, layout: "side", hidden: new Set() };
  const colour = new Map(data.controllers.map((c) => [c.name, c.colour]));
  let drawn = []; // [{controller, panel, x, y, psi, px, py}] of the last frame
  let readoutCells = new Map(); // controller -> {row, cells}
  let lastFrame = null;

  const $ = (id) => document.getElementById(id);
  function el(tag, text, cls) {
    const e = document.createElement(tag);
    if (text !== undefined && text !== null) e.textContent = String(text);
    if (cls) e.className = cls;
    return e;
  }
  function swatch(name) {
    const s = el("span", null, "swatch");
    s.style.background = colour.get(name) || "#888";
    return s;
  }
  const scenario = () => data.scenarios[state.scenario];
  const visible = () => scenario().episodes.filter((e) => !state.hidden.has(e.controller));
  const fmt = (v, d) => (v === null || v === undefined || !isFinite(v) ? "-" : v.toFixed(d));

  // ------------------------------------------------------------------ interpolation
  function endTime(ep) {
    return ep.t.length ? ep.t[ep.t.length - 1] : 0;
  }
  function bracket(ts, t) {
    // [k, f]: t lies at fraction f between samples k and k + 1 (clamped to the ends).
    const n = ts.length;
    if (t <= ts[0] || n === 1) return [0, 0];
    if (t >= ts[n - 1]) return [n - 1, 0];
    let lo = 0, hi = n - 1;
    while (hi - lo > 1) {
      const mid = (lo + hi) >> 1;
      if (ts[mid] <= t) lo = mid; else hi = mid;
    }
    const span = ts[lo + 1] - ts[lo];
    return [lo, span > 0 ? (t - ts[lo]) / span : 0];
  }
  function lerp(values, k, f) {
    const a = values[k];
    if (f === 0 || k + 1 >= values.length) return a;
    const b = values[k + 1];
    return a === null || b === null ? null : a + f * (b - a);
  }
  function angleLerp(values, k, f) {
    const a = values[k];
    if (f === 0 || k + 1 >= values.length) return a;
    let d = values[k + 1] - a;
    d = Math.atan2(Math.sin(d), Math.cos(d)); // the short way round
    return a + f * d;
  }
  function at(ep, t) {
    if (!ep.t.length) return null;
    const [k, f] = bracket(ep.t, t);
    const out = {
      x: lerp(ep.x, k, f), y: lerp(ep.y, k, f), psi: angleLerp(ep.psi, k, f),
      ended: t >= endTime(ep), speed: null, force: [null, null, null], clearance: null,
    };
    if (ep.samples) {
      out.speed = lerp(ep.samples.speed, k, f);
      out.force = ep.samples.force.map((col) => lerp(col, k, f));
      out.clearance = lerp(ep.samples.clearance, k, f);
    }
    return out;
  }

  // ------------------------------------------------------------------------ drawing
  function viewBox(sc) {
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    const add = (x, y) => {
      if (x === null || y === null) return;
      x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
    };
    add(sc.spawn[0], sc.spawn[1]);
    add(sc.target[0], sc.target[1]);
    for (const ep of sc.episodes) for (let i = 0; i < ep.x.length; i++) add(ep.x[i], ep.y[i]);
    const [bx0, by0, bx1, by1] = sc.bounds;
    return [Math.max(bx0 - 0.3, x0 - MARGIN_M), Math.max(by0 - 0.3, y0 - MARGIN_M),
      Math.min(bx1 + 0.3, x1 + MARGIN_M), Math.min(by1 + 0.3, y1 + MARGIN_M)];
  }
  function pathRings(ctx, rings, toPx) {
    ctx.beginPath();
    for (const ring of rings) {
      ring.forEach((p, i) => {
        const [u, v] = toPx(p[0], p[1]);
        if (i === 0) ctx.moveTo(u, v); else ctx.lineTo(u, v);
      });
      ctx.closePath();
    }
  }
  function hullRing(hull, pose) {
    const c = Math.cos(pose[2]), s = Math.sin(pose[2]);
    return hull.map((p) => [pose[0] + c * p[0] - s * p[1], pose[1] + s * p[0] + c * p[1]]);
  }
  function drawPanel(canvas, sc, episodes, t, panelIndex) {
    const box = viewBox(sc);
    const width = Math.max(200, canvas.clientWidth || 400);
    // As the view's aspect, but no taller than 3/4 of the width (nor 520 px): letterboxed.
    const aspect = (box[3] - box[1]) / (box[2] - box[0]);
    const height = Math.max(120, Math.min(520, 0.75 * width, width * aspect));
    const dpr = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(width * dpr)) canvas.width = Math.round(width * dpr);
    if (canvas.height !== Math.round(height * dpr)) canvas.height = Math.round(height * dpr);
    canvas.style.height = height + "px";
    const ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const scale = Math.min(width / (box[2] - box[0]), height / (box[3] - box[1]));
    const ox = (width - scale * (box[2] - box[0])) / 2, oy = (height - scale * (box[3] - box[1])) / 2;
    const toPx = (x, y) => [ox + (x - box[0]) * scale, height - oy - (y - box[1]) * scale];
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, width, height);
    for (const bay of sc.bays) {
      pathRings(ctx, bay.rings, toPx);
      ctx.fillStyle = bay.fill; ctx.fill("evenodd");
      ctx.strokeStyle = "#9fb3c8"; ctx.lineWidth = 0.8; ctx.stroke();
    }
    for (const ob of sc.obstacles) {
      pathRings(ctx, ob.rings, toPx);
      ctx.fillStyle = ob.fill; ctx.fill("evenodd");
    }
    pathRings(ctx, [hullRing(sc.hull, sc.target)], toPx);
    ctx.setLineDash([4, 3]); ctx.strokeStyle = "#2ca02c"; ctx.lineWidth = 1.2; ctx.stroke();
    ctx.setLineDash([]);
    pathRings(ctx, [hullRing(sc.hull, sc.spawn)], toPx);
    ctx.strokeStyle = "#1f77b4"; ctx.lineWidth = 0.8; ctx.stroke();
    for (const ep of episodes) {
      const c = colour.get(ep.controller) || "#888";
      const pose = at(ep, t);
      if (!pose) continue;
      const line = (upto, alpha, w) => {
        ctx.beginPath();
        let started = false;
        for (let i = 0; i < upto; i++) {
          if (ep.x[i] === null || ep.y[i] === null) continue;
          const [u, v] = toPx(ep.x[i], ep.y[i]);
          if (!started) { ctx.moveTo(u, v); started = true; } else ctx.lineTo(u, v);
        }
        if (upto < ep.t.length || alpha === 1) {
          const [u, v] = toPx(pose.x, pose.y);
          if (started) ctx.lineTo(u, v);
        }
        ctx.globalAlpha = alpha; ctx.strokeStyle = c; ctx.lineWidth = w; ctx.stroke();
        ctx.globalAlpha = 1;
      };
      line(ep.t.length, 0.25, 1); // the whole episode, faint
      line(bracket(ep.t, t)[0] + 1, 1, 1.6); // the way so far
      if (pose.x === null || pose.y === null || pose.psi === null) continue;
      pathRings(ctx, [hullRing(sc.hull, [pose.x, pose.y, pose.psi])], toPx);
      ctx.fillStyle = c; ctx.fill();
      ctx.strokeStyle = "#000"; ctx.lineWidth = 0.6; ctx.stroke();
      const [px, py] = toPx(pose.x, pose.y);
      drawn.push({ controller: ep.controller, panel: panelIndex, x: pose.x, y: pose.y,
        psi: pose.psi, px: px * dpr, py: py * dpr });
    }
  }
  function render() {
    const sc = scenario();
    const panels = $("panels").querySelectorAll("canvas");
    drawn = [];
    if (state.layout === "overlay") {
      if (panels[0]) drawPanel(panels[0], sc, visible(), state.t, 0);
    } else {
      visible().forEach((ep, i) => { if (panels[i]) drawPanel(panels[i], sc, [ep], state.t, i); });
    }
    const end = maxTime();
    $("time").value = String(state.t);
    $("clock").textContent = "t = " + state.t.toFixed(1) + " s of " + end.toFixed(1) + " s";
    updateReadout();
  }

  // ----------------------------------------------------------------------- structure
  function maxTime() {
    return Math.max(0, ...scenario().episodes.map(endTime));
  }
  function outcomeText(ep) {
    return ep.outcome + (ep.time_to_dock_s !== null ? " " + ep.time_to_dock_s.toFixed(1) + " s" : "");
  }
  function buildPanels() {
    const root = $("panels");
    root.replaceChildren();
    root.className = state.layout === "overlay" ? "overlay" : "";
    const groups = state.layout === "overlay" ? [visible()] : visible().map((ep) => [ep]);
    for (const group of groups) {
      const panel = el("div", null, "panel");
      const head = el("h3");
      if (state.layout === "overlay") {
        head.append(el("span", "scenario " + scenario().index + ": every controller shown"));
      } else {
        head.append(swatch(group[0].controller), el("span", group[0].controller),
          el("span", "(" + outcomeText(group[0]) + ")", "message"));
      }
      const canvas = el("canvas");
      panel.append(head, canvas);
      root.append(panel);
    }
  }
  function buildToggles() {
    const root = $("toggles");
    root.replaceChildren();
    for (const ep of scenario().episodes) {
      const label = el("label");
      const box = el("input");
      box.type = "checkbox";
      box.checked = !state.hidden.has(ep.controller);
      box.dataset.controller = ep.controller; // an attribute value: no markup is parsed
      box.addEventListener("change", () => {
        if (box.checked) state.hidden.delete(ep.controller); else state.hidden.add(ep.controller);
        rebuild(false);
      });
      label.append(box, swatch(ep.controller), el("span", ep.controller),
        el("span", outcomeText(ep), "message"));
      if (ep.message) label.title = ep.message;
      root.append(label);
    }
  }
  const READOUT_HEAD = ["controller", "state", "speed (m/s)", "|X| / limit", "|Y| / limit",
    "|N| / limit", "clearance (m)", "x (m)", "y (m)", "heading (deg)"];
  function buildReadout() {
    const table = $("readout");
    table.replaceChildren();
    const head = el("tr");
    READOUT_HEAD.forEach((h) => head.append(el("th", h)));
    const thead = el("thead"); thead.append(head);
    const body = el("tbody");
    readoutCells = new Map();
    for (const ep of visible()) {
      const row = el("tr");
      const name = el("td"); name.append(swatch(ep.controller), " ", el("span", ep.controller));
      const cells = READOUT_HEAD.slice(1).map(() => el("td"));
      const meters = [2, 3, 4].map((i) => {
        const m = el("meter"); m.min = 0; m.max = 1; m.low = 0.7; m.high = 0.95; m.optimum = 0;
        cells[i].append(m, el("span")); return m;
      });
      row.append(name, ...cells);
      body.append(row);
      readoutCells.set(ep.controller, { cells, meters });
    }
    table.append(thead, body);
  }
  function updateReadout() {
    for (const ep of visible()) {
      const entry = readoutCells.get(ep.controller);
      if (!entry) continue;
      const p = at(ep, state.t);
      const c = entry.cells;
      if (!p) { c[0].textContent = outcomeText(ep) + ": no trajectory"; continue; }
      c[0].textContent = p.ended ? outcomeText(ep) + " (ended)" : "under way";
      c[1].textContent = fmt(p.speed, 3);
      p.force.forEach((f, i) => {
        entry.meters[i].value = f === null ? 0 : Math.min(1, f);
        c[2 + i].lastChild.textContent = " " + (f === null ? "-" : (100 * f).toFixed(0) + " %");
      });
      c[5].textContent = fmt(p.clearance, 2);
      c[6].textContent = fmt(p.x, 2);
      c[7].textContent = fmt(p.y, 2);
      c[8].textContent = p.psi === null ? "-" : (p.psi * 180 / Math.PI).toFixed(1);
    }
  }
  function rebuild(resetTime) {
    if (resetTime) { state.t = 0; pause(); }
    $("time").max = String(Math.max(maxTime(), 0.1));
    buildPanels();
    buildReadout();
    render();
  }
  function selectScenario(i) {
    state.scenario = i;
    buildToggles();
    rebuild(true);
  }

  // ------------------------------------------------------------------------- playing
  function frame(now) {
    if (!state.playing) return;
    if (lastFrame !== null) {
      state.t = Math.min(maxTime(), state.t + (now - lastFrame) / 1000 * state.speed);
    }
    lastFrame = now;
    render();
    if (state.t >= maxTime()) { pause(); return; }
    requestAnimationFrame(frame);
  }
  function play() {
    if (state.t >= maxTime()) state.t = 0;
    state.playing = true; lastFrame = null;
    $("play").textContent = "pause";
    requestAnimationFrame(frame);
  }
  function pause() {
    state.playing = false;
    $("play").textContent = "play";
  }

  // ---------------------------------------------------------------------------- setup
  function setup() {
    $("title").textContent = data.title;
    $("subtitle").textContent = data.subtitle;
    for (const w of data.warnings) $("warnings").append(el("li", "Warning: " + w));
    const pick = $("scenario");
    data.scenarios.forEach((sc, i) => {
      const o = el("option", "scenario " + sc.index + " (seed " + sc.seed + ", goal bay " +
        sc.goal_bay + ")");
      o.value = String(i);
      pick.append(o);
    });
    pick.addEventListener("change", () => selectScenario(Number(pick.value)));
    const speed = $("speed");
    SPEEDS.forEach((s) => {
      const o = el("option", s + "x"); o.value = String(s); o.selected = s === state.speed;
      speed.append(o);
    });
    speed.addEventListener("change", () => { state.speed = Number(speed.value); });
    $("layout").addEventListener("change", () => { state.layout = $("layout").value; rebuild(false); });
    $("play").addEventListener("click", () => (state.playing ? pause() : play()));
    $("time").addEventListener("input", () => { pause(); state.t = Number($("time").value); render(); });
    window.addEventListener("resize", render);
    const table = $("summary");
    const head = el("tr");
    data.table.header.forEach((h) => head.append(el("th", h)));
    const thead = el("thead"); thead.append(head);
    const body = el("tbody");
    for (const row of data.table.rows) {
      const tr = el("tr");
      row.forEach((cell, i) => {
        const td = el("td");
        if (i === 0) td.append(swatch(cell), " ");
        td.append(el("span", cell));
        tr.append(td);
      });
      body.append(tr);
    }
    table.append(thead, body);
    if (data.scenarios.length) selectScenario(0);
    else $("panels").append(el("p", "No episodes to replay."));
    document.body.dataset.ready = "1";
  }

  window.replay = {
    version: data.version,
    state: () => ({ scenario: state.scenario, t: state.t, playing: state.playing,
      speed: state.speed, layout: state.layout, hidden: [...state.hidden] }),
    drawn: () => drawn.map((d) => ({ ...d })),
  };
  setup();
})();
