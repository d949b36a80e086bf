// uqvla operator dashboard. Plain JS, no build step, no external assets.
// Data: the service's /v1 routes (polled with backoff) and the /v1/events SSE stream
// (live decisions). Mutations (mark recorded) send the token from sessionStorage.
"use strict";

const POLL_MS = 3000; // steady polling period while the service answers
const MAX_BACKOFF_MS = 15000; // polling / SSE retry ceiling while it does not
const MAX_EPISODES = 12; // live cards kept on screen (open first, then recently closed)
const TOKEN_KEY = "uqvla.dashboard.token";
const POOL_KEY = "uqvla.dashboard.pool";
const COLORS = ["#2563eb", "#d97706", "#059669", "#db2777", "#7c3aed", "#0891b2", "#65a30d", "#dc2626", "#475569", "#ca8a04"];

const state = {
  connected: null, // null = unknown yet, true / false after the first poll
  backoff: POLL_MS,
  model: null,
  pools: [],
  pool: sessionStorage.getItem(POOL_KEY) || "",
  scores: null,
  scoresSig: "",
  taskFilter: "",
  sort: { key: "score", dir: -1 },
  queriesSig: "",
  thresholds: {}, // task_id -> Threshold
  episodes: new Map(), // episode_id -> {episode_id, task_id, status, decisions: []}
  roundsSig: "",
  events: null,
  eventsRetryMs: 1000,
  eventsTimer: null,
};

// ---- helpers ----------------------------------------------------------------------------

const $ = (sel) => document.querySelector(sel);
const esc = (v) => String(v ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
const fmt = (x, digits = 4) => (x === null || x === undefined || Number.isNaN(x) ? "—" : Number(x).toPrecision(digits));
const pct = (x) => (x === null || x === undefined ? "—" : (100 * x).toFixed(1) + " %");
const show = (el, on) => el.classList.toggle("hidden", !on);

class NetworkError extends Error {}

async function api(path, options = {}) {
  let resp;
  try {
    resp = await fetch(path, { cache: "no-store", ...options });
  } catch (err) {
    throw new NetworkError(String(err));
  }
  let body = null;
  const text = await resp.text();
  try { body = text ? JSON.parse(text) : null; } catch { body = { raw: text }; }
  if (!resp.ok) {
    const e = (body && body.error) || {};
    const err = new Error(e.message ? `${e.code}: ${e.message}${e.field ? ` (${e.field})` : ""}` : `HTTP ${resp.status}`);
    err.status = resp.status;
    err.code = e.code;
    throw err;
  }
  return body;
}

function toast(message, bad = false) {
  const el = $("#toast");
  el.textContent = message;
  el.classList.toggle("bad", bad);
  show(el, true);
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => show(el, false), 5000);
}

function ago(iso) {
  const t = Date.parse(iso);
  if (Number.isNaN(t)) return "";
  const s = Math.max(0, (Date.now() - t) / 1000);
  if (s < 60) return `${Math.round(s)} s ago`;
  if (s < 3600) return `${Math.round(s / 60)} min ago`;
  if (s < 86400) return `${(s / 3600).toFixed(1)} h ago`;
  return `${(s / 86400).toFixed(1)} days ago`;
}

function token() { return sessionStorage.getItem(TOKEN_KEY) || ""; }
function authHeaders() { return token() ? { Authorization: `Bearer ${token()}` } : {}; }

// ---- connection banner ------------------------------------------------------------------

function setStatus(kind, text) {
  const el = $("#status");
  el.className = `status status-${kind}`;
  el.textContent = text;
  el.dataset.state = kind;
}

function describeConnection() {
  if (state.connected === false) {
    setStatus("down", `Service unreachable — retrying in ${Math.round(state.backoff / 1000)} s`);
  } else if (!state.model) {
    setStatus("connecting", "Connected, but no ensemble is loaded (not ready)");
  } else {
    const live = state.events && state.events.readyState === EventSource.OPEN ? "live updates on" : "live stream reconnecting";
    setStatus("ok", `Connected · ensemble ${state.model.ensemble_version} · ${live}`);
  }
}

// ---- ensemble & health ------------------------------------------------------------------

