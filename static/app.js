// flowviz dashboard: every number and image comes from the REST API (docs/app.md).
// All shared state (frame, sequence, weights, finetune settings, model, jobs) reaches this
// page through one change feed, GET /api/changes (a long-poll: followChanges); the page
// writes with PUT/POST and lets the feed bring the result back, as it does the viewer's.
"use strict";

const $ = (id) => document.getElementById(id);
const ui = {
  seq: null, frame: 0, frames: 1, playing: false, version: 0, modelVersion: 0,
  weightsRev: 0, pendingFrame: null, putting: false, viewNames: [], cursor: null, showWeights: null,
  cameraViews: [], cameraFlow: null,  // null: the server's default, camera_flows[0]
};

async function api(method, url, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(url, opts);
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = { detail: text }; }
  if (!r.ok) {
    const d = data && data.detail;
    // a validation error's detail is a list: show its messages, not the JSON
    const listed = Array.isArray(d) ? d.map((x) => (x && x.msg) ? `${(x.loc || []).slice(1).join(".") || "request"}: ${x.msg}` : JSON.stringify(x)).join("; ") : null;
    const err = new Error(typeof d === "string" ? d : listed || JSON.stringify(d));
    err.status = r.status;
    throw err;
  }
  return data;
}

const fmt = (v) => (v === null || v === undefined ? "—" : Math.abs(v) >= 1e4 || (Math.abs(v) < 1e-3 && v !== 0) ? v.toExponential(3) : (+v).toFixed(4));

function table(rows, head) {
  const h = head ? `<tr>${head.map((c) => `<th>${c}</th>`).join("")}</tr>` : "";
  return `<table>${h}${rows.map((r) => `<tr>${r.map((c) => `<td>${c}</td>`).join("")}</tr>`).join("")}</table>`;
}

// ---------------------------------------------------------------- navigation & sync
function setFrameControls(cur) {
  ui.seq = cur.seq; ui.frame = cur.frame; ui.frames = cur.frames; ui.playing = cur.playing; ui.version = cur.version;
  const slider = $("frame");
  slider.max = String(Math.max(cur.frames - 1, 1));
  if (ui.pendingFrame === null) slider.value = String(cur.frame);
  $("play").textContent = cur.playing ? "Pause" : "Play";
  if (document.activeElement !== $("fps")) $("fps").value = String(cur.fps);
  $("frame-label").textContent = `frame ${cur.frame} / ${cur.frames - 1}`;
  $("seq").value = cur.seq;
}

async function putCurrent(update) {
  try {
    const cur = await api("PUT", "/api/current", update);
    const changed = cur.version !== ui.version;
    if (cur.seq !== ui.seq) await switchSequence(cur.seq);
    setFrameControls(cur);
    if (changed) await loadFrame();
  } catch (e) { showError(e); }
}

// Slider drags send only the latest frame, one request at a time.
async function requestFrame(i) {
  ui.pendingFrame = i;
  if (ui.putting) return;
  ui.putting = true;
  while (ui.pendingFrame !== null) {
    const f = ui.pendingFrame;
    ui.pendingFrame = null;
    await putCurrent({ frame: f });
  }
  ui.putting = false;
}

// ---------------------------------------------------------------- the change feed
// One long-poll, GET /api/changes?after=CURSOR, brings every piece of shared state (the
// frame and sequence, loss weights, finetune settings, model version, finetune job, long
// jobs), whoever changed it: this page, the viewer or another client of the API.
async function followChanges() {
  for (;;) {
    let d;
    try {
      const after = ui.cursor === null ? "" : `after=${ui.cursor}&`;
      d = await api("GET", `/api/changes?${after}timeout=20`);
    } catch (e) {
      await new Promise((r) => setTimeout(r, 1000));
      continue;
    }
    ui.cursor = d.cursor;
    if (d.closing) { $("model-line").textContent = "the server stopped"; return; }
    try { await applyChanges(d); } catch (e) { showError(e); }
  }
}

