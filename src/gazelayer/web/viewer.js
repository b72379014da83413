// gazelayer web viewer: click where the eye looks, change the tracker, see what the eye sees.
//
// Requests: when the gaze, the tracker or the display changes, a reduced-size preview first, then
// the full-size refinement (with progress for long decompositions). When only the eye focus
// changes and the server holds the full-size patterns, straight to full size: the server
// re-perceives them (the answer says "decomposed": false). The newest value wins: it is sent at
// once; a request for other patterns is aborted (the server cancels it), one for the same
// patterns at another eye focus may finish its image (the server drops its quality), a late
// answer is never shown over a newer one. Answers come in two parts (NDJSON): the perceived image,
// then its ground truth and quality. Identical settings are never sent twice. A heartbeat notices
// a stopped server while the page is idle. The page state lives in the URL, so reload and shared
// links restore it.
"use strict";

const $ = (id) => document.getElementById(id);
const clientId = "c" + Math.random().toString(36).slice(2, 12);
const st = {
  config: null, scenes: [], scene: null, view: "colour",
  gazeDeg: [0, 0], cursorDeg: null, focusFollowsGaze: true, seed: 0,
  issued: 0, shown: 0, inflight: [], last: null,
  shownFull: null, shownPreview: null, fullKeys: [], failed: null,
  unreachable: false, retryTimer: null, progressTimer: null, sceneGone: null, instance: null,
  inputAt: new Map(), lastWanted: null,  // settings (JSON) -> when the user last turned to them (performance.now())
};
// input -> image of every full-size image shown (read by benchmarks/bench_web_scrub.py)
window.gazelayerTimings = [];


const SOURCE_WORDS = {
  both: "from vergence and gaze (V·W)", vergence_only: "from the vergence alone (V; W disjoint)",
  gaze_only: "from the gaze cone alone (W)", scene_range: "the whole scene range (no usable reading)",
  union: "spanning both V and W (they disagree)",
};

function fmt(x, digits = 2) { return (x === null || x === undefined || !isFinite(x)) ? "–" : Number(x).toFixed(digits); }
function metresText(dpt) { return dpt <= 1e-6 ? "infinity" : (dpt > 1 ? `${fmt(100 / dpt, 0)} cm` : `${fmt(1 / dpt, 2)} m`); }

function setStatus(state, text, progress) {
  const s = $("status"); s.dataset.state = state; $("status-text").textContent = text;
  const bar = $("progress");
  if (progress && progress.total > 0) { bar.hidden = false; bar.max = progress.total; bar.value = progress.done; }
  else bar.hidden = true;
}

function showError(msg) { $("error").textContent = msg || ""; }

class HttpError extends Error {
  constructor(status, msg, body) { super(`${status}: ${msg}`); this.status = status; this.body = body || {}; }
}

async function failure(r) {
  let body = null;
  try { body = await r.json(); } catch (e) { body = null; }
  const d = body && body.detail;
  const msg = Array.isArray(d) ? d.map((e) => `${(e.loc || []).slice(1).join(".")}: ${e.msg}`).join("\n")
                               : (d || r.statusText);
  return new HttpError(r.status, msg, body);
}

async function getJSON(url, opts) {
  const r = await fetch(url, opts);  // a network failure rejects with a TypeError
  if (!r.ok) throw await failure(r);
  return await r.json();
}

// the JSON objects of an NDJSON answer (or of a plain JSON one), each handed to ``onPart`` as it arrives
async function readParts(res, onPart) {
  const reader = res.body.getReader(), dec = new TextDecoder();
  let buf = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buf += dec.decode(value, { stream: true });
    let nl;
    while ((nl = buf.indexOf("\n")) >= 0) {
      const line = buf.slice(0, nl); buf = buf.slice(nl + 1);
      if (line.trim()) onPart(JSON.parse(line));
    }
  }
  if (buf.trim()) onPart(JSON.parse(buf));
}

// ---------------------------------------------------------------------------------------------
// state <-> URL

function writeURL() {
  const p = new URLSearchParams();
  p.set("scene", st.scene);
  p.set("gx", fmt(st.gazeDeg[0], 3)); p.set("gy", fmt(st.gazeDeg[1], 3));
  p.set("acc", $("accuracy").value); p.set("verr", $("vergence-error").value);
  if (!st.focusFollowsGaze) p.set("focus", $("true-focus").value);
  p.set("arch", $("architecture").value);
  if ($("fusion").value !== st.config.fusion) p.set("fusion", $("fusion").value);
  if ($("compare").value) p.set("cmp", $("compare").value);
  if (st.seed) p.set("seed", String(st.seed));
  if (st.view !== "colour") p.set("view", st.view);
  history.replaceState(null, "", "?" + p.toString());
}

