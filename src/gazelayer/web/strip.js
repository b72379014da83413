// gazelayer web viewer: the depth strip (a canvas): the scene's depth range as a context bar,
// a lane of labels, the zoomed plot of V, W, U, the view volume, the layers and the eye focus.
// Loaded before viewer.js, whose globals ($, st, fmt, currentScene, showTip, ...) it uses when called.
"use strict";

function niceStep(span, target) {
  const raw = span / target, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 2.5, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

function zoomRange(r) {
  const pts = [r.true_focus_dpt, r.layers.front_dpt, r.layers.back_dpt];
  if (r.uses_tracker) pts.push(r.focus.far_dpt, r.focus.near_dpt, r.fixation_dpt, r.measured_vergence_dpt);
  if (r.volume) pts.push(r.volume.far_dpt, r.volume.near_dpt);
  let lo = Math.min(...pts), hi = Math.max(...pts);
  const pad = Math.max(0.12, 0.25 * (hi - lo));
  lo = Math.max(0, lo - pad); hi = hi + pad;
  if (hi - lo < 0.4) { const c = (hi + lo) / 2; lo = Math.max(0, c - 0.2); hi = lo + 0.4; }
  return [lo, hi];
}

function binSet(set, lo, hi, n) {
  const out = new Array(n).fill(0);
  if (!set) return null;
  const bw = (hi - lo) / n;
  for (let i = 0; i < set.depths_dpt.length; i++) {
    const k = Math.floor((set.depths_dpt[i] - lo) / bw);
    if (k >= 0 && k < n) out[k] += set.weights[i];
  }
  return out;
}

function histogramBins(h, lo, hi, n) {
  const out = new Array(n).fill(0), bw = (hi - lo) / n;
  for (let i = 0; i < h.counts.length; i++) {
    if (!h.counts[i]) continue;
    const k = Math.floor((i * h.bin_dpt - lo) / bw);
    if (k >= 0 && k < n) out[k] += h.counts[i];
  }
  return out;
}

// greedy label placement: each label in the first row where it does not overlap a neighbour
function placeLabels(g, labels, rows) {
  const taken = Array.from({ length: rows }, () => []);
  labels.sort((a, b) => a.x - b.x);
  for (const l of labels) {
    const w = g.measureText(l.text).width + 8;
    l.x0 = l.x - w / 2; l.x1 = l.x + w / 2;
    l.row = taken.findIndex((row) => row.every((o) => l.x1 <= o.x0 || l.x0 >= o.x1));
    if (l.row < 0) l.row = rows - 1;
    taken[l.row].push(l);
  }
  return labels;
}

function drawStrip(r) {
  const cv = $("depth-strip"), dpr = window.devicePixelRatio || 1;
  const W = Math.max(200, cv.clientWidth), H = Math.max(150, cv.clientHeight);
  cv.width = Math.round(W * dpr); cv.height = Math.round(H * dpr);
  const g = cv.getContext("2d"); g.setTransform(dpr, 0, 0, dpr, 0, 0); g.clearRect(0, 0, W, H);
  g.font = "12px system-ui, sans-serif"; g.textBaseline = "alphabetic";
  const L = 10, R = 12, ctxTop = 4, ctxH = 14, laneTop = 26, rows = 2, laneH = 14;
  const T = laneTop + rows * laneH + 4, B = 30;
  const [zlo, zhi] = zoomRange(r);
  const X = (d) => L + (W - L - R) * (d - zlo) / (zhi - zlo);
  const reachHi = r.reachable_dpt[1], reachLo = r.reachable_dpt[0];
  const sceneHi = Math.max(r.histogram.counts.length * r.histogram.bin_dpt + 0.1, reachHi + 0.1, zhi);

  // context bar: the whole range 0..sceneHi with the zoom framed
  const CX = (d) => L + (W - L - R) * d / sceneHi;
  const nctx = Math.max(20, Math.floor((W - L - R) / 4));
  const ch = histogramBins(r.histogram, 0, sceneHi, nctx).map(Math.sqrt), cm = Math.max(...ch, 1e-12);
  g.fillStyle = "#f0f0f0"; g.fillRect(L, ctxTop, W - L - R, ctxH);
  g.fillStyle = "#b5b5b5";
  for (let i = 0; i < nctx; i++) { const hh = ctxH * ch[i] / cm; g.fillRect(CX(i * sceneHi / nctx), ctxTop + ctxH - hh, Math.max(1, (W - L - R) / nctx - 0.5), hh); }
  if (reachHi < sceneHi) hatch(g, CX(reachHi), ctxTop, CX(sceneHi) - CX(reachHi), ctxH);
  g.strokeStyle = "#111"; g.lineWidth = 1.5; g.strokeRect(CX(zlo), ctxTop - 1, Math.max(2, CX(zhi) - CX(zlo)), ctxH + 2);
  g.fillStyle = "#555"; g.font = "10px system-ui, sans-serif"; g.textAlign = "left";  // inside the bar: no collisions
  g.fillText("0", L + 2, ctxTop + ctxH - 3); g.textAlign = "right"; g.fillText(`${fmt(sceneHi, 1)} dpt`, W - R - 2, ctxTop + ctxH - 3);
  g.font = "12px system-ui, sans-serif";

  // zoomed plot
  // bins: whole multiples of the sets' 0.01 dpt quantum, so each quantum falls in one bin
  const q = r.histogram.bin_dpt, maxBins = Math.max(20, Math.min(160, Math.floor((W - L - R) / 3)));
  const k = Math.max(1, Math.ceil((zhi - zlo) / q / maxBins)), bw = k * q;
  const b0 = (Math.floor(zlo / q) - 0.5) * q, n = Math.ceil((zhi - b0) / bw), Y0 = H - B, PH = Y0 - T;
  if (reachHi < zhi) hatch(g, X(Math.max(reachHi, zlo)), T, X(zhi) - X(Math.max(reachHi, zlo)), PH);
  if (reachLo > zlo) hatch(g, X(zlo), T, X(reachLo) - X(zlo), PH);
  if (r.volume) {
    const x0 = X(r.volume.far_dpt), x1 = X(r.volume.near_dpt), wv = Math.max(3, x1 - x0);
    g.fillStyle = "rgba(230, 85, 13, 0.16)"; g.fillRect((x0 + x1 - wv) / 2, T, wv, PH);
    g.strokeStyle = "rgba(230, 85, 13, 0.7)"; g.lineWidth = 1; g.strokeRect((x0 + x1 - wv) / 2, T, wv, PH);
  }
  const b1 = b0 + n * bw;
  g.save(); g.beginPath(); g.rect(L, 0, W - L - R, H); g.clip();  // bins may start left of the axis
  const hist = histogramBins(r.histogram, b0, b1, n).map(Math.sqrt), hm = Math.max(...hist, 1e-12);
  g.fillStyle = "#d0d0d0";
  for (let i = 0; i < n; i++) { const hh = PH * 0.9 * hist[i] / hm; g.fillRect(X(b0 + i * bw) + 0.5, Y0 - hh, Math.max(1, X(b0 + bw) - X(b0) - 1), hh); }
  const sets = r.uses_tracker ? { V: binSet(r.sets.V, b0, b1, n), W: binSet(r.sets.W, b0, b1, n), U: binSet(r.sets.U, b0, b1, n) } : {};
  const yOf = (v, m) => Y0 - PH * 0.9 * v / m;
  const stepPath = (vals) => {
    const m = Math.max(...vals, 1e-12); g.beginPath();
    for (let i = 0; i < n; i++) { const y = yOf(vals[i], m); if (i === 0) g.moveTo(X(b0), y); else g.lineTo(X(b0 + i * bw), y); g.lineTo(X(b0 + (i + 1) * bw), y); }
  };
  if (sets.U) {  // U: filled, under the lines
    stepPath(sets.U); g.lineTo(X(b1), Y0); g.lineTo(X(b0), Y0); g.closePath();
    g.fillStyle = "rgba(230, 85, 13, 0.30)"; g.fill();
    stepPath(sets.U); g.strokeStyle = "#e6550d"; g.lineWidth = 1.5; g.setLineDash([]); g.stroke();
  }
  if (sets.V) { stepPath(sets.V); g.strokeStyle = "#2c7fb8"; g.lineWidth = 2; g.setLineDash([6, 3]); g.stroke(); g.setLineDash([]); }
  if (sets.W) {  // W: a line with dots at its bins, drawn last so that U cannot hide it
    stepPath(sets.W); g.strokeStyle = "#238b45"; g.lineWidth = 1.5; g.stroke();
    const m = Math.max(...sets.W, 1e-12); g.fillStyle = "#238b45";
    for (let i = 0; i < n; i++) if (sets.W[i] > 0) { g.beginPath(); g.arc(X(b0 + (i + 0.5) * bw), yOf(sets.W[i], m), 2, 0, 2 * Math.PI); g.fill(); }
  }
  g.restore();

  // vertical markers with labels in a lane above the plot
  const marks = [];
  const vmark = (d, color, text, dash) => { if (d === null || d === undefined || d < zlo || d > zhi) return; marks.push({ x: X(d), color, text, dash }); };
  if (r.layers.front_transparent) vmark(r.layers.back_dpt, "#6a3d9a", "plane");
  else { vmark(r.layers.back_dpt, "#6a3d9a", "back"); vmark(r.layers.front_dpt, "#6a3d9a", "front"); }
  vmark(r.true_focus_dpt, "#c0392b", "eye focus", [4, 3]);
  if (r.uses_tracker) vmark(r.measured_vergence_dpt, "#2c7fb8", "vergence", [1, 3]);
  placeLabels(g, marks, rows);
  for (const m of marks) {
    g.strokeStyle = m.color; g.lineWidth = 2; g.setLineDash(m.dash || []);
    g.beginPath(); g.moveTo(m.x, laneTop + m.row * laneH + 3); g.lineTo(m.x, Y0); g.stroke(); g.setLineDash([]);
    g.fillStyle = "#fff"; g.fillRect(m.x0 + 1, laneTop + m.row * laneH - 9, m.x1 - m.x0 - 2, 12);
    g.fillStyle = m.color; g.textAlign = "center"; g.fillText(m.text, m.x, laneTop + m.row * laneH + 1);
  }

  // axis
  g.strokeStyle = "#555"; g.lineWidth = 1; g.beginPath(); g.moveTo(L, Y0); g.lineTo(W - R, Y0); g.stroke();
  g.fillStyle = "#444"; g.textAlign = "center";
  const step = niceStep(zhi - zlo, Math.max(3, Math.floor((W - L - R) / 70)));
  const digits = step < 0.1 ? 2 : 1;
  let lastRight = -1e9;
  for (let d = Math.ceil(zlo / step - 1e-9) * step; d <= zhi + 1e-9; d += step) {
    const x = X(d), text = d.toFixed(digits), w = g.measureText(text).width;
    g.beginPath(); g.moveTo(x, Y0); g.lineTo(x, Y0 + 4); g.stroke();
    if (x - w / 2 > lastRight + 6 && x + w / 2 < W - R - 95) { g.fillText(text, x, Y0 + 16); lastRight = x + w / 2; }
  }
  g.textAlign = "right"; g.fillText("dpt, far → near", W - R, Y0 + 16);
  st.strip = { zlo, zhi, b0, L, R, W, n, bw, sets };
  describeStrip(r, zlo, zhi);
}

function hatch(g, x, y, w, h) {
  if (w <= 0) return;
  g.save(); g.beginPath(); g.rect(x, y, w, h); g.clip();
  g.fillStyle = "rgba(200,200,200,0.35)"; g.fillRect(x, y, w, h);
  g.strokeStyle = "rgba(120,120,120,0.5)"; g.lineWidth = 1;
  for (let k = -h; k < w; k += 6) { g.beginPath(); g.moveTo(x + k, y + h); g.lineTo(x + k + h, y); g.stroke(); }
  g.restore();
}

function describeStrip(r, zlo, zhi) {
  const sc = currentScene();
  let t = `Depth strip zoomed to ${fmt(zlo)}–${fmt(zhi)} dpt` + (sc ? ` of the scene's ${fmt(sc.far_dpt)}–${fmt(sc.near_dpt)} dpt` : "") + ". ";
  if (r.uses_tracker) t += `U's 95 % interval ${fmt(r.focus.far_dpt)}–${fmt(r.focus.near_dpt)} dpt, inferred focus ${fmt(r.focus.focus_dpt)} dpt. `;
  if (r.volume) t += `View volume ${fmt(r.volume.far_dpt)}–${fmt(r.volume.near_dpt)} dpt. `;
  t += `Display: ${layersText(r)}. Eye focus ${fmt(r.true_focus_dpt)} dpt. The display reaches ${fmt(r.reachable_dpt[0])}–${fmt(r.reachable_dpt[1])} dpt.`;
  $("depth-strip").setAttribute("aria-label", t); $("strip-text").textContent = t;
}

function stripHover(ev) {
  const s = st.strip, r = st.last; if (!s || !r) return;
  const box = $("depth-strip").getBoundingClientRect(), x = ev.clientX - box.left;
  const d = s.zlo + (x - s.L) / (s.W - s.L - s.R) * (s.zhi - s.zlo);
  if (d < s.zlo || d > s.zhi) { hideTip(); return; }
  const k = Math.min(s.n - 1, Math.max(0, Math.floor((d - s.b0) / s.bw)));
  const rel = (vals) => (vals ? fmt(vals[k] / Math.max(...vals, 1e-12), 2) : "–");
  let t = `${fmt(d)} dpt (${metresText(d)})`;
  if (r.uses_tracker) t += ` · V ${rel(s.sets.V)} · W ${rel(s.sets.W)} · U ${rel(s.sets.U)} of each curve's maximum`;
  if (d > r.reachable_dpt[1]) t += ` · beyond the display's reach (${fmt(r.reachable_dpt[1])} dpt)`;
  if (r.volume && d >= r.volume.far_dpt && d <= r.volume.near_dpt) t += " · inside the view volume";
  showTip(t, ev.clientX, ev.clientY);
}
