/* CTMap web map. Plain JavaScript over the CTMap REST API (same origin); no external assets.
 *
 * World coordinates are metres in the twin's local frame (x east, y north, origin south-west);
 * the canvas shows them north up. Signal values are dBm.
 */
"use strict";

// ------------------------------------------------------------------ constants
const OBJ = {
  "shortest":       { label: "Shortest",         color: "#ff5c7a", chart: "#e11d48" },
  "inverse-signal": { label: "Strongest signal", color: "#22d3ee", chart: "#0891b2" },
  "widest":         { label: "Widest (max-min)", color: "#fb923c", chart: "#ea580c" },
  "coverage":       { label: "Coverage",         color: "#c084fc", chart: "#9333ea" },
  "balanced":       { label: "Balanced",         color: "#f8fafc", chart: "#475569" },
  "paper":          { label: "Paper Alg. 1",     color: "#a3e635", chart: "#65a30d" },
};
const COMPARE_DEFAULT = ["shortest", "inverse-signal"];
// [key, label, unit, decimals, better ("min" | "max" | null), scale]
const METRICS = [
  ["length_m", "Length", "m", 1, "min", 1],
  ["mean_rss_dbm", "Mean RSS", "dBm", 1, "max", 1],
  ["min_rss_dbm", "Min RSS", "dBm", 1, "max", 1],
  ["p10_rss_dbm", "P10 RSS", "dBm", 1, "max", 1],
  ["std_rss_dbm", "RSS std", "dB", 1, null, 1],
  ["cum_power_ratio", "Power / shortest", "×", 2, "max", 1],
  ["outage_m", "Below T", "m", 1, "min", 1],
  ["outage_share", "Below T", "%", 1, "min", 100],
  ["handovers", "Handovers", "", 0, "min", 1],
  ["mean_sinr_db", "Mean SINR", "dB", 1, "max", 1],
];

// ------------------------------------------------------------------ state
const S = {
  info: null, layers: null, buildings: null, landmarks: [], img: null, layer: "",
  view: { k: 1, ox: 0, oy: 0 }, fitted: false,
  start: null, end: null, mode: "single",
  routes: [],            // [{objective, feature, visible}]
  placing: false,
  profileHover: null, hoverWorld: null, busy: false, liveOk: true,
};
window.ctmap = S; // for tests and the curious

const $ = (id) => document.getElementById(id);
const mapCanvas = $("map"), mapWrap = $("map-wrap"), ctx = mapCanvas.getContext("2d");

// ------------------------------------------------------------------ API
async function api(path, opts = {}) {
  const init = { ...opts, headers: { "Content-Type": "application/json", ...(opts.headers || {}) } };
  if (init.body && typeof init.body !== "string") init.body = JSON.stringify(init.body);
  let r;
  try { r = await fetch(path, init); } catch (e) { throw Object.assign(new Error("server unreachable"), { code: "Network" }); }
  const ct = r.headers.get("content-type") || "";
  const data = ct.includes("json") ? await r.json() : null;
  if (!r.ok) {
    const e = new Error((data && data.message) || r.statusText);
    e.code = (data && data.code) || String(r.status); e.status = r.status;
    throw e;
  }
  return data;
}

function b64bytes(s) {
  const bin = atob(s), u = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) u[i] = bin.charCodeAt(i);
  return u;
}

async function loadLayers() {
  const L = await api("/api/twin/layers");
  L.rss = new Int16Array(b64bytes(L.rss_cdbm).buffer);   // hundredths of dBm, little-endian
  L.serving = new Int8Array(b64bytes(L.serving).buffer);
  L.walk = b64bytes(L.walkable);
  S.layers = L;
  drawColorbar();
}

function loadHeatmap() {
  return new Promise((resolve) => {
    const img = new Image();
    const q = new URLSearchParams({ v: String(S.info.version) });
    if (S.layer) q.set("bs", S.layer);
    img.onload = () => { S.img = img; draw(); resolve(); };
    img.onerror = () => { toast("could not load the heat map"); resolve(); };
    img.src = "/api/twin/heatmap.png?" + q.toString();
  });
}

async function loadTwin() {
  S.info = await api("/api/twin");
  renderFacts();
  await Promise.all([loadLayers(), loadHeatmap()]);
  renderBsTable();
}

// ------------------------------------------------------------------ view transform
function worldSize() { const L = S.layers; return [L.width_m, L.height_m]; }
function w2s(x, y) { return [S.view.ox + x * S.view.k, S.view.oy - y * S.view.k]; }
function s2w(px, py) { return [(px - S.view.ox) / S.view.k, (S.view.oy - py) / S.view.k]; }

function fit() {
  const W = mapWrap.clientWidth, H = mapWrap.clientHeight, [ww, wh] = worldSize();
  const k = Math.min(W / ww, H / wh) * 0.97;
  S.view = { k, ox: (W - ww * k) / 2, oy: H - (H - wh * k) / 2 };
  S.fitted = true;
  draw();
}

function resizeCanvas() {
  const dpr = window.devicePixelRatio || 1;
  mapCanvas.width = Math.max(1, Math.round(mapWrap.clientWidth * dpr));
  mapCanvas.height = Math.max(1, Math.round(mapWrap.clientHeight * dpr));
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  if (S.layers && !S.fitted) fit(); else draw();
}

