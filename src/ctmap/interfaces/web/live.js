/* CTMap web map: the twin's facts and live updates. Loading the twin, the base-station controls,
 * obstacles, undo (rollback), the event log, and following versions made by other clients.
 * Writes need the server's token (GET /api/health says "writes": token | anonymous | off): the page
 * asks for it before it shows the live-update controls, keeps it in sessionStorage and sends it as
 * "Authorization: Bearer TOKEN" with every write.
 */

import { $, S, OBJ, api, esc, errText, hint, signed, toast } from "./state.js";
import { draw, loadLayers, mapWrap, obstacleBox, obstacleFeatures, refreshTiles } from "./map.js";
import { planRoute } from "./route.js";

const TOKEN_KEY = "ctmap.apiToken";
let writes = null; // the server's write mode, from /api/health: "token" | "anonymous" | "off"

function authHeaders() {
  const t = sessionStorage.getItem(TOKEN_KEY);
  return writes === "token" && t ? { Authorization: `Bearer ${t}` } : {};
}

/** Show the live-update controls only when writes can be made: anonymous writes, or a token given. */
function gateControls() {
  const unlocked = writes === "anonymous" || (writes === "token" && !!sessionStorage.getItem(TOKEN_KEY));
  if (writes === "off") S.liveOk = false;
  for (const el of [$("bs-table"), $("obstacle-btn").parentElement, $("obstacle-list")]) el.style.display = unlocked ? "" : "none";
  let form = $("token-form");
  if (writes === "token" && !unlocked && !form) {
    form = document.createElement("form"); form.id = "token-form"; form.className = "row small";
    form.innerHTML = `<input id="token-input" type="password" autocomplete="off" placeholder="API token" aria-label="API token for live updates"><button class="primary">Unlock</button>`;
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      const v = $("token-input").value.trim();
      if (v) { sessionStorage.setItem(TOKEN_KEY, v); form.remove(); $("live-note").hidden = true; gateControls(); }
    });
    $("live-note").after(form);
  }
  if (writes === "off") liveUnavailable("Live updates are off: this server has no write token (start it with --token-file FILE).");
}

export async function loadTwin() {
  if (writes === null) {
    try { writes = (await api("/api/health")).writes || "anonymous"; } catch (e) { writes = "anonymous"; }
  }
  S.info = await api("/api/twin");
  renderFacts();
  await loadLayers();
  refreshTiles();
  renderBsTable();
  gateControls();
}

function renderFacts() {
  const i = S.info, g = i.grid;
  $("twin-facts").textContent = `${i.name || "twin"} · ${g.nx}×${g.ny} cells at ${g.cell_size_m} m · ${i.base_stations.length} BS at ${(i.frequency_hz / 1e9).toFixed(2)} GHz · coverage ${(100 * i.coverage_fraction).toFixed(1)}% of walkable cells`;
  $("twin-version").textContent = String(i.version);
}


// ------------------------------------------------------------------ live updates
function renderBsTable() {
  const t = $("bs-table"); t.innerHTML = "";
  for (const bs of S.info.base_stations) {
    const tr = document.createElement("tr");
    const lo = Math.max(-30, Math.round(bs.power_dbm) - 30), hi = Math.min(80, Math.round(bs.power_dbm) + 20);
    tr.innerHTML = `<td class="name">${esc(bs.name)}</td>
      <td><input type="range" min="${lo}" max="${hi}" step="1" value="${bs.power_dbm}" aria-label="${esc(bs.name)} power"> <span class="pw">${bs.power_dbm.toFixed(0)} dBm</span></td>
      <td><label class="switch" title="on / off"><input type="checkbox" ${bs.enabled ? "checked" : ""} aria-label="${esc(bs.name)} on"><span></span></label></td>`;
    const range = tr.querySelector("input[type=range]"), pw = tr.querySelector(".pw"), sw = tr.querySelector("input[type=checkbox]");
    range.addEventListener("input", () => { pw.textContent = `${range.value} dBm`; });
    range.addEventListener("change", () => sendEvents([{ type: "set_power", bs: bs.name, power_dbm: Number(range.value) }], `${bs.name} → ${range.value} dBm`));
    sw.addEventListener("change", () => sendEvents([{ type: sw.checked ? "enable_bs" : "disable_bs", bs: bs.name }], `${bs.name} ${sw.checked ? "on" : "off"}`));
    [range, sw].forEach((el) => { el.disabled = !S.liveOk; });
    t.appendChild(tr);
  }
  $("obstacle-btn").disabled = !S.liveOk;
  $("undo-btn").disabled = !S.liveOk || S.info.version <= 1;
}

export function liveUnavailable(message) {
  S.liveOk = false;
  const n = $("live-note"); n.textContent = message; n.hidden = false;
  renderBsTable();
}

/** Events run as a background job on the server (GET /api/twin/jobs/{id}): the page shows its stage and
 * progress and stays usable meanwhile; only the live-update controls wait for it. */