function readURL() {
  const p = new URLSearchParams(location.search), num = (k) => (p.has(k) && isFinite(Number(p.get(k))) ? Number(p.get(k)) : null);
  return { scene: p.get("scene"), gx: num("gx"), gy: num("gy"), acc: num("acc"), verr: num("verr"), focus: num("focus"),
           arch: p.get("arch"), cmp: p.get("cmp"), seed: num("seed"), view: p.get("view"), fusion: p.get("fusion") };
}

// ---------------------------------------------------------------------------------------------
// what to compute

function currentScene() { return st.scenes.find((s) => s.name === st.scene); }

function wanted() {
  return {
    scene: st.scene, gaze_x_deg: st.gazeDeg[0], gaze_y_deg: st.gazeDeg[1],
    accuracy_deg: Number($("accuracy").value), vergence_error_dpt: Number($("vergence-error").value),
    true_focus_dpt: st.focusFollowsGaze ? null : Number($("true-focus").value),
    architecture: $("architecture").value, compare_with: $("compare").value || null, seed: st.seed,
    fusion: $("fusion").value,
  };
}
// what the patterns depend on (everything but the eye focus)
function patternKey(w) { const { true_focus_dpt, ...rest } = w; return JSON.stringify(rest); }

// the user changed something
function touch() {
  const str = JSON.stringify(wanted());
  if (str !== st.lastWanted) {  // asked for (again) now: a value revisited is timed from this input
    st.lastWanted = str;
    st.inputAt.delete(str);
    st.inputAt.set(str, performance.now());
    if (st.inputAt.size > 256) st.inputAt.delete(st.inputAt.keys().next().value);
  }
  writeURL(); updateCursor(); pump();
}

// send the newest settings at once; abort what cannot help show them
function pump() {
  if (!st.scene || !st.config || st.unreachable || st.sceneGone) return;
  const w = wanted(), str = JSON.stringify(w), key = patternKey(w);
  const done = st.shownFull === str || st.failed === str;
  const live = st.inflight.filter((r) => !r.aborted);
  // the oldest full-size request for the same patterns keeps running: its image is a step of the drag
  const keep = done ? null : live.find((r) => r.full && r.key === key && r.str !== str);
  for (const r of live) {
    if (r.str === str && !done) continue;
    if (r !== keep) { r.aborted = true; r.controller.abort(); }
  }
  if (done) { if (st.last && !st.failed && !st.inflight.some((r) => !r.aborted)) readyStatus(); return; }
  if (live.some((r) => r.str === str)) return;  // asked already
  const full = st.fullKeys.includes(key) || st.shownPreview === str || st.config.preview_px >= st.config.full_px;
  send(w, str, key, full);
}

function readyStatus() {
  const r = st.last;
  setStatus("refined", `ready · ${r.size_px}×${r.height_px} px` + (r.cached ? " (repeat, from cache)" : ""));
}

async function send(w, str, key, full) {
  const id = ++st.issued;
  const req = { id, str, key, full, controller: new AbortController(), aborted: false, started: performance.now() };
  st.inflight.push(req);
  const size = full ? null : st.config.preview_px;
  setStatus("busy", full ? `computing at ${st.config.full_px} px…` : `preview at ${size} px…`);
  clearTimeout(st.progressTimer);
  st.progressTimer = setTimeout(() => pollProgress(id), 350);
  try {
    const res = await fetch("/api/compute", {
      method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ ...w, size_px: size, request_id: id, client_id: clientId, stream: true }),
      signal: req.controller.signal,
    });
    if (!res.ok) throw await failure(res);
    await readParts(res, (part) => onPart(req, part));
    showError("");
  } catch (e) {
    if (e.name === "AbortError") { /* superseded by the user */ }
    else if (e instanceof HttpError && e.status === 404 && e.body.scene_gone === st.scene) sceneGone(st.scene);
    else if (e instanceof HttpError) { st.failed = str; showError(e.message); setStatus("error", `not computed (${e.status})`); }
    else if (!req.aborted) enterUnreachable();
  } finally {
    st.inflight = st.inflight.filter((r) => r !== req);
    if (!st.inflight.length) clearTimeout(st.progressTimer);
    $("status").dataset.requestId = String(st.shown);
    if (!st.inflight.some((r) => !r.aborted) && st.last && !st.last.preview && !st.failed && !st.unreachable &&
        !st.sceneGone && id === st.shown) readyStatus();
  }
  pump();
}

