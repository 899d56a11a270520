/* CTMap web map: pointer and toolbar interactions on the map. Hover readout (the RSS at the cursor),
 * pan, zoom, clicks (handed to the handler set with setMapClick), layer choice, landmarks, fit.
 */

import { $, S, api, esc } from "./state.js";
import { cellAt, draw, fit, loadHeatmap, mapCanvas, mapWrap, s2w } from "./map.js";

let clickHandler = () => {};
/** What a click on the map (not a drag) does with its world point [x, y] in metres. */
export function setMapClick(fn) { clickHandler = fn; }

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
  if (!wasDrag && e.target === mapCanvas && S.layers) clickHandler(s2w(e.offsetX, e.offsetY));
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

$("layer-select").addEventListener("change", () => { S.layer = $("layer-select").value; loadHeatmap(); });
$("show-landmarks").addEventListener("change", draw);
$("fit-btn").addEventListener("click", fit);