// ------------------------------------------------------------------ sampling the grid
function cellAt(x, y) {
  const L = S.layers; if (!L) return null;
  const ix = Math.floor(x / L.cell_size_m), iy = Math.floor(y / L.cell_size_m);
  if (ix < 0 || iy < 0 || ix >= L.nx || iy >= L.ny) return null;
  return { ix, iy, i: iy * L.nx + ix };
}
function rssAt(x, y) { const c = cellAt(x, y); return c ? S.layers.rss[c.i] / 100 : null; }

// ------------------------------------------------------------------ drawing the map
function draw() {
  const W = mapWrap.clientWidth, H = mapWrap.clientHeight;
  ctx.clearRect(0, 0, W, H);
  ctx.fillStyle = "#1b2130"; ctx.fillRect(0, 0, W, H);
  if (!S.layers) return;
  const [ww, wh] = worldSize();
  const [x0, y0] = w2s(0, wh);
  if (S.img) {
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(S.img, x0, y0, ww * S.view.k, wh * S.view.k);
  }
  ctx.strokeStyle = "rgba(255,255,255,.25)"; ctx.lineWidth = 1;
  ctx.strokeRect(x0, y0, ww * S.view.k, wh * S.view.k);
  ctx.save(); ctx.beginPath(); ctx.rect(x0, y0, ww * S.view.k, wh * S.view.k); ctx.clip();
  drawBuildings();
  ctx.restore();
  drawObstacles();
  for (const r of S.routes) if (r.visible) drawRoute(r);
  drawProfileMarker();
  if (S.start) drawPin(S.start, "#22c55e", "A");
  if (S.end) drawPin(S.end, "#ef4444", "B");
  if ($("show-landmarks").checked) drawLandmarks();
  drawBaseStations();
  if (S.placing && S.hoverWorld) drawObstacleShape(obstacleBox(S.hoverWorld), true);
  drawScaleBar();
}

function pathOf(geom) {
  if (!geom) return [];
  if (geom.type === "Polygon") return [geom.coordinates];
  if (geom.type === "MultiPolygon") return geom.coordinates;
  return [];
}

function drawBuildings() {
  const fc = S.buildings; if (!fc || !fc.features) return;
  ctx.strokeStyle = "rgba(55,60,78,.85)"; ctx.lineWidth = 1;
  ctx.beginPath();
  for (const f of fc.features) if (!(f.properties && f.properties.kind === "obstacle")) for (const poly of pathOf(f.geometry)) for (const ring of poly) {
    ring.forEach((p, j) => { const [sx, sy] = w2s(p[0], p[1]); j ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); });
    ctx.closePath();
  }
  ctx.stroke();
}

function drawRoute(r) {
  const pts = r.feature.geometry.coordinates; if (!pts.length) return;
  const col = (OBJ[r.objective] || {}).color || "#fff";
  const trace = () => { ctx.beginPath(); pts.forEach((p, j) => { const [sx, sy] = w2s(p[0], p[1]); j ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); }); };
  ctx.lineJoin = "round"; ctx.lineCap = "round";
  trace(); ctx.strokeStyle = "rgba(10,12,20,.7)"; ctx.lineWidth = 6.5; ctx.stroke();
  trace(); ctx.strokeStyle = col; ctx.lineWidth = 3.2; ctx.stroke();
}

function drawPin(p, color, letter) {
  const [sx, sy] = w2s(p[0], p[1]);
  ctx.beginPath(); ctx.arc(sx, sy, 8, 0, 2 * Math.PI);
  ctx.fillStyle = color; ctx.fill(); ctx.lineWidth = 2.5; ctx.strokeStyle = "#fff"; ctx.stroke();
  ctx.fillStyle = "#fff"; ctx.font = "bold 10px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
  ctx.fillText(letter, sx, sy + 0.5);
}

function drawBaseStations() {
  if (!S.info) return;
  ctx.font = "600 11px system-ui, sans-serif"; ctx.textAlign = "left"; ctx.textBaseline = "middle";
  for (const bs of S.info.base_stations) {
    const [sx, sy] = w2s(bs.position_m[0], bs.position_m[1]);
    const on = bs.enabled, sel = S.layer === bs.name;
    ctx.save(); ctx.translate(sx, sy); ctx.rotate(Math.PI / 4);
    ctx.fillStyle = on ? "#f97316" : "#64748b"; ctx.strokeStyle = sel ? "#fde047" : "#fff"; ctx.lineWidth = sel ? 3 : 2;
    ctx.fillRect(-6, -6, 12, 12); ctx.strokeRect(-6, -6, 12, 12); ctx.restore();
    const label = `${bs.name} ${on ? bs.power_dbm.toFixed(0) + " dBm" : "off"}`;
    halo(label, sx + 11, sy);
  }
}

function halo(text, x, y) {
  ctx.lineWidth = 3; ctx.strokeStyle = "rgba(15,20,32,.85)"; ctx.strokeText(text, x, y);
  ctx.fillStyle = "#fff"; ctx.fillText(text, x, y);
}

function drawLandmarks() {
  if (!S.landmarks.length) return;
  ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "left"; ctx.textBaseline = "middle";
  const placed = []; // label boxes already drawn: a label that would overlap one is left out
  const names = S.landmarks.length <= 40 || S.view.k >= 1.8; // many places: names once zoomed in
  for (const lm of S.landmarks) {
    const [sx, sy] = w2s(lm.position_m[0], lm.position_m[1]);
    ctx.beginPath(); ctx.arc(sx, sy, 2.5, 0, 2 * Math.PI); ctx.fillStyle = "#1e293b"; ctx.fill();
    if (!names) continue;
    const box = [sx + 5, sy - 7, sx + 5 + ctx.measureText(lm.name).width, sy + 7];
    if (placed.some((b) => box[0] < b[2] && b[0] < box[2] && box[1] < b[3] && b[1] < box[3])) continue;
    placed.push(box); ctx.fillStyle = "#1e293b"; ctx.fillText(lm.name, sx + 5, sy);
  }
}

