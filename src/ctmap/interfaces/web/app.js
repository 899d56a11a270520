/* CTMap web map, the page's entry module (native ES modules, no build step, no CDN: Leaflet is served by
 * the app under /vendor/ after scripts/setup.sh). It wires the modules together (a click or tap on the
 * map sets the start, the end, or drops an obstacle) and starts the page: objectives, buildings, places,
 * the twin, the map, then version polling. Modules: state.js (shared state, REST client), map.js and
 * mapinput.js (the map), profile.js (the RSS chart), route.js (the route panel), chat.js (/api/ask),
 * live.js (twin facts, live updates).
 */

import { $, S, OBJ, api, clearToast, errText, esc, hint, routeOptions, toast } from "./state.js";
import { draw, initMap, inMap, worldSize } from "./map.js";
import { setMapClick, wireMap } from "./mapinput.js";
import { drawProfile } from "./profile.js";
import { planRoute, renderStats, syncInputs } from "./route.js";
import { loadStreets } from "./streets.js";
import "./chat.js";
import { dropObstacle, followVersion, liveUnavailable, loadTwin, renderObstacles } from "./live.js";

/** Where a clicked point goes under the API's snap rule (GET /api/twin/snap), or a plain refusal. */
async function checkPoint(w) {
  if (!inMap(w[0], w[1])) {
    const [W, H] = worldSize();
    throw Object.assign(new Error(`(${w[0].toFixed(0)}, ${w[1].toFixed(0)}) m is beyond the map's edge (0 to ${W.toFixed(0)} m east, 0 to ${H.toFixed(0)} m north). Nothing was set`), { code: "OutOfBounds" });
  }
  const o = routeOptions();
  return api(`/api/twin/snap?x=${w[0].toFixed(2)}&y=${w[1].toFixed(2)}&snap=${o.snap}&radius=${o.snap_radius}`);
}

let clickSeq = 0;
async function onMapClick(w) {
  if (S.placing) { dropObstacle(w); return; }
  const seq = ++clickSeq, which = !S.start || S.end ? "start" : "end";
  let r;
  try { r = await checkPoint(w); } catch (e) {
    if (seq !== clickSeq) return;
    toast(errText(e)); S.refused = { point: w, code: e.code, message: errText(e) };
    return; // sets nothing
  }
  if (seq !== clickSeq) return;
  S.refused = null; clearToast();
  const p = r.snapped_m, moved = r.moved_m > 0.05 ? ` (snapped ${r.moved_m.toFixed(1)} m to the streets)` : "";
  if (which === "start") {
    S.start = p; S.end = null; S.routes = [];
    renderStats(); drawProfile();
    hint(`Start set${moved}. Now click or tap the end.`);
  } else {
    S.end = p;
    syncInputs(); await planRoute();
    if (moved) hint($("mode-hint").textContent + ` End${moved}.`);
  }
  syncInputs(); draw();
}

setMapClick(onMapClick);

// ------------------------------------------------------------------ start
async function init() {
  const objSel = $("objective-select");
  objSel.innerHTML = Object.entries(OBJ).map(([k, v]) => `<option value="${k}">${v.label}</option>`).join("");
  objSel.value = "inverse-signal";
  if (!window.L) {
    $("map").innerHTML = `<p class="missing">The map library (Leaflet) is not installed on this server. Run <code>scripts/setup.sh</code> once (it installs it from npm), then reload.</p>`;
    document.body.dataset.state = "error";
    return;
  }
  try {
    const [health, buildings, places] = await Promise.all([api("/api/health"), api("/api/twin/buildings"), api("/api/places?limit=2000")]);
    S.buildings = buildings; S.landmarks = places.places || [];
    $("place-names").innerHTML = S.landmarks.map((l) => `<option value="${esc(l.name)}" label="${esc(String(l.kind || "").replace(/_/g, " "))}">`).join("");
    if (S.landmarks.length >= 2) S.example = `strongest signal from ${S.landmarks[0].name} to ${S.landmarks[1].name}`;
    if (S.example) $("chat-example").textContent = `“${S.example}”`;
    await loadTwin();
    initMap(); wireMap();
    try { await loadStreets(S.map, S.control); } catch (e) { toast("The street network did not load: " + errText(e)); }
    if (!health.live_updates) liveUnavailable("Live updates are not available on this server (read-only twin).");
    renderObstacles(); draw();
    new ResizeObserver(() => { if (S.map) S.map.invalidateSize(); drawProfile(); }).observe($("map-wrap"));
    drawProfile();
    document.body.dataset.state = "ready";
    setInterval(followVersion, 4000);
  } catch (e) {
    toast("Could not load the twin. " + errText(e));
    document.body.dataset.state = "error";
  }
}
init();
