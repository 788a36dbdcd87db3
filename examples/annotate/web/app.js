// hopgpu's annotation page: plain JavaScript and canvas 2D. The geometry (brush, axes,
// transfer) and EC-fit run in the Rust server; this page draws meshes, turns clicks into
// surface points (face + barycentrics) and calls the JSON API. `window.annotate` is the
// same API for scripts; `?script=1` runs the server's scripted session (tests).
"use strict";

const $ = (id) => document.getElementById(id);

function setStatus(text, isError) {
  const s = $("status");
  s.textContent = text;
  s.className = isError ? "error" : "";
}

async function api(method, path, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.body = JSON.stringify(body);
    opts.headers["Content-Type"] = "application/json";
  }
  const r = await fetch(path, opts);
  const v = await r.json();
  if (!r.ok) throw new Error(v.error || ("HTTP " + r.status));
  return v;
}

// ---- a mesh viewer: orthographic orbit camera, painter's algorithm, picking ----

class Viewer {
  constructor(canvas, vertices, faces) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.v = vertices; // flat [x, y, z, ...], metres
    this.f = faces; // [[a, b, c], ...]
    this.yaw = 0;
    this.pitch = 0;
    this.zoom = 1;
    this.faceColor = () => [200, 200, 200];
    this.overlay = () => {};
    const n = vertices.length / 3;
    const lo = [Infinity, Infinity, Infinity];
    const hi = [-Infinity, -Infinity, -Infinity];
    for (let i = 0; i < n; i++) {
      for (let k = 0; k < 3; k++) {
        lo[k] = Math.min(lo[k], vertices[3 * i + k]);
        hi[k] = Math.max(hi[k], vertices[3 * i + k]);
      }
    }
    this.centre = [0, 1, 2].map((k) => (lo[k] + hi[k]) / 2);
    const size = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-6);
    this.scale = (0.8 * Math.min(canvas.width, canvas.height)) / size;
    this.hookMouse();
  }

  // View coordinates of a point: camera frame turned by yaw and pitch about the centre
  // (x right, y down, z away from the viewer), in pixels.
  view(p) {
    const x0 = p[0] - this.centre[0], y0 = p[1] - this.centre[1], z0 = p[2] - this.centre[2];
    const cy = Math.cos(this.yaw), sy = Math.sin(this.yaw);
    const cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const x1 = cy * x0 + sy * z0, z1 = -sy * x0 + cy * z0;
    const y2 = cp * y0 - sp * z1, z2 = sp * y0 + cp * z1;
    const s = this.scale * this.zoom;
    return [this.canvas.width / 2 + s * x1, this.canvas.height / 2 + s * y2, s * z2];
  }

  vertex(i) {
    return [this.v[3 * i], this.v[3 * i + 1], this.v[3 * i + 2]];
  }

  project() {
    const n = this.v.length / 3;
    this.p = new Array(n);
    for (let i = 0; i < n; i++) this.p[i] = this.view(this.vertex(i));
  }

  draw() {
    this.project();
    const ctx = this.ctx, p = this.p;
    ctx.clearRect(0, 0, this.canvas.width, this.canvas.height);
    const order = this.f.map((f, i) => [i, p[f[0]][2] + p[f[1]][2] + p[f[2]][2]]);
    order.sort((a, b) => b[1] - a[1]); // farthest first
    for (const [i] of order) {
      const [a, b, c] = this.f[i].map((k) => p[k]);
      // Shade by the face's view normal (orthographic: its z component).
      const ux = b[0] - a[0], uy = b[1] - a[1], uz = b[2] - a[2];
      const vx = c[0] - a[0], vy = c[1] - a[1], vz = c[2] - a[2];
      const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
      const len = Math.hypot(nx, ny, nz) || 1;
      const shade = 0.35 + 0.65 * Math.abs(nz / len);
      const col = this.faceColor(i).map((x) => Math.round(x * shade));
      ctx.fillStyle = ctx.strokeStyle = `rgb(${col[0]},${col[1]},${col[2]})`;
      ctx.beginPath();
      ctx.moveTo(a[0], a[1]);
      ctx.lineTo(b[0], b[1]);
      ctx.lineTo(c[0], c[1]);
      ctx.closePath();
      ctx.fill();
      ctx.stroke();
    }
    this.overlay(ctx);
  }

  // The front-most face under pixel (x, y) and the barycentrics of the point there (exact in
  // 3D: the projection is orthographic), or null.
  pick(x, y) {
    if (!this.p) this.project();
    let best = null;
    for (let i = 0; i < this.f.length; i++) {
      const [a, b, c] = this.f[i].map((k) => this.p[k]);
      const d = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1]);
      if (Math.abs(d) < 1e-12) continue;
      const w0 = ((b[1] - c[1]) * (x - c[0]) + (c[0] - b[0]) * (y - c[1])) / d;
      const w1 = ((c[1] - a[1]) * (x - c[0]) + (a[0] - c[0]) * (y - c[1])) / d;
      const w2 = 1 - w0 - w1;
      if (w0 < 0 || w1 < 0 || w2 < 0) continue;
      const z = w0 * a[2] + w1 * b[2] + w2 * c[2];
      if (!best || z < best.z) best = { face: i, bary: [w0, w1, w2], z };
    }
    return best && { face: best.face, bary: best.bary };
  }

  hookMouse() {
    const c = this.canvas;
    let drag = null;
    c.addEventListener("contextmenu", (e) => e.preventDefault());
    c.addEventListener("mousedown", (e) => {
      const turn = e.button === 2 || e.shiftKey;
      drag = { turn, x: e.offsetX, y: e.offsetY };
      if (!turn && this.onPick) this.onPick(this.pick(e.offsetX, e.offsetY), false);
    });
    c.addEventListener("mousemove", (e) => {
      if (!drag) return;
      if (drag.turn) {
        this.yaw += (e.offsetX - drag.x) * 0.01;
        this.pitch += (e.offsetY - drag.y) * 0.01;
        drag.x = e.offsetX;
        drag.y = e.offsetY;
        this.draw();
      } else if (this.onPick) {
        this.onPick(this.pick(e.offsetX, e.offsetY), true);
      }
    });
    window.addEventListener("mouseup", () => (drag = null));
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.zoom *= Math.exp(-e.deltaY * 0.001);
      this.draw();
    });
  }
}

