/* CTMap web map: the map, drawn by Leaflet (served by the app from npm under /vendor/, no CDN) in
 * L.CRS.Simple, whose units are the twin's local metres (lat = y north, lng = x east). The signal layers
 * are tiles of /api/tiles at the resolution of the view; buildings, landmarks, base stations, routes and
 * pins are vector layers. Also the compact signal grid (/api/twin/layers) that the hover readout samples,
 * and the colour bar. Pointer interactions are in mapinput.js.
 */

import { $, S, OBJ, b64bytes, api, esc, indexAtDistance, routeOptions, toast } from "./state.js";

export const mapWrap = $("map-wrap");
const L = window.L;
export let map = null;
const groups = {};
let base = null;          // the tile layer shown
let bounds = null;

// ------------------------------------------------------------------ loading
export async function loadLayers() {
  const P = await api("/api/twin/layers");
  P.rss = new Int16Array(b64bytes(P.rss_cdbm).buffer);   // hundredths of dBm, little-endian
  P.serving = new Int8Array(b64bytes(P.serving).buffer);
  P.walk = b64bytes(P.walkable);
  P.main = b64bytes(P.main);
  P.blocked = P.blocked_by ? b64bytes(P.blocked_by) : null;  // bits: 1 buildings, 2 water, 4 rail, 8 barriers
  S.layers = P;
  drawColorbar();
}

/** The map itself, once the layers payload is in (its extent fixes the bounds). */
export function initMap() {
  const P = S.layers;
  bounds = L.latLngBounds([0, 0], [P.height_m, P.width_m]);
  map = L.map("map", { crs: L.CRS.Simple, minZoom: -6, maxZoom: 5, zoomSnap: 0.25, zoomDelta: 0.5,
    attributionControl: false, maxBounds: bounds.pad(0.5), maxBoundsViscosity: 0.8, keyboard: true });
  map.getContainer().setAttribute("aria-label", "signal map: click or tap to set the start, then the end");
  L.control.scale({ metric: true, imperial: false, maxWidth: 140 }).addTo(map);
  for (const k of ["buildings", "landmarks", "bs", "routes", "marks"]) groups[k] = L.layerGroup().addTo(map);
  const bases = { "Best server": tiles("best"), "Coverage (at or above T)": tiles("coverage") };
  for (const b of S.info.base_stations) bases[`${b.name} only`] = tiles(b.name);
  base = bases["Best server"].addTo(map);
  S.baseLayers = bases;
  S.control = L.control.layers(bases, { "Buildings": groups.buildings, "Landmarks": groups.landmarks },
    { collapsed: window.innerWidth < 700, position: "topright" }).addTo(map);
  map.on("baselayerchange", (e) => { base = e.layer; S.layer = e.layer.options.layer; drawBaseStations(); });
  fit();
  S.map = map;
}

function tiles(layer) {
  const t = L.tileLayer("/api/tiles/{layer}/{z}/{x}/{y}.png?v={v}&t={t}", {
    layer, v: () => S.info.version, t: () => routeOptions().threshold_dbm, bounds, noWrap: true,
    minNativeZoom: -6, maxNativeZoom: 5, tileSize: 256, keepBuffer: 2, className: "heat",
  });
  t.on("tileerror", () => toast("Some map tiles did not load. Reload the page; if it stays, restart the server."));
  return t;
}

/** Reload the tiles (a new twin version or a new threshold T) and the vector layers. */
export function refreshTiles() { if (base) base.redraw(); }

export function fit() { if (map) map.fitBounds(bounds, { padding: [8, 8] }); }
export function worldSize() { return [S.layers.width_m, S.layers.height_m]; }
export function inMap(x, y) { const [w, h] = worldSize(); return x >= 0 && y >= 0 && x < w && y < h; }

/** Page coordinates (CSS px) of world point (x, y) metres (for tests and the curious). */
S.screenOf = (x, y) => {
  const p = map.latLngToContainerPoint([y, x]), r = map.getContainer().getBoundingClientRect();
  return [r.left + p.x, r.top + p.y];
};

// ------------------------------------------------------------------ sampling the grid
export function cellAt(x, y) {
  const P = S.layers; if (!P) return null;
  const ix = Math.floor(x / P.cell_size_m), iy = Math.floor(y / P.cell_size_m);
  if (ix < 0 || iy < 0 || ix >= P.nx || iy >= P.ny) return null;
  return { ix, iy, i: iy * P.nx + ix };
}
export function rssAt(x, y) { const c = cellAt(x, y); return c ? S.layers.rss[c.i] / 100 : null; }

// ------------------------------------------------------------------ vector layers
const ll = (p) => [p[1], p[0]];

/** Redraw every vector layer from the state (cheap: a few hundred shapes). */
export function draw() {
  if (!map) return;
  drawBuildings(); drawLandmarks(); drawBaseStations(); drawRoutes(); drawMarks();
}

let buildingsFor = null;
function drawBuildings() {
  if (buildingsFor === S.buildings) return;
  buildingsFor = S.buildings; groups.buildings.clearLayers();
  if (!S.buildings) return;
  L.geoJSON(S.buildings, { interactive: false, style: (f) => (f.properties && f.properties.kind === "obstacle")
    ? { color: "#c2410c", weight: 2, fillColor: "#f97316", fillOpacity: 0.5 }
    : { color: "#394056", weight: 1, fill: false, opacity: 0.7 } }).addTo(groups.buildings);
}