async function applyChanges(d) {
  const changed = new Set(d.changed);
  let reload = false;
  if (changed.has("current") && d.current.version !== ui.version) {
    if (d.current.seq !== ui.seq) await switchSequence(d.current.seq);
    setFrameControls(d.current);
    reload = true;
  }
  if (changed.has("weights") && d.revisions.weights !== ui.weightsRev) {
    ui.weightsRev = d.revisions.weights;
    if (ui.showWeights) ui.showWeights(d.loss_weights);
    reload = true;
  }
  if (changed.has("finetune_settings")) showFinetuneSettings(d.finetune_settings);
  if (changed.has("model") && d.model.version !== ui.modelVersion) {
    showModel(d.model);
    reload = true;
  } else if (changed.has("model")) showModel(d.model);
  if (changed.has("job") && d.job) {
    showJob(d.job);
    $("ft-run").disabled = !["done", "failed", "discarded"].includes(d.job.state);
  }
  if (reload) await loadFrame();
  else if (changed.has("work")) {
    const job = d.work.find((j) => j.kind === "trajectory" && j.seq === ui.seq);
    if (job) { await drawTrajectory(); showTrajectoryJob(job); }
  }
}

async function switchSequence(seq) {
  ui.seq = seq;
  const detail = await api("GET", `/api/sequences/${seq}`);
  buildViews(detail.views);
  buildCameraViews(detail);
}

function showTrajectoryJob(job) {
  if (["done", "failed", "cancelled"].includes(job.state)) return;
  $("traj-status").textContent += ` · computing pair ${job.done}/${job.total}`;
}

function showFinetuneSettings(ft) {
  for (const [id, v] of [["ft-steps", ft.steps], ["ft-lr", ft.lr], ["ft-sigma", ft.sigma_cells]]) {
    if (document.activeElement !== $(id)) $(id).value = v;
  }
}

// ---------------------------------------------------------------- frame content
function viewUrl(name) {
  return `/api/sequences/${ui.seq}/frames/${ui.frame}/views/${name}.png?m=${ui.modelVersion}&w=${ui.weightsRev}`;
}

function buildViews(names) {
  ui.viewNames = names;
  $("views").innerHTML = names.map((n) => `<figure class="view"><img id="view-${n}" alt="${n}" data-view="${n}"><figcaption>${n}</figcaption></figure>`).join("");
}

// Camera views (GET .../camera/{view}.png): frame i's image, the pair's optical flow and
// masks; only for sequences with camera images (detail.camera_views non-empty). The flows
// are detail.camera_flows, the default first: "model" (the server's camera network) only
// when the server has one, then "dis" and "gt" (the twin only).
const CAMERA_CAPTIONS = {
  image: "image (frame i)", optical_flow: "optical flow (i-1 → i)",
  reference_mask: "reference mask (white = on its epipolar line)", motion_mask: "static mask (white = static)",
};
const cameraCaption = (n) => (n === "motion_mask" && ui.cameraFlow === "model")
  ? "learned motion mask (white = static)" : (CAMERA_CAPTIONS[n] || n);

function buildCameraViews(detail) {
  ui.cameraViews = detail.camera_views || [];
  $("camera-section").hidden = ui.cameraViews.length === 0;
  const flows = detail.camera_flows || [];
  if (!flows.includes(ui.cameraFlow)) ui.cameraFlow = flows[0] || null;  // the default first
  $("camera-flow").innerHTML = flows.map((f) => `<option value="${f}"${f === ui.cameraFlow ? " selected" : ""}>${f}</option>`).join("");
  $("camera-views").innerHTML = ui.cameraViews.map((n) =>
    `<figure class="view"><img id="camera-${n}" alt="camera ${n}"><figcaption>${cameraCaption(n)}</figcaption></figure>`).join("");
}

