// flowviz dashboard: every number and image comes from the REST API (docs/app.md).
// All shared state (frame, sequence, weights, finetune settings, model, jobs) reaches this
// page through one change feed, GET /api/changes (a long-poll: followChanges); the page
// writes with PUT/POST and lets the feed bring the result back, as it does the viewer's.
//
// Images: each <img> keeps the URL it shows; a new URL is set only when it differs (what
// changed reloads, nothing else), and never while the image is still loading (the newest
// wanted URL waits for the load in flight: an image aborted on every frame never shows).
// window.flowviz.allShown(frame) says whether every image of that frame is on screen
// (the browser benchmark of `flowviz bench app` waits on it).
"use strict";

const $ = (id) => document.getElementById(id);
const ui = {
  seq: null, frame: 0, frames: 1, playing: false, version: 0, modelVersion: 0,
  weightsRev: 0, pendingFrame: null, putting: false, viewNames: [], cursor: null, showWeights: null,
  cameraViews: [], cameraFlow: null,  // null: the server's default, camera_flows[0]
  legend: null, viewsToken: null, viewNotes: {}, source: null,
  reference: { seq: null, track: null, note: null }, traj: null, trajView: null,
  shownLog: {}, playStart: null, resultWanted: 0, resultBusy: false, lightbox: null, extractSeq: 0, lastExtract: null,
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
const pct = (v) => (v === null || v === undefined ? "—" : `${(100 * v).toFixed(0)} %`);
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);

function table(rows, head) {
  const h = head ? `<tr>${head.map((c) => `<th>${c}</th>`).join("")}</tr>` : "";
  return `<table>${h}${rows.map((r) => `<tr>${r.map((c) => `<td>${c}</td>`).join("")}</tr>`).join("")}</table>`;
}

// ---------------------------------------------------------------- images
// Show ``url`` in ``img`` once it has loaded; null clears it (no stale picture stays).
function setSrc(img, url, frame) {
  img.dataset.frame = String(frame);
  if (url === null) {
    img.dataset.want = "";
    img.dataset.loading = "";
    img.removeAttribute("src");
    img.dataset.shown = "";
    return;
  }
  img.dataset.want = url;
  if (img.dataset.loading === "1") return;  // picked up when the load in flight ends
  if (img.dataset.shown === url) { onShown(img); return; }  // unchanged: nothing reloads
  startLoad(img, url);
}

function startLoad(img, url) {
  img.dataset.loading = "1";
  img.dataset.cur = url;
  img.dataset.curFrame = img.dataset.frame;
  img.src = url;
}

// A load that ends is shown (the picture it brought stays until the next one loads), then
// the latest wanted URL loads: while playing faster than an image can be made, the image
// shows every frame it could get, not none.
function endLoad(img, ok) {
  img.dataset.loading = "";
  img.dataset.shown = ok ? img.dataset.cur : "";
  img.dataset.failed = ok ? "" : "1";
  if (ok) onShown(img);
  const want = img.dataset.want;
  if (want && want !== img.dataset.cur) startLoad(img, want);
}

function watchImage(img, onError) {
  img.addEventListener("load", () => endLoad(img, true));
  img.addEventListener("error", () => { endLoad(img, false); if (onError) onError(); });
}

// The images the current frame shows (those not hidden and not cleared).
function frameImages() {
  return [...document.querySelectorAll("#views img[data-want], #camera-views img[data-want]")]
    .filter((img) => img.dataset.want && !img.closest("[hidden]") && !img.closest(".paused"));
}

// While playing, the views made by a pair's analysis or by the camera pipeline (hundreds of
// ms of a core each) pause with their last picture, so that the flow, the grid layers and
// the camera image keep up with the frames; on Pause they load for the frame shown.
function markPaused(fig, paused) {
  fig.classList.toggle("paused", paused);
  fig.title = paused ? "paused while playing: shown again for the frame you stop on" : "";
}

function allShown(frame) {
  if (ui.frame !== frame) return false;
  return frameImages().every((img) => img.dataset.frame === String(frame)
    && (img.dataset.shown === img.dataset.want || img.dataset.failed === "1") && !img.dataset.loading);
}

function onShown(img) {
  if (ui.lightbox && ui.lightbox === img.id) showLightbox(img.id);
  if (img.id === `camera-${CAMERA_LEAD}` && img.dataset.cur && img.dataset.cur.includes(`flow=${ui.cameraFlow}`)) {
    loadCameraFollowers(parseInt(img.dataset.curFrame, 10));
  }
  if (ui.playing) {
    const log = ui.shownLog[img.id] || (ui.shownLog[img.id] = []);
    const frame = img.dataset.curFrame;  // the frame of the picture that just loaded
    if (!log.length || log[log.length - 1].frame !== frame) log.push({ t: performance.now(), frame });
  }
}

