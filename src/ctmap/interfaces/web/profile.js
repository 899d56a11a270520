/* CTMap web map: the RSS-along-the-route chart, linked to the map (hovering it marks the point on
 * every shown route).
 */

import { $, S, OBJ, fmt, indexAtDistance, routeOptions } from "./state.js";
import { drawMarks as draw } from "./map.js";

// ------------------------------------------------------------------ RSS profile chart
const profile = $("profile"), pctx = profile.getContext("2d");
const PAD = { l: 40, r: 10, t: 10, b: 26 };

function profileGeometry() {
  const vis = S.routes.filter((r) => r.visible);
  const L = S.layers;
  const thr = routeOptions().threshold_dbm;
  let xmax = 1, lo = Math.min(L ? L.scale.vmin_dbm : -120, thr - 5), hi = L ? L.scale.vmax_dbm : -40;
  for (const r of vis) {
    const p = r.feature.properties;
    xmax = Math.max(xmax, p.distance_m[p.distance_m.length - 1] || 0);
    for (const v of p.rss_dbm) if (v != null && v > hi) hi = v;
  }
  lo = Math.floor(lo / 10) * 10; hi = Math.ceil(hi / 10) * 10;
  const W = profile.clientWidth, H = profile.clientHeight;
  const X = (d) => PAD.l + d / xmax * (W - PAD.l - PAD.r);
  const Y = (v) => PAD.t + (hi - Math.max(lo, Math.min(hi, v))) / (hi - lo) * (H - PAD.t - PAD.b);
  return { vis, thr, xmax, lo, hi, W, H, X, Y };
}

export function drawProfile() {
  const dpr = window.devicePixelRatio || 1;
  profile.width = Math.round(profile.clientWidth * dpr); profile.height = Math.round(profile.clientHeight * dpr);
  pctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const g = profileGeometry(), c = pctx;
  c.clearRect(0, 0, g.W, g.H);
  c.font = "11px system-ui, sans-serif"; c.fillStyle = "#64748b"; c.strokeStyle = "#e2e8f0"; c.lineWidth = 1;
  if (!g.vis.length) { c.textAlign = "center"; c.textBaseline = "middle"; c.fillText("RSS vs distance appears here", g.W / 2, g.H / 2); return; }
  c.textAlign = "right"; c.textBaseline = "middle";
  for (let v = g.lo; v <= g.hi; v += 10) {
    const y = g.Y(v); c.beginPath(); c.moveTo(PAD.l, y); c.lineTo(g.W - PAD.r, y); c.stroke(); c.fillText(String(v), PAD.l - 5, y);
  }
  const xstep = niceStep(g.xmax / 5);
  c.textAlign = "center"; c.textBaseline = "top";
  for (let d = 0; d <= g.xmax + 1e-9; d += xstep) { const x = g.X(d); c.fillRect(x, g.H - PAD.b, 1, 4); c.fillText(String(Math.round(d)), x, g.H - PAD.b + 5); }
  c.textAlign = "right"; c.fillText("distance (m)", g.W - PAD.r, g.H - 11);
  c.save(); c.translate(10, PAD.t + (g.H - PAD.t - PAD.b) / 2); c.rotate(-Math.PI / 2); c.textAlign = "center"; c.fillText("RSS (dBm)", 0, 0); c.restore();
  // threshold
  c.save(); c.setLineDash([5, 4]); c.strokeStyle = "#dc2626"; c.beginPath(); c.moveTo(PAD.l, g.Y(g.thr)); c.lineTo(g.W - PAD.r, g.Y(g.thr)); c.stroke(); c.restore();
  c.fillStyle = "#dc2626"; c.textAlign = "left"; c.textBaseline = "bottom"; c.fillText(`T = ${g.thr} dBm`, PAD.l + 4, g.Y(g.thr) - 2);
  // series
  for (const r of g.vis) {
    const p = r.feature.properties; c.beginPath();
    p.rss_dbm.forEach((v, i) => { const x = g.X(p.distance_m[i]), y = g.Y(v == null ? g.lo : v); i ? c.lineTo(x, y) : c.moveTo(x, y); });
    c.strokeStyle = OBJ[r.objective].chart; c.lineWidth = 1.8; c.stroke();
  }
  if (S.profileHover != null) {
    const x = g.X(S.profileHover); c.strokeStyle = "#0f172a"; c.lineWidth = 1; c.beginPath(); c.moveTo(x, PAD.t); c.lineTo(x, g.H - PAD.b); c.stroke();
    let ty = PAD.t + 2; c.textBaseline = "top";
    for (const r of g.vis) {
      const i = indexAtDistance(r.feature.properties.distance_m, S.profileHover); if (i == null) continue;
      const v = r.feature.properties.rss_dbm[i];
      const label = `${OBJ[r.objective].label}: ${fmt(v, 1)} dBm`;
      const left = x + 6 + c.measureText(label).width < g.W - PAD.r;
      c.textAlign = left ? "left" : "right"; c.fillStyle = OBJ[r.objective].chart;
      c.fillText(label, left ? x + 6 : x - 6, ty); ty += 13;
    }
  }
}
function niceStep(raw) { const p = Math.pow(10, Math.floor(Math.log10(Math.max(raw, 1e-9)))); return [1, 2, 5, 10].map((f) => f * p).find((v) => v >= raw) || p; }
profile.addEventListener("mousemove", (e) => {
  const g = profileGeometry(); if (!g.vis.length) return;
  const d = (e.offsetX - PAD.l) / (g.W - PAD.l - PAD.r) * g.xmax;
  S.profileHover = d >= 0 && d <= g.xmax ? d : null; drawProfile(); draw();
});
profile.addEventListener("mouseleave", () => { S.profileHover = null; drawProfile(); draw(); });