function loadCameraViews(frame) {
  if (!ui.cameraViews.length) return;
  $("camera-views").style.opacity = frame === 0 ? "0.25" : "1";
  if (frame === 0) return;
  for (const n of ui.cameraViews) {
    const img = $(`camera-${n}`);
    img.onerror = () => { img.nextElementSibling.textContent = `${cameraCaption(n)}: not available`; };
    img.nextElementSibling.textContent = cameraCaption(n);
    img.src = `/api/sequences/${ui.seq}/frames/${frame}/camera/${n}.png?flow=${ui.cameraFlow}`;
  }
}

async function loadFrame() {
  const frame = ui.frame;
  loadCameraViews(frame);
  if (frame === 0) {
    $("no-pair").hidden = false;
    $("views").style.opacity = "0.25";
    $("numbers").innerHTML = "<p>frame 0 has no pair</p>";
    $("boxes").textContent = "";
    $("pair-label").textContent = "";
    drawTrajectory();
    return;
  }
  $("no-pair").hidden = true;
  $("views").style.opacity = "1";
  let result;
  try {
    result = await api("GET", `/api/sequences/${ui.seq}/frames/${frame}/result`);
  } catch (e) { showError(e); return; }
  if (frame !== ui.frame) return; // moved on meanwhile
  ui.modelVersion = result.model_version;
  $("pair-label").textContent = `pair (${result.pair[0]}, ${result.pair[1]})`;
  for (const n of ui.viewNames) {
    const img = $(`view-${n}`);
    const available = result.views.includes(n);
    img.parentElement.hidden = !available;
    if (available) img.src = viewUrl(n);
  }
  renderNumbers(result);
  loadBoxes(frame);
  drawTrajectory();
}

function renderNumbers(r) {
  const t = r.transform;
  const rows = [
    ["yaw (deg)", fmt(t.yaw_deg)],
    ["t x, y (m)", `${fmt(t.translation_m[0])}, ${fmt(t.translation_m[1])}`],
  ];
  if (r.reference_T_2_from_1) {
    const R = r.reference_T_2_from_1;
    rows.push(["reference yaw (deg)", fmt((Math.atan2(R[1][0], R[0][0]) * 180) / Math.PI)]);
    rows.push(["reference t x, y (m)", `${fmt(R[0][3])}, ${fmt(R[1][3])}`]);
  }
  const losses = Object.entries(r.losses).map(([k, v]) => [k, fmt(v)]);
  const metrics = Object.entries(r.metrics).map(([k, v]) => [k, fmt(v)]);
  const times = Object.entries(r.timings_ms).map(([k, v]) => [k, fmt(v)]);
  $("numbers").innerHTML =
    `<b>fitted T_2_from_1</b>${table(rows)}<b>losses</b>${table(losses)}<b>metrics</b>${table(metrics)}${r.metrics_note ? `<div class="dim" id="metrics-note">${r.metrics_note}</div>` : ""}<b>timings (ms)</b>${table(times)}<div class="dim">model v${r.model_version}</div>`;
}

async function loadBoxes(frame) {
  try {
    const b = await api("GET", `/api/sequences/${ui.seq}/frames/${frame}/boxes`);
    const ids = (list) => list.map((x) => `${x.cls} ${x.track_id}`).join(", ") || "none";
    $("boxes").innerHTML = table([
      ['<span style="color:#2870ff">last</span>', b.last.length, ids(b.last)],
      ['<span style="color:#ff2828">current</span>', b.current.length, ids(b.current)],
      ['<span style="color:#28dc5a">propagated</span>', b.propagated.length, ids(b.propagated)],
    ], ["set", "n", "tracks"]);
  } catch (e) { $("boxes").textContent = e.message; }
}