// one part of an answer: the image (shown unless a newer one is), its quality, or why none follows
function onPart(req, p) {
  if (p.part === "image" || p.part === "full") {
    if (p.stale || p.request_id <= st.shown) return;  // a late answer: never over a newer one
    st.shown = p.request_id; st.failed = null;
    applyView(p);
    if (req.full) {
      st.shownFull = req.str; st.fullKeys = [req.key, ...st.fullKeys.filter((k) => k !== req.key)].slice(0, 24);
      const entry = logTiming(req, p);
      if (p.part === "full") { entry.metrics_ms = entry.image_ms; entry.stage_seconds = p.stage_seconds; }
    } else st.shownPreview = req.str;
    if (p.part === "full") applyQuality(p);
  } else if (p.part === "metrics" && p.request_id === st.shown && st.last) {
    const entry = window.gazelayerTimings.findLast((t) => t.request_id === p.request_id);
    if (entry) { entry.metrics_ms = performance.now(); entry.stage_seconds = p.stage_seconds; }
    const images = { ...st.last.images, ...p.images };
    st.last = { ...st.last, ...p, images, part: "full" };
    applyQuality(st.last);
  } else if (p.part === "end" && p.request_id === st.shown) {
    if (p.error) showError(p.error);
    $("metrics").textContent = "quality not computed: a newer eye focus overtook it";
  }
}

function logTiming(req, p) {
  const input = st.inputAt.get(req.str), t = performance.now();
  const entry = { request_id: p.request_id, architecture: p.architecture, true_focus_dpt: p.true_focus_dpt,
                  input_ms: input === undefined ? req.started : input, sent_ms: req.started, image_ms: t,
                  server_image_s: p.image_seconds === undefined ? null : p.image_seconds };
  window.gazelayerTimings.push(entry);
  if (window.gazelayerTimings.length > 2000) window.gazelayerTimings.shift();
  const img = $("perceived");
  img.decode().then(() => { entry.painted_ms = performance.now(); }, () => {});
  return entry;
}

// what the server is doing for the newest request (a long decomposition: the static light field)
async function pollProgress(id) {
  const mine = () => st.inflight.find((r) => r.id === id && !r.aborted);
  if (!mine()) return;
  try {
    const p = await getJSON(`/api/progress?client_id=${clientId}`);
    const req = mine();
    if (req && p.running && p.request_id === id) {
      const secs = ` · ${fmt((performance.now() - req.started) / 1000, 0)} s`;
      const size = req.full ? "" : " (preview)";
      const words = p.stage === "decomposing" ? `decomposing${size} · iteration ${p.done}/${p.total}`
                  : p.stage === "focal stack" ? `rendering the focal stack${size} (then ${p.total} iterations)`
                  : `${p.stage}${size}`;
      setStatus("busy", words + secs, p);
    }
  } catch (e) { /* the compute request reports failures */ }
  if (mine()) st.progressTimer = setTimeout(() => pollProgress(id), 400);
}

// ---------------------------------------------------------------------------------------------
// the server's health: a heartbeat while idle, a banner when it is gone, a scene that went

const HEARTBEAT_MS = 1500, HEARTBEAT_TIMEOUT_MS = 3000;  // a dead server is noticed within 4.5 s

function startHeartbeat() {
  let beating = false;
  setInterval(async () => {
    if (beating || st.unreachable) return;  // the retry loop runs while unreachable
    beating = true;
    const c = new AbortController(), timer = setTimeout(() => c.abort(), HEARTBEAT_TIMEOUT_MS);
    try {
      const r = await fetch("/api/health", { signal: c.signal, cache: "no-store" });
      if (!r.ok) throw new Error(String(r.status));
      const { instance } = await r.json();
      if (st.instance && instance !== st.instance) await restarted();  // between two beats
      st.instance = instance;
    } catch (e) { if (!st.unreachable) enterUnreachable(); }
    finally { clearTimeout(timer); beating = false; }
  }, HEARTBEAT_MS);
}

// the server was restarted: its scenes may differ (an upload it did not keep)
async function restarted() {
  await refreshScenes(bounded());
  if (st.scene && !currentScene()) sceneGone(st.scene); else pump();
}

function enterUnreachable() {
  st.unreachable = true;
  setStatus("unreachable", "server unreachable");
  const b = $("banner"); b.hidden = false;
  b.textContent = "The server is unreachable (stopped, or the network is down). The images show the last result, " +
                  "marked stale; retrying every 2 s.";
  markStale(true);
  clearTimeout(st.retryTimer);
  st.retryTimer = setTimeout(retry, 2000);
}