async function refreshModel() {
  const ready = await fetch("/readyz", { cache: "no-store" }).then((r) => r.json().then((b) => ({ ok: r.ok, b })), (e) => { throw new NetworkError(String(e)); });
  $("#health").innerHTML = ready.ok ? '<span class="pill ok">ready</span>' : '<span class="pill bad">not ready</span>';
  if (!ready.ok) {
    state.model = null;
    $("#ensemble-version").textContent = "none loaded";
    $("#ensemble-since").textContent = "—";
    $("#ensemble-members").textContent = "—";
    $("#ensemble-spec").textContent = "Load one with uqvla serve --ensemble DIR or POST /v1/admin/reload.";
    return;
  }
  const m = await api("/v1/model");
  const changed = !state.model || state.model.ensemble_version !== m.ensemble_version;
  state.model = m;
  $("#ensemble-version").textContent = m.ensemble_version;
  $("#ensemble-since").innerHTML = `${esc(new Date(m.loaded_at).toLocaleString())}<br><span class="muted">${esc(ago(m.loaded_at))}</span>`;
  const kinds = m.member_kinds || [];
  $("#ensemble-members").innerHTML = `${m.num_members} <span class="muted">× ${esc([...new Set(kinds)].join(", "))}</span>`;
  $("#ensemble-spec").innerHTML =
    `chunk ${m.chunk_len} × action ${m.action_dim} · state ${m.state_dim} · ` +
    `cameras ${esc((m.cameras || []).join(", ") || "none")} ${m.image_size ? esc(m.image_size.join("×")) : ""}` +
    ` · estimators ${esc((m.estimators || []).join(", "))}`;
  const sel = $("#estimator-select");
  if (sel.options.length !== (m.estimators || []).length) {
    const cur = sel.value || "vfd";
    sel.innerHTML = (m.estimators || ["vfd"]).map((e) => `<option${e === cur ? " selected" : ""}>${esc(e)}</option>`).join("");
  }
  if (changed) state.scoresSig = ""; // scores are per version: redraw
}

// ---- tasks & candidate scores -----------------------------------------------------------

async function refreshPools() {
  const data = await api("/v1/pools");
  state.pools = (data && data.pools) || [];
  const sel = $("#pool-select");
  const ids = state.pools.map((p) => p.pool_id);
  if (!ids.includes(state.pool)) state.pool = ids.length ? ids[ids.length - 1] : "";
  const sig = ids.join("\u0000") + "|" + state.pool;
  if (sel.dataset.sig !== sig) {
    sel.innerHTML = state.pools.map((p) => `<option value="${esc(p.pool_id)}"${p.pool_id === state.pool ? " selected" : ""}>${esc(p.pool_id)} (${p.num_candidates})</option>`).join("");
    sel.dataset.sig = sig;
  }
  show($("#task-empty"), !state.pools.length);
  show($("#pool-controls"), !!state.pools.length);
}

async function refreshScores() {
  if (!state.pool || !state.model) {
    state.scores = null;
    renderScores();
    return;
  }
  const tau = Number($("#tau").value);
  const q = new URLSearchParams({ estimator: $("#estimator-select").value || "vfd", tau: Number.isFinite(tau) && tau >= 0 ? tau : 1 });
  state.scores = await api(`/v1/dashboard/pools/${encodeURIComponent(state.pool)}/scores?${q}`);
  renderScores();
}