// ---------------------------------------------------------------- trajectory
async function drawTrajectory() {
  let t;
  try { t = await api("GET", `/api/sequences/${ui.seq}/trajectory`); } catch (e) { return; }
  const cv = $("trajectory");
  const ctx = cv.getContext("2d");
  ctx.clearRect(0, 0, cv.width, cv.height);
  const tracks = [t.reference, t.kiss_icp, t.estimated].filter((x) => x && x.positions.length);
  const pts = tracks.flatMap((tr) => tr.positions);
  if (!pts.length) return;
  // Top view like the grid images: x (forward) up, y (left) left.
  let minX = Math.min(...pts.map((p) => p[0])), maxX = Math.max(...pts.map((p) => p[0]));
  let minY = Math.min(...pts.map((p) => p[1])), maxY = Math.max(...pts.map((p) => p[1]));
  const span = Math.max(maxX - minX, maxY - minY, 1.0) * 1.1;
  const cx = (minX + maxX) / 2, cy = (minY + maxY) / 2;
  const s = Math.min(cv.width, cv.height) / span;
  const toPx = (p) => [cv.width / 2 - (p[1] - cy) * s, cv.height / 2 - (p[0] - cx) * s];
  const line = (tr, colour, width) => {
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.beginPath();
    tr.positions.forEach((p, k) => { const [u, v] = toPx(p); if (k) ctx.lineTo(u, v); else ctx.moveTo(u, v); });
    ctx.stroke();
  };
  if (t.reference) line(t.reference, "#bbbbbb", 2);
  if (t.kiss_icp) line(t.kiss_icp, "#4dabf7", 2);  // without poses: KISS-ICP beside the network
  line(t.estimated, "#ff9f1a", 2);
  const mark = (tr, colour) => {
    const k = tr.frames.indexOf(ui.frame);
    if (k < 0) return;
    const [u, v] = toPx(tr.positions[k]);
    ctx.fillStyle = colour; ctx.beginPath(); ctx.arc(u, v, 4, 0, 2 * Math.PI); ctx.fill();
  };
  if (t.reference) mark(t.reference, "#ffffff");
  mark(t.estimated, "#ff9f1a");
  const kiss = t.kiss_icp ? ` · KISS-ICP (blue) frames 0..${t.kiss_icp.frames.length - 1}` : t.kiss_icp_note ? ` · KISS-ICP: ${t.kiss_icp_note}` : "";
  $("traj-status").textContent = `estimated (orange) frames 0..${t.estimated.frames.length - 1} of ${t.frames - 1}${t.reference ? "" : ` · no reference poses (${t.reference_note})${kiss}`}`;
}

async function computeTrajectory() {
  const target = Math.max(ui.frame, 1);
  $("traj-compute").disabled = true;
  try {
    // The server computes the pairs as a job (one at a time, queued); asking again keeps
    // the job alive and reports its progress; it stops by itself when nobody asks.
    for (let k = 0; k < 3600; k++) {
      const t = await api("GET", `/api/sequences/${ui.seq}/trajectory?compute_to=${target}&wait=1`);
      await drawTrajectory();
      const job = t.job;
      if (!job || ["done", "failed", "cancelled"].includes(job.state)) break;  // progress: the change feed
    }
  } catch (e) { showError(e); }
  $("traj-compute").disabled = false;
}

// ---------------------------------------------------------------- loss weights
async function buildWeights() {
  // log10 sliders: the defaults run from 1 (data) to 0.003 (motion, spatial); far left = 0 (off)
  const LOG_MIN = -4, LOG_MAX = 1;
  const toPos = (w) => (w <= 10 ** LOG_MIN ? LOG_MIN : Math.min(Math.log10(w), LOG_MAX));
  const toWeight = (p) => (+p <= LOG_MIN + 1e-9 ? 0 : 10 ** Math.min(+p, LOG_MAX));
  const show = (w) => (w === 0 ? "off" : w.toPrecision(2));
  const w = await api("GET", "/api/loss-weights");
  $("weights").innerHTML = Object.entries(w).map(([k, v]) =>
    `<div class="weight"><label for="w-${k}">${k}</label><input id="w-${k}" type="range" min="${LOG_MIN}" max="${LOG_MAX}" step="0.05" value="${toPos(+v)}" data-weight="${k}" title="log10 of the weight; far left = 0"><span id="wv-${k}" class="mono">${show(+v)}</span></div>`).join("");
  ui.showWeights = (weights) => {  // the change feed: a weight set elsewhere moves its slider
    for (const [k, v] of Object.entries(weights)) {
      const input = $(`w-${k}`);
      if (!input) continue;
      input.value = String(toPos(+v));
      $(`wv-${k}`).textContent = show(+v);
    }
  };
  for (const input of document.querySelectorAll("[data-weight]")) {
    input.addEventListener("input", () => { $(`wv-${input.dataset.weight}`).textContent = show(toWeight(input.value)); });
    input.addEventListener("change", async () => {
      try {  // the change feed reloads the frame
        await api("PUT", "/api/loss-weights", { [input.dataset.weight]: toWeight(input.value) });
      } catch (e) { showError(e); }
    });
  }
}

