// knee-ctl live view: draws the server's frames (Server-Sent Events) and sends the mouse's
// hand and drawn constraints back (with the run's token). No build step, no libraries.
"use strict";

const token = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
const view = $("view");
const ctx = view.getContext("2d");
const depthCanvas = $("depth");
const dctx = depthCanvas.getContext("2d");
const ZONE_NAMES = { 1: "I", 2: "II", 3: "III" };
const GRAB_PX = 25;         // grab the cutter within this many pixels of it
const HAND_RESEND_MS = 200; // keep a held hand alive (the server lets go after 1 s of silence)
const CUT_RETRY_MS = 500;   // fetch the cut region's missing points at most this often

let config = null;          // /api/config
let constraint = null;      // /api/constraint
let frame = null;           // the newest frame
let cut = [];               // the cut region's points [x, y, z] (m)
let loadingConstraint = false;
let loadingCut = false, cutAskedAt = -Infinity;
let framesSeen = 0, fps = 0, fpsSince = performance.now();
let dirty = true;           // redraw only when something changed (a frame, a click, a reply)

// View: metres <-> canvas pixels, about the position monitor's centre (y up on screen).
const mapping = { cx: 0, cy: 0, pxPerM: 1 };
function fitView() {
  const r = config.monitor_region;
  mapping.cx = r.centre_m[0];
  mapping.cy = r.centre_m[1];
  mapping.pxPerM = view.width / (2 * 1.15 * r.radius_m);
  view.dataset.pxPerM = mapping.pxPerM.toFixed(3);
}
const toPx = (x, y) => [view.width / 2 + (x - mapping.cx) * mapping.pxPerM, view.height / 2 - (y - mapping.cy) * mapping.pxPerM];
const toM = (px, py) => [mapping.cx + (px - view.width / 2) / mapping.pxPerM, mapping.cy - (py - view.height / 2) / mapping.pxPerM];

function message(text, kind) {
  const m = $("message");
  m.textContent = text;
  m.className = "message " + (kind || "");
}

async function getJson(path) {
  const r = await fetch(path, { cache: "no-store", headers: { "X-Knee-Token": token } });
  if (!r.ok) throw new Error(`${path}: HTTP ${r.status}`);
  return r.json();
}

async function post(path, body) {
  const r = await fetch(path, {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-Knee-Token": token },
    body: JSON.stringify(body),
  });
  let reply = {};
  try { reply = await r.json(); } catch (e) { /* no body */ }
  return { status: r.status, reply };
}

async function loadConstraint() {
  if (loadingConstraint) return;
  loadingConstraint = true;
  try { constraint = await getJson("/api/constraint"); } finally { loadingConstraint = false; dirty = true; }
}

// The points the page lacks (it joined late or fell behind): one request at a time, at most
// every CUT_RETRY_MS, from the first point it lacks.
async function loadCut() {
  if (loadingCut) return;
  const now = performance.now();
  if (now - cutAskedAt < CUT_RETRY_MS) return;
  loadingCut = true;
  cutAskedAt = now;
  try {
    const r = await getJson(`/api/cut?from=${cut.length}`);
    if (r.from <= cut.length) {
      for (let i = cut.length - r.from; i < r.cut.length; i++) cut.push(r.cut[i]);
    }
  } finally { loadingCut = false; dirty = true; }
}

function onFrame(f) {
  frame = f;
  dirty = true;
  framesSeen += 1;
  if (constraint && f.constraint_version !== constraint.version) loadConstraint();
  if (f.cut_start > cut.length) {
    loadCut().catch(() => {});  // a gap (the page joined late or fell behind): fetch what is missing
  } else {
    for (let i = cut.length - f.cut_start; i < f.cut.length; i++) cut.push(f.cut[i]);
  }
}

function connect() {
  const es = new EventSource(`/api/stream?token=${encodeURIComponent(token)}`);  // EventSource sends no headers
  es.onopen = () => { $("conn").textContent = "connected"; $("conn").className = "conn on"; };
  es.onmessage = (e) => onFrame(JSON.parse(e.data));
  es.onerror = () => { $("conn").textContent = "disconnected (run ended?)"; $("conn").className = "conn off"; };
}

// ---- the mouse's hand (eq. 5.49: the pointer is X_E2, the cutter follows through a spring)

const hand = { dragging: false, anchor: null, inFlight: false, dirty: false, timer: null };