async function retry() {
  try {
    await getJSON("/api/config", bounded());
    st.unreachable = false; $("banner").hidden = true; markStale(false);
    await restarted();
  } catch (e) { st.retryTimer = setTimeout(retry, 2000); }
}

// the fetch options of a recovery request: bounded like a heartbeat, so that a request a dying
// server accepted but never answers cannot stall the retry loop or the heartbeat
function bounded() { return { signal: AbortSignal.timeout(HEARTBEAT_TIMEOUT_MS), cache: "no-store" }; }

// the scene shown is no longer on the server (a restart without its upload folder, or dropped to
// make room): say so, mark what is shown stale, offer to upload again
function sceneGone(name) {
  st.sceneGone = name;
  for (const r of st.inflight) { r.aborted = true; r.controller.abort(); }
  markStale(true);
  setStatus("error", "scene gone");
  const b = $("banner"); b.hidden = false; b.textContent = "";
  b.append(`The scene “${name}” is no longer on the server (it was restarted without keeping uploads, ` +
           "or dropped it to make room for newer ones). What you see is stale. ");
  const again = document.createElement("button");
  again.type = "button"; again.id = "upload-again"; again.textContent = "Upload it again";
  again.addEventListener("click", () => { $("upload-box").open = true; $("upload-form").querySelector("input[name=color]").focus(); });
  b.append(again, " or choose another scene.");
  refreshScenes().catch(() => {});
}

function clearSceneGone() {
  if (!st.sceneGone) return;
  st.sceneGone = null; $("banner").hidden = true; markStale(false);
}

function markStale(on) {
  for (const el of document.querySelectorAll(".imgwrap")) el.classList.toggle("stale", on);
}

// ---------------------------------------------------------------------------------------------
// showing a result

function placeMarker(el, deg) {
  const sc = currentScene();
  if (!sc || !deg) { el.style.display = "none"; return; }
  const fx = deg[0] / sc.fov_deg + 0.5, fy = deg[1] / sc.fov_y_deg + 0.5;
  const inside = fx >= 0 && fx <= 1 && fy >= 0 && fy <= 1;
  el.style.display = inside ? "block" : "none";
  el.style.left = (100 * fx) + "%"; el.style.top = (100 * fy) + "%";
}

function updateCursor() {
  const r = st.last, pending = st.cursorDeg || st.gazeDeg;
  const same = r && r.scene === st.scene && Math.abs(r.gaze_deg[0] - pending[0]) < 1e-6 && Math.abs(r.gaze_deg[1] - pending[1]) < 1e-6;
  placeMarker($("gaze-cursor"), same ? null : pending);
}

function layersText(d) {
  const L = d.layers;
  return L.front_transparent ? `one plane at ${fmt(L.back_dpt)} dpt (front transparent)`
                             : `front ${fmt(L.front_dpt)} · back ${fmt(L.back_dpt)} dpt`;
}
function metricsText(m) {
  const psnr = m.psnr_db === null ? "∞" : fmt(m.psnr_db, 1);  // null: identical images
  return `PSNR ${psnr} dB · SSIM ${fmt(m.ssim, 3)} · FLIP ${fmt(m.flip, 3)}`;
}
function fillNotices(ul, list) {
  ul.innerHTML = "";
  for (const n of list) { const li = document.createElement("li"); li.dataset.kind = n.kind; li.textContent = n.text; ul.appendChild(li); }
}