function renderScores() {
  const s = state.scores;
  const sig = s ? JSON.stringify([s.ensemble_version, s.tau, s.estimator, s.num_scored, s.pool_id, s.pool_created_at, state.taskFilter, state.sort]) + s.candidates.length : "";
  if (sig === state.scoresSig) return;
  state.scoresSig = sig;
  const taskTable = $("#task-table");
  const candTable = $("#candidate-table");
  show(taskTable, !!s);
  show(candTable, !!s);
  show($("#candidate-section"), !!s);
  show($("#task-filter-clear"), !!state.taskFilter);
  if (!s) {
    $("#pool-state").textContent = "";
    $("#candidate-count").textContent = "";
    return;
  }
  $("#pool-state").innerHTML = s.num_scored === s.num_candidates
    ? `<span class="pill ok">scored</span> ${s.num_scored} / ${s.num_candidates} candidates under ${esc(s.ensemble_version)}`
    : `<span class="pill warn">not scored yet</span> ${s.num_scored} / ${s.num_candidates} candidates have ${esc(s.estimator)} scores under ${esc(s.ensemble_version)} — run <code>select</code> on this pool`;
  const maxW = Math.max(1e-12, ...s.tasks.map((t) => t.weight || 0));
  taskTable.tBodies[0].innerHTML = s.tasks.map((t) => `
    <tr data-task="${esc(t.task_id)}" class="${t.task_id === state.taskFilter ? "selected" : ""}">
      <td>${esc(t.task_id)}</td><td>${esc(t.instruction)}</td>
      <td class="num">${t.num_candidates}</td><td class="num">${t.num_scored}</td>
      <td class="num mean">${fmt(t.mean_score)}</td>
      <td class="weight">${t.weight === null ? '<span class="muted">—</span>' :
        `<div class="bar"><div class="track"><div class="fill" style="width:${(100 * t.weight / maxW).toFixed(1)}%"></div></div>${(100 * t.weight).toFixed(1)} %</div>`}</td>
    </tr>`).join("");
  let rows = s.candidates.filter((c) => !state.taskFilter || c.task_id === state.taskFilter);
  const { key, dir } = state.sort;
  rows = rows.slice().sort((a, b) => {
    const x = a[key], y = b[key];
    if (x === null || x === undefined) return 1; // unscored last either way
    if (y === null || y === undefined) return -1;
    return (typeof x === "number" ? x - y : String(x).localeCompare(String(y), undefined, { numeric: true })) * dir;
  });
  $("#candidate-count").textContent = `(${rows.length}${state.taskFilter ? ` of task ${state.taskFilter}` : ""})`;
  const pool = encodeURIComponent(s.pool_id);
  const v = encodeURIComponent(s.pool_created_at || "");
  candTable.tBodies[0].innerHTML = rows.map((c) => `
    <tr><td>${esc(c.candidate_id)}</td><td>${esc(c.task_id)}</td><td>${esc(c.init_state_id)}</td>
      <td class="num">${fmt(c.score)}</td>
      <td><img class="mini" loading="lazy" alt="" src="/v1/dashboard/pools/${pool}/candidates/${encodeURIComponent(c.candidate_id)}/image.png?v=${v}" onerror="this.style.visibility='hidden'"></td></tr>`).join("");
  for (const th of candTable.tHead.querySelectorAll("th[data-key]")) {
    th.classList.toggle("sort-asc", th.dataset.key === key && dir === 1);
    th.classList.toggle("sort-desc", th.dataset.key === key && dir === -1);
  }
}

// ---- queries ----------------------------------------------------------------------------

async function refreshQueries() {
  const [pending, recorded] = await Promise.all([api("/v1/queries?status=pending"), api("/v1/queries?status=recorded")]);
  const p = (pending && pending.queries) || [];
  const r = (recorded && recorded.queries) || [];
  const sig = JSON.stringify([p.map((q) => q.query_id), r.map((q) => q.query_id)]);
  if (sig === state.queriesSig) return; // keep what the operator is typing in the rows
  state.queriesSig = sig;
  $("#query-count").textContent = p.length ? `(${p.length})` : "";
  show($("#query-empty"), !p.length);
  show($("#query-table"), !!p.length);
  $("#query-table").tBodies[0].innerHTML = p.map((q) => `
    <tr data-query="${esc(q.query_id)}">
      <td><img class="thumb" alt="agentview of ${esc(q.candidate_id)}" src="/v1/dashboard/queries/${encodeURIComponent(q.query_id)}/image.png" onerror="this.replaceWith(Object.assign(document.createElement('span'),{className:'muted',textContent:'no image'}))"></td>
      <td>${esc(q.task_id)}</td><td>${esc(q.instruction)}</td><td>${esc(q.init_state_id) || '<span class="muted">—</span>'}</td>
      <td>${esc(q.candidate_id)}</td><td class="num">${fmt(q.score)}</td>
      <td><div class="record"><input class="episode-ref" placeholder="episode ref" title="optional: where the demonstration was saved">
        <button class="primary mark" type="button">Mark recorded</button><span class="err"></span></div></td>
    </tr>`).join("");
  $("#recorded-count").textContent = `(${r.length})`;
  $("#recorded-table").tBodies[0].innerHTML = r.map((q) => `
    <tr data-query="${esc(q.query_id)}"><td>${esc(q.task_id)}</td><td>${esc(q.instruction)}</td><td>${esc(q.init_state_id)}</td>
      <td>${esc(q.candidate_id)}</td><td><span class="pill ok status-recorded">${esc(q.status)}</span></td></tr>`).join("");
}

