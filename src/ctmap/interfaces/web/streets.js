/* CTMap web map: the streets of network mode. The street network layer (GET /api/twin/streets, the
 * street name or the way's kind on hover), the streets/grid choice of the route card (sent as the
 * request's `mode`), and the directions card: the route's turn-by-turn steps with their signal.
 */

import { $, S, api, esc, fmt } from "./state.js";

/** Draw the network and show the streets/grid choice, when the twin has a network. */
export async function loadStreets(map, control) {
  const has = !!(S.info && S.info.network);
  $("way-row").hidden = !has;
  if (!has) return;
  const gj = await api("/api/twin/streets");
  const L = window.L;
  const layer = L.geoJSON(gj, {
    coordsToLatLng: (c) => L.latLng(c[1], c[0]),
    style: (f) => ({ color: f.properties.name ? "#37474f" : "#78909c", weight: f.properties.name ? 2 : 1, opacity: 0.55 }),
    onEachFeature: (f, l) => l.bindTooltip(esc(f.properties.name || String(f.properties.kind).replace(/_/g, " ")), { sticky: true }),
  });
  layer.addTo(map);
  control.addOverlay(layer, "Streets");
  S.streets = layer;
}

/** The directions card: the steps of the first shown route (network routes only). */
export function renderDirections() {
  const card = $("directions-card"), list = $("directions-list");
  const r = S.routes.find((x) => x.visible) || S.routes[0];
  const steps = r && r.feature.properties.instructions;
  card.hidden = !steps;
  if (!steps) { list.innerHTML = ""; return; }
  list.innerHTML = steps.map((s) => {
    const sig = s.mean_rss_dbm == null ? "" : ` <small>${fmt(s.mean_rss_dbm, 0)} dBm mean, ${fmt(s.min_rss_dbm, 0)} min</small>`;
    return `<li class="${s.text.includes("weak signal") ? "weak" : ""}" data-turn="${esc(s.turn)}">${esc(s.text)}${sig}</li>`;
  }).join("");
}