// the image part of an answer: the perceived image, the patterns and the readouts (not the quality)
function applyView(r) {
  st.last = r;
  clearSceneGone(); markStale(false);
  for (const [id, key] of [["perceived", "perceived"], ["front-pattern", "front"], ["back-pattern", "back"]]) {
    if ($(id).src !== r.images[key]) $(id).src = r.images[key];
  }
  $("perceived").alt = `perceived by an eye focused at ${fmt(r.true_focus_dpt)} dpt through the ${r.architecture} display`;
  $("perceived-caption").textContent = `perceived at ${fmt(r.true_focus_dpt)} dpt eye focus · ${r.size_px}×${r.height_px} px` +
                                       (r.preview ? " (preview)" : "");
  $("metrics").textContent = "PSNR · SSIM · FLIP: computing…";
  $("metrics").dataset.pending = "true";
  $("truth-wrap").classList.add("pending");
  $("front-caption").textContent = r.layers.front_transparent ? "front layer: transparent"
    : `front layer at ${fmt(r.layers.front_dpt)} dpt (the lower-resolution panel)`;
  $("back-caption").textContent = `back layer at ${fmt(r.layers.back_dpt)} dpt`;

  const mode = $("mode");
  if (r.mode) {
    mode.textContent = r.mode.replace("_", "-") + (r.architecture.startsWith("ours_") ? " (forced)" : "");
    mode.className = "help"; mode.dataset.help = "mode-" + r.mode;
    mode.setAttribute("aria-describedby", "help-mode-" + r.mode);
  } else {
    mode.textContent = `${r.mode_line} (no modes)`; mode.className = "none"; mode.dataset.help = "";
    mode.removeAttribute("aria-describedby");
  }
  mode.dataset.mode = r.mode || "";
  $("display-words").textContent = r.display.charAt(0).toUpperCase() + r.display.slice(1) + ".";
  fillNotices($("notices"), r.notices);
  for (const el of document.querySelectorAll(".tracker-only")) el.classList.toggle("hidden-for-display", !r.uses_tracker);
  for (const el of document.querySelectorAll(".ours-only")) el.classList.toggle("hidden-for-display", !r.volume);
  $("tracker-note").hidden = r.uses_tracker;

  const vol = $("volume");
  if (r.volume) {
    vol.textContent = `${fmt(r.volume.far_dpt)}–${fmt(r.volume.near_dpt)} dpt (±${fmt(r.volume.half_width_dpt, 3)})` +
                      (r.volume.clamped ? ` · clamped to the reachable ${fmt(r.reachable_dpt[0])}–${fmt(r.reachable_dpt[1])} dpt` : "");
    vol.dataset.halfWidthDpt = String(r.volume.half_width_dpt);
  } else { vol.textContent = "–"; vol.dataset.halfWidthDpt = ""; }
  $("layers").textContent = layersText(r);
  $("focus").textContent = `${fmt(r.focus.focus_dpt)} dpt, 95 %: ${fmt(r.focus.far_dpt)}–${fmt(r.focus.near_dpt)} dpt, ` +
                           SOURCE_WORDS[r.focus.source];
  $("reading").textContent = `gaze (${fmt(r.measured_gaze_deg[0])}°, ${fmt(r.measured_gaze_deg[1])}°), ` +
    `vergence ${fmt(r.measured_vergence_dpt)} dpt (±${fmt(r.uncertainty_dpt)})`;
  timingText(r);

  if (st.focusFollowsGaze) { $("true-focus").value = r.true_focus_dpt; $("true-focus-out").textContent = fmt(r.true_focus_dpt); }
  placeMarker($("gaze-true"), r.gaze_deg);
  placeMarker($("gaze-measured"), r.uses_tracker ? r.measured_gaze_deg : null);
  updateCursor();
  drawStrip(r);
  describeScene();
}

function timingText(r) {
  const what = r.cached ? "repeat (cached)" : r.decomposed ? `decomposed ${r.decomposed_for.join(" + ")}` : "re-perceived (no decomposition)";
  const secs = r.seconds === undefined ? `image in ${fmt(r.image_seconds * 1000, 0)} ms` : `${fmt(r.seconds * 1000, 0)} ms`;
  $("timing").textContent = `${secs} · ${what}` + (r.iterations ? ` · ${r.iterations} NTF it.` : "");
  $("timing").dataset.decomposed = String(r.decomposed);
}

// the quality part: the ground truth, PSNR/SSIM/FLIP, the comparison
function applyQuality(r) {
  $("ground-truth").src = r.images.ground_truth;
  $("ground-truth").alt = `ground truth at ${fmt(r.true_focus_dpt)} dpt`;
  $("truth-caption").textContent = `ground truth at ${fmt(r.true_focus_dpt)} dpt eye focus: the real scene's depth of field`;
  $("truth-wrap").classList.remove("pending");
  $("metrics").textContent = metricsText(r.metrics);
  $("metrics").dataset.pending = "false";
  timingText(r);
  applyComparison(r);
}