function obstacleBox(center) {
  const w = +$("ob-w").value || 12, d = +$("ob-d").value || 4, h = +$("ob-h").value || 4;
  return { center_m: [round1(center[0]), round1(center[1])], size_m: [w, d, h], yaw_deg: 0 };
}

function drawObstacleShape(box, preview) {
  const [cx, cy] = box.center_m, [w, d] = box.size_m;
  const [sx, sy] = w2s(cx - w / 2, cy + d / 2);
  ctx.save();
  ctx.setLineDash(preview ? [4, 3] : []);
  ctx.fillStyle = "rgba(249,115,22,.25)";
  ctx.strokeStyle = "#f97316"; ctx.lineWidth = 2;
  ctx.fillRect(sx, sy, w * S.view.k, d * S.view.k); ctx.strokeRect(sx, sy, w * S.view.k, d * S.view.k);
  ctx.restore();
}
function drawObstacles() {
  ctx.save(); ctx.fillStyle = "rgba(249,115,22,.45)"; ctx.strokeStyle = "#f97316"; ctx.lineWidth = 2;
  for (const f of obstacleFeatures()) for (const poly of pathOf(f.geometry)) {
    ctx.beginPath();
    for (const ring of poly) ring.forEach((p, j) => { const [sx, sy] = w2s(p[0], p[1]); j ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); });
    ctx.closePath(); ctx.fill(); ctx.stroke();
  }
  ctx.restore();
}

function drawScaleBar() {
  const W = mapWrap.clientWidth, H = mapWrap.clientHeight;
  const target = 110 / S.view.k, pow = Math.pow(10, Math.floor(Math.log10(target)));
  const m = [1, 2, 5, 10].map((f) => f * pow).filter((v) => v <= target).pop() || pow;
  const px = m * S.view.k, x = W - px - 16, y = H - 16;
  ctx.fillStyle = "rgba(15,20,32,.65)"; ctx.fillRect(x - 8, y - 20, px + 16, 28);
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 2; ctx.beginPath();
  ctx.moveTo(x, y - 4); ctx.lineTo(x, y); ctx.lineTo(x + px, y); ctx.lineTo(x + px, y - 4); ctx.stroke();
  ctx.fillStyle = "#fff"; ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  ctx.fillText(`${m} m`, x + px / 2, y - 5);
}

function drawProfileMarker() {
  if (S.profileHover == null) return;
  for (const r of S.routes) {
    if (!r.visible) continue;
    const i = indexAtDistance(r.feature.properties.distance_m, S.profileHover);
    if (i == null) continue;
    const p = r.feature.geometry.coordinates[i], [sx, sy] = w2s(p[0], p[1]);
    ctx.beginPath(); ctx.arc(sx, sy, 6, 0, 2 * Math.PI);
    ctx.lineWidth = 3; ctx.strokeStyle = (OBJ[r.objective] || {}).color || "#fff"; ctx.stroke();
  }
}

// ------------------------------------------------------------------ colour bar
function drawColorbar() {
  const cv = $("colorbar"), c = cv.getContext("2d"), L = S.layers;
  const W = cv.width, x0 = 8, x1 = W - 8, y0 = 4, h = 14;
  c.clearRect(0, 0, W, cv.height);
  const g = c.createLinearGradient(x0, 0, x1, 0);
  L.colormap.forEach((col, i) => g.addColorStop(i / (L.colormap.length - 1), col));
  c.fillStyle = g; c.fillRect(x0, y0, x1 - x0, h);
  c.strokeStyle = "rgba(0,0,0,.25)"; c.strokeRect(x0 + .5, y0 + .5, x1 - x0 - 1, h - 1);
  const { vmin_dbm: lo, vmax_dbm: hi } = L.scale;
  const step = (hi - lo) > 60 ? 20 : 10;
  c.fillStyle = "#475569"; c.font = "11px system-ui, sans-serif"; c.textAlign = "center"; c.textBaseline = "top";
  for (let v = Math.ceil(lo / step) * step; v <= hi; v += step) {
    const x = x0 + (v - lo) / (hi - lo) * (x1 - x0);
    c.fillRect(x, y0 + h, 1, 4); c.fillText(String(v), x, y0 + h + 5);
  }
  c.textAlign = "right"; c.fillText("RSS (dBm)", x1, y0 + h + 17);
}

// ------------------------------------------------------------------ tooltip (hover RSS)
function showTooltip(px, py, w) {
  const tip = $("tooltip"), c = cellAt(w[0], w[1]);
  if (!c) { tip.hidden = true; return; }
  const L = S.layers, rss = L.rss[c.i] / 100, walk = L.walk[c.i] === 1, srv = L.serving[c.i];
  const floor = L.scale.floor_dbm;
  const sig = rss <= floor + 1e-6 ? "no signal" : `<b>${rss.toFixed(1)} dBm</b>${srv >= 0 ? " · " + L.base_stations[srv] : ""}`;
  tip.innerHTML = `${w[0].toFixed(1)}, ${w[1].toFixed(1)} m<br>${sig}${walk ? "" : "<br><i>building / obstacle</i>"}` +
    (S.layer ? `<br><span id="tip-bs">${esc(S.layer)}: …</span>` : "");
  tip.hidden = false;
  if (S.layer) fetchLayerRss(w);
  const W = mapWrap.clientWidth;
  tip.style.left = (px + 14 + tip.offsetWidth > W ? px - tip.offsetWidth - 10 : px + 14) + "px";
  tip.style.top = Math.max(4, py - 10) + "px";
}