// The fps reached while playing: how often the slowest image on screen showed a new frame
// over the last 10 s (an image that waits for its load in flight skips frames, so this is
// the rate at which the whole page really shows frames).
const FPS_WINDOW_MS = 10000;
function updateFpsReached() {
  if (!ui.playing || ui.playStart === null) return;
  const now = performance.now();
  const span = Math.min(FPS_WINDOW_MS, now - ui.playStart);
  if (span < 2000) return;
  const imgs = frameImages();
  if (!imgs.length) return;
  const rates = imgs.map((img) => (ui.shownLog[img.id] || []).filter((x) => now - x.t <= span).length / (span / 1000));
  $("fps-reached").textContent = `reached ${Math.min(...rates).toFixed(1)} fps`;
}
setInterval(updateFpsReached, 1000);
window.flowviz = { allShown, frameImages: () => frameImages().map((i) => i.id), ui };

// ---------------------------------------------------------------- view decorations
function niceScale(extent) {
  const target = extent / 5;
  for (const s of [100, 50, 20, 10, 5, 2, 1, 0.5]) if (s <= target) return s;
  return 0.5;
}

// Orientation marks and a scale bar (metres) for a grid view (extent_m across).
function marksHtml(extent) {
  const L = niceScale(extent);
  return `<span class="mark fwd">&#9650; forward</span><span class="mark left">&#9664; left</span>` +
    `<div class="scalebar" style="width:${(100 * L) / extent}%"><span>${L} m</span></div>`;
}

const tickText = (v) => (Math.abs(v) >= 10 || Number.isInteger(v) ? String(+v.toFixed(1)) : String(+v.toFixed(2)));

function colourBarHtml(info, over) {
  if (!info) return "";
  const o = over || {};
  const ticks = (o.ticks || info.ticks || []).map((t) => `<span style="left:${(100 * t.pos).toFixed(1)}%">${tickText(t.value)}</span>`).join("");
  let unit = esc(o.unit || info.unit || "");
  if (info.kind === "mask") unit = `0 = ${esc(info.zero)} · 1 = ${esc(info.one)}`;
  else if (info.kind === "flow") unit = `magnitude, ${unit}; hue = direction (wheel above)`;
  else if (info.log) unit += " (log scale)";
  return `<div class="cbar"><div class="bar"><img src="/api/legend/${info.legend}.png" alt="colour bar"><div class="ticks">${ticks}</div></div><div class="unit">${unit}</div></div>`;
}

const CAMERA_CAPTIONS = {
  image: "image (frame i)", optical_flow: "optical flow (i-1 → i)",
  reference_mask: "reference mask (white = on its epipolar line)", motion_mask: "static mask (white = static)",
};
const cameraCaption = (n) => (n === "motion_mask" && ui.cameraFlow === "model")
  ? "learned motion mask (white = static)" : (CAMERA_CAPTIONS[n] || n);

// Colour bars of the camera views (their flow full scale is in pixels).
function cameraInfo(n) {
  const L = ui.legend;
  if (!L) return null;
  if (n === "optical_flow") {
    const px = L.camera_flow_full_scale_px;
    return { kind: "flow", legend: "flow_magnitude", unit: "px/frame", ticks: [0, 0.25, 0.5, 0.75, 1].map((p) => ({ pos: p, value: p * px })) };
  }
  if (n === "reference_mask") return { kind: "mask", legend: "mask", ticks: [{ pos: 0, value: 0 }, { pos: 1, value: 1 }], zero: "off its epipolar line", one: "on its epipolar line (8-point reference)" };
  if (n === "motion_mask") return { kind: "mask", legend: "mask", ticks: [{ pos: 0, value: 0 }, { pos: 1, value: 1 }], zero: "moving", one: "static" };
  return null;
}

// ---------------------------------------------------------------- lightbox
function openLightbox(id) {
  ui.lightbox = id;
  $("lightbox").hidden = false;
  showLightbox(id);
}

function closeLightbox() {
  ui.lightbox = null;
  $("lightbox").hidden = true;
}

function showLightbox(id) {
  const img = $(id);
  if (!img) { closeLightbox(); return; }
  const fig = img.closest("figure");
  const camera = fig.classList.contains("camera");
  const pic = $("lb-pic");
  pic.className = `pic${camera ? " camera" : ""}`;
  const lb = $("lb-img");
  const note = fig.querySelector(".note");
  const noteText = note && !note.hidden ? note.textContent : "";
  const shown = img.dataset.shown || (img.dataset.want === undefined ? img.currentSrc : "");
  if (shown) lb.src = shown; else lb.removeAttribute("src");
  $("lb-note").hidden = !noteText;
  $("lb-note").textContent = noteText;
  pic.querySelectorAll(".mark, .scalebar").forEach((e) => e.remove());
  if (fig.dataset.grid === "1" && ui.legend) pic.insertAdjacentHTML("beforeend", marksHtml(ui.legend.grid.extent_m));
  $("lb-title").textContent = `${fig.dataset.title || img.alt} · frame ${img.dataset.frame}`;
  $("lb-caption").innerHTML = fig.dataset.caption || "";
  $("lb-legend").innerHTML = (fig.querySelector(".cbar") || { outerHTML: "" }).outerHTML +
    (fig.dataset.kind === "flow" ? `<img src="/api/legend/flow.png" width="96" height="96" alt="flow colour wheel">` : "");
  lb.onload = () => { $("lb-size").textContent = `${lb.naturalWidth} x ${lb.naturalHeight} px, shown at ${Math.round(lb.clientWidth)} px wide`; };
}

