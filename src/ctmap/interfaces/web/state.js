/* CTMap web map: the shared state, the constants of the page, the REST client and small helpers.
 * Every other module imports from here; nothing here imports another module of the page.
 * World coordinates are metres in the twin's local frame (x east, y north, origin south-west); dBm.
 */

// ------------------------------------------------------------------ constants
export const OBJ = {
  "shortest":       { label: "Shortest",         color: "#ff5c7a", chart: "#e11d48" },
  "inverse-signal": { label: "Strongest signal", color: "#22d3ee", chart: "#0891b2" },
  "widest":         { label: "Widest (max-min)", color: "#fb923c", chart: "#ea580c" },
  "coverage":       { label: "Coverage",         color: "#c084fc", chart: "#9333ea" },
  "balanced":       { label: "Balanced",         color: "#f8fafc", chart: "#475569" },
  "paper":          { label: "Paper Alg. 1",     color: "#a3e635", chart: "#65a30d" },
};
export const COMPARE_DEFAULT = ["shortest", "inverse-signal"];
// [key, label, unit, decimals, better ("min" | "max" | null), scale]
export const METRICS = [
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
export const S = {
  info: null, layers: null, buildings: null, landmarks: [], img: null, layer: "",
  view: { k: 1, ox: 0, oy: 0 }, fitted: false,
  start: null, end: null, mode: "single",
  routes: [],            // [{objective, feature, visible}]
  placing: false,
  profileHover: null, hoverWorld: null, busy: false, liveOk: true,
};
window.ctmap = S; // for tests and the curious

export const $ = (id) => document.getElementById(id);

// ------------------------------------------------------------------ API
export async function api(path, opts = {}) {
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

export function b64bytes(s) {
  const bin = atob(s), u = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) u[i] = bin.charCodeAt(i);
  return u;
}

// ------------------------------------------------------------------ helpers
export function hint(text) { $("mode-hint").textContent = text; }
let toastTimer = null;
export function toast(text, ok = false) {
  const t = $("toast"); t.textContent = text; t.className = "toast" + (ok ? " ok" : ""); t.hidden = false;
  clearTimeout(toastTimer); toastTimer = setTimeout(() => { t.hidden = true; }, ok ? 2500 : 6000);
}
export function errText(e) { return e.code ? `${e.code}: ${e.message}` : String(e.message || e); }
export const round1 = (v) => Math.round(v * 10) / 10;
export const esc = (s) => String(s).replace(/[&<>"']/g, (ch) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[ch]));
export function fmt(v, dec) { return v == null || !Number.isFinite(v) ? "–" : v.toFixed(dec); }
/** A number with its sign, "+0" rather than "-0" once rounded. */
export function signed(v, dec) { const r = Number(v.toFixed(dec)) || 0; return (r >= 0 ? "+" : "") + r.toFixed(dec); }
export function indexAtDistance(dist, d) {
  if (!dist || !dist.length || d > dist[dist.length - 1] + 1e-9) return null;
  let lo = 0, hi = dist.length - 1;
  while (lo < hi) { const m = (lo + hi) >> 1; if (dist[m] < d) lo = m + 1; else hi = m; }
  return lo;
}
export function routeOptions() {
  const thr = Number($("threshold-input").value);
  return { snap: $("snap-input").checked, threshold_dbm: Number.isFinite(thr) ? thr : -100 };
}
