// The calibration page: draws what the session says, reports what it drew, forwards keys.
"use strict";
const TOKEN = new URLSearchParams(location.search).get("token") || "";
const CARD_W_MM = 85.60, CARD_H_MM = 53.98;
const SCREEN_KEY = `${screen.width}x${screen.height}@${window.devicePixelRatio || 1}`;
let state = null, mmPerPx = null, shownKey = null, markersFor = null;
let dotR = 5, innerR = 24, targetPx = 60;
const $ = (id) => document.getElementById(id);

async function api(path, body) {
  const sep = path.includes("?") ? "&" : "?";
  const opts = body === undefined ? {} : {method: "POST", body: JSON.stringify(body),
    headers: {"Content-Type": "application/json"}};
  const r = await fetch(`${path}${sep}token=${encodeURIComponent(TOKEN)}`, opts);
  return r.json();
}

function viewport() { return {w: window.innerWidth, h: window.innerHeight}; }
function mmToPx(u, v) { const s = viewport(); return [s.w / 2 + u / mmPerPx, s.h / 2 + v / mmPerPx]; }
function pxToMm(x, y) { const s = viewport(); return [(x - s.w / 2) * mmPerPx, (y - s.h / 2) * mmPerPx]; }

// --- screen measurement -------------------------------------------------------------
function setCard(px) {
  px = Math.max(150, Math.min(1200, px));
  $("card-slider").value = px;
  $("card").style.width = `${px}px`;
  $("card").style.height = `${px * CARD_H_MM / CARD_W_MM}px`;
  $("card-readout").textContent = `${px.toFixed(1)} px → ${(CARD_W_MM / px * viewport().w).toFixed(0)} mm wide screen`;
}
$("card-slider").addEventListener("input", (e) => setCard(parseFloat(e.target.value)));
async function submitScreen() {
  const s = viewport();
  const mm = parseFloat($("width-mm").value);
  const body = {key: SCREEN_KEY, width_px: s.w, height_px: s.h};
  if (isFinite(mm) && mm > 0) body.width_mm = mm; else body.card_width_px = parseFloat($("card-slider").value);
  $("screen-ok").disabled = true;
  const r = await api("/api/screen", body);
  if (r.error) { $("saved-note").textContent = r.error; $("screen-ok").disabled = false; }
}
$("screen-ok").addEventListener("click", submitScreen);
$("accept").addEventListener("click", () => api("/api/decision", {decision: "accept"}));
$("redo").addEventListener("click", () => api("/api/decision", {decision: "redo"}));

// --- drawing ------------------------------------------------------------------------
function placeMarkers(layout) {
  const tag = JSON.stringify(layout) + mmPerPx;
  if (markersFor === tag) return;
  markersFor = tag;
  const side = layout.marker_mm / mmPerPx;
  layout.corners_mm.forEach(([u, v], k) => {
    const img = $(`marker${k}`);
    const [x, y] = mmToPx(u, v);
    Object.assign(img.style, {left: `${x}px`, top: `${y}px`, width: `${side}px`, height: `${side}px`,
                              display: "block"});
    img.src = `/marker/${k}.png?token=${encodeURIComponent(TOKEN)}`;
  });
}

function drawTarget(t) {
  const el = $("target");
  if (!t) { el.hidden = true; shownKey = null; return; }
  const [x, y] = mmToPx(t.u_mm, t.v_mm);
  Object.assign(el.style, {left: `${x}px`, top: `${y}px`, width: `${targetPx}px`, height: `${targetPx}px`});
  el.hidden = false;
  if (shownKey !== t.key) {
    shownKey = t.key;
    // Report where the dot really is (from the DOM), in screen mm, after layout.
    requestAnimationFrame(() => {
      const r = $("dot").getBoundingClientRect();
      const [u, v] = pxToMm(r.left + r.width / 2, r.top + r.height / 2);
      api("/api/shown", {key: t.key, u_mm: u, v_mm: v});
    });
  }
}

function fmt(x, d = 2) { return x === null || x === undefined ? "–" : Number(x).toFixed(d); }

function drawReview(res) {
  const rho = res.rho_deg;
  $("rho").textContent = `ρ (CalNN, Eq. 6) = (${fmt(rho.calnn[0])}°, ${fmt(rho.calnn[1])}°); ` +
    `constant offset (Eq. 1–2) = (${fmt(rho.baseline[0])}°, ${fmt(rho.baseline[1])}°)`;
  drawGeometry(res);
  const v = res.validation, tb = $("val-table").querySelector("tbody");
  tb.innerHTML = "";
  for (const p of v.per_distance.concat([{distance_mm: "all", n_fixations: v.n_fixations,
      before_deg: v.before_deg, after_baseline_deg: v.after_baseline_deg, after_calnn_deg: v.after_calnn_deg,
      after_geometry_deg: v.after_geometry_deg}])) {
    const tr = document.createElement("tr");
    const d = p.distance_mm === "all" ? "all" : `${(p.distance_mm / 10).toFixed(0)} cm`;
    tr.innerHTML = `<td>${d}</td><td>${p.n_fixations}</td><td>${fmt(p.before_deg)}°</td>` +
      `<td>${fmt(p.after_baseline_deg)}°</td><td>${fmt(p.after_calnn_deg)}°</td>` +
      `<td>${fmt(p.after_geometry_deg)}°</td>`;
    tb.appendChild(tr);
  }
  $("val-note").textContent = `mean angular error on ${v.n_fixations} validation fixations ` +
    `(${v.data} data; targets not used for ρ)`;
}