function applyComparison(r) {
  const c = r.comparison, panel = $("compare-panel");
  panel.hidden = !c;
  if (!c) return;
  $("compare-title").textContent = `${r.architecture} vs. ${c.architecture}, same gaze and eye focus`;
  $("compare-perceived").src = c.images.perceived;
  $("compare-caption").textContent = `${c.architecture}: ${layersText(c)}` + (c.mode ? `, ${c.mode.replace("_", "-")} mode` : "");
  $("compare-metrics").textContent = metricsText(c.metrics);
  $("ssim-a").src = r.images.ssim_map; $("ssim-b").src = c.images.ssim_map;
  $("ssim-lo").textContent = `SSIM ${fmt(r.ssim_map_range[0], 2)}` + (r.ssim_map_range[0] > 0 ? " or less" : "");
  $("ssim-a-caption").textContent = `SSIM map, ${r.architecture} vs. truth (mean ${fmt(r.metrics.ssim, 3)})`;
  $("ssim-b-caption").textContent = `SSIM map, ${c.architecture} vs. truth (mean ${fmt(c.metrics.ssim, 3)})`;
  fillNotices($("compare-notices"), c.notices.map((n) => ({ kind: n.kind, text: `${c.architecture}: ${n.text}` })));
}

// ---------------------------------------------------------------------------------------------
// tooltips (hover and keyboard focus)

function showTip(text, x, y) {
  const tip = $("tip"); tip.textContent = text; tip.hidden = false;
  const w = tip.offsetWidth, h = tip.offsetHeight;
  tip.style.left = Math.max(4, Math.min(window.innerWidth - w - 4, x + 12)) + "px";
  tip.style.top = Math.max(4, Math.min(window.innerHeight - h - 4, y + 14)) + "px";
}
function hideTip() { $("tip").hidden = true; }
// the explanation of a help term: its entry in the page's glossary (which aria-describedby names)
function helpFor(el) {
  const entry = el.dataset.help ? document.getElementById("help-" + el.dataset.help) : null;
  return entry ? entry.textContent.replace(/\s+/g, " ").trim() : "";
}
function setupHelp() {
  for (const el of document.querySelectorAll(".help")) {
    const show = (x, y) => { const t = helpFor(el); if (t) showTip(t, x, y); };
    el.addEventListener("mouseenter", (e) => show(e.clientX, e.clientY));
    el.addEventListener("mouseleave", hideTip);
  }
  const cv = $("depth-strip");
  cv.addEventListener("mousemove", stripHover); cv.addEventListener("mouseleave", hideTip);
}

// ---------------------------------------------------------------------------------------------
// scenes, gaze, keyboard

function describeScene() {
  const sc = currentScene(); if (!sc) return;
  const r = st.last && st.last.scene === st.scene ? st.last : null;
  const view = st.view === "depth" ? "depth map" : "all-in-focus colour image";
  let t = `Scene ${sc.name}, ${view}, ${fmt(sc.fov_deg, 1)}° × ${fmt(sc.fov_y_deg, 1)}°, depths ${fmt(sc.far_dpt)}–${fmt(sc.near_dpt)} dpt. `;
  t += `The eye looks at (${fmt(st.gazeDeg[0])}°, ${fmt(st.gazeDeg[1])}°)` + (r ? `, scene depth ${fmt(r.fixation_dpt)} dpt` : "") + ". ";
  t += "Arrow keys move a cursor, Enter makes the eye look there.";
  $("scene-box").setAttribute("aria-label", t);
  $("scene-image").alt = `${sc.name}: ${view}`;
}

function loadSceneImage() {
  $("scene-image").src = `/api/scenes/${encodeURIComponent(st.scene)}/${st.view === "depth" ? "depth" : "image"}.png`;
  $("view-colour").setAttribute("aria-pressed", String(st.view !== "depth"));
  $("view-depth").setAttribute("aria-pressed", String(st.view === "depth"));
  const sc = currentScene();
  $("depth-legend").hidden = st.view !== "depth" || !sc;
  if (sc) {
    $("depth-legend").querySelector(".bar").style.background = `linear-gradient(to right, ${sc.depth_colormap.join(", ")})`;
    $("depth-far").textContent = `far ${fmt(sc.far_dpt)} dpt`; $("depth-near").textContent = `near ${fmt(sc.near_dpt)} dpt`;
  }
  describeScene();
}

// the scene menu from the server's list; a scene shown but gone stays as a disabled entry saying so
async function refreshScenes(opts) {
  st.scenes = await getJSON("/api/scenes", opts);
  const sel = $("scene-select"); sel.innerHTML = "";
  for (const s of st.scenes) {
    const o = document.createElement("option"); o.value = s.name;
    o.textContent = `${s.name} (${s.source})`; sel.appendChild(o);
  }
  if (st.scene && !currentScene()) {
    const o = document.createElement("option"); o.value = st.scene; o.disabled = true;
    o.textContent = `${st.scene} (gone from the server)`; sel.appendChild(o);
  }
  if (st.scene) sel.value = st.scene;
}

