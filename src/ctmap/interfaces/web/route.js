/* CTMap web map: the route panel. Start and end (typed "x, y" or a place name), objective, single or
 * compare mode, planning through /api/route and /api/compare, and the statistics table.
 */

import { $, S, OBJ, COMPARE_DEFAULT, METRICS, api, clearToast, errText, esc, fmt, hint, round1, routeOptions, toast } from "./state.js";
import { draw, refreshTiles } from "./map.js";
import { drawProfile } from "./profile.js";
import { renderDirections } from "./streets.js";

export function syncInputs() {
  $("start-input").value = S.start ? `${round1(S.start[0])}, ${round1(S.start[1])}` : "";
  $("end-input").value = S.end ? `${round1(S.end[0])}, ${round1(S.end[1])}` : "";
}
/** "x, y" in metres, or a place: its name or alias matched tolerantly on the server by the Ask box's
 * matcher (GET /api/places?q=). Returns [x, y] or throws an error whose message says what to do. */
async function parsePoint(text) {
  const m = text.replace(/[()\[\]]/g, "").split(/[\s,;]+/).filter(Boolean).map(Number);
  if (m.length === 2 && m.every(Number.isFinite)) return m;
  const r = await api(`/api/places?q=${encodeURIComponent(text.trim())}&limit=5`);
  if (r.match) return [r.match.cell_m[0], r.match.cell_m[1]];
  const near = r.places.slice(0, 3).map((p) => `“${p.name}”`).join(", ");
  throw Object.assign(new Error(`'${text}' is neither "x, y" in metres nor a place this map knows` +
    (r.message && r.message.includes("several") ? ` (${r.message})` : "") + (near ? `. Did you mean ${near}?` : ". Pick a name from the list.")), { code: "" });
}
function sameText(id, p) { return p && $(id).value === `${round1(p[0])}, ${round1(p[1])}`; }


// ------------------------------------------------------------------ planning
export async function planRoute() {
  try {
    for (const [id, key] of [["start-input", "start"], ["end-input", "end"]]) {
      const text = $(id).value;
      if (text.trim() && !sameText(id, S[key])) S[key] = await parsePoint(text);
    }
  } catch (e) { toast(errText(e)); return; }
  if (!S.start || !S.end) { toast("Set a start and an end first: click or tap the map, or type a place or x, y."); return; }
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
    clearToast();
    routeHint();
  } catch (e) {
    S.routes = []; toast(errText(e)); hint("Click or tap the map to set the start.");
  } finally { S.busy = false; }
  renderStats(); drawProfile(); draw();
}

/** The hint line: the first shown route's numbers and how far its ends were snapped. */
export function routeHint() {
  const r0 = S.routes.find((r) => r.visible) || S.routes[0];
  if (!r0) { hint("Click or tap the map to set the start."); return; }
  const st = r0.feature.properties.stats, sn = r0.feature.properties.snap || {};
  const moved = [["start", sn.start_m], ["end", sn.end_m]].filter(([, d]) => d > 0.05).map(([w, d]) => `${w} snapped ${d.toFixed(1)} m`);
  hint(`${OBJ[r0.objective].label}: ${st.length_m.toFixed(0)} m, mean ${fmt(st.mean_rss_dbm, 1)} dBm` +
    (moved.length ? ` (${moved.join(", ")} to the streets)` : "") + ". Click to start again.");
}


// ------------------------------------------------------------------ statistics table
export function renderStats() {
  const table = $("stats-table"), empty = $("stats-empty"), chips = $("route-toggles");
  chips.innerHTML = "";
  if (!S.routes.length) { table.hidden = true; chips.hidden = true; empty.hidden = false; $("stats-sub").textContent = ""; $("stats-help").hidden = true; renderDirections(); return; }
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
  const thr = routeOptions().threshold_dbm;
  for (const [key, label0, unit, dec, better, scale, what] of METRICS) {
    const label = label0.replace("Below T", `Below T (${thr} dBm)`);
    const vals = cols.map((r) => { const v = r.feature.properties.stats[key]; return v == null ? null : v * scale; });
    if (!cols.length || vals.every((v) => v == null)) continue;
    const finite = vals.filter((v) => v != null && Number.isFinite(v));
    const best = better && cols.length > 1 && finite.length ? (better === "min" ? Math.min(...finite) : Math.max(...finite)) : null;
    html += `<tr data-metric="${key}" title="${esc(what)}"><td>${label}${unit ? ` <small>${unit}</small>` : ""}</td>` + vals.map((v) =>
      `<td class="${best != null && v === best ? "best" : ""}">${fmt(v, dec)}</td>`).join("") + "</tr>";
  }
  table.innerHTML = html + "</tbody>";
  $("stats-help").hidden = false;
  renderDirections();
}

// ------------------------------------------------------------------ controls
export function setMode(mode, replan = true) {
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
$("clear-btn").addEventListener("click", () => { S.start = S.end = null; S.routes = []; syncInputs(); renderStats(); drawProfile(); draw(); clearToast(); hint("Click or tap the map to set the start."); });
["start-input", "end-input"].forEach((id) => $(id).addEventListener("keydown", (e) => { if (e.key === "Enter") planRoute(); }));
$("threshold-input").addEventListener("change", () => { refreshTiles(); if (S.start && S.end) planRoute(); });
["snap-input", "snap-radius", "way-select"].forEach((id) => $(id).addEventListener("change", () => { if (S.start && S.end) planRoute(); }));