/** With one BS's layer shown, its RSS at the cursor comes from /api/twin/rss (debounced). */
let layerTimer = null, layerSeq = 0;
function fetchLayerRss(w) {
  clearTimeout(layerTimer);
  const seq = ++layerSeq, bs = S.layer;
  layerTimer = setTimeout(async () => {
    try {
      const r = await api(`/api/twin/rss?x=${w[0].toFixed(2)}&y=${w[1].toFixed(2)}`);
      const el = $("tip-bs"); if (seq !== layerSeq || !el) return;
      const v = r.per_bs_dbm[bs];
      el.innerHTML = `${esc(bs)}: ${v <= S.layers.scale.floor_dbm + 1e-6 ? "no signal" : `<b>${v.toFixed(1)} dBm</b>`}`;
    } catch (e) { /* off the map: the tooltip says so already */ }
  }, 60);
}

// ------------------------------------------------------------------ interactions on the map
let drag = null;
mapCanvas.addEventListener("mousedown", (e) => { drag = { x: e.offsetX, y: e.offsetY, ox: S.view.ox, oy: S.view.oy, moved: false }; });
window.addEventListener("mouseup", (e) => {
  if (!drag) return;
  const wasDrag = drag.moved; drag = null; mapWrap.classList.remove("dragging");
  if (!wasDrag && e.target === mapCanvas && S.layers) onMapClick(s2w(e.offsetX, e.offsetY));
});
mapCanvas.addEventListener("mousemove", (e) => {
  if (!S.layers) return;
  if (drag) {
    const dx = e.offsetX - drag.x, dy = e.offsetY - drag.y;
    if (!drag.moved && Math.hypot(dx, dy) > 4) { drag.moved = true; mapWrap.classList.add("dragging"); }
    if (drag.moved) { S.view.ox = drag.ox + dx; S.view.oy = drag.oy + dy; draw(); }
  }
  const w = s2w(e.offsetX, e.offsetY);
  S.hoverWorld = w;
  showTooltip(e.offsetX, e.offsetY, w);
  if (S.placing) draw();
});
mapCanvas.addEventListener("mouseleave", () => { $("tooltip").hidden = true; S.hoverWorld = null; if (S.placing) draw(); });
mapCanvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  const f = Math.exp(-e.deltaY * 0.0015), [wx, wy] = s2w(e.offsetX, e.offsetY);
  const k = Math.min(Math.max(S.view.k * f, 0.05), 80);
  S.view = { k, ox: e.offsetX - wx * k, oy: e.offsetY + wy * k };
  draw();
}, { passive: false });

function onMapClick(w) {
  if (S.placing) { dropObstacle(w); return; }
  if (!S.start || S.end) {
    S.start = w; S.end = null; S.routes = [];
    renderStats(); drawProfile();
    hint("Now click the end.");
  } else {
    S.end = w;
    syncInputs(); planRoute();
  }
  syncInputs(); draw();
}

function hint(text) { $("mode-hint").textContent = text; }
let toastTimer = null;
function toast(text, ok = false) {
  const t = $("toast"); t.textContent = text; t.className = "toast" + (ok ? " ok" : ""); t.hidden = false;
  clearTimeout(toastTimer); toastTimer = setTimeout(() => { t.hidden = true; }, ok ? 2500 : 6000);
}
function errText(e) { return e.code ? `${e.code}: ${e.message}` : String(e.message || e); }
const round1 = (v) => Math.round(v * 10) / 10;

function syncInputs() {
  $("start-input").value = S.start ? `${round1(S.start[0])}, ${round1(S.start[1])}` : "";
  $("end-input").value = S.end ? `${round1(S.end[0])}, ${round1(S.end[1])}` : "";
}
/** "x, y" in metres, or the name (or alias) of a landmark: its nearest walkable cell. */
function parsePoint(text) {
  const m = text.replace(/[()\[\]]/g, "").split(/[\s,;]+/).filter(Boolean).map(Number);
  if (m.length === 2 && m.every(Number.isFinite)) return m;
  const key = text.trim().toLowerCase();
  if (!key) return null;
  const lm = S.landmarks.find((l) => l.name.toLowerCase() === key || (l.aliases || []).some((a) => a.toLowerCase() === key));
  return lm ? [lm.cell_m[0], lm.cell_m[1]] : null;
}

// ------------------------------------------------------------------ planning
function routeOptions() {
  const thr = Number($("threshold-input").value);
  return { snap: $("snap-input").checked, threshold_dbm: Number.isFinite(thr) ? thr : -100 };
}

