/* CTMap web map: the map canvas. Loading the signal layers and the heat map, the view transform
 * (world metres <-> screen pixels, north up), sampling the grid, drawing everything on the map and the
 * colour bar. Pointer interactions are in mapinput.js.
 */

import { $, S, OBJ, b64bytes, api, round1, toast, indexAtDistance } from "./state.js";

export const mapCanvas = $("map"), mapWrap = $("map-wrap"), ctx = mapCanvas.getContext("2d");

// ------------------------------------------------------------------ loading
export async function loadLayers() {
  const L = await api("/api/twin/layers");
  L.rss = new Int16Array(b64bytes(L.rss_cdbm).buffer);   // hundredths of dBm, little-endian
  L.serving = new Int8Array(b64bytes(L.serving).buffer);
  L.walk = b64bytes(L.walkable);
  S.layers = L;
  drawColorbar();
}

export function loadHeatmap() {
  return new Promise((resolve) => {
    const img = new Image();
    const q = new URLSearchParams({ v: String(S.info.version) });
    if (S.layer) q.set("bs", S.layer);
    img.onload = () => { S.img = img; draw(); resolve(); };
    img.onerror = () => { toast("could not load the heat map"); resolve(); };
    img.src = "/api/twin/heatmap.png?" + q.toString();
  });
}

// ------------------------------------------------------------------ view transform
export function worldSize() { const L = S.layers; return [L.width_m, L.height_m]; }
export function w2s(x, y) { return [S.view.ox + x * S.view.k, S.view.oy - y * S.view.k]; }
export function s2w(px, py) { return [(px - S.view.ox) / S.view.k, (S.view.oy - py) / S.view.k]; }

export function fit() {
  const W = mapWrap.clientWidth, H = mapWrap.clientHeight, [ww, wh] = worldSize();
  const k = Math.min(W / ww, H / wh) * 0.97;
  S.view = { k, ox: (W - ww * k) / 2, oy: H - (H - wh * k) / 2 };
  S.fitted = true;
  draw();
}

export function resizeCanvas() {
  const dpr = window.devicePixelRatio || 1;
  mapCanvas.width = Math.max(1, Math.round(mapWrap.clientWidth * dpr));
  mapCanvas.height = Math.max(1, Math.round(mapWrap.clientHeight * dpr));
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  if (S.layers && !S.fitted) fit(); else draw();
}

// ------------------------------------------------------------------ sampling the grid
export function cellAt(x, y) {
  const L = S.layers; if (!L) return null;
  const ix = Math.floor(x / L.cell_size_m), iy = Math.floor(y / L.cell_size_m);
  if (ix < 0 || iy < 0 || ix >= L.nx || iy >= L.ny) return null;
  return { ix, iy, i: iy * L.nx + ix };
}
export function rssAt(x, y) { const c = cellAt(x, y); return c ? S.layers.rss[c.i] / 100 : null; }

// ------------------------------------------------------------------ drawing the map
export function draw() {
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

export function obstacleBox(center) {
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

/** Obstacles added by live updates: the buildings layer's features of kind "obstacle". */
export function obstacleFeatures() {
  return ((S.buildings && S.buildings.features) || []).filter((f) => f.properties && f.properties.kind === "obstacle");
}

// ------------------------------------------------------------------ colour bar
export function drawColorbar() {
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