// fetch the scenes and show ``name`` (if known; else the current or the default one) with ``gaze``
async function loadScenes(name, gaze) {
  const asked = name;
  st.scenes = await getJSON("/api/scenes");
  const known = (n) => n && st.scenes.some((s) => s.name === n);
  const chosen = known(name) ? name : known(st.scene) ? st.scene : st.config.default_scene || st.scenes[0].name;
  st.scene = chosen;
  await refreshScenes();
  selectScene(chosen, chosen === name && gaze ? roundGaze(gaze) : null);
  if (asked && !known(asked)) {
    const b = $("banner"); b.hidden = false;
    b.textContent = `The scene “${asked}” of this link is not on the server (an upload it no longer keeps?); showing ${chosen}.`;
  }
}

function selectScene(name, gaze) {
  if (!st.scenes.some((s) => s.name === name)) return;  // the entry of a scene that is gone
  clearSceneGone();
  st.scene = name; $("scene-select").value = name;
  const sc = currentScene();
  st.gazeDeg = gaze || [0, 0]; st.cursorDeg = null;
  document.documentElement.style.setProperty("--aspect", `${sc.width_px} / ${sc.height_px}`);
  $("true-focus").max = Math.min(st.config.limits.true_focus_dpt[1], Math.ceil(Math.max(sc.near_dpt, 5) + 0.5));
  const proto = sc.pitch_vs_prototype;
  const pitch = Math.abs(proto - 1) < 0.01 ? "the prototype's pitch" : `${fmt(proto, 2)}× the prototype's pitch`;
  $("scene-info").textContent = `Field ${fmt(sc.fov_deg, 2)}° × ${fmt(sc.fov_y_deg, 2)}° on ${sc.width_px}×${sc.height_px} px: ` +
    `${fmt(sc.pitch_deg, 4)}°/px (${fmt(1 / sc.pitch_deg, 1)} px/deg), ${pitch}. Depths ${fmt(sc.far_dpt)}–${fmt(sc.near_dpt)} dpt.`;
  loadSceneImage();
  placeMarker($("gaze-true"), null); placeMarker($("gaze-measured"), null);
  touch();
}

function clampGaze(deg) {
  const sc = currentScene(), hx = sc.fov_deg / 2, hy = sc.fov_y_deg / 2;
  return [Math.min(hx, Math.max(-hx, deg[0])), Math.min(hy, Math.max(-hy, deg[1]))];
}
// gaze angles to 0.001 deg (a thirtieth of the prototype's pixel): what the URL keeps, so a
// reloaded view asks for exactly the same computation
function roundGaze(deg) { return clampGaze(deg.map((v) => Math.round(v * 1000) / 1000)); }

function onSceneClick(ev) {
  const sc = currentScene(); if (!sc) return;
  const box = $("scene-image").getBoundingClientRect();
  const fx = (ev.clientX - box.left) / box.width, fy = (ev.clientY - box.top) / box.height;
  if (fx < 0 || fx > 1 || fy < 0 || fy > 1) return;
  st.gazeDeg = roundGaze([(fx - 0.5) * sc.fov_deg, (fy - 0.5) * sc.fov_y_deg]); st.cursorDeg = null;
  touch();
}

function onSceneKey(ev) {
  const sc = currentScene(); if (!sc) return;
  const moves = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] };
  if (moves[ev.key]) {
    ev.preventDefault();
    const step = sc.fov_deg / (ev.shiftKey ? 8 : 32), c = st.cursorDeg || st.gazeDeg.slice();
    st.cursorDeg = roundGaze([c[0] + moves[ev.key][0] * step, c[1] + moves[ev.key][1] * step]);
    updateCursor();
    $("scene-live").textContent = `cursor at (${fmt(st.cursorDeg[0])}°, ${fmt(st.cursorDeg[1])}°); Enter to look there`;
  } else if ((ev.key === "Enter" || ev.key === " ") && st.cursorDeg) {
    ev.preventDefault();
    st.gazeDeg = st.cursorDeg; st.cursorDeg = null;
    $("scene-live").textContent = `the eye looks at (${fmt(st.gazeDeg[0])}°, ${fmt(st.gazeDeg[1])}°)`;
    touch();
  } else if (ev.key === "Escape" && st.cursorDeg) {
    st.cursorDeg = null; updateCursor();
  }
}