async function planRoute() {
  for (const [id, key] of [["start-input", "start"], ["end-input", "end"]]) {
    const text = $(id).value, p = parsePoint(text);
    if (p) S[key] = p;
    else if (text.trim()) { toast(`'${text}' is neither "x, y" in metres nor a known place`); return; }
  }
  if (!S.start || !S.end) { toast("set a start and an end first (click the map or type x, y)"); return; }
  const body = { start: S.start, end: S.end, ...routeOptions() };
  const prevVisible = Object.fromEntries(S.routes.map((r) => [r.objective, r.visible]));
  S.busy = true; hint("Planning…");
  try {
    if (S.mode === "single") {
      const obj = $("objective-select").value;
      const f = await api("/api/route", { method: "POST", body: { ...body, objective: obj } });
      S.routes = [{ objective: obj, feature: f, visible: true }];
    } else {
      const fc = await api("/api/compare", { method: "POST", body });
      S.routes = fc.features.map((f) => {
        const o = f.properties.objective;
        return { objective: o, feature: f, visible: o in prevVisible ? prevVisible[o] : COMPARE_DEFAULT.includes(o) };
      });
    }
    const r0 = S.routes.find((r) => r.visible) || S.routes[0];
    const st = r0.feature.properties.stats;
    hint(`${OBJ[r0.objective].label}: ${st.length_m.toFixed(0)} m, mean ${fmt(st.mean_rss_dbm, 1)} dBm. Click to start again.`);
  } catch (e) {
    S.routes = []; toast(errText(e)); hint("Click the map to set the start.");
  } finally { S.busy = false; }
  renderStats(); drawProfile(); draw();
}

function fmt(v, dec) { return v == null || !Number.isFinite(v) ? "–" : v.toFixed(dec); }

// ------------------------------------------------------------------ statistics table
function renderStats() {
  const table = $("stats-table"), empty = $("stats-empty"), chips = $("route-toggles");
  chips.innerHTML = "";
  if (!S.routes.length) { table.hidden = true; chips.hidden = true; empty.hidden = false; $("stats-sub").textContent = ""; return; }
  table.hidden = false; empty.hidden = true;
  $("stats-sub").textContent = `twin v${S.routes[0].feature.properties.twin_version}`;
  chips.hidden = S.routes.length < 2;
  if (S.routes.length > 1) {
    S.routes.forEach((r) => {
      const b = document.createElement("button");
      b.className = "chip" + (r.visible ? " on" : ""); b.dataset.objective = r.objective;
      b.innerHTML = `<i style="background:${OBJ[r.objective].chart}"></i>${OBJ[r.objective].label}`;
      b.title = r.visible ? "hide this route" : "show this route";
      b.addEventListener("click", () => { r.visible = !r.visible; renderStats(); drawProfile(); draw(); });
      chips.appendChild(b);
    });
  }
  const cols = S.routes.filter((r) => r.visible);
  let html = "<thead><tr><th></th>" + cols.map((r) =>
    `<th data-objective="${r.objective}"><i style="background:${OBJ[r.objective].chart}"></i>${OBJ[r.objective].label}</th>`).join("") + "</tr></thead><tbody>";
  for (const [key, label, unit, dec, better, scale] of METRICS) {
    const vals = cols.map((r) => { const v = r.feature.properties.stats[key]; return v == null ? null : v * scale; });
    if (!cols.length || vals.every((v) => v == null)) continue;
    const finite = vals.filter((v) => v != null && Number.isFinite(v));
    const best = better && cols.length > 1 && finite.length ? (better === "min" ? Math.min(...finite) : Math.max(...finite)) : null;
    html += `<tr data-metric="${key}"><td>${label}${unit ? ` <small>${unit}</small>` : ""}</td>` + vals.map((v) =>
      `<td class="${best != null && v === best ? "best" : ""}">${fmt(v, dec)}</td>`).join("") + "</tr>";
  }
  html += `<tr data-metric="cost"><td>Objective cost</td>` + cols.map((r) => `<td>${fmtCost(r.feature.properties.cost)}</td>`).join("") + "</tr>";
  table.innerHTML = html + "</tbody>";
}
function fmtCost(v) { return v == null ? "–" : Math.abs(v) >= 1e4 || (Math.abs(v) < 1e-2 && v !== 0) ? v.toExponential(2) : v.toFixed(2); }

// ------------------------------------------------------------------ RSS profile chart
const profile = $("profile"), pctx = profile.getContext("2d");
const PAD = { l: 40, r: 10, t: 10, b: 26 };

function profileGeometry() {
  const vis = S.routes.filter((r) => r.visible);
  const L = S.layers;
  const thr = routeOptions().threshold_dbm;
  let xmax = 1, lo = Math.min(L ? L.scale.vmin_dbm : -120, thr - 5), hi = L ? L.scale.vmax_dbm : -40;
  for (const r of vis) {
    const p = r.feature.properties;
    xmax = Math.max(xmax, p.distance_m[p.distance_m.length - 1] || 0);
    for (const v of p.rss_dbm) if (v != null && v > hi) hi = v;
  }
  lo = Math.floor(lo / 10) * 10; hi = Math.ceil(hi / 10) * 10;
  const W = profile.clientWidth, H = profile.clientHeight;
  const X = (d) => PAD.l + d / xmax * (W - PAD.l - PAD.r);
  const Y = (v) => PAD.t + (hi - Math.max(lo, Math.min(hi, v))) / (hi - lo) * (H - PAD.t - PAD.b);
  return { vis, thr, xmax, lo, hi, W, H, X, Y };
}