function dot(ctx, q, r, color) {
  ctx.fillStyle = color;
  ctx.beginPath();
  ctx.arc(q[0], q[1], r, 0, 2 * Math.PI);
  ctx.fill();
}

function arrow(ctx, a, b, color) {
  ctx.strokeStyle = color;
  ctx.lineWidth = 3;
  ctx.beginPath();
  ctx.moveTo(a[0], a[1]);
  ctx.lineTo(b[0], b[1]);
  ctx.stroke();
  ctx.lineWidth = 1;
  dot(ctx, a, 5, color);
  const ang = Math.atan2(b[1] - a[1], b[0] - a[0]);
  ctx.fillStyle = color;
  ctx.beginPath();
  ctx.moveTo(b[0], b[1]);
  ctx.lineTo(b[0] - 12 * Math.cos(ang - 0.4), b[1] - 12 * Math.sin(ang - 0.4));
  ctx.lineTo(b[0] - 12 * Math.cos(ang + 0.4), b[1] - 12 * Math.sin(ang + 0.4));
  ctx.fill();
}

// ---- the page's state ----

const REGION_TINT = { fingers: [170, 200, 235], thumb: [180, 225, 175], palm: [235, 220, 170] };
const S = {
  sample: null, hand: null, object: null,
  painted: new Set(), axes: {}, transfers: {}, clicks: [], busy: false,
};

function region() { return $("region").value; }