async function markRecorded(row) {
  const button = row.querySelector("button.mark");
  const err = row.querySelector(".err");
  button.disabled = true;
  err.textContent = "";
  try {
    await api(`/v1/queries/${encodeURIComponent(row.dataset.query)}/recorded`, {
      method: "POST",
      headers: { "Content-Type": "application/json", ...authHeaders() },
      body: JSON.stringify({ episode_ref: row.querySelector(".episode-ref").value.trim() }),
    });
    toast("Query marked recorded");
    state.queriesSig = "";
    await refreshQueries();
  } catch (e) {
    button.disabled = false;
    err.textContent = e.status === 401 ? "needs a token" : e.status === 403 ? "token rejected" : e.message;
    toast(`Could not mark recorded: ${e.message}`, true);
  }
}

// ---- live episodes ----------------------------------------------------------------------

async function refreshEpisodes() {
  const [open, th] = await Promise.all([api("/v1/episodes?status=open&include_decisions=true"), api("/v1/thresholds")]);
  state.thresholds = Object.fromEntries(((th && th.thresholds) || []).map((t) => [t.task_id, t]));
  const seen = new Set();
  for (const ep of (open && open.episodes) || []) {
    seen.add(ep.episode_id);
    state.episodes.set(ep.episode_id, { ...ep, decisions: ep.decisions || [] });
  }
  for (const [id, ep] of state.episodes) if (!seen.has(id) && ep.status !== "closed") ep.status = "closed";
  renderEpisodes();
}

function onDecision(ev) {
  let ep = state.episodes.get(ev.episode_id);
  if (!ep) {
    ep = { episode_id: ev.episode_id, task_id: ev.task_id, status: "open", decisions: [] };
    state.episodes.set(ev.episode_id, ep);
  }
  // the next poll may already have brought this decision: the store and the event share created_at
  if (ep.decisions.some((d) => d.created_at === ev.created_at && d.step === (ev.step || 0))) return;
  ep.decisions.push({ step: ev.step || 0, vfd: ev.vfd, scores: ev.scores || {}, alarm: !!ev.alarm, created_at: ev.created_at });
  scheduleEpisodes();
}

function scheduleEpisodes() {
  if (scheduleEpisodes.pending) return;
  scheduleEpisodes.pending = true;
  requestAnimationFrame(() => { scheduleEpisodes.pending = false; renderEpisodes(); });
}

function windowed(values, w) {
  if (w <= 1) return values;
  return values.map((_, i) => values.slice(Math.max(0, i - w + 1), i + 1).reduce((a, b) => a + b, 0));
}