// ---------------------------------------------------------------- navigation & sync
function setFrameControls(cur) {
  ui.seq = cur.seq; ui.frame = cur.frame; ui.frames = cur.frames; ui.version = cur.version;
  if (ui.playing !== cur.playing) {
    ui.shownLog = {};
    ui.playStart = cur.playing ? performance.now() : null;
    if (cur.playing) $("fps-reached").textContent = "";
  }
  ui.playing = cur.playing;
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
    if (changed) loadFrame();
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
  if (reload) loadFrame();
  else if (changed.has("work")) {
    const job = d.work.find((j) => j.kind === "trajectory" && j.seq === ui.seq);
    if (job) { await drawTrajectory(); showTrajectoryJob(job); }
  }
}

async function switchSequence(seq) {
  ui.seq = seq;
  const detail = await api("GET", `/api/sequences/${seq}`);
  ui.source = detail.source;
  ui.cameraFlowsList = detail.camera_flows || [];
  ui.trajView = null;
  ui.lastViews = null;
  buildViews(detail.views);
  buildCameraViews(detail);
}

function showTrajectoryJob(job) {
  if (["done", "failed", "cancelled"].includes(job.state)) return;
  $("traj-status").textContent += ` · job ${job.id}: computing pair ${job.done}/${job.total}`;
}

function showFinetuneSettings(ft) {
  for (const [id, v] of [["ft-steps", ft.steps], ["ft-lr", ft.lr], ["ft-sigma", ft.sigma_cells]]) {
    if (document.activeElement !== $(id)) $(id).value = v;
  }
}

// ---------------------------------------------------------------- frame content
const LAYER = (n) => ui.legend && ui.legend.views[n] && ui.legend.views[n].kind === "layer";

function viewUrl(name, frame) {
  // grid layers depend on the frame alone; the pair's views on what views_token names
  const base = `/api/sequences/${ui.seq}/frames/${frame}/views/${name}.png`;
  return LAYER(name) ? base : `${base}?t=${ui.viewsToken || `m${ui.modelVersion}`}`;
}

function buildViews(names) {
  ui.viewNames = names;
  const extent = ui.legend ? ui.legend.grid.extent_m : 60;
  $("views").innerHTML = names.map((n) => {
    const info = ui.legend ? ui.legend.views[n] : null;
    const caption = info ? esc(info.caption) : "";
    return `<figure class="view" id="fig-${n}" data-view="${n}" data-grid="1" data-kind="${info ? info.kind : ""}" data-title="${n}" data-caption="${caption}">` +
      `<div class="pic"><img id="view-${n}" alt="${n}" data-view="${n}">${marksHtml(extent)}<div class="note" hidden></div></div>` +
      `<figcaption><b>${n}</b> ${caption ? `· ${caption}` : ""}</figcaption>${colourBarHtml(info)}</figure>`;
  }).join("");
  for (const n of names) {
    const img = $(`view-${n}`);
    watchImage(img);
    img.parentElement.addEventListener("click", () => openLightbox(img.id));
  }
}

// Camera views (GET .../camera/{view}.png): frame i's image, the pair's optical flow and
// masks; only for sequences with camera images (detail.camera_views non-empty). The flows
// are detail.camera_flows, the default first: "model" (the server's camera network) only
// when the server has one, then "dis" and "gt" (the twin only).
function buildCameraViews(detail) {
  ui.cameraViews = detail.camera_views || [];
  $("camera-section").hidden = ui.cameraViews.length === 0;
  const flows = detail.camera_flows || [];
  if (!flows.includes(ui.cameraFlow)) ui.cameraFlow = flows[0] || null;  // the default first
  $("camera-flow").innerHTML = flows.map((f) => `<option value="${f}"${f === ui.cameraFlow ? " selected" : ""}>${f}</option>`).join("");
  $("camera-views").innerHTML = ui.cameraViews.map((n) =>
    `<figure class="view camera" data-title="camera ${n}" data-kind="${n === "optical_flow" ? "flow" : ""}" data-caption="${esc(cameraCaption(n))}">` +
    `<div class="pic camera"><img id="camera-${n}" alt="camera ${n}"><div class="note" hidden></div></div>` +
    `<figcaption>${cameraCaption(n)}</figcaption>${colourBarHtml(cameraInfo(n))}</figure>`).join("");
  for (const n of ui.cameraViews) {
    const img = $(`camera-${n}`);
    watchImage(img, () => {
      img.closest("figure").querySelector("figcaption").textContent = `${cameraCaption(n)}: not available`;
      if (n === CAMERA_LEAD) loadCameraFollowers(parseInt(img.dataset.curFrame, 10));  // they say why too
    });
    img.parentElement.addEventListener("click", () => openLightbox(img.id));
  }
  const ex = $("ex-modality");
  ex.innerHTML = `<option value="grid">grid</option>${ui.cameraViews.length ? '<option value="camera">camera</option>' : ""}`;
  setExtractFlows();
}

// The camera views of the pair (flow, masks) come from one computation: the optical flow
// loads first and the masks once it has come for that frame (loadCameraFollowers), so a
// frame's camera views hold two of the browser's six connections to the server, not four.
const CAMERA_LEAD = "optical_flow";
const CAMERA_FOLLOWS = (n) => n !== "image" && n !== CAMERA_LEAD && ui.cameraViews.includes(CAMERA_LEAD);