// ---------------------------------------------------------------- finetune
async function runFinetune() {
  $("ft-run").disabled = true;
  try {
    const job = await api("POST", "/api/finetune", {
      steps: parseInt($("ft-steps").value, 10), lr: parseFloat($("ft-lr").value), sigma_cells: parseFloat($("ft-sigma").value),
    });
    showJob(job);  // the change feed follows it
  } catch (e) { $("ft-status").innerHTML = `<span class="err">${e.message}</span>`; $("ft-run").disabled = false; }
}

function showJob(job) {
  const p = $("ft-progress");
  p.hidden = ["done", "failed", "discarded"].includes(job.state);
  p.value = job.progress;
  const cls = job.state === "failed" ? "err" : job.state === "done" ? "ok" : "";
  $("ft-status").innerHTML = `<span class="${cls}">job ${job.id}: ${job.state}</span> · ${job.steps_done}/${job.steps} steps on frame ${job.frame}` +
    (job.reason ? ` · <i>${job.reason}</i>` : "") + (job.error ? ` · <span class="err">${job.error}</span>` : "");
  const before = job.terms_before || {}, after = job.terms_after || {};
  const names = [...new Set([...Object.keys(before), ...Object.keys(after)])];
  $("ft-terms").innerHTML = names.length ? table(names.map((k) => [k, fmt(before[k]), fmt(after[k])]), ["term", "before", "after"]) : "";
  drawCurve(job);
}

function drawCurve(job) {
  const cv = $("ft-curve");
  const ctx = cv.getContext("2d");
  ctx.clearRect(0, 0, cv.width, cv.height);
  const ys = [];
  if (job.terms_before && job.terms_before.total != null) ys.push([0, job.terms_before.total]);
  for (const c of job.curve) if (c.total != null) ys.push([c.step, c.total]);
  if (ys.length < 1) return;
  const maxS = Math.max(...ys.map((p) => p[0]), 1);
  let lo = Math.min(...ys.map((p) => p[1])), hi = Math.max(...ys.map((p) => p[1]));
  if (hi - lo < 1e-9) { hi += 1e-3; lo -= 1e-3; }
  const pad = 24;
  const toPx = ([s, y]) => [pad + (s / maxS) * (cv.width - 2 * pad), cv.height - pad - ((y - lo) / (hi - lo)) * (cv.height - 2 * pad)];
  ctx.strokeStyle = "#e8590c"; ctx.lineWidth = 2; ctx.beginPath();
  ys.forEach((p, k) => { const [u, v] = toPx(p); if (k) ctx.lineTo(u, v); else ctx.moveTo(u, v); });
  ctx.stroke();
  ctx.fillStyle = "#9aa0a6"; ctx.font = "11px sans-serif";
  ctx.fillText(`total loss ${fmt(hi)}`, 4, 12); ctx.fillText(fmt(lo), 4, cv.height - 6);
  ctx.fillText(`step ${maxS}`, cv.width - 50, cv.height - 6);
}

async function refreshModel() {
  showModel(await api("GET", "/api/model"));
}