function traceSvg(ep, th) {
  const W = 600, H = 170, L = 48, R = 12, T = 12, B = 24;
  const est = th ? th.estimator : "vfd";
  const raw = ep.decisions.map((d) => (d.scores && d.scores[est] !== undefined ? d.scores[est] : d.vfd));
  const vals = windowed(raw, th ? th.window : 1);
  const n = vals.length;
  // A threshold far above the trace would flatten it: then keep the data's scale and say so.
  const dataMax = Math.max(1e-9, ...vals);
  const offScale = th && th.threshold > 3 * dataMax;
  const ymax = Math.max(dataMax, th && !offScale ? th.threshold : 0) * 1.12;
  const x = (i) => L + (n <= 1 ? 0 : (i / (n - 1)) * (W - L - R));
  const y = (v) => T + (1 - v / ymax) * (H - T - B);
  const pts = vals.map((v, i) => `${x(i).toFixed(1)},${y(v).toFixed(1)}`).join(" ");
  const dots = vals.map((v, i) => {
    const d = ep.decisions[i];
    return `<circle class="trace-dot${d.alarm ? " alarm" : ""}" cx="${x(i).toFixed(1)}" cy="${y(v).toFixed(1)}" r="${d.alarm ? 4.5 : 2.5}"><title>step ${d.step}: ${fmt(v)}${d.alarm ? " — ALARM" : ""}</title></circle>`;
  }).join("");
  const ty = th && !offScale ? y(th.threshold).toFixed(1) : 0;
  const thrLine = th && !offScale ? `<line class="threshold-line" x1="${L}" x2="${W - R}" y1="${ty}" y2="${ty}"></line>` : "";
  const thrLabel = !th ? "" : offScale
    ? `<text class="threshold-label" x="${W - R}" y="${T + 8}" text-anchor="end">threshold ${fmt(th.threshold, 3)} ↑ (off scale)</text>`
    : `<text class="threshold-label" x="${W - R}" y="${(ty - 4).toFixed(1)}" text-anchor="end">threshold ${fmt(th.threshold, 3)}</text>`;
  const first = ep.decisions.length ? ep.decisions[0].step : 0;
  const last = ep.decisions.length ? ep.decisions[n - 1].step : 0;
  return `<svg viewBox="0 0 ${W} ${H}" preserveAspectRatio="none" data-points="${n}" role="img" aria-label="score trace of ${esc(ep.episode_id)}">
    <line class="axis" x1="${L}" x2="${L}" y1="${T}" y2="${H - B}"></line><line class="axis" x1="${L}" x2="${W - R}" y1="${H - B}" y2="${H - B}"></line>
    <text class="axis-label" x="${L - 6}" y="${T + 8}" text-anchor="end">${fmt(ymax, 2)}</text>
    <text class="axis-label" x="${L - 6}" y="${H - B}" text-anchor="end">0</text>
    <text class="axis-label" x="${L}" y="${H - 6}">step ${first}</text>
    <text class="axis-label" x="${W - R}" y="${H - 6}" text-anchor="end">step ${last}</text>
    ${thrLine}<polyline class="trace-line" points="${pts}"></polyline>${dots}${thrLabel}</svg>`;
}

function renderEpisodes() {
  const list = [...state.episodes.values()].sort((a, b) => (a.status === "open" ? 0 : 1) - (b.status === "open" ? 0 : 1));
  while (list.length > MAX_EPISODES) state.episodes.delete(list.pop().episode_id);
  show($("#episode-empty"), !list.length);
  const box = $("#episode-list");
  box.innerHTML = list.map((ep) => {
    const th = state.thresholds[ep.task_id];
    const alarms = ep.decisions.filter((d) => d.alarm);
    const est = th ? `${th.estimator}${th.window > 1 ? ` (window ${th.window})` : ""}` : "vfd";
    const badge = alarms.length
      ? `<span class="pill bad alarm-badge">ALARM · first at step ${alarms[0].step} (${alarms.length}×)</span>`
      : th ? '<span class="pill ok">below threshold</span>' : '<span class="pill grey">no threshold for this task</span>';
    const closed = ep.status === "closed" ? `<span class="pill grey">closed</span>` : "";
    return `<article class="episode${alarms.length ? " alarm" : ""}${ep.status === "closed" ? " closed" : ""}" data-episode-id="${esc(ep.episode_id)}">
      <header><span class="eid">${esc(ep.episode_id)}</span><span>${badge} ${closed}</span></header>
      <div class="muted">task ${esc(ep.task_id || "—")} · ${ep.decisions.length} decisions · ${esc(est)}${th ? ` · threshold ${fmt(th.threshold, 3)}` : ""}</div>
      ${traceSvg(ep, th)}</article>`;
  }).join("");
}

// ---- round history ----------------------------------------------------------------------