let landmarksFor = null;
function drawLandmarks() {
  if (landmarksFor === S.landmarks) return;
  landmarksFor = S.landmarks; groups.landmarks.clearLayers();
  for (const lm of S.landmarks) {
    L.circleMarker(ll(lm.position_m), { radius: 5, color: "#ffffff", weight: 2, fillColor: "#db2777", fillOpacity: 1, className: "landmark" })
      .bindTooltip(esc(lm.name) + (lm.kind ? ` · ${esc(String(lm.kind).replace(/_/g, " "))}` : "") +
        (lm.count > 1 ? ` (${lm.count} places of this name)` : ""), { direction: "top", offset: [0, -4] })
      .addTo(groups.landmarks);
  }
}

function drawBaseStations() {
  groups.bs.clearLayers();
  if (!S.info) return;
  for (const bs of S.info.base_stations) {
    const on = bs.enabled, sel = S.layer === bs.name;
    const icon = L.divIcon({ className: "bs-icon" + (on ? "" : " off") + (sel ? " sel" : ""), iconSize: [14, 14],
      html: `<i></i><span>${esc(bs.name)} ${on ? bs.power_dbm.toFixed(0) + " dBm" : "off"}</span>` });
    L.marker(ll(bs.position_m), { icon, interactive: false, keyboard: false }).addTo(groups.bs);
  }
}

function drawRoutes() {
  groups.routes.clearLayers();
  for (const r of S.routes) {
    if (!r.visible) continue;
    const pts = r.feature.geometry.coordinates.map(ll), col = (OBJ[r.objective] || {}).color || "#fff";
    L.polyline(pts, { color: "#0a0c14", opacity: 0.7, weight: 7, interactive: false }).addTo(groups.routes);
    L.polyline(pts, { color: col, weight: 3.5, className: "route route-" + r.objective })
      .bindTooltip((OBJ[r.objective] || {}).label || r.objective, { sticky: true }).addTo(groups.routes);
  }
}

function pin(p, color, letter, label) {
  const icon = L.divIcon({ className: "pin", iconSize: [20, 20], html: `<b style="background:${color}">${letter}</b>` });
  return L.marker(ll(p), { icon, interactive: false, keyboard: false, alt: label });
}

export function drawMarks() {
  groups.marks.clearLayers();
  if (S.start) pin(S.start, "#15803d", "A", "start").addTo(groups.marks);
  if (S.end) pin(S.end, "#b91c1c", "B", "end").addTo(groups.marks);
  if (S.profileHover != null) for (const r of S.routes) {
    if (!r.visible) continue;
    const i = indexAtDistance(r.feature.properties.distance_m, S.profileHover); if (i == null) continue;
    L.circleMarker(ll(r.feature.geometry.coordinates[i]), { radius: 6, weight: 3, color: (OBJ[r.objective] || {}).color, fill: false, interactive: false }).addTo(groups.marks);
  }
  if (S.placing && S.hoverWorld) {
    const b = obstacleBox(S.hoverWorld), [cx, cy] = b.center_m, [w, d] = b.size_m;
    L.rectangle([[cy - d / 2, cx - w / 2], [cy + d / 2, cx + w / 2]], { color: "#f97316", weight: 2, dashArray: "4 3", fillOpacity: 0.25, interactive: false }).addTo(groups.marks);
  }
}

export function obstacleBox(center) {
  const w = +$("ob-w").value || 12, d = +$("ob-d").value || 4, h = +$("ob-h").value || 4;
  return { center_m: [Math.round(center[0] * 10) / 10, Math.round(center[1] * 10) / 10], size_m: [w, d, h], yaw_deg: 0 };
}

/** Obstacles added by live updates: the buildings layer's features of kind "obstacle". */
export function obstacleFeatures() {
  return ((S.buildings && S.buildings.features) || []).filter((f) => f.properties && f.properties.kind === "obstacle");
}

// ------------------------------------------------------------------ colour bar
export function drawColorbar() {
  const cv = $("colorbar"), c = cv.getContext("2d"), P = S.layers;
  const W = cv.width, x0 = 14, x1 = W - 14, y0 = 4, h = 14;
  c.clearRect(0, 0, W, cv.height);
  const g = c.createLinearGradient(x0, 0, x1, 0);
  P.colormap.forEach((col, i) => g.addColorStop(i / (P.colormap.length - 1), col));
  c.fillStyle = g; c.fillRect(x0, y0, x1 - x0, h);
  c.strokeStyle = "rgba(0,0,0,.25)"; c.strokeRect(x0 + .5, y0 + .5, x1 - x0 - 1, h - 1);
  const { vmin_dbm: lo, vmax_dbm: hi } = P.scale;
  const step = (hi - lo) > 60 ? 20 : 10;
  c.fillStyle = "#334155"; c.font = "11px system-ui, sans-serif"; c.textBaseline = "top";
  const ticks = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi; v += step) ticks.push(v);
  ticks.forEach((v, j) => {
    const x = x0 + (v - lo) / (hi - lo) * (x1 - x0);
    // the end labels are aligned inwards so that the minus sign is never clipped
    c.textAlign = j === 0 && x - x0 < 12 ? "left" : j === ticks.length - 1 && x1 - x < 12 ? "right" : "center";
    c.fillRect(x, y0 + h, 1, 4); c.fillText(String(v), x, y0 + h + 5);
  });
  c.textAlign = "right"; c.fillText("RSS (dBm)", x1, y0 + h + 17);
  cv.setAttribute("aria-label", `colour bar: received signal from ${lo} dBm (dark purple) to ${hi} dBm (yellow)`);
  S.colorbarTicks = ticks;
}