function drawProfile() {
  const dpr = window.devicePixelRatio || 1;
  profile.width = Math.round(profile.clientWidth * dpr); profile.height = Math.round(profile.clientHeight * dpr);
  pctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const g = profileGeometry(), c = pctx;
  c.clearRect(0, 0, g.W, g.H);
  c.font = "11px system-ui, sans-serif"; c.fillStyle = "#64748b"; c.strokeStyle = "#e2e8f0"; c.lineWidth = 1;
  if (!g.vis.length) { c.textAlign = "center"; c.textBaseline = "middle"; c.fillText("RSS vs distance appears here", g.W / 2, g.H / 2); return; }
  c.textAlign = "right"; c.textBaseline = "middle";
  for (let v = g.lo; v <= g.hi; v += 10) {
    const y = g.Y(v); c.beginPath(); c.moveTo(PAD.l, y); c.lineTo(g.W - PAD.r, y); c.stroke(); c.fillText(String(v), PAD.l - 5, y);
  }
  const xstep = niceStep(g.xmax / 5);
  c.textAlign = "center"; c.textBaseline = "top";
  for (let d = 0; d <= g.xmax + 1e-9; d += xstep) { const x = g.X(d); c.fillRect(x, g.H - PAD.b, 1, 4); c.fillText(String(Math.round(d)), x, g.H - PAD.b + 5); }
  c.textAlign = "right"; c.fillText("distance (m)", g.W - PAD.r, g.H - 11);
  c.save(); c.translate(10, PAD.t + (g.H - PAD.t - PAD.b) / 2); c.rotate(-Math.PI / 2); c.textAlign = "center"; c.fillText("RSS (dBm)", 0, 0); c.restore();
  // threshold
  c.save(); c.setLineDash([5, 4]); c.strokeStyle = "#dc2626"; c.beginPath(); c.moveTo(PAD.l, g.Y(g.thr)); c.lineTo(g.W - PAD.r, g.Y(g.thr)); c.stroke(); c.restore();
  c.fillStyle = "#dc2626"; c.textAlign = "left"; c.textBaseline = "bottom"; c.fillText(`T = ${g.thr} dBm`, PAD.l + 4, g.Y(g.thr) - 2);
  // series
  for (const r of g.vis) {
    const p = r.feature.properties; c.beginPath();
    p.rss_dbm.forEach((v, i) => { const x = g.X(p.distance_m[i]), y = g.Y(v == null ? g.lo : v); i ? c.lineTo(x, y) : c.moveTo(x, y); });
    c.strokeStyle = OBJ[r.objective].chart; c.lineWidth = 1.8; c.stroke();
  }
  if (S.profileHover != null) {
    const x = g.X(S.profileHover); c.strokeStyle = "#0f172a"; c.lineWidth = 1; c.beginPath(); c.moveTo(x, PAD.t); c.lineTo(x, g.H - PAD.b); c.stroke();
    let ty = PAD.t + 2; c.textBaseline = "top";
    for (const r of g.vis) {
      const i = indexAtDistance(r.feature.properties.distance_m, S.profileHover); if (i == null) continue;
      const v = r.feature.properties.rss_dbm[i];
      const label = `${OBJ[r.objective].label}: ${fmt(v, 1)} dBm`;
      const left = x + 6 + c.measureText(label).width < g.W - PAD.r;
      c.textAlign = left ? "left" : "right"; c.fillStyle = OBJ[r.objective].chart;
      c.fillText(label, left ? x + 6 : x - 6, ty); ty += 13;
    }
  }
}
function niceStep(raw) { const p = Math.pow(10, Math.floor(Math.log10(Math.max(raw, 1e-9)))); return [1, 2, 5, 10].map((f) => f * p).find((v) => v >= raw) || p; }
function indexAtDistance(dist, d) {
  if (!dist || !dist.length || d > dist[dist.length - 1] + 1e-9) return null;
  let lo = 0, hi = dist.length - 1;
  while (lo < hi) { const m = (lo + hi) >> 1; if (dist[m] < d) lo = m + 1; else hi = m; }
  return lo;
}
profile.addEventListener("mousemove", (e) => {
  const g = profileGeometry(); if (!g.vis.length) return;
  const d = (e.offsetX - PAD.l) / (g.W - PAD.l - PAD.r) * g.xmax;
  S.profileHover = d >= 0 && d <= g.xmax ? d : null; drawProfile(); draw();
});
profile.addEventListener("mouseleave", () => { S.profileHover = null; drawProfile(); draw(); });

// ------------------------------------------------------------------ chat (/api/ask)
function chatMsg(cls, html) {
  const log = $("chat-log"), div = document.createElement("div");
  div.className = "msg " + cls; div.innerHTML = html; log.appendChild(div); log.scrollTop = log.scrollHeight;
  return div;
}
const esc = (s) => String(s).replace(/[&<>"']/g, (ch) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[ch]));

/** A route dict of `ctmap route --json` (as in /api/ask answers) as a Feature with RSS profile. */
function featureFromRouteDict(rd) {
  const pts = rd.path || [];
  const dist = [0]; for (let i = 1; i < pts.length; i++) dist.push(dist[i - 1] + Math.hypot(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1]));
  return { type: "Feature", geometry: { type: "LineString", coordinates: pts },
    properties: { objective: rd.objective, cost: rd.cost, stats: rd.stats || {}, snap: rd.snap, twin_version: rd.twin_version ?? S.info.version,
      rss_dbm: pts.map((p) => rssAt(p[0], p[1])), distance_m: dist } };
}

$("chat-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const q = $("chat-input").value.trim(); if (!q) return;
  chatMsg("user", esc(q)); $("chat-input").value = "";
  const wait = chatMsg("bot", "…");
  try {
    const out = await api("/api/ask", { method: "POST", body: { query: q, snap: $("snap-input").checked } });
    let html = esc(out.answer || "");
    for (const w of out.warnings || []) html += `<span class="warn">⚠ ${esc(w)}</span>`;
    wait.innerHTML = html || "(no answer)";
    if (out.route && out.route.path) {
      const rq = out.request || {};
      if (rq.start) S.start = rq.start; if (rq.end) S.end = rq.end;
      const f = featureFromRouteDict(out.route);
      S.routes = [{ objective: f.properties.objective, feature: f, visible: true }];
      if (OBJ[f.properties.objective]) $("objective-select").value = f.properties.objective;
      setMode("single", false);
      syncInputs(); renderStats(); drawProfile(); draw();
    }
  } catch (err) { wait.className = "msg bot err"; wait.textContent = errText(err); }
});