function objectPoint(pt) {
  const f = S.sample.object.faces[pt.face];
  const v = (k) => S.object.vertex(f[k]);
  return [0, 1, 2].map((k) => pt.bary[0] * v(0)[k] + pt.bary[1] * v(1)[k] + pt.bary[2] * v(2)[k]);
}

function counts() {
  const names = S.sample.regions;
  const per = names.map((n, r) =>
    [...S.painted].filter((v) => S.sample.hand.region[v] === r).length);
  $("counts").textContent = names
    .map((n, r) => `${n}: ${per[r]} painted${S.transfers[n] ? ", transferred" : ""}`)
    .join(" · ");
}

function redraw() {
  S.hand.draw();
  S.object.draw();
  counts();
}

function setupViews() {
  const h = S.sample.hand, o = S.sample.object;
  S.hand = new Viewer($("hand"), h.vertices, h.faces);
  S.hand.faceColor = (i) => {
    const f = h.faces[i];
    const painted = f.filter((v) => S.painted.has(v)).length;
    if (painted >= 2) return [220, 40, 40];
    return REGION_TINT[S.sample.regions[h.region[f[0]]]];
  };
  S.hand.overlay = (ctx) => {
    for (const [name, a] of Object.entries(S.axes)) {
      const end = a.start.map((x, k) => x + a.direction[k] * Math.max(a.length, 0.01) * 0.5);
      arrow(ctx, S.hand.view(a.start), S.hand.view(end), name === region() ? "#003cff" : "#7080b0");
    }
  };
  S.hand.onPick = (pt, moving) => { if (pt) paint({ face: pt.face, bary: pt.bary }, moving); };
  S.object = new Viewer($("object"), o.vertices, o.faces);
  S.object.overlay = (ctx) => {
    for (const t of Object.values(S.transfers)) {
      for (const p of t.points) dot(ctx, S.object.view(p), 2.5, "#d02020");
    }
    S.clicks.forEach((c, i) => dot(ctx, S.object.view(objectPoint(c)), 6, i ? "#00a000" : "#003cff"));
    if (S.clicks.length === 2) {
      arrow(ctx, S.object.view(objectPoint(S.clicks[0])), S.object.view(objectPoint(S.clicks[1])), "#003cff");
    }
  };
  S.object.onPick = (pt, moving) => { if (pt && !moving) clickObject(pt); };
}

// ---- actions (also window.annotate) ----

async function paint(at, moving) {
  if (S.busy && moving) return null; // drags drop strokes while one is in flight
  S.busy = true;
  try {
    const body = Object.assign({}, at, {
      radius_mm: Number($("radius").value), mode: $("mode").value, region: region(),
    });
    const r = await api("POST", "/api/paint", body);
    S.painted = new Set(r.painted);
    for (const [name, a] of Object.entries(r.axes)) {
      if (a) S.axes[name] = a; else delete S.axes[name];
    }
    S.transfers = r.transfers;
    setStatus(`painted: ${r.changed} vertices changed`);
    redraw();
    return r;
  } catch (e) {
    setStatus("paint: " + e.message, true);
    throw e;
  } finally {
    S.busy = false;
  }
}

async function clickObject(pt) {
  S.clicks = S.clicks.length >= 2 ? [pt] : S.clicks.concat([pt]);
  if (S.clicks.length < 2) {
    setStatus(`${region()}: axis start set; click the direction`);
    redraw();
    return null;
  }
  try {
    const t = await api("POST", "/api/transfer", {
      region: region(),
      start: { face: S.clicks[0].face, bary: S.clicks[0].bary },
      toward: { face: S.clicks[1].face, bary: S.clicks[1].bary },
    });
    S.transfers[region()] = t;
    setStatus(`${region()}: ${t.points.length} points transferred (${t.clamped} clamped)`);
    redraw();
    return t;
  } catch (e) {
    S.clicks = [];
    setStatus("transfer: " + e.message, true);
    redraw();
    throw e;
  }
}

