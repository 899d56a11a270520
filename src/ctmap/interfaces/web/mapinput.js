/* CTMap web map: pointer interactions on the map. The hover readout (what the cell under the cursor is,
 * its RSS), clicks and taps (handed to the handler set with setMapClick; Leaflet tells a click from a
 * drag), and the obstacle preview while placing one. Pan, zoom, the scale and the layer switch are
 * Leaflet's own controls (map.js).
 */

import { $, S, api, esc } from "./state.js";
import { cellAt, drawMarks, fit, map, mapWrap } from "./map.js";

let clickHandler = () => {};
/** What a click or tap on the map does with its world point [x, y] in metres. */
export function setMapClick(fn) { clickHandler = fn; }

/** What blocks a cell, from the twin's walkability layers (bit 1 buildings, 2 water, 4 rail, 8 barriers). */
function blockedBy(b) {
  if (!b || (b & 1)) return "building or obstacle";
  return [[2, "water"], [4, "railway tracks"], [8, "fence, wall or hedge"]].filter(([k]) => b & k).map(([, w]) => w).join(", ");
}

/** What the cell at world point w is, in one consistent line: building, water, rail, barrier, enclosed area, or its signal. */
export function describeCell(w) {
  const c = cellAt(w[0], w[1]);
  if (!c) return null;
  const P = S.layers, rss = P.rss[c.i] / 100, srv = P.serving[c.i];
  if (P.walk[c.i] !== 1) return { kind: "building", html: `<i>${blockedBy(P.blocked ? P.blocked[c.i] : 1)}</i> (no route passes here)` };
  const sig = rss <= P.scale.floor_dbm + 1e-6 ? "no signal (no ray reaches this cell)"
    : `<b>${rss.toFixed(1)} dBm</b>${srv >= 0 ? " · served by " + esc(P.base_stations[srv]) : ""}`;
  if (P.main[c.i] !== 1) return { kind: "enclosed", html: `${sig}<br><i>enclosed area: no route from the streets reaches it</i>` };
  return { kind: "street", html: sig };
}

// ------------------------------------------------------------------ tooltip (hover RSS)
function showTooltip(pt, w) {
  const tip = $("tooltip"), d = describeCell(w);
  if (!d) { tip.hidden = true; return; }
  tip.innerHTML = `${w[0].toFixed(1)}, ${w[1].toFixed(1)} m<br>${d.html}` +
    (S.layer && S.layer !== "best" && S.layer !== "coverage" && d.kind !== "building" ? `<br><span id="tip-bs">${esc(S.layer)}: …</span>` : "");
  tip.hidden = false;
  if (document.getElementById("tip-bs")) fetchLayerRss(w);
  const W = mapWrap.clientWidth;
  tip.style.left = (pt.x + 14 + tip.offsetWidth > W ? pt.x - tip.offsetWidth - 10 : pt.x + 14) + "px";
  tip.style.top = Math.max(4, pt.y - 10) + "px";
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
export function wireMap() {
  map.on("click", (e) => clickHandler([e.latlng.lng, e.latlng.lat]));
  map.on("mousemove", (e) => {
    const w = [e.latlng.lng, e.latlng.lat];
    S.hoverWorld = w;
    showTooltip(e.containerPoint, w);
    if (S.placing) drawMarks();
  });
  map.on("mouseout", () => { $("tooltip").hidden = true; S.hoverWorld = null; if (S.placing) drawMarks(); });
  map.on("movestart", () => { $("tooltip").hidden = true; });
}

$("fit-btn").addEventListener("click", fit);
