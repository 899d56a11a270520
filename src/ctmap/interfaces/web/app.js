/* CTMap web map, the page's entry module (native ES modules, no build step, no external assets).
 * It wires the modules together (a click on the map sets the start, the end, or drops an obstacle) and
 * starts the page: objectives, buildings, landmarks, the twin, then the resize observer and version
 * polling. Modules: state.js (shared state, REST client), map.js and mapinput.js (the map), profile.js
 * (the RSS chart), route.js (the route panel), chat.js (/api/ask), live.js (twin facts, live updates).
 */

import { $, S, OBJ, api, esc, errText, hint, toast } from "./state.js";
import { draw, mapWrap, resizeCanvas } from "./map.js";
import { setMapClick } from "./mapinput.js";
import { drawProfile } from "./profile.js";
import { planRoute, renderStats, syncInputs } from "./route.js";
import "./chat.js";
import { dropObstacle, followVersion, liveUnavailable, loadTwin, renderObstacles } from "./live.js";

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

setMapClick(onMapClick);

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