async function sendHand(on) {
  if (!hand.anchor) return;
  if (hand.inFlight) { hand.dirty = true; return; }
  hand.inFlight = true;
  try {
    const { status, reply } = await post("/api/hand", { x_m: hand.anchor[0], y_m: hand.anchor[1], on_handle: on });
    if (status !== 200) message(`hand refused (${status}): ${reply.error || ""}`, "error");
  } finally {
    hand.inFlight = false;
    if (hand.dirty) { hand.dirty = false; sendHand(hand.dragging); }
  }
}

function pointerPx(e) {
  const rect = view.getBoundingClientRect();
  return [(e.clientX - rect.left) * view.width / rect.width, (e.clientY - rect.top) * view.height / rect.height];
}

view.addEventListener("pointerdown", (e) => {
  if (!frame || !config) return;
  const p = pointerPx(e);
  if (draw.active) { draw.points.push(toM(p[0], p[1])); updateDrawButtons(); dirty = true; return; }
  const c = toPx(frame.x_m[0], frame.x_m[1]);
  if (Math.hypot(p[0] - c[0], p[1] - c[1]) > GRAB_PX) { message("grab the cutter (the black disc) to drag it", ""); return; }
  view.setPointerCapture(e.pointerId);
  hand.dragging = true;
  hand.anchor = toM(p[0], p[1]);
  view.classList.add("dragging");
  sendHand(true);
  hand.timer = setInterval(() => sendHand(true), HAND_RESEND_MS);
});

view.addEventListener("pointermove", (e) => {
  if (!hand.dragging) return;
  const p = pointerPx(e);
  hand.anchor = toM(Math.min(Math.max(p[0], 0), view.width), Math.min(Math.max(p[1], 0), view.height));
  sendHand(true);
});

function release() {
  if (!hand.dragging) return;
  hand.dragging = false;
  clearInterval(hand.timer);
  view.classList.remove("dragging");
  sendHand(false);
}
view.addEventListener("pointerup", release);
view.addEventListener("pointercancel", release);
window.addEventListener("blur", release);

// ---- drawing a constraint: click its control points, then Apply

const draw = { active: false, points: [] };
function updateDrawButtons() {
  dirty = true;
  $("apply").disabled = !draw.active || draw.points.length < 4;
  $("cancel").disabled = !draw.active;
  $("draw").disabled = draw.active;
  view.classList.toggle("drawing", draw.active);
}
$("draw").addEventListener("click", () => {
  release();
  draw.active = true;
  draw.points = [];
  updateDrawButtons();
  message("Click at least 4 points around the cutter (B-spline control points, inside the dotted circle: the dashed monitor circle less its margin), then Apply.", "");
});
$("cancel").addEventListener("click", () => { draw.active = false; draw.points = []; updateDrawButtons(); message("", ""); });
$("apply").addEventListener("click", async () => {
  const { status, reply } = await post("/api/constraint", { points_m: draw.points });
  if (status === 200) {
    message(reply.message || "new constraint applied", "ok");
    draw.active = false;
    draw.points = [];
    updateDrawButtons();
    loadConstraint();
  } else {
    message(`constraint refused: ${reply.error || "HTTP " + status}`, "error");
  }
});
window.addEventListener("keydown", (e) => {
  if (!draw.active) return;
  if (e.key === "Escape") $("cancel").click();
  if (e.key === "Enter" && !$("apply").disabled) $("apply").click();
});

// ---- drawing

function polygon(points, close) {
  ctx.beginPath();
  points.forEach((p, i) => { const q = toPx(p[0], p[1]); if (i === 0) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]); });
  if (close) ctx.closePath();
}

function zoneFill(label, fill, stroke, width) {
  const curves = constraint.outlines.filter((o) => o.label === label);
  if (!curves.length) return;
  ctx.beginPath();
  curves.forEach((o) => o.points_m.forEach((p, i) => { const q = toPx(p[0], p[1]); if (i === 0) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]); }));
  ctx.fillStyle = fill; ctx.fill("evenodd");
  ctx.strokeStyle = stroke; ctx.lineWidth = width; ctx.stroke();
}

function css(name) { return getComputedStyle(document.documentElement).getPropertyValue(name).trim(); }