// ------------------------------------------------------------------ live updates
function renderBsTable() {
  const t = $("bs-table"); t.innerHTML = "";
  for (const bs of S.info.base_stations) {
    const tr = document.createElement("tr");
    const lo = Math.max(-30, Math.round(bs.power_dbm) - 30), hi = Math.min(80, Math.round(bs.power_dbm) + 20);
    tr.innerHTML = `<td class="name">${esc(bs.name)}</td>
      <td><input type="range" min="${lo}" max="${hi}" step="1" value="${bs.power_dbm}" aria-label="${esc(bs.name)} power"> <span class="pw">${bs.power_dbm.toFixed(0)} dBm</span></td>
      <td><label class="switch" title="on / off"><input type="checkbox" ${bs.enabled ? "checked" : ""} aria-label="${esc(bs.name)} on"><span></span></label></td>`;
    const range = tr.querySelector("input[type=range]"), pw = tr.querySelector(".pw"), sw = tr.querySelector("input[type=checkbox]");
    range.addEventListener("input", () => { pw.textContent = `${range.value} dBm`; });
    range.addEventListener("change", () => sendEvents([{ type: "set_power", bs: bs.name, power_dbm: Number(range.value) }], `${bs.name} → ${range.value} dBm`));
    sw.addEventListener("change", () => sendEvents([{ type: sw.checked ? "enable_bs" : "disable_bs", bs: bs.name }], `${bs.name} ${sw.checked ? "on" : "off"}`));
    [range, sw].forEach((el) => { el.disabled = !S.liveOk; });
    t.appendChild(tr);
  }
  $("obstacle-btn").disabled = !S.liveOk;
  $("undo-btn").disabled = !S.liveOk || S.info.version <= 1;
}

function liveUnavailable(message) {
  S.liveOk = false;
  const n = $("live-note"); n.textContent = message; n.hidden = false;
  renderBsTable();
}

function sendEvents(events, what) { return sendUpdate("/api/twin/events", { events }, what); }

/** POST a live update (events or a rollback) with the routes on screen to re-plan; log what changed. */
async function sendUpdate(path, payload, what) {
  if (!S.liveOk) return;
  const shown = S.start && S.end ? S.routes.filter((r) => r.visible).slice(0, 10) : [];
  const replan = shown.map((r) => ({ start: S.start, end: S.end, objective: r.objective }));
  setBusyLive(true);
  try {
    const out = await api(path, { method: "POST", body: { ...payload, replan } });
    const [buildings] = await Promise.all([api("/api/twin/buildings"), loadTwin()]);
    S.buildings = buildings; renderObstacles();
    let html = `<b>v${out.twin_version}</b> ${esc(what)} · update ${(out.update_s * 1000).toFixed(0)} ms`;
    if (replan.length) {
      html += `, re-plan ${(out.replan_s * 1000).toFixed(0)} ms`;
      for (const row of out.routes) {
        const label = (OBJ[row.objective] || {}).label || row.objective;
        if (row.error) { html += `<br>&nbsp;${label}: ${esc(row.error.code)}`; continue; }
        const dl = row.delta ? row.delta.length_m : 0, ds = row.delta ? row.delta.mean_rss_db || 0 : 0;
        html += `<br>&nbsp;${label}: ${row.changed ? "re-routed" : "same path"}` +
          (row.delta ? `, ${signed(dl, 0)} m, ${signed(ds, 1)} dB mean` : "") +
          (row.blocked_cells ? `, ${row.blocked_cells} cells were blocked` : "");
      }
      await planRoute(); // redraw the shown routes (with their profiles) on the new version
    }
    const line = document.createElement("div"); line.innerHTML = html; $("event-log").prepend(line);
    $("live-sub").textContent = `twin v${out.twin_version}`;
    return out;
  } catch (e) {
    if (e.status === 501 || e.status === 409) liveUnavailable(e.message);
    else toast(errText(e));
    renderBsTable(); // restore the controls to the twin's state
  } finally { setBusyLive(false); }
}

/** A number with its sign, "+0" rather than "-0" once rounded. */
function signed(v, dec) { const r = Number(v.toFixed(dec)) || 0; return (r >= 0 ? "+" : "") + r.toFixed(dec); }

function setBusyLive(on) { $("live-card").classList.toggle("busy", on); }

/** Obstacles added by live updates: the buildings layer's features of kind "obstacle". */
function obstacleFeatures() {
  return ((S.buildings && S.buildings.features) || []).filter((f) => f.properties && f.properties.kind === "obstacle");
}