function cameraUrl(n, frame) {
  return `/api/sequences/${ui.seq}/frames/${frame}/camera/${n}.png?flow=${ui.cameraFlow}`;
}

function loadCameraFollowers(frame) {
  if (frame === 0 || ui.playing) return;
  for (const n of ui.cameraViews) if (CAMERA_FOLLOWS(n)) setSrc($(`camera-${n}`), cameraUrl(n, frame), frame);
}

function loadCameraViews(frame) {
  for (const n of ui.cameraViews) {
    const img = $(`camera-${n}`);
    const fig = img.closest("figure");
    const note = fig.querySelector(".note");
    markPaused(fig, ui.playing && frame !== 0 && n !== "image");
    fig.querySelector("figcaption").textContent = cameraCaption(n);
    if (frame === 0) {
      setSrc(img, null, frame);
      note.hidden = false;
      note.textContent = "frame 0 has no pair";
      continue;
    }
    note.hidden = true;
    if (ui.playing && n !== "image") continue;
    if (CAMERA_FOLLOWS(n)) continue;  // after the optical flow of this frame
    setSrc(img, cameraUrl(n, frame), frame);
  }
}

// Frame 0: its grid layers; the pair's views are cleared (no stale picture is left).
// which = "flow" (the frame's result has not come yet): only the views of the flow and the
// grid; the views that wait for the pair's analysis keep their picture and load once the
// result is here ("all"), so that they never hold the browser's few connections to the
// server while an analysis runs.
const ANALYSIS_VIEW = (n) => !ui.legend || !ui.legend.views[n] || ui.legend.views[n].analysis !== false;
function setGridViews(frame, available, which = "all") {
  for (const n of ui.viewNames) {
    markPaused($(`view-${n}`).closest("figure"), ui.playing && frame !== 0 && ANALYSIS_VIEW(n));
    if (frame !== 0 && which === "flow" && ANALYSIS_VIEW(n)) continue;
    const img = $(`view-${n}`);
    const fig = img.closest("figure");
    const note = fig.querySelector(".note");
    const pic = fig.querySelector(".pic");
    const has = available ? available.includes(n) : true;
    fig.hidden = !has && frame !== 0;
    const text = frame === 0 && !LAYER(n) ? "frame 0 has no previous frame: no pair, so no pair view" : (ui.viewNotes[n] || "");
    note.hidden = !text;
    note.textContent = text;
    pic.classList.toggle("empty", Boolean(text));
    if (text || !has) setSrc(img, null, frame);
    else setSrc(img, viewUrl(n, frame), frame);
  }
}

// The frame shown: its images at once; its result (numbers, boxes, trajectory, the views'
// token) by loadResult, which nothing waits for, so that neither the change feed nor the
// images wait for a pair's analysis (while playing, frames come faster than analyses).
function loadFrame() {
  const frame = ui.frame;
  loadCameraViews(frame);
  if (frame === 0) {
    $("no-pair").hidden = false;
    setGridViews(0, null);
    $("numbers").innerHTML = "<p>frame 0 has no pair</p>";
    $("boxes").textContent = "";
    $("pair-label").textContent = "";
    $("ex-out").innerHTML = "";
    $("ex-status").textContent = "frame 0 has no pair";
    drawTrajectory();
    return;
  }
  $("no-pair").hidden = true;
  // the views of the flow and the grid at once, with the views token known so far; the
  // others once the result (the pair's analysis) is here (showResult)
  setGridViews(frame, ui.lastViews || null, "flow");
  if (ui.playing) return;  // the numbers and the analysed views wait for Pause
  ui.resultWanted += 1;
  loadResult();
}

// One result request at a time, always for the latest frame: a request that comes back
// for a frame the page has left is dropped and the frame now shown is asked for.
async function loadResult() {
  if (ui.resultBusy) return;  // the request in flight asks again when it ends
  ui.resultBusy = true;
  try {
    let asked = -1;
    while (asked !== ui.resultWanted) {
      asked = ui.resultWanted;
      const frame = ui.frame, seq = ui.seq;
      if (frame === 0) return;
      let result;
      try {
        result = await api("GET", `/api/sequences/${seq}/frames/${frame}/result`);
      } catch (e) {
        if (asked === ui.resultWanted) { showError(e); return; }
        continue;  // moved on meanwhile: ask for the frame shown now
      }
      if (seq === ui.seq && frame === ui.frame && !ui.playing) showResult(frame, result);
    }
  } finally { ui.resultBusy = false; }
}

function showResult(frame, result) {
  ui.modelVersion = result.model_version;
  ui.lastViews = result.views;
  const notes = JSON.stringify(result.view_notes || {});
  if (result.views_token !== ui.viewsToken || notes !== JSON.stringify(ui.viewNotes)) {
    ui.viewsToken = result.views_token;
    ui.viewNotes = result.view_notes || {};
  }
  setGridViews(frame, result.views);  // only images whose URL changed reload
  $("pair-label").textContent = `pair (${result.pair[0]}, ${result.pair[1]})`;
  renderNumbers(result);
  loadBoxes(frame);
  drawTrajectory();
  if ($("ex-auto").checked) scheduleExtract(frame);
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
    `<b>fitted T_2_from_1</b>${table(rows)}<b title="${esc(r.losses_definition || "")}">losses (analysis: full-resolution flow, one level)</b>${table(losses)}` +
    `<div class="dim">${esc(r.losses_definition || "")}</div><b>metrics</b>${table(metrics)}${r.metrics_note ? `<div class="dim" id="metrics-note">${esc(r.metrics_note)}</div>` : ""}<b>timings (ms)</b>${table(times)}<div class="dim">model v${r.model_version}</div>`;
}