function render() {
  requestAnimationFrame(render);
  const now = performance.now();
  if (now - fpsSince >= 1000) { fps = framesSeen * 1000 / (now - fpsSince); framesSeen = 0; fpsSince = now; }
  if (!config || !dirty) return;
  dirty = false;
  ctx.fillStyle = css("--zone3");
  ctx.fillRect(0, 0, view.width, view.height);
  if (constraint) {
    // A slice may have several curves per boundary (a dome's ring, a kidney's notch): fill
    // each boundary's curves together by the even-odd rule, so holes stay holes.
    zoneFill("zone II/III", css("--zone2"), "#8a3b12", 2);
    zoneFill("zone I/II", css("--zone1"), "#5b7f3a", 1);
  }
  // The position monitor's region (the target's own check; fixed for the run).
  const r = config.monitor_region;
  const c = toPx(r.centre_m[0], r.centre_m[1]);
  ctx.beginPath(); ctx.arc(c[0], c[1], r.radius_m * mapping.pxPerM, 0, 2 * Math.PI);
  ctx.setLineDash([6, 5]); ctx.strokeStyle = "#555"; ctx.lineWidth = 1; ctx.stroke(); ctx.setLineDash([]);
  if (draw.active) {
    // While drawing: a drawn boundary must stay the monitor's margin inside it (dotted).
    ctx.beginPath(); ctx.arc(c[0], c[1], config.draw_radius_m * mapping.pxPerM, 0, 2 * Math.PI);
    ctx.setLineDash([2, 4]); ctx.strokeStyle = "#1b4fd1"; ctx.lineWidth = 1; ctx.stroke(); ctx.setLineDash([]);
  }
  // The region already cut (Fig. 7.34): with a workpiece, the material really removed, each
  // cell shaded by the depth reached (a cell comes again as it deepens, drawn over).
  if (cut.length && config.cut_kind === "removed") {
    const side = Math.max(1, config.cut_cell_m * mapping.pxPerM);
    let deepest = 0;
    for (const p of cut) deepest = Math.max(deepest, p[2]);
    for (const p of cut) {
      const q = toPx(p[0], p[1]), f = deepest > 0 ? p[2] / deepest : 0;
      ctx.fillStyle = `rgb(${Math.round(225 - 135 * f)}, ${Math.round(200 - 140 * f)}, ${Math.round(160 - 120 * f)})`;
      ctx.fillRect(q[0] - side / 2, q[1] - side / 2, side, side);
    }
    ctx.fillStyle = "#333"; ctx.font = "12px sans-serif";
    ctx.fillText(`cut: depth reached ${(deepest * 1e3).toFixed(2)} mm`, 8, view.height - 8);
  } else if (cut.length) {
    // Without one: the cutter's path with the spindle on.
    ctx.strokeStyle = "rgba(90, 60, 40, 0.45)"; ctx.lineWidth = Math.max(2, 2e-3 * mapping.pxPerM);
    ctx.lineCap = "round"; ctx.lineJoin = "round";
    polygon(cut, false); ctx.stroke();
  }
  if (draw.active && draw.points.length) {
    polygon(draw.points, draw.points.length >= 3); ctx.strokeStyle = "#1b4fd1"; ctx.lineWidth = 1.5; ctx.setLineDash([4, 3]); ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = "#1b4fd1";
    draw.points.forEach((p) => { const q = toPx(p[0], p[1]); ctx.fillRect(q[0] - 3, q[1] - 3, 6, 6); });
  }
  if (!frame) return;
  const x = toPx(frame.x_m[0], frame.x_m[1]);
  // The hand: its anchor X_E2 and the spring to the cutter.
  if (frame.hand.on_handle && frame.hand.anchor_m) {
    const a = toPx(frame.hand.anchor_m[0], frame.hand.anchor_m[1]);
    ctx.beginPath(); ctx.moveTo(x[0], x[1]); ctx.lineTo(a[0], a[1]); ctx.strokeStyle = "#1b4fd1"; ctx.lineWidth = 1; ctx.stroke();
    ctx.beginPath(); ctx.arc(a[0], a[1], 7, 0, 2 * Math.PI); ctx.stroke();
  }
  // The hand force as an arrow, 1 mm per newton on the view.
  const f = frame.force_n;
  const fx = x[0] + f[0] * 1e-3 * mapping.pxPerM, fy = x[1] - f[1] * 1e-3 * mapping.pxPerM;
  ctx.beginPath(); ctx.moveTo(x[0], x[1]); ctx.lineTo(fx, fy); ctx.strokeStyle = "#b0127a"; ctx.lineWidth = 2.5; ctx.stroke();
  ctx.beginPath(); ctx.arc(x[0], x[1], 6, 0, 2 * Math.PI); ctx.fillStyle = frame.safe ? "#a3261a" : "#111"; ctx.fill();
  view.dataset.cutterPx = `${x[0].toFixed(1)},${x[1].toFixed(1)}`;
  ctx.fillStyle = "#1d2327"; ctx.font = "13px system-ui, sans-serif";
  ctx.fillText(`slice at z = ${(frame.x_m[2] * 1e3).toFixed(2)} mm · zone I green, II yellow, III red · dashed: position monitor`, 8, 18);
  ctx.fillText("10 mm", 8, view.height - 12);
  ctx.fillRect(8, view.height - 8, 10e-3 * mapping.pxPerM, 3);
  panels(frame);
  renderDepth(frame);
}

