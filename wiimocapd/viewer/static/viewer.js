// wiimocapd viewer: the pose stream (server-sent events from `wiimocapd view`) drawn on a canvas.
// Forward kinematics by skeleton.mjs (docs/wire-format.md), the page by hand: no libraries.
import { StreamSkeleton } from "./skeleton.mjs";

const NEVER_FRESH = 2 ** 30;           // sensors.ticks_since_fresh of a sensor never seen
const STALE_TICKS = 2;                 // as the daemon's "stale" flag
const PLOT_SAMPLES = 300;              // 5 s at 60 Hz
const SENSOR_BONES = { forearm: "LowerArm", upperarm: "UpperArm", shin: "LowerLeg", thigh: "UpperLeg" };

const state = {
  skeleton: null, body: null, pose: null, sensors: null, status: null, bridge: null,
  poses: 0, frames: 0, gaps: 0, lost: 0, lastSeq: null, rate: 0,
  rateCount: 0, rateT0: performance.now(), dirty: true, connected: false,
  history: [], screen: [],
};
window.wiimocapdViewer = state;        // read by the browser test

// --------------------------------------------------------------------------------- camera
const canvas = document.getElementById("scene");
const ctx = canvas.getContext("2d");
const HOME = { yaw: -0.6, pitch: 0.3, dist: 3.6, target: [0, 0.85, 0] };
const cam = { ...HOME };
function project(p) {
  // orbit: the camera looks at target from yaw (around +Y) and pitch; the body faces +Z
  const x = p[0] - cam.target[0], y = p[1] - cam.target[1], z = p[2] - cam.target[2];
  const cy = Math.cos(cam.yaw), sy = Math.sin(cam.yaw), cp = Math.cos(cam.pitch), sp = Math.sin(cam.pitch);
  const x1 = cy * x - sy * z, z1 = sy * x + cy * z;          // yaw
  const y2 = cp * y - sp * z1, z2 = sp * y + cp * z1;        // pitch
  const depth = cam.dist - z2;             // the camera sits on the view's +Z axis, looking at -Z
  if (depth < 0.05) return null;
  const f = canvas.height * 1.2 / depth;
  // a body facing the camera (+Z at yaw 0) shows its left (+X) on the right of the screen
  return [canvas.width / 2 + x1 * f, canvas.height / 2 - y2 * f, depth];
}
function line(a, b, color, width, dash) {
  const pa = project(a), pb = project(b);
  if (!pa || !pb) return;
  ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash || []);
  ctx.beginPath(); ctx.moveTo(pa[0], pa[1]); ctx.lineTo(pb[0], pb[1]); ctx.stroke();
}

let drag = null;
canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
canvas.addEventListener("pointerup", () => { drag = null; });
canvas.addEventListener("pointermove", (e) => {
  if (!drag) return;
  cam.yaw += (e.clientX - drag[0]) * 0.01;
  cam.pitch = Math.max(-1.4, Math.min(1.4, cam.pitch + (e.clientY - drag[1]) * 0.01));
  drag = [e.clientX, e.clientY]; state.dirty = true;
});
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  cam.dist = Math.max(0.8, Math.min(15, cam.dist * Math.exp(e.deltaY * 0.001))); state.dirty = true;
}, { passive: false });
document.getElementById("reset").addEventListener("click", () => { Object.assign(cam, HOME, { target: HOME.target.slice() }); state.dirty = true; });

// ---------------------------------------------------------------------------------- scene
function sideColor(name) {
  if (/(_L|^Left)/.test(name)) return "#5aa9ff";
  if (/(_R|^Right)/.test(name)) return "#ff6b6b";
  return "#d8d8d8";
}
function missingBones() {
  const out = new Set();
  const s = state.sensors, p = state.pose;
  if (!s) return out;
  s.names.forEach((name, i) => {
    const gone = (p && p.missing && p.missing.includes(name)) || s.ticks_since_fresh[i] >= NEVER_FRESH;
    const m = /^([a-z]+)_([lr])$/.exec(name);
    if (gone && m && SENSOR_BONES[m[1]]) out.add(`${SENSOR_BONES[m[1]]}_${m[2].toUpperCase()}`);
  });
  return out;
}
function drawScene() {
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  for (let k = -8; k <= 8; k++) {                             // floor grid, 0.25 m, 4 m square
    const c = k === 0 ? "#3a4150" : "#23272e";
    line([k * 0.25, 0, -2], [k * 0.25, 0, 2], c, 1);
    line([-2, 0, k * 0.25], [2, 0, k * 0.25], c, 1);
  }
  line([0, 0, 0], [0, 0, 0.4], "#69f", 2);                    // +Z: where the body faces
  const sk = state.body, pose = state.pose;
  if (!sk || !pose || pose.quat.length !== sk.joints.length) {
    ctx.fillStyle = "#889"; ctx.font = "16px system-ui";
    ctx.fillText(sk ? "waiting for poses…" : "waiting for the skeleton…", 20, 30);
    state.screen = [];
    return;
  }
  const { positions: pos, ends } = sk.grounded(pose.quat);
  const gone = missingBones();
  for (let i = 1; i < pos.length; i++) {
    const p = sk.parents[i], name = sk.joints[p];
    line(pos[p], pos[i], gone.has(name) ? "#f90" : sideColor(sk.joints[i]), 5, gone.has(name) ? [6, 5] : null);
  }
  ends.forEach((e, i) => {
    if (!e) return;
    const name = sk.joints[i];
    line(pos[i], e, gone.has(name) ? "#f90" : sideColor(name), 4, gone.has(name) ? [6, 5] : null);
    if ((sk.humanoid && sk.humanoid[i] === "Neck") || name === "Neck" || name === "Head") {
      const c = project(pos[i].map((v, k) => v + (e[k] - v) * 0.6));
      if (c) { ctx.setLineDash([]); ctx.strokeStyle = "#d8d8d8"; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.arc(c[0], c[1], Math.max(4, 0.09 * canvas.height * 1.2 / c[2]), 0, 2 * Math.PI); ctx.stroke(); }
    }
  });
  state.screen = [];
  for (const p of pos) {
    const s = project(p);
    if (!s) continue;
    state.screen.push([Math.round(s[0]), Math.round(s[1])]);
    ctx.fillStyle = "#fff"; ctx.beginPath(); ctx.arc(s[0], s[1], 3, 0, 2 * Math.PI); ctx.fill();
  }
  state.frames++;
}