async function onUpload(ev) {
  ev.preventDefault();
  const msg = $("upload-message"); msg.className = ""; msg.textContent = "uploading…";
  try {
    const res = await getJSON("/api/scenes/upload", { method: "POST", body: new FormData($("upload-form")) });
    msg.className = "ok";
    msg.textContent = `added ${res.name} (${res.width_px}×${res.height_px} px, ${fmt(res.fov_deg, 1)}° across, ` +
                      `depths ${fmt(res.far_dpt)}–${fmt(res.near_dpt)} dpt; depth map: ${res.depth_read_as})` +
                      (res.kept ? "; kept across restarts" : "; kept until the server stops");
    msg.dataset.depthUnit = res.depth_unit;
    await loadScenes(res.name);
  } catch (e) { msg.textContent = e instanceof HttpError ? e.message.replace(/^\d+: /, "") : "the server is unreachable"; }
}

// ---------------------------------------------------------------------------------------------

function setupSlider(id, range, value) {
  const el = $(id); el.min = range[0]; el.max = range[1]; el.value = value;
  $(id + "-out").textContent = fmt(Number(el.value));
  el.addEventListener("input", () => { $(id + "-out").textContent = fmt(Number(el.value)); touch(); });
}

function fillDisplays(sel, withNone) {
  for (const a of st.config.architectures) {
    const o = document.createElement("option"); o.value = a; o.textContent = st.config.architecture_labels[a]; sel.appendChild(o);
  }
  if (withNone) sel.value = "";
}

async function main() {
  try {
    st.config = await getJSON("/api/config");
    const lim = st.config.limits, d = st.config.defaults, u = readURL();
    const within = (v, range, dflt) => (v === null ? dflt : Math.min(range[1], Math.max(range[0], v)));
    setupSlider("accuracy", lim.accuracy_deg, within(u.acc, lim.accuracy_deg, d.accuracy_deg));
    setupSlider("vergence-error", lim.vergence_error_dpt, within(u.verr, lim.vergence_error_dpt, d.vergence_error_dpt));
    setupSlider("true-focus", lim.true_focus_dpt, within(u.focus, lim.true_focus_dpt, 1.0));
    $("true-focus").addEventListener("input", () => { st.focusFollowsGaze = false; $("focus-follows-gaze").checked = false; touch(); });
    if (u.focus !== null) { st.focusFollowsGaze = false; $("focus-follows-gaze").checked = false; }
    $("focus-follows-gaze").addEventListener("change", (e) => { st.focusFollowsGaze = e.target.checked; touch(); });
    fillDisplays($("architecture"), false); fillDisplays($("compare"), true);
    if (st.config.architectures.includes(u.arch)) $("architecture").value = u.arch;
    if (st.config.architectures.includes(u.cmp)) $("compare").value = u.cmp;
    $("architecture").addEventListener("change", touch);
    $("compare").addEventListener("change", touch);
    for (const f of st.config.fusions) {
      const o = document.createElement("option"); o.value = f; o.textContent = f.replace("_", " "); $("fusion").appendChild(o);
    }
    $("fusion").value = st.config.fusions.includes(u.fusion) ? u.fusion : st.config.fusion;
    $("fusion").addEventListener("change", touch);
    st.seed = u.seed !== null && u.seed >= 0 ? Math.floor(u.seed) : 0; $("seed-out").textContent = st.seed;
    $("resample").addEventListener("click", () => { st.seed += 1; $("seed-out").textContent = st.seed; touch(); });
    st.view = u.view === "depth" ? "depth" : "colour";
    $("view-colour").addEventListener("click", () => { st.view = "colour"; loadSceneImage(); writeURL(); });
    $("view-depth").addEventListener("click", () => { st.view = "depth"; loadSceneImage(); writeURL(); });
    $("scene-select").addEventListener("change", (e) => selectScene(e.target.value));
    $("scene-box").addEventListener("click", onSceneClick);
    $("scene-box").addEventListener("keydown", onSceneKey);
    $("upload-form").addEventListener("submit", onUpload);
    setupHelp();
    $("upload-limit").textContent = `each file at most ${Number(st.config.max_upload_mib.toPrecision(3))} MiB`;
    startHeartbeat();
    $("ssim-legend").querySelector(".bar").style.background = `linear-gradient(to right, ${st.config.ssim_colormap.join(", ")})`;
    window.addEventListener("resize", () => { if (st.last) drawStrip(st.last); });
    await loadScenes(u.scene, u.gx !== null && u.gy !== null ? [u.gx, u.gy] : null);
  } catch (e) {
    if (e instanceof HttpError) { showError(String(e.message)); setStatus("error", "error"); }
    else enterUnreachableAtStart();
  }
}

function enterUnreachableAtStart() {
  setStatus("unreachable", "server unreachable");
  const b = $("banner"); b.hidden = false; b.textContent = "The server is unreachable; reload the page once it runs.";
}

main();