async function loadBoxes(frame) {
  try {
    const b = await api("GET", `/api/sequences/${ui.seq}/frames/${frame}/boxes`);
    if (frame !== ui.frame) return;
    const ids = (list) => list.map((x) => `${x.cls} ${x.track_id}`).join(", ") || "none";
    let html = table([
      ['<span style="color:#2870ff">last</span>', b.last.length, ids(b.last)],
      ['<span style="color:#ff2828">current</span>', b.current.length, ids(b.current)],
      ['<span style="color:#28dc5a">propagated</span>', b.propagated.length, ids(b.propagated)],
      ['<span class="dim">dropped</span>', (b.dropped || []).length, ids(b.dropped || [])],
    ], ["set", "n", "tracks"]);
    const why = (list, title) => (list && list.length
      ? `<div class="box-why"><b>${title}</b><ul class="legend-list">${list.map((d) => `<li>${esc(d.cls)} ${d.track_id}: ${esc(d.detail)}</li>`).join("")}</ul></div>` : "");
    html += why(b.dropped, "not propagated (why)") + why(b.notes, "propagated on weak support");
    $("boxes").innerHTML = html;
  } catch (e) { $("boxes").textContent = e.message; }
}

// ---------------------------------------------------------------- trajectory
async function fetchTrajectory(extra) {
  const seq = ui.seq;
  const haveRef = ui.reference.seq === seq;
  const q = [haveRef ? "reference=false" : "", extra || ""].filter(Boolean).join("&");
  const t = await api("GET", `/api/sequences/${seq}/trajectory${q ? `?${q}` : ""}`);
  if (!haveRef) ui.reference = { seq, track: t.reference, note: t.reference_note };
  t.reference = ui.reference.track;
  ui.traj = t;
  return t;
}

// The view: fit to the estimate (and the reference over the estimated frames) unless the
// user zoomed or panned (ui.trajView), or asked for the whole reference.
function trajFit(t) {
  const est = t.estimated.positions;
  let pts = est.slice();
  if (t.kiss_icp) pts = pts.concat(t.kiss_icp.positions);
  if (t.reference) {
    const last = est.length ? Math.max(...t.estimated.frames) : Math.max(ui.frame, 1);
    pts = pts.concat(t.reference.positions.filter((p, k) => $("traj-whole").checked || t.reference.frames[k] <= last));
  }
  if (!pts.length) return null;
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const minX = Math.min(...xs), maxX = Math.max(...xs), minY = Math.min(...ys), maxY = Math.max(...ys);
  return { cx: (minX + maxX) / 2, cy: (minY + maxY) / 2, span: Math.max(maxX - minX, maxY - minY, 2.0) * 1.15 };
}

function renderTrajectory() {
  const t = ui.traj;
  const cv = $("trajectory");
  const ctx = cv.getContext("2d");
  ctx.clearRect(0, 0, cv.width, cv.height);
  if (!t) return;
  const v = ui.trajView || trajFit(t);
  if (!v) return;
  const s = Math.min(cv.width, cv.height) / v.span;
  // Top view like the grid images: x (forward) up, y (left) left.
  const toPx = (p) => [cv.width / 2 - (p[1] - v.cy) * s, cv.height / 2 - (p[0] - v.cx) * s];
  ui.trajToWorld = (u, w) => [v.cx - (w - cv.height / 2) / s, v.cy - (u - cv.width / 2) / s];
  const line = (tr, colour, width) => {
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.beginPath();
    tr.positions.forEach((p, k) => { const [u, w] = toPx(p); if (k) ctx.lineTo(u, w); else ctx.moveTo(u, w); });
    ctx.stroke();
  };
  if (t.reference) line(t.reference, "#bbbbbb", 2);
  if (t.kiss_icp) line(t.kiss_icp, "#4dabf7", 2);  // without poses: KISS-ICP beside the network
  line(t.estimated, "#ff9f1a", 2);
  const mark = (tr, colour) => {
    const k = tr.frames.indexOf(ui.frame);
    if (k < 0) return;
    const [u, w] = toPx(tr.positions[k]);
    ctx.fillStyle = colour; ctx.beginPath(); ctx.arc(u, w, 4, 0, 2 * Math.PI); ctx.fill();
  };
  if (t.reference) mark(t.reference, "#ffffff");
  mark(t.estimated, "#ff9f1a");
  // scale bar (metres) and the zoom state
  const L = niceScale(v.span * 1.2);
  ctx.strokeStyle = "#e6e6e6"; ctx.lineWidth = 2; ctx.beginPath();
  ctx.moveTo(10, cv.height - 10); ctx.lineTo(10 + L * s, cv.height - 10); ctx.stroke();
  ctx.fillStyle = "#e6e6e6"; ctx.font = "11px sans-serif";
  ctx.fillText(`${L} m`, 12, cv.height - 14);
  ctx.fillText(ui.trajView ? "zoomed (double-click: fit)" : "fitted to the estimate", cv.width - 150, 14);
}