function lineChart(svg, series, { ymin = 0, ymax = null, xs = [], asPct = false }) {
  const W = 560, H = 240, L = 50, R = 110, T = 12, B = 40;
  const all = series.flatMap((s) => s.points.map((p) => p[1]));
  const top = ymax !== null ? ymax : Math.max(1e-9, ...all) * 1.1;
  const x0 = Math.min(...xs), x1 = Math.max(...xs);
  const x = (v) => L + (x1 === x0 ? (W - L - R) / 2 : ((v - x0) / (x1 - x0)) * (W - L - R));
  const y = (v) => T + (1 - (v - ymin) / (top - ymin)) * (H - T - B);
  const lab = (v) => (asPct ? `${Math.round(100 * v)}%` : fmt(v, 2));
  let out = `<line class="axis" x1="${L}" x2="${L}" y1="${T}" y2="${H - B}"></line><line class="axis" x1="${L}" x2="${W - R}" y1="${H - B}" y2="${H - B}"></line>`;
  for (const v of [ymin, (ymin + top) / 2, top]) out += `<text class="axis-label" x="${L - 6}" y="${(y(v) + 4).toFixed(1)}" text-anchor="end">${lab(v)}</text>`;
  for (const v of xs) out += `<text class="axis-label" x="${x(v).toFixed(1)}" y="${H - B + 16}" text-anchor="middle">${v}</text>`;
  out += `<text class="axis-label" x="${(W - R + L) / 2}" y="${H - 4}" text-anchor="middle">round</text>`;
  series.forEach((s, i) => {
    const pts = s.points.map(([a, b]) => `${x(a).toFixed(1)},${y(b).toFixed(1)}`).join(" ");
    out += `<polyline fill="none" stroke="${s.color}" stroke-width="${s.bold ? 3.5 : 1.8}" points="${pts}"></polyline>`;
    out += s.points.map(([a, b]) => `<circle cx="${x(a).toFixed(1)}" cy="${y(b).toFixed(1)}" r="${s.bold ? 3.5 : 2.5}" fill="${s.color}"><title>${esc(s.name)} round ${a}: ${lab(b)}</title></circle>`).join("");
    out += `<text class="legend" x="${W - R + 8}" y="${T + 10 + i * 14}" fill="${s.color}" font-weight="${s.bold ? 700 : 400}">${esc(s.name)}</text>`;
  });
  svg.innerHTML = out;
}

async function refreshRounds() {
  const data = await api("/v1/dashboard/rounds");
  const sig = JSON.stringify(data);
  if (sig === state.roundsSig) return;
  state.roundsSig = sig;
  const rounds = data.rounds || [];
  const errs = data.errors || [];
  const errBox = $("#rounds-errors");
  errBox.innerHTML = errs.map((e) => `<div>${esc(e.path)}: ${esc(e.message)}</div>`).join("");
  show(errBox, !!errs.length);
  $("#rounds-empty").innerHTML = data.runs_dir === null
    ? "No runs folder configured: start the service with <code>UQVLA_DASHBOARD_RUNS_DIR=&lt;controller runs folder&gt;</code>."
    : `No round manifests yet in <code>${esc(data.runs_dir)}</code> (expects <code>round_XXX/manifest.json</code>).`;
  show($("#rounds-empty"), !rounds.length);
  show($("#rounds-body"), !!rounds.length);
  if (!rounds.length) return;
  const tasks = [...new Set(rounds.flatMap((r) => [...Object.keys(r.per_task_success), ...Object.keys(r.per_task_uncertainty)]))].sort();
  const color = (t) => COLORS[tasks.indexOf(t) % COLORS.length];
  const xs = rounds.map((r) => r.round);
  const succ = tasks.map((t) => ({ name: t, color: color(t), points: rounds.filter((r) => t in r.per_task_success).map((r) => [r.round, r.per_task_success[t]]) }));
  succ.push({ name: "macro", color: "#111827", bold: true, points: rounds.filter((r) => r.macro_success !== null).map((r) => [r.round, r.macro_success]) });
  lineChart($("#rounds-success"), succ, { ymin: 0, ymax: 1, xs, asPct: true });
  const unc = tasks.map((t) => ({ name: t, color: color(t), points: rounds.filter((r) => t in r.per_task_uncertainty).map((r) => [r.round, r.per_task_uncertainty[t]]) }));
  lineChart($("#rounds-uncertainty"), unc.filter((s) => s.points.length), { ymin: 0, xs });
  const table = $("#rounds-table");
  table.tHead.innerHTML = `<tr><th>Round</th><th>Version</th><th class="num">Demos</th><th class="num">Macro success</th>${tasks.map((t) => `<th class="num">${esc(t)} success</th>`).join("")}${tasks.map((t) => `<th class="num">${esc(t)} U</th>`).join("")}</tr>`;
  table.tBodies[0].innerHTML = rounds.map((r) => `<tr data-round="${r.round}"><td>${r.round}</td><td>${esc(r.ensemble_version)}</td><td class="num">${r.num_demos ?? "—"}</td>
    <td class="num macro"><b>${pct(r.macro_success)}</b></td>${tasks.map((t) => `<td class="num">${pct(r.per_task_success[t])}</td>`).join("")}
    ${tasks.map((t) => `<td class="num">${fmt(r.per_task_uncertainty[t], 3)}</td>`).join("")}</tr>`).join("");
}