function sendEvents(events, what) { return sendUpdate("/api/twin/events?background=true", { events }, what); }

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
async function followJob(job, what) {
  const box = $("live-progress"), bar = box.querySelector("progress"), txt = box.querySelector("span");
  box.hidden = false;
  while (true) {
    const left = job.estimated && job.stage === "tracing" && job.estimate_s
      ? `, about ${Math.max(1, Math.round(job.estimate_s - (job.stage_elapsed_s || 0)))} s left (${job.estimate_from === "last update" ? "estimated from the last update" : "a first guess"})` : "";
    bar.value = job.fraction || 0;
    txt.textContent = `${what}: ${job.message}${job.done ? "" : ` · ${Math.round(job.elapsed_s || 0)} s${left}`}`;
    S.job = job;
    if (job.done) break;
    await sleep(400);
    job = await api(`/api/twin/jobs/${encodeURIComponent(job.id)}`);
  }
  box.hidden = true;
  if (job.error) throw Object.assign(new Error(job.error.message), { code: job.error.code, status: job.error.status });
  return job.result;
}

/** POST a live update (events or a rollback) with the routes on screen to re-plan; log what changed. */
async function sendUpdate(path, payload, what) {
  if (!S.liveOk) return;
  const shown = S.start && S.end ? S.routes.filter((r) => r.visible).slice(0, 10) : [];
  const replan = shown.map((r) => ({ start: S.start, end: S.end, objective: r.objective }));
  setBusyLive(true);
  try {
    let out = await api(path, { method: "POST", body: { ...payload, replan }, headers: authHeaders() });
    if (out && out.id && out.stage) out = await followJob(out, what);
    const [buildings] = await Promise.all([api("/api/twin/buildings"), loadTwin()]);
    S.buildings = buildings; renderObstacles();
    let html = `<b>v${out.twin_version}</b> ${esc(what)} · update ${(out.update_s * 1000).toFixed(0)} ms`;
    if (replan.length) {
      html += `, re-plan ${(out.replan_s * 1000).toFixed(0)} ms`;
      for (const row of out.routes) {
        const label = (OBJ[row.objective] || {}).label || row.objective;
        if (row.error) { html += `<br>&nbsp;${label}: ${esc(row.error.code)}`; continue; }
        const dl = row.delta ? row.delta.length_m : 0, ds = row.delta ? row.delta.mean_rss_db || 0 : 0;
        html += `<br>&nbsp;${label}: ${row.changed ? "re-routed" : "same path"}` +
          (row.delta ? `, ${signed(dl, 0)} m, ${signed(ds, 1)} dB mean` : "") +
          (row.blocked_cells ? `, ${row.blocked_cells} cells were blocked` : "");
      }
      await planRoute(); // redraw the shown routes (with their profiles) on the new version
    }
    const line = document.createElement("div"); line.innerHTML = html; $("event-log").prepend(line);
    $("live-sub").textContent = `twin v${out.twin_version}`;
    return out;
  } catch (e) {
    if (e.status === 501 || e.status === 409 || e.status === 403) liveUnavailable(e.message);
    else if (e.status === 401) { sessionStorage.removeItem(TOKEN_KEY); toast(errText(e)); gateControls(); }
    else toast(errText(e));
    renderBsTable(); // restore the controls to the twin's state
  } finally { setBusyLive(false); }
}

function setBusyLive(on) {
  $("live-card").classList.toggle("busy", on);
  $("live-card").querySelectorAll("input, button").forEach((el) => { el.disabled = on || !S.liveOk; });
  if (!on) $("undo-btn").disabled = !S.liveOk || S.info.version <= 1;
}


export async function dropObstacle(w) {
  setPlacing(false);
  const taken = new Set(obstacleFeatures().map((f) => f.properties.name));
  let k = 1; while (taken.has(`obstacle-${k}`)) k++;
  const box = obstacleBox(w), name = `obstacle-${k}`;
  await sendEvents([{ type: "add_obstacle", name, box, material: "metal" }], `${name} dropped at ${box.center_m.join(", ")} m`);
}
export function renderObstacles() {
  const ul = $("obstacle-list"); ul.innerHTML = "";
  for (const f of obstacleFeatures()) {
    const name = f.properties.name, li = document.createElement("li");
    li.innerHTML = `<span>${esc(name)} · ${esc(f.properties.material || "")} · ${f.properties.height_m} m high</span><button class="ghost">remove</button>`;
    li.querySelector("button").addEventListener("click", () => sendEvents([{ type: "remove_obstacle", name }], `${name} removed`));
    ul.appendChild(li);
  }
  draw();
}
export function setPlacing(on) {
  S.placing = on; $("obstacle-btn").classList.toggle("active", on); mapWrap.classList.toggle("placing", on);
  hint(on ? "Click the map to drop the obstacle (Esc cancels)." : "Click or tap the map to set the start.");
  draw();
}

$("obstacle-btn").addEventListener("click", () => setPlacing(!S.placing));
$("undo-btn").addEventListener("click", () => {
  const v = S.info.version - 1;
  sendUpdate("/api/twin/rollback", { version: v }, `undo: maps of v${v} restored`);
});
window.addEventListener("keydown", (e) => { if (e.key === "Escape" && S.placing) setPlacing(false); });

/** Another client may update the twin: when the served version changes, reload and re-plan. */
export async function followVersion() {
  if (S.following || $("live-card").classList.contains("busy") || document.hidden) return;
  S.following = true;
  try {
    const h = await api("/api/health");
    if (S.info && h.twin_version !== S.info.version) {
      const [buildings] = await Promise.all([api("/api/twin/buildings"), loadTwin()]);
      S.buildings = buildings; renderObstacles();
      if (S.start && S.end && S.routes.length) await planRoute();
      $("live-sub").textContent = `twin v${S.info.version}`;
    }
  } catch (e) { /* the server may be restarting; try again at the next tick */ }
  finally { S.following = false; }
}