async function drawTrajectory() {
  try { await fetchTrajectory(); } catch (e) { return; }
  renderTrajectory();
  $("traj-status").textContent = trajStatus(ui.traj);
}

function trajStatus(t) {
  const n = t.estimated.frames.length;
  const kiss = t.kiss_icp ? ` · KISS-ICP (blue) frames 0..${t.kiss_icp.frames.length - 1}` : t.kiss_icp_note ? ` · KISS-ICP: ${t.kiss_icp_note}` : "";
  return `estimated (orange) frames 0..${Math.max(n - 1, 0)} of ${t.frames - 1}` +
    (t.reference ? "" : ` · no reference poses${ui.reference.note ? ` (${ui.reference.note})` : ""}${kiss}`);
}

async function computeTrajectory() {
  const target = Math.max(ui.frame, 1);
  $("traj-compute").disabled = true;
  try {
    // The server computes the pairs as a job (one at a time, queued); asking again keeps
    // the job alive and reports its progress (every pair); it stops when nobody asks.
    for (let k = 0; k < 7200; k++) {
      const t = await fetchTrajectory(`compute_to=${target}&wait=0.5`);
      renderTrajectory();
      const job = t.job;
      let line = trajStatus(t);
      if (job) line += ` · job ${job.id}: ${job.state}, pair ${job.done}/${job.total}${job.reason ? ` · ${job.reason}` : ""}`;
      $("traj-status").textContent = line;
      if (!job || ["done", "failed", "cancelled"].includes(job.state)) break;
    }
  } catch (e) { showError(e); }
  $("traj-compute").disabled = false;
}

function setupTrajectoryZoom() {
  const cv = $("trajectory");
  const current = () => ui.trajView || (ui.traj && trajFit(ui.traj));
  const at = (ev) => { const r = cv.getBoundingClientRect(); return [(ev.clientX - r.left) * (cv.width / r.width), (ev.clientY - r.top) * (cv.height / r.height)]; };
  cv.addEventListener("wheel", (ev) => {
    const v = current();
    if (!v || !ui.trajToWorld) return;
    ev.preventDefault();
    const [u, w] = at(ev);
    const [x, y] = ui.trajToWorld(u, w);
    const f = Math.exp(ev.deltaY * 0.0015);
    // keep the point under the cursor where it is
    ui.trajView = { span: v.span * f, cx: x + (v.cx - x) * f, cy: y + (v.cy - y) * f };
    renderTrajectory();
  }, { passive: false });
  let drag = null;
  cv.addEventListener("mousedown", (ev) => { const v = current(); if (v) drag = { at: at(ev), v }; });
  window.addEventListener("mouseup", () => { drag = null; });
  cv.addEventListener("mousemove", (ev) => {
    if (!drag) return;
    const [u, w] = at(ev);
    const s = Math.min(cv.width, cv.height) / drag.v.span;
    ui.trajView = { span: drag.v.span, cx: drag.v.cx + (w - drag.at[1]) / s, cy: drag.v.cy + (u - drag.at[0]) / s };
    renderTrajectory();
  });
  const fit = () => { ui.trajView = null; renderTrajectory(); };
  cv.addEventListener("dblclick", fit);
  $("traj-fit").addEventListener("click", fit);
  $("traj-whole").addEventListener("change", fit);
}

// ---------------------------------------------------------------- extraction
function setExtractFlows() {
  const camera = $("ex-modality").value === "camera";
  const prev = $("ex-flow").value;
  const flows = camera ? [...(ui.cameraFlowsList || [])] : ["dis", "model", ...(ui.source === "twin" ? ["gt"] : [])];
  // the demo's default: the best estimated flow, not the ground truth
  const def = camera ? (flows.includes("model") ? "model" : "dis") : "dis";
  $("ex-flow").innerHTML = flows.map((f) => `<option value="${f}">${f}${f === "gt" ? " (ground truth)" : ""}</option>`).join("");
  $("ex-flow").value = flows.includes(prev) ? prev : def;
  $("ex-cells-label").hidden = camera;
}

// Following the frame, the extraction runs once the frame's images are all shown and the
// frame has stayed for EXTRACT_SETTLE_MS, never while playing: it must not slow the
// next switch down (the server cannot stop an extraction once it runs).
const EXTRACT_SETTLE_MS = 1000;
let extractTimer = null;
function scheduleExtract(frame) {
  clearTimeout(extractTimer);
  if (ui.playing) { $("ex-status").textContent = "paused while playing"; return; }
  let since = null;
  const wait = () => {
    if (ui.frame !== frame || ui.playing) return;
    if (!allShown(frame)) since = null;
    else if (since === null) since = performance.now();
    else if (performance.now() - since >= EXTRACT_SETTLE_MS) { runExtract(); return; }
    extractTimer = setTimeout(wait, 150);
  };
  extractTimer = setTimeout(wait, 150);
}