async function save() {
  try {
    const r = await api("POST", "/api/save");
    setStatus("saved " + r.files.join(", "));
    return r;
  } catch (e) {
    setStatus(e.message, true);
    throw e;
  }
}

function showFit(s) {
  $("progress").value = s.total_steps ? s.done_steps / s.total_steps : 0;
  let t = "EC-fit " + s.state;
  if (s.state === "running") {
    t += s.stage ? `: stage ${s.stage}, step ${s.step}/${s.steps}, loss ${s.loss.toFixed(5)}` : ": setting up";
  }
  if (s.state === "done") t += ` in ${s.seconds.toFixed(1)} s → ${s.out}`;
  if (s.state === "failed") t += ": " + s.error;
  $("fit-text").textContent = t;
}

async function pollFit() {
  const s = await api("GET", "/api/fit");
  showFit(s);
  if (s.state === "running") setTimeout(pollFit, 500);
  return s;
}

async function runFit(request) {
  const req = request || {};
  if (!request) {
    req.preset = $("preset").value;
    if ($("inits").value) req.inits = Number($("inits").value);
    if ($("steps").value) req.steps = $("steps").value.split(",").map(Number);
  }
  try {
    await api("POST", "/api/fit", req);
    setStatus("EC-fit started");
    return pollFit();
  } catch (e) {
    setStatus("EC-fit: " + e.message, true);
    throw e;
  }
}

function setRegion(name) {
  $("region").value = name;
  S.clicks = [];
  redraw();
}

// ---- the scripted session (tests): /api/script = {"actions": [{"op": ...}, ...]} ----

async function log(message) {
  try { await api("POST", "/api/log", { message }); } catch (e) { /* the log is best effort */ }
}

async function runScript() {
  const script = await api("GET", "/api/script");
  for (const [i, a] of script.actions.entries()) {
    try {
      let out = null;
      if (a.op === "region") setRegion(a.region);
      else if (a.op === "brush") {
        $("mode").value = a.mode;
        $("radius").value = a.radius_mm;
      } else if (a.op === "paint") out = await paint(a.at, false);
      else if (a.op === "click_object") out = await clickObject(a.at);
      else if (a.op === "save") out = await save();
      else if (a.op === "fit") out = await runFit(a.request);
      else throw new Error("unknown op " + a.op);
      await log(`ok ${i} ${a.op}` + (out && out.files ? " " + out.files.join(" ") : ""));
    } catch (e) {
      await log(`failed ${i} ${a.op}: ${e.message}`);
      document.title = "script failed";
      return;
    }
  }
  await log("script done");
  document.title = "script done";
}

async function start() {
  try {
    S.sample = await api("GET", "/api/sample");
  } catch (e) {
    setStatus("loading the sample: " + e.message, true);
    return;
  }
  $("sample").textContent = `${S.sample.folder} (${S.sample.side} hand, ${S.sample.category}; transfers measured on ${S.sample.transfer_hand})`;
  S.painted = new Set(S.sample.painted);
  S.axes = S.sample.axes;
  S.transfers = S.sample.transfers;
  setupViews();
  redraw();
  setStatus("ready");
  $("radius").addEventListener("input", () => ($("radius-mm").textContent = $("radius").value));
  $("region").addEventListener("change", () => setRegion(region()));
  $("save").addEventListener("click", () => save().catch(() => {}));
  $("fit").addEventListener("click", () => runFit().catch(() => {}));
  $("clear").addEventListener("click", async () => {
    try {
      const r = await api("POST", "/api/clear", { region: region() });
      S.painted = new Set(r.painted);
      S.axes = r.axes;
      S.transfers = r.transfers;
      redraw();
    } catch (e) { setStatus(e.message, true); }
  });
  await pollFit();
  if (new URLSearchParams(location.search).get("script") === "1") await runScript();
}

window.annotate = {
  paintAt: (at) => paint(at, false), clickObject, save, runFit, setRegion, state: S,
};
window.annotate.ready = start();