function showModel(m) {
  ui.modelVersion = m.version;
  const where = m.untrained ? "untrained weights" : m.checkpoint_path;
  $("model-line").textContent = `model v${m.version}${m.finetuned ? " (finetuned)" : ""} · ${where} · ${(m.parameters / 1e6).toFixed(2)} M params`;
  if (m.note) $("model-line").title = m.note;
}

async function resetModel() {
  try { await api("POST", "/api/model/reset"); $("ft-status").textContent = "reset to the loaded checkpoint"; }
  catch (e) { showError(e); }
}

async function saveAs() {
  try {
    const r = await api("POST", "/api/model/save", { path: $("save-path").value });
    $("save-status").innerHTML = `<span class="ok">saved to ${r.path}</span>`;
  } catch (e) { $("save-status").innerHTML = `<span class="err">${e.message}</span>`; }
}

function showError(e) {
  console.warn("flowviz:", e.message);
  $("ft-status").innerHTML = `<span class="err">${e.message}</span>`;
}

// ---------------------------------------------------------------- start
async function main() {
  const health = await api("GET", "/api/health");
  if (health.viewer_port) {
    const url = `${location.protocol}//${location.hostname}:${health.viewer_port}/`;
    $("viewer").src = url;
    $("viewer-link").href = url;
  } else {
    $("viewer-section").hidden = true;
    $("viewer-link").hidden = true;
  }
  fetch("/api/legend/flow.png").then((r) => { $("full-scale").textContent = r.headers.get("X-Flow-Full-Scale-Cells") || "?"; });
  const seqs = await api("GET", "/api/sequences");
  $("seq").innerHTML = seqs.map((s) => `<option value="${s.seq}">${s.seq} (${s.source})</option>`).join("");
  const cur = await api("GET", "/api/current");
  setFrameControls(cur);
  const detail = await api("GET", `/api/sequences/${cur.seq}`);
  buildViews(detail.views);
  buildCameraViews(detail);
  const ft = await api("GET", "/api/finetune/settings");
  $("ft-steps").value = ft.steps; $("ft-lr").value = ft.lr; $("ft-sigma").value = ft.sigma_cells;
  await Promise.all([buildWeights(), refreshModel()]);
  await loadFrame();

  $("frame").addEventListener("input", () => requestFrame(parseInt($("frame").value, 10)));
  $("prev").addEventListener("click", () => putCurrent({ step: -1 }));
  $("next").addEventListener("click", () => putCurrent({ step: 1 }));
  $("play").addEventListener("click", () => putCurrent({ playing: !ui.playing }));
  $("fps").addEventListener("change", () => putCurrent({ fps: parseFloat($("fps").value) }));
  $("seq").addEventListener("change", () => putCurrent({ seq: $("seq").value }));
  for (const [id, key, parse] of [["ft-steps", "steps", parseInt], ["ft-lr", "lr", parseFloat], ["ft-sigma", "sigma_cells", parseFloat]]) {
    $(id).addEventListener("change", () => api("PUT", "/api/finetune/settings", { [key]: parse($(id).value) }).catch(showError));
  }
  $("camera-flow").addEventListener("change", () => { ui.cameraFlow = $("camera-flow").value; loadCameraViews(ui.frame); });
  $("traj-compute").addEventListener("click", computeTrajectory);
  $("ft-run").addEventListener("click", runFinetune);
  $("ft-reset").addEventListener("click", resetModel);
  $("save").addEventListener("click", saveAs);
  document.addEventListener("keydown", (ev) => {
    if (ev.target.tagName === "INPUT") return;
    if (ev.key === "ArrowLeft") putCurrent({ step: -1 });
    if (ev.key === "ArrowRight") putCurrent({ step: 1 });
  });
  followChanges();
}

main().catch((e) => { document.body.insertAdjacentHTML("afterbegin", `<p class="err">flowviz failed to start: ${e.message}</p>`); });