async function runExtract() {
  const frame = ui.frame;
  if (frame === 0) return;
  const modality = $("ex-modality").value;
  const body = { seq: ui.seq, frame, modality, depth: parseInt($("ex-depth").value, 10), flow: $("ex-flow").value };
  if (modality === "grid") body.cells = $("ex-cells").value;
  const ticket = ++ui.extractSeq;
  $("ex-status").textContent = `extracting frame ${frame} (${body.flow} flow, depth ${body.depth}) ...`;
  $("ex-run").disabled = true;
  try {
    const r = await api("POST", "/api/extract", body);
    if (ticket !== ui.extractSeq) return;
    ui.lastExtract = r;
    renderExtract(r);
    $("ex-status").textContent = `frame ${r.frame}: ${r.levels.length} level(s) of ${r.depth}${r.stopped_early ? ` · stopped early: ${r.stop_reason}` : ""}`;
  } catch (e) {
    if (ticket === ui.extractSeq) { $("ex-status").innerHTML = `<span class="err">${esc(e.message)}</span>`; $("ex-out").innerHTML = ""; }
  } finally { if (ticket === ui.extractSeq) $("ex-run").disabled = false; }
}

function renderExtract(r) {
  const camera = r.modality === "camera";
  const extent = ui.legend ? ui.legend.grid.extent_m : 60;
  const g = r.gt_scores;
  const byLevel = {};
  if (g) for (const l of g.levels) byLevel[l.level] = l;
  const rows = r.levels.map((lv) => {
    const s = byLevel[lv.level];
    const m = lv.motion;
    const motion = camera ? `${fmt(m.rotation_deg)}°` : `${fmt(m.yaw_deg)}°, ${fmt(m.t_m[0])}, ${fmt(m.t_m[1])}`;
    const target = !s ? "—" : s.target === 0 ? "static" : s.target === null ? "none" : `agent ${s.target}`;
    return [`<span class="swatch" style="background:${lv.colour}"></span>${lv.level}${lv.level === 0 ? " (ego)" : ""}`,
      lv.n_cells, motion, target, s ? pct(s.iou) : "—", s ? pct(s.recall) : "—", s && s.matched !== null ? (s.matched ? "yes" : "no") : "—"];
  });
  const head = ["level", camera ? "pixels" : "cells", camera ? "rotation" : "yaw, t x, y (m)", "gt target", "IoU", "recall", "match"];
  const summary = g
    ? `<p class="small">ground truth (twin): ${g.n_movers} mover(s) of at least ${g.min_gt} ${camera ? "pixels" : "cells"}, ${g.n_matched} matched at IoU &ge; 0.5 · mover recall ${pct(g["recall_at_0.5"])}. Recall of a level = the share of its target's ${camera ? "pixels" : "cells"} inside it.</p>`
    : `<p class="small dim">no ground truth for this sequence: no recall or IoU.</p>`;
  const url = `${r.mask_url}`;
  $("ex-out").innerHTML =
    `<figure class="view${camera ? " camera" : ""}" data-grid="${camera ? "" : "1"}" data-title="extraction levels" data-caption="levels on frame i-1's ${camera ? "image" : "grid"}: grey = ego motion, colours = moving levels, dark grey = unexplained, black = not asked">` +
    `<div class="pic${camera ? " camera" : ""}"><img id="ex-mask" alt="extraction levels">${camera ? "" : marksHtml(extent)}</div>` +
    `<figcaption><b>levels</b> · ${r.flow} flow, depth ${r.depth}${camera ? "" : `, ${r.cells} cells`}; on frame ${r.pair[0]}'s ${camera ? "image" : "grid"}</figcaption></figure>` +
    `<div class="ex-table"><div id="ex-levels" class="ex-levels"></div>${table(rows, head)}${summary}</div>`;
  const img = $("ex-mask");
  img.parentElement.addEventListener("click", () => openLightbox("ex-mask"));
  img.addEventListener("load", () => levelMasks(img, r.levels));
  img.src = url;
}