// ---- live stream (SSE) ------------------------------------------------------------------

function connectEvents() {
  clearTimeout(state.eventsTimer);
  if (state.events) state.events.close();
  const es = new EventSource("/v1/events");
  state.events = es;
  es.onopen = () => { state.eventsRetryMs = 1000; describeConnection(); refreshAll(); };
  es.addEventListener("decision", (m) => onDecision(JSON.parse(m.data)));
  es.addEventListener("queries", () => { state.queriesSig = ""; refreshQueries().catch(() => {}); refreshScores().catch(() => {}); });
  es.addEventListener("episode_closed", (m) => {
    const ev = JSON.parse(m.data);
    const ep = state.episodes.get(ev.episode_id);
    if (ep) { ep.status = "closed"; scheduleEpisodes(); }
  });
  es.addEventListener("reload", () => refreshAll());
  es.onerror = () => {
    describeConnection();
    // The browser retries by itself while readyState is CONNECTING; once CLOSED (the server
    // answered with an error, e.g. during shutdown) it gives up, so retry with backoff here.
    if (es.readyState === EventSource.CLOSED) {
      state.eventsTimer = setTimeout(connectEvents, state.eventsRetryMs);
      state.eventsRetryMs = Math.min(MAX_BACKOFF_MS, state.eventsRetryMs * 2);
    }
  };
}

// ---- polling loop -----------------------------------------------------------------------

async function refreshAll() {
  await refreshModel();
  await refreshPools();
  await Promise.all([refreshScores(), refreshQueries(), refreshEpisodes(), refreshRounds()]);
}

async function poll() {
  try {
    await refreshAll();
    const wasDown = state.connected === false;
    state.connected = true;
    state.backoff = POLL_MS;
    if (wasDown || !state.events || state.events.readyState === EventSource.CLOSED) connectEvents();
  } catch (e) {
    if (e instanceof NetworkError || e.status === 502 || e.status === 503) {
      state.backoff = state.connected === false ? Math.min(MAX_BACKOFF_MS, state.backoff * 2) : 1000;
      state.connected = false;
    } else {
      toast(e.message, true); // a real error answer: show it, keep polling normally
    }
  }
  describeConnection();
  setTimeout(poll, state.connected === false ? state.backoff : POLL_MS);
}

// ---- wiring -----------------------------------------------------------------------------

function init() {
  const input = $("#token");
  input.value = token();
  const tokenState = () => { $("#token-state").textContent = token() ? "token set" : "no token"; };
  tokenState();
  $("#token-form").addEventListener("submit", (e) => {
    e.preventDefault();
    if (input.value) sessionStorage.setItem(TOKEN_KEY, input.value);
    else sessionStorage.removeItem(TOKEN_KEY);
    tokenState();
    toast(token() ? "Token saved for this tab" : "Token cleared");
  });
  $("#pool-select").addEventListener("change", (e) => {
    state.pool = e.target.value;
    state.taskFilter = "";
    sessionStorage.setItem(POOL_KEY, state.pool);
    refreshScores().catch((err) => toast(err.message, true));
  });
  for (const id of ["#tau", "#estimator-select"]) $(id).addEventListener("change", () => refreshScores().catch((err) => toast(err.message, true)));
  $("#task-table").addEventListener("click", (e) => {
    const tr = e.target.closest("tr[data-task]");
    if (!tr) return;
    state.taskFilter = state.taskFilter === tr.dataset.task ? "" : tr.dataset.task;
    renderScores();
  });
  $("#task-filter-clear").addEventListener("click", () => { state.taskFilter = ""; renderScores(); });
  $("#candidate-table").tHead.addEventListener("click", (e) => {
    const th = e.target.closest("th[data-key]");
    if (!th) return;
    const key = th.dataset.key;
    state.sort = { key, dir: state.sort.key === key ? -state.sort.dir : key === "score" ? -1 : 1 };
    renderScores();
  });
  $("#query-table").addEventListener("click", (e) => {
    const b = e.target.closest("button.mark");
    if (b) markRecorded(b.closest("tr"));
  });
  poll();
}

init();