async function dropObstacle(w) {
  setPlacing(false);
  const taken = new Set(obstacleFeatures().map((f) => f.properties.name));
  let k = 1; while (taken.has(`obstacle-${k}`)) k++;
  const box = obstacleBox(w), name = `obstacle-${k}`;
  await sendEvents([{ type: "add_obstacle", name, box, material: "metal" }], `${name} dropped at ${box.center_m.join(", ")} m`);
}
function renderObstacles() {
  const ul = $("obstacle-list"); ul.innerHTML = "";
  for (const f of obstacleFeatures()) {
    const name = f.properties.name, li = document.createElement("li");
    li.innerHTML = `<span>${esc(name)} · ${esc(f.properties.material || "")} · ${f.properties.height_m} m high</span><button class="ghost">remove</button>`;
    li.querySelector("button").addEventListener("click", () => sendEvents([{ type: "remove_obstacle", name }], `${name} removed`));
    ul.appendChild(li);
  }
  draw();
}
function setPlacing(on) {
  S.placing = on; $("obstacle-btn").classList.toggle("active", on); mapWrap.classList.toggle("placing", on);
  hint(on ? "Click the map to drop the obstacle (Esc cancels)." : "Click the map to set the start.");
  draw();
}

// ------------------------------------------------------------------ controls
function setMode(mode, replan = true) {
  S.mode = mode;
  document.querySelectorAll(".seg-btn").forEach((b) => b.classList.toggle("active", b.dataset.mode === mode));
  $("objective-select").disabled = mode === "compare";
  if (replan && S.start && S.end) planRoute();
}
$("mode-single").addEventListener("click", () => setMode("single"));
$("mode-compare").addEventListener("click", () => setMode("compare"));
$("route-btn").addEventListener("click", planRoute);
$("objective-select").addEventListener("change", () => { if (S.start && S.end) planRoute(); });
$("swap-btn").addEventListener("click", () => { [S.start, S.end] = [S.end, S.start]; syncInputs(); if (S.start && S.end) planRoute(); else draw(); });
$("clear-btn").addEventListener("click", () => { S.start = S.end = null; S.routes = []; syncInputs(); renderStats(); drawProfile(); draw(); hint("Click the map to set the start."); });
["start-input", "end-input"].forEach((id) => $(id).addEventListener("keydown", (e) => { if (e.key === "Enter") planRoute(); }));
$("threshold-input").addEventListener("change", () => { if (S.start && S.end) planRoute(); });
$("snap-input").addEventListener("change", () => { if (S.start && S.end) planRoute(); });
$("layer-select").addEventListener("change", () => { S.layer = $("layer-select").value; loadHeatmap(); });
$("show-landmarks").addEventListener("change", draw);
$("fit-btn").addEventListener("click", fit);
$("obstacle-btn").addEventListener("click", () => setPlacing(!S.placing));
$("undo-btn").addEventListener("click", () => {
  const v = S.info.version - 1;
  sendUpdate("/api/twin/rollback", { version: v }, `undo: maps of v${v} restored`);
});
window.addEventListener("keydown", (e) => { if (e.key === "Escape" && S.placing) setPlacing(false); });

function renderFacts() {
  const i = S.info, g = i.grid;
  $("twin-facts").textContent = `${i.name || "twin"} · ${g.nx}×${g.ny} cells at ${g.cell_size_m} m · ${i.base_stations.length} BS at ${(i.frequency_hz / 1e9).toFixed(2)} GHz · coverage ${(100 * i.coverage_fraction).toFixed(1)}% of walkable cells`;
  $("twin-version").textContent = String(i.version);
  const sel = $("layer-select"), cur = sel.value;
  sel.innerHTML = `<option value="">best server</option>` + i.base_stations.map((b) => `<option value="${esc(b.name)}">${esc(b.name)}</option>`).join("");
  sel.value = cur;
}

/** Another client may update the twin: when the served version changes, reload and re-plan. */
async function followVersion() {
  if (S.following || $("live-card").classList.contains("busy") || document.hidden) return;
  S.following = true;
  try {
    const h = await api("/api/health");
    if (S.info && h.twin_version !== S.info.version) {
      const [buildings] = await Promise.all([api("/api/twin/buildings"), loadTwin()]);
      S.buildings = buildings; renderObstacles();
      if (S.start && S.end && S.routes.length) await planRoute();
      $("live-sub").textContent = `twin v${S.info.version}`;
    }
  } catch (e) { /* the server may be restarting; try again at the next tick */ }
  finally { S.following = false; }
}

// ------------------------------------------------------------------ start
async function init() {
  const objSel = $("objective-select");
  objSel.innerHTML = Object.entries(OBJ).map(([k, v]) => `<option value="${k}">${v.label} (${k})</option>`).join("");
  objSel.value = "inverse-signal";
  try {
    const [health, buildings, lms] = await Promise.all([api("/api/health"), api("/api/twin/buildings"), api("/api/twin/landmarks")]);
    S.buildings = buildings; S.landmarks = lms.landmarks || [];
    $("place-names").innerHTML = S.landmarks.map((l) => `<option value="${esc(l.name)}">`).join("");
    if (S.landmarks.length >= 2) $("chat-example").textContent = `“strongest signal from ${S.landmarks[0].name} to ${S.landmarks[1].name}”`;
    await loadTwin();
    if (!health.live_updates) liveUnavailable("Live updates are not available on this server (read-only twin).");
    renderObstacles();
    new ResizeObserver(() => { resizeCanvas(); drawProfile(); }).observe(mapWrap);
    resizeCanvas(); drawProfile();
    document.body.dataset.state = "ready";
    setInterval(followVersion, 4000);
  } catch (e) {
    toast("could not load the twin: " + errText(e));
    document.body.dataset.state = "error";
  }
}
init();
