/* CTMap web map: the chat panel. A route request in words goes to /api/ask; the answer is shown and
 * its route drawn like a planned one.
 */

import { $, S, OBJ, api, clearToast, esc, errText } from "./state.js";
import { draw, rssAt } from "./map.js";
import { drawProfile } from "./profile.js";
import { renderStats, routeHint, setMode, syncInputs } from "./route.js";

// ------------------------------------------------------------------ chat (/api/ask)
function chatMsg(cls, html) {
  const log = $("chat-log"), div = document.createElement("div");
  div.className = "msg " + cls; div.innerHTML = html; log.appendChild(div); log.scrollTop = log.scrollHeight;
  return div;
}

/** A route dict of `ctmap route --json` (as in /api/ask answers) as a Feature with RSS profile. */
function featureFromRouteDict(rd) {
  const pts = rd.path || [];
  const dist = [0]; for (let i = 1; i < pts.length; i++) dist.push(dist[i - 1] + Math.hypot(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1]));
  return { type: "Feature", geometry: { type: "LineString", coordinates: pts },
    properties: { objective: rd.objective, cost: rd.cost, stats: rd.stats || {}, snap: rd.snap, twin_version: rd.twin_version ?? S.info.version,
      rss_dbm: pts.map((p) => rssAt(p[0], p[1])), distance_m: dist } };
}

$("chat-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const q = $("chat-input").value.trim(); if (!q) return;
  chatMsg("user", esc(q)); $("chat-input").value = "";
  const wait = chatMsg("bot", "…");
  try {
    const out = await api("/api/ask", { method: "POST", body: { query: q, snap: $("snap-input").checked } });
    let html = esc(out.answer || "");
    for (const w of out.warnings || []) html += `<span class="warn">⚠ ${esc(w)}</span>`;
    wait.innerHTML = html || "(no answer)";
    if (out.route && out.route.path) {
      const rq = out.request || {};
      if (rq.start) S.start = rq.start; if (rq.end) S.end = rq.end;
      const f = featureFromRouteDict(out.route);
      S.routes = [{ objective: f.properties.objective, feature: f, visible: true }];
      if (OBJ[f.properties.objective]) $("objective-select").value = f.properties.objective;
      setMode("single", false);
      syncInputs(); renderStats(); drawProfile(); draw(); clearToast(); routeHint();
    }
  } catch (err) { wait.className = "msg bot err"; wait.textContent = errText(err); }
  $("chat-log").scrollTop = $("chat-log").scrollHeight;
});