// Each level's mask on its own, cut from the levels PNG by the level's colour.
function levelMasks(img, levels) {
  const w = img.naturalWidth, h = img.naturalHeight;
  const src = document.createElement("canvas");
  src.width = w; src.height = h;
  const sctx = src.getContext("2d");
  sctx.drawImage(img, 0, 0);
  const data = sctx.getImageData(0, 0, w, h).data;
  const box = $("ex-levels");
  box.innerHTML = "";
  for (const lv of levels) {
    const c = [1, 3, 5].map((k) => parseInt(lv.colour.slice(k, k + 2), 16));
    const cv = document.createElement("canvas");
    cv.width = w; cv.height = h;
    const ctx = cv.getContext("2d");
    const out = ctx.createImageData(w, h);
    for (let p = 0; p < w * h; p++) {
      const on = data[4 * p] === c[0] && data[4 * p + 1] === c[1] && data[4 * p + 2] === c[2];
      out.data[4 * p] = on ? c[0] : 0; out.data[4 * p + 1] = on ? c[1] : 0; out.data[4 * p + 2] = on ? c[2] : 0; out.data[4 * p + 3] = 255;
    }
    ctx.putImageData(out, 0, 0);
    const fig = document.createElement("figure");
    fig.appendChild(cv);
    fig.insertAdjacentHTML("beforeend", `<figcaption>level ${lv.level}${lv.level === 0 ? " (ego)" : ""}: ${lv.n_cells}</figcaption>`);
    box.appendChild(fig);
  }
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
      try {  // the change feed reloads the frame: the numbers; the views keep their token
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
    (job.phase ? ` · <span class="mono">${esc(job.phase)}</span> (${Math.round(100 * job.progress)} %)` : "") +
    (job.reason ? ` · <i>${job.reason}</i>` : "") + (job.error ? ` · <span class="err">${job.error}</span>` : "");
  const before = job.terms_before || {}, after = job.terms_after || {};
  const names = [...new Set([...Object.keys(before), ...Object.keys(after)])];
  $("ft-terms").innerHTML = names.length ? `<b>training objective</b>${table(names.map((k) => [k, fmt(before[k]), fmt(after[k])]), ["term", "before", "after"])}` : "";
  $("ft-definition").textContent = job.terms_definition ? `Training objective = ${job.terms_definition}.` : "";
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
  ctx.fillText(`training objective total ${fmt(hi)}`, 4, 12); ctx.fillText(fmt(lo), 4, cv.height - 6);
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

// ---------------------------------------------------------------- viewer
function setViewer(on, url) {
  $("viewer-toggle").checked = on;
  $("viewer-section").hidden = !on;
  // an unloaded iframe costs nothing: the viewer renders only while it is shown
  const want = on ? url : "about:blank";
  if ($("viewer").getAttribute("src") !== want) $("viewer").src = want;
  try { localStorage.setItem("flowviz.viewer", on ? "1" : "0"); } catch (e) { /* private mode */ }
}

function renderViewerLegend(L) {
  const m = L.viewer_points["motion mask"], h = L.viewer_points.height;
  $("viewer-legend").innerHTML =
    `<div>Points coloured by <b>motion mask</b>:</div><ul class="legend-list">${m.classes.map((c) => `<li><span class="swatch" style="background:${c.colour}"></span>${esc(c.label)}</li>`).join("")}</ul>` +
    `<div>by <b>height</b> (turbo, ${esc(h.unit)}):</div><div class="hbar"></div><div class="row small" style="justify-content:space-between;margin:0"><span>${h.min} m</span><span>${h.max} m</span></div>` +
    `<div class="dim">Extraction colours: see the Extraction panel's levels.</div>`;
}

// ---------------------------------------------------------------- start
async function main() {
  const health = await api("GET", "/api/health");
  ui.legend = await api("GET", "/api/legend");
  $("full-scale").textContent = String(ui.legend.flow_full_scale_cells);
  $("full-scale-m").textContent = ui.legend.flow_full_scale_m_per_frame.toFixed(2);
  renderViewerLegend(ui.legend);
  if (health.viewer_port) {
    const url = `${location.protocol}//${location.hostname}:${health.viewer_port}/`;
    $("viewer-link").href = url;
    let on = false;
    try { on = localStorage.getItem("flowviz.viewer") === "1"; } catch (e) { /* private mode */ }
    setViewer(on, url);
    $("viewer-toggle").addEventListener("change", () => setViewer($("viewer-toggle").checked, url));
  } else {
    $("viewer-section").hidden = true;
    $("viewer-link").hidden = true;
    $("viewer-toggle").parentElement.hidden = true;
  }
  const seqs = await api("GET", "/api/sequences");
  $("seq").innerHTML = seqs.map((s) => `<option value="${s.seq}">${s.seq} (${s.source})</option>`).join("");
  const cur = await api("GET", "/api/current");
  setFrameControls(cur);
  const detail = await api("GET", `/api/sequences/${cur.seq}`);
  ui.source = detail.source;
  ui.cameraFlowsList = detail.camera_flows || [];
  buildViews(detail.views);
  buildCameraViews(detail);
  const ft = await api("GET", "/api/finetune/settings");
  $("ft-steps").value = ft.steps; $("ft-lr").value = ft.lr; $("ft-sigma").value = ft.sigma_cells;
  await Promise.all([buildWeights(), refreshModel()]);
  loadFrame();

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
  setupTrajectoryZoom();
  $("ex-modality").addEventListener("change", () => { setExtractFlows(); runExtract(); });
  for (const id of ["ex-flow", "ex-depth", "ex-cells"]) $(id).addEventListener("change", runExtract);
  $("ex-run").addEventListener("click", runExtract);
  $("ft-run").addEventListener("click", runFinetune);
  $("ft-reset").addEventListener("click", resetModel);
  $("save").addEventListener("click", saveAs);
  $("lightbox").addEventListener("click", (ev) => { if (ev.target === $("lightbox")) closeLightbox(); });
  $("lb-close").addEventListener("click", closeLightbox);
  document.addEventListener("keydown", (ev) => {
    if (ev.target.tagName === "INPUT" || ev.target.tagName === "SELECT") return;
    if (ev.key === "Escape") closeLightbox();
    if (ev.key === "ArrowLeft") putCurrent({ step: -1 });
    if (ev.key === "ArrowRight") putCurrent({ step: 1 });
  });
  followChanges();
}

main().catch((e) => { document.body.insertAdjacentHTML("afterbegin", `<p class="err">flowviz failed to start: ${e.message}</p>`); });