function fmt(v, d) { return v === null || v === undefined ? "–" : Number(v).toFixed(d); }

function panels(f) {
  $("clock").textContent = `t = ${f.t.toFixed(2)} s`;
  const z = $("zone");
  z.textContent = ZONE_NAMES[f.zone] || "?";
  z.dataset.zone = f.zone;
  z.className = `zone z${f.zone}`;
  $("distance").textContent = f.distance_m >= 0 ? `${(f.distance_m * 1e3).toFixed(2)} mm inside the boundary` : `${(-f.distance_m * 1e3).toFixed(2)} mm beyond the boundary`;
  const pos = $("pos");
  pos.dataset.xMm = (f.x_m[0] * 1e3).toFixed(3);
  pos.dataset.yMm = (f.x_m[1] * 1e3).toFixed(3);
  pos.textContent = `x = ${(f.x_m[0] * 1e3).toFixed(2)}, y = ${(f.x_m[1] * 1e3).toFixed(2)} mm`;
  // The spindle's own state, and whether anyone holds it: "on" alone read as cutting with no hand.
  $("cutter").textContent = !f.cutter_on ? "spindle off" : f.hand.on_handle ? "spindle on" : "spindle on, no hand on the handle";
  const fn = Math.hypot(f.force_n[0], f.force_n[1], f.force_n[2]);
  $("force").textContent = `${fn.toFixed(2)} N`;
  $("force-xyz").textContent = `(${f.force_n.map((v) => v.toFixed(1)).join(", ")}) N`;
  $("hand").textContent = f.hand.on_handle ? "mouse hand on the handle" : "hand off the handle";
  const s = $("safe");
  s.textContent = f.safe ? `SAFE: ${f.safe_cause}` : "armed";
  s.className = "big" + (f.safe ? " safe-on" : "");
  const t = f.timing_us;
  $("t-host").textContent = `${fmt(t.host_compute, 0)} µs`;
  $("t-host99").textContent = `${fmt(t.host_compute_p99, 0)} µs`;
  $("t-period").textContent = `${fmt(t.tick_period, 1)} µs`;
  $("t-late").textContent = `${fmt(t.tick_lateness, 1)} µs`;
  $("t-tick").textContent = `${fmt(t.tick_compute, 1)} µs`;
  // Against the report's threshold (at most 0.1 % of the ticks), so a climbing count has a scale.
  const ticks = config.ts2_s ? Math.max(1, Math.round(f.t / config.ts2_s)) : 0;
  const share = ticks ? (100 * t.overruns) / ticks : null;
  $("t-over").textContent = share === null ? `${t.overruns}` : `${t.overruns} (${share.toFixed(3)} % of ticks; ≤ 0.1 % is within)`;
  $("t-fps").textContent = `${fps.toFixed(0)} /s`;
}

function renderDepth(f) {
  const w = depthCanvas.width, h = depthCanvas.height, pad = 10;
  const [lo, hi] = config.z_range_m;
  const span = hi - lo;
  const margin = 0.15 * span;
  const zToPx = (z) => pad + (h - 2 * pad) * (1 - (z - (lo - margin)) / (span + 2 * margin));
  dctx.clearRect(0, 0, w, h);
  dctx.fillStyle = css("--zone3"); dctx.fillRect(20, pad, 30, h - 2 * pad);
  dctx.fillStyle = css("--zone2"); dctx.fillRect(20, zToPx(hi), 30, zToPx(lo) - zToPx(hi));
  const d2 = config.zone2_width_m;
  dctx.fillStyle = css("--zone1"); dctx.fillRect(20, zToPx(hi - d2), 30, zToPx(lo + d2) - zToPx(hi - d2));
  const zc = Math.min(Math.max(f.x_m[2], lo - margin), hi + margin);
  dctx.fillStyle = "#111"; dctx.fillRect(14, zToPx(zc) - 1.5, 42, 3);
  $("z").textContent = `z = ${(f.x_m[2] * 1e3).toFixed(2)} mm (${((f.x_m[2] - lo) * 1e3).toFixed(1)} above the floor)`;
}

(async function start() {
  if (!token) {  // every request carries the run's token: without it there is nothing to show
    message("no token in the URL: open the URL knee-ctl run --live printed (it ends in ?token=...)", "error");
    return;
  }
  try {
    config = await getJson("/api/config");
    fitView();
    await loadConstraint();
    await loadCut();
  } catch (e) {
    message(`could not load the run: ${e}`, "error");
    return;
  }
  connect();
  requestAnimationFrame(render);
})();
