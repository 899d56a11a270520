/* CTMap web map: the route panel. Start and end (typed "x, y" or a place name), objective, single or
 * compare mode, planning through /api/route and /api/compare, and the statistics table.
 */

import { $, S, OBJ, COMPARE_DEFAULT, METRICS, api, errText, fmt, hint, round1, routeOptions, toast } from "./state.js";
import { draw } from "./map.js";
import { drawProfile } from "./profile.js";

export function syncInputs() {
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
export async function planRoute() {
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


// ------------------------------------------------------------------ statistics table
export function renderStats() {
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
$("clear-btn").addEventListener("click", () => { S.start = S.end = null; S.routes = []; syncInputs(); renderStats(); drawProfile(); draw(); hint("Click the map to set the start."); });
["start-input", "end-input"].forEach((id) => $(id).addEventListener("keydown", (e) => { if (e.key === "Enter") planRoute(); }));
$("threshold-input").addEventListener("change", () => { if (S.start && S.end) planRoute(); });
$("snap-input").addEventListener("change", () => { if (S.start && S.end) planRoute(); });