// ---------------------------------------------------------------------------------- panels
const plots = document.getElementById("plots");
const plotCanvases = new Map();
function plotFor(name) {
  if (!plotCanvases.has(name)) {
    const c = document.createElement("canvas");
    c.width = 300; c.height = 46; c.title = name;
    plots.appendChild(c); plotCanvases.set(name, c);
  }
  return plotCanvases.get(name);
}
function drawPlots() {
  const s = state.sensors;
  if (!s) return;
  s.names.forEach((name, i) => {
    const c = plotFor(name), g = c.getContext("2d"), h = c.height, w = c.width;
    g.clearRect(0, 0, w, h);
    g.strokeStyle = "#2a2d33"; g.lineWidth = 1;
    for (const v of [-1, 0, 1]) { const y = h / 2 - v * h / 6; g.beginPath(); g.moveTo(0, y); g.lineTo(w, y); g.stroke(); }
    ["#f66", "#6d6", "#69f"].forEach((color, k) => {
      g.strokeStyle = color; g.beginPath();
      state.history.forEach((row, t) => {
        const v = row[i] ? row[i][k] : 0, x = (t + PLOT_SAMPLES - state.history.length) * w / PLOT_SAMPLES;
        const y = h / 2 - Math.max(-3, Math.min(3, v)) * h / 6;
        if (t === 0) g.moveTo(x, y); else g.lineTo(x, y);
      });
      g.stroke();
    });
    g.fillStyle = "#aab"; g.font = "11px system-ui"; g.fillText(name, 4, 12);
  });
}
function drawSensors() {
  const s = state.sensors, ul = document.getElementById("sensors");
  if (!s) return;
  const items = s.names.map((name, i) => {
    const held = s.ticks_since_fresh[i];
    const missing = (state.pose && state.pose.missing && state.pose.missing.includes(name)) || held >= NEVER_FRESH;
    const cls = missing ? "missing" : held >= STALE_TICKS ? "stale" : "fresh";
    const what = missing ? "missing" : held >= STALE_TICKS ? `stale ${held} ticks` : "fresh";
    return [cls, `${name}: ${what}`];
  });
  if (ul.children.length !== items.length) {
    ul.textContent = "";
    items.forEach(() => ul.appendChild(document.createElement("li")));
  }
  items.forEach(([cls, text], i) => { ul.children[i].className = cls; ul.children[i].textContent = text; });
}
function text(id, value) { document.getElementById(id).textContent = value; }
function drawHud() {
  const conn = document.getElementById("conn");
  conn.textContent = state.connected ? (state.pose ? "live" : "connected, no poses yet") : "disconnected";
  conn.className = state.connected && state.pose ? "ok" : "bad";
  text("rate", state.rate.toFixed(1));
  text("seq", state.lastSeq === null ? "–" : String(state.lastSeq));
  text("gaps", String(state.gaps)); text("lost", String(state.lost));
  text("flags", state.pose && state.pose.flags.length ? state.pose.flags.join(", ") : "none");
  if (state.bridge) text("bridge", `bridge ${state.bridge.endpoint}: ${state.bridge.received} messages, ${state.bridge.dropped} dropped by this page's queue`);
  document.body.dataset.frames = String(state.frames);
  document.body.dataset.poses = String(state.poses);
}

function tick() {
  const now = performance.now();
  if (now - state.rateT0 >= 1000) {
    state.rate = state.rateCount * 1000 / (now - state.rateT0);
    state.rateCount = 0; state.rateT0 = now;
  }
  if (state.dirty) {
    state.dirty = false;
    drawScene(); drawPlots(); drawSensors();
  }
  drawHud();
  requestAnimationFrame(tick);
}

// ---------------------------------------------------------------------------------- stream
function on(source, event, handler) {
  source.addEventListener(event, (e) => { handler(JSON.parse(e.data)); state.dirty = true; });
}
function connect() {
  const source = new EventSource("events");
  source.onopen = () => { state.connected = true; };
  source.onerror = () => { state.connected = false; };   // EventSource reconnects by itself
  on(source, "skeleton", (m) => {
    if (!state.skeleton || state.skeleton.joints_version !== m.joints_version) {
      state.body = StreamSkeleton.fromMessage(m);
    }
    state.skeleton = m;
  });
  on(source, "status", (m) => { state.status = m; });
  on(source, "bridge", (m) => { state.bridge = m; });
  on(source, "pose", (m) => {
    if (state.lastSeq !== null && m.seq !== state.lastSeq + 1) {
      state.gaps++; state.lost += Math.max(0, m.seq - state.lastSeq - 1);
    }
    state.lastSeq = m.seq; state.poses++; state.rateCount++;
    if (!state.skeleton || m.joints_version !== state.skeleton.joints_version) return;
    state.pose = m;
  });
  on(source, "sensors", (m) => {
    state.sensors = m;
    state.history.push(m.accel_g);
    if (state.history.length > PLOT_SAMPLES) state.history.shift();
  });
}
connect();
requestAnimationFrame(tick);
