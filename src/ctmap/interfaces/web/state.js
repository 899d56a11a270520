/* CTMap web map: the shared state, the constants of the page, the REST client and small helpers.
 * Every other module imports from here; nothing here imports another module of the page.
 * World coordinates are metres in the twin's local frame (x east, y north, origin south-west); dBm.
 */

// ------------------------------------------------------------------ constants
export const OBJ = {
  "shortest":       { label: "Shortest",                      color: "#ff5c7a", chart: "#e11d48" },
  "inverse-signal": { label: "Strongest signal",              color: "#22d3ee", chart: "#0891b2" },
  "widest":         { label: "Best weakest point",            color: "#fb923c", chart: "#ea580c" },
  "coverage":       { label: "Least distance below T",        color: "#c084fc", chart: "#9333ea" },
  "balanced":       { label: "Balanced length and signal",    color: "#f8fafc", chart: "#475569" },
  "paper":          { label: "Paper's Algorithm 1",           color: "#a3e635", chart: "#65a30d" },
};
export const COMPARE_DEFAULT = ["shortest", "inverse-signal"];
// [key, label, unit, decimals, better ("min" | "max" | null), scale, what the row means]
export const METRICS = [
  ["length_m", "Length", "m", 1, "min", 1, "length of the route"],
  ["mean_rss_dbm", "Mean signal", "dBm", 1, "max", 1, "mean received signal strength (RSS) along the route; higher is better"],
  ["min_rss_dbm", "Weakest signal", "dBm", 1, "max", 1, "the lowest RSS on the route"],
  ["p10_rss_dbm", "10th percentile", "dBm", 1, "max", 1, "a tenth of the route has a signal below this"],
  ["std_rss_dbm", "Signal spread", "dB", 1, null, 1, "standard deviation of the RSS along the route"],
  ["cum_power_ratio", "Power vs shortest", "×", 2, "max", 1, "received power summed along the route (linear, mW), over the shortest route's"],
  ["outage_m", "Below T", "m", 1, "min", 1, "metres of the route where the signal is below the threshold T"],
  ["outage_share", "Below T", "%", 1, "min", 100, "share of the route's length below the threshold T"],
  ["handovers", "Handovers", "", 0, "min", 1, "how often the serving base station changes along the route"],
  ["mean_sinr_db", "Mean SINR", "dB", 1, "max", 1, "mean signal to interference and noise ratio along the route"],
];

// ------------------------------------------------------------------ state
export const S = {
  info: null, layers: null, buildings: null, landmarks: [], img: null, layer: "",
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
  clearTimeout(toastTimer); toastTimer = setTimeout(() => { t.hidden = true; }, ok ? 3000 : 9000);
}
/** An error in plain words with what to do (the code word stays in the API's JSON, e.code). */
export function errText(e) {
  const m = String((e && e.message) || e || "").replace(/;? ?pass --snap \(snap=True\) to use it/, "");
  const lead = {
    OutOfBounds: "That point is outside the map.",
    InsideBuilding: "That point is inside a building.",
    NoRoute: "No route joins these two points.",
    NotUnderstood: "I could not read that as a route request.",
    InvalidQuery: "That request could not be used.",
    Network: "The server does not answer. Check that `ctmap serve` is still running, then try again.",
    LiveUpdatesOff: "Live updates are off on this server.",
  }[e && e.code];
  const cutOff = e && e.code === "NoRoute" && m.includes("enclosed area");
  const what = {
    OutOfBounds: "Click inside the map.",
    InsideBuilding: "Click on a street (a coloured cell), or nearer to one.",
    NoRoute: "Pick points on the streets (not in a hatched enclosed area).",
    NotUnderstood: `Try for example: “${S.example || "strongest signal from Building A to Building C"}”.`,
  }[e && e.code];
  if (cutOff) return `That point is cut off from the streets: ${m}`;
  if (!lead) return m || "Something went wrong; try again.";
  if (e.code === "Network") return lead;
  return `${lead} ${m.charAt(0).toUpperCase()}${m.slice(1)}${m.endsWith(".") ? "" : "."}${what ? " " + what : ""}`;
}
export function clearToast() { clearTimeout(toastTimer); $("toast").hidden = true; }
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
  const rad = Number($("snap-radius").value);
  const way = $("way-row") && !$("way-row").hidden ? $("way-select").value : "grid";
  return { snap: $("snap-input").checked, snap_radius: Number.isFinite(rad) && rad > 0 ? Math.min(rad, 500) : 50,
    threshold_dbm: Number.isFinite(thr) ? thr : -100, mode: way };
}