// The wearer's fitted geometry: what was kept, with its 95 % intervals, or why ρ alone.
function drawGeometry(res) {
  const g = res.geometry, el = $("geometry");
  if (!g) { el.textContent = ""; return; }
  const iv = (k, d = 1) => g.intervals[k] ? ` [${fmt(g.intervals[k][0], d)}, ${fmt(g.intervals[k][1], d)}]` : "";
  const axes = ["x", "y", "z"].map((a, i) => g.kept.includes("eye_" + a)
    ? `${a} ${fmt(g.eye_mm[i], 1)}${iv("eye_" + a)}` : `${a} ${fmt(g.eye_mm[i], 1)} (nominal)`);
  const gain = g.kept.includes("gain") ? `gain ${fmt(g.gain, 3)}${iv("gain", 3)}` : "gain 1 (nominal)";
  el.textContent = `Geometry: eye ${axes.join(", ")} mm; ${gain}; ` +
    `kept: ${g.kept.length ? g.kept.join(", ") : "bias only"} ` +
    `(${g.fit.n_fixations} fixations at ${g.fit.n_distances} distances). ` +
    (res.geometry_used ? "Saved in the profile." : (res.geometry_note || ""));
  el.dataset.used = res.geometry_used ? "yes" : "no";
}

function render(s) {
  state = s;
  document.body.dataset.phase = s.phase;
  document.body.classList.toggle("paused", !!s.paused);
  if (s.screen) mmPerPx = s.screen.mm_per_px;
  $("screen-step").hidden = s.phase !== "screen";
  if (s.phase === "screen" && s.saved_screen && !$("card").dataset.preset) {
    $("card").dataset.preset = "1";
    setCard(CARD_W_MM / s.saved_screen.mm_per_px);
    $("saved-note").textContent = "(this screen was measured before: check and confirm)";
  }
  if (s.layout && mmPerPx) placeMarkers(s.layout);
  const recording = (s.phase === "calibrate" || s.phase === "validate") && s.target && mmPerPx;
  drawTarget(recording ? s.target : null);
  const instr = {position: ["Move to the new distance", s.message], starting: ["Connecting", s.message],
    compute: ["Computing", s.message], saved: ["Done", s.message], aborted: ["Aborted", s.message],
    device_lost: ["Device lost", s.message], error: ["Error", s.message]}[s.phase];
  const reviewShown = (s.phase === "review" || s.phase === "saved") && !!s.result;
  $("instructions").hidden = !instr || reviewShown;
  if (instr) {
    $("instr-title").textContent = instr[0];
    let text = instr[1] || "";
    if (s.phase === "position" && s.distance) {
      const m = s.distance.measured_mm;
      text += ` — measured: ${m ? (m / 10).toFixed(0) + " cm" : "markers not seen"}`;
    }
    $("instr-text").textContent = text;
  }
  $("review").hidden = !reviewShown;
  $("review-buttons").hidden = s.phase !== "review";
  $("saved-msg").hidden = s.phase !== "saved";
  $("saved-msg").textContent = s.phase === "saved" ? `Done: ${s.message}` : "";
  if (s.result && s.result.validation) drawReview(s.result);
  $("phase").textContent = s.paused ? `${s.phase} (paused)` : s.phase;
  const p = s.progress;
  $("progress").textContent = p ? `calibration ${p.cal_done}/${p.cal_total} · validation ${p.val_done}/${p.val_total}` : "";
  $("message").textContent = s.message || "";
  const st = s.stability;
  $("stability").textContent = st && recording ? ` · ${st.reason || "stable"}` +
    (st.gaze_sd_deg !== null ? ` (gaze SD ${fmt(st.gaze_sd_deg)}°)` : "") : "";
}

async function poll() {
  try { render(await api(`/api/state?screen_key=${encodeURIComponent(SCREEN_KEY)}`)); }
  catch (e) { $("message").textContent = `wizard not reachable (${e})`; }
  setTimeout(poll, 100);
}

document.addEventListener("keydown", (e) => {
  const phase = state ? state.phase : "screen";
  if (phase === "screen") {
    const step = e.shiftKey ? 10 : 0.5, cur = parseFloat($("card-slider").value);
    if (e.key === "ArrowRight") setCard(cur + step);
    else if (e.key === "ArrowLeft") setCard(cur - step);
    else if (e.key === "Enter") submitScreen();
    return;
  }
  if (e.key === "+" || e.key === "=") dotR = Math.min(12, dotR + 1);
  else if (e.key === "-") dotR = Math.max(2, dotR - 1);
  else if (e.key === "]") innerR = Math.min(40, innerR + 2);
  else if (e.key === "[") innerR = Math.max(8, innerR - 2);
  else if ([" ", "r", "Escape", "Enter"].includes(e.key)) { e.preventDefault(); api("/api/key", {key: e.key}); }
  $("dot").setAttribute("r", dotR);
  $("inner-ring").setAttribute("r", innerR);
});

setCard(323);
poll();
