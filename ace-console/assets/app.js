// The ace console's page: follows the run's message log over server-sent events, draws it,
// and sends what the person decides. No framework, nothing fetched from elsewhere.
"use strict";

const token = document.querySelector('meta[name="ace-token"]').content;
const tab = "tab-" + Math.random().toString(36).slice(2, 8);
const loadedAt = Date.now();
const $ = (id) => document.getElementById(id);

// Everything the page knows is the message log; the view is a function of a prefix of it.
const msgs = [];
let upto = Infinity; // look-back: the timeline's position
let mode = "live";
let artifacts = new Set();
let closed = false;
let paused = false;
let clickMode = "pick";
let painting = null; // { review, data: Uint8Array }
let shownReview = null;
let marker = null;

// For the browser tests and anyone curious: event-to-browser latencies, ms.
window.aceStats = { tab, latencies: [], received: 0 };

function api(path) {
  return path + (path.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(token);
}

async function post(path, body) {
  const res = await fetch(path, {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-Ace-Token": token },
    body: JSON.stringify(body || {}),
  });
  let data = {};
  try { data = await res.json(); } catch (_) { /* a refusal in plain text */ }
  if (!res.ok) throw new Error(data.error || res.statusText);
  return data;
}

function secs(at) {
  if (!at) return 0;
  return (at.secs || 0) + (at.nanos || 0) / 1e9;
}

function text(el, s) { el.textContent = s == null ? "" : String(s); }

function el(tag, cls, content) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (content != null) e.textContent = content;
  return e;
}

// --- the view -------------------------------------------------------------------------------

// One line per event for the log (none for the noisy ones).
function describe(e) {
  const k = e.kind || e;
  switch (k.event) {
    case "task-started": return ["task", (k.resumed ? "resumed: " : "started: ") + k.instruction];
    case "scene-surveyed": return ["survey", `${k.objects} objects, ${k.zones} zones`];
    case "planned": return ["plan", (k.scope ? `revised (${k.scope}): ` : "") + k.steps.length + " step(s) left" + (k.message ? " — " + k.message : "")];
    case "step-started": return ["step", `${e.step_id} attempt ${k.attempt}: ${k.description}`];
    case "grounded": return ["ground", `${e.step_id}: pick ${k.pick_area} px (score ${k.pick_score.toFixed(2)}), place ${k.place_area} px${k.repaired ? " (repaired)" : ""}`];
    case "review-requested": return ["review", `${e.step_id}: round ${k.round}, waiting for a person`];
    case "reviewed": return ["review", `${e.step_id}: ${k.verdict}${k.feedback ? " — " + k.feedback : ""}`];
    case "tracking-started": return ["track", `${e.step_id}: tracking ${k.object_id || "the object"}`];
    case "chunk-executed": return ["execute", `${e.step_id}: ${k.ticks} ticks${k.tracked ? "" : " (target not seen)"}${k.clamped ? " (clamped)" : ""}`];
    case "verified": return ["verify", `${e.step_id}: ${k.outcome.outcome}, place overlap ${k.place_iou.toFixed(2)}`];
    case "decided": return ["decide", `${e.step_id || ""}: ${k.decision.decision}${k.decision.scope ? " " + k.decision.scope : ""}${k.decision.reason ? " — " + k.decision.reason : ""}`];
    case "rechecked": return ["recheck", `${k.checked} done step(s) checked, ${k.reopened.length} reopened`];
    case "user-message": return ["user", k.text];
    case "paused": return ["arm", k.paused ? "paused" : "goes on"];
    case "arm-stopped": return ["arm", "stopped: " + k.reason];
    case "task-finished": return ["task", "finished: " + (k.status.status || "") + (k.status.reason ? " — " + k.status.reason : "")];
    default: return [k.event || "?", ""];
  }
}

// What the prefix of the log says.
function fold(n) {
  const s = { memory: null, reviews: new Map(), events: [], pending: null, picture: null, closed: null, attempt: {} };
  for (let i = 0; i < n && i < msgs.length; i++) {
    const m = msgs[i];
    switch (m.type) {
      case "hello": break;
      case "memory": s.memory = m; break;
      case "review":
        s.reviews.set(m.id, { view: m, resolved: null });
        s.pending = m.id;
        s.picture = { src: api(`/api/review/${m.id}/overlay.png`), caption: `${m.step_id} attempt ${m.attempt}, review ${m.round}`, review: m };
        break;
      case "resolved": {
        const r = s.reviews.get(m.id);
        if (r) r.resolved = m;
        if (s.pending === m.id) s.pending = null;
        break;
      }
      case "event": {
        const e = m.event;
        s.events.push(e);
        const k = e.kind;
        if (k.event === "step-started") s.attempt[e.step_id] = k.attempt;
        // Pictures the run directory keeps (look-back, or live with a run directory).
        const a = s.attempt[e.step_id] || 1;
        const pic = (tag) => `overlays/${e.step_id}-a${a}-${tag}.png`;
        if (k.event === "grounded" && artifacts.has(pic("ground")) && !s.pending) {
          s.picture = { src: api("/api/artifact/" + pic("ground")), caption: `${e.step_id} attempt ${a}: grounded` };
        }
        if (k.event === "verified" && artifacts.has(pic("verify"))) {
          s.picture = { src: api("/api/artifact/" + pic("verify")), caption: `${e.step_id} attempt ${a}: verified, ${k.outcome.outcome}` };
        }
        break;
      }
      case "live":
        // The executing step, live: the latest frame with the tracked mask.
        if (!s.pending) {
          s.picture = { src: api(`/api/live.png?n=${m.n}`), caption: `${m.step_id}: executing${m.tracked ? "" : " (tracker lost the object)"}`, live: true };
        }
        break;
      case "closed": s.closed = m.reason; break;
    }
  }
  return s;
}

let lastRendered = -1;
function render() {
  const n = Math.min(upto, msgs.length);
  const s = fold(n);
  const mem = s.memory;
  text($("instruction"), mem ? mem.instruction : "");
  const st = $("status");
  const status = s.closed && mem && mem.status === "running" ? "stopped" : (mem ? mem.status : "—");
  text(st, status);
  st.className = "pill " + (status === "succeeded" ? "ok" : status.startsWith("aborted") || status === "stopped" ? "bad" : "wait");

  // Workflow.
  const steps = $("steps");
  steps.replaceChildren();
  if (mem) {
    mem.steps.forEach((step, i) => {
      const li = el("li", step.status + (i === mem.cursor && step.status !== "done" ? " active" : ""));
      li.dataset.step = step.id;
      li.append(el("span", null, step.text), el("span", "status", step.status + (i === mem.cursor && step.status !== "done" ? " ◀ now" : "")));
      if (step.rationale) li.append(el("div", "why", step.rationale));
      steps.append(li);
    });
  }

  // Dialogue.
  const dlg = $("dialogue");
  dlg.replaceChildren();
  if (mem) for (const t of mem.dialogue) {
    const d = el("div", "turn " + t.speaker);
    d.append(el("span", "who", t.speaker), document.createTextNode(t.text));
    dlg.append(d);
  }
  dlg.scrollTop = dlg.scrollHeight;

  // Event log: execution chunks folded into one line per stretch.
  const log = $("log");
  log.replaceChildren();
  let last = null;
  let lastAt = 0;
  for (const e of s.events) {
    // The engine's closing "arm stopped" carries no time of its own: it follows the last.
    const at = e.kind.event === "arm-stopped" ? lastAt : secs(e.at);
    lastAt = at;
    const [kind, line] = describe(e);
    if (kind === "execute" && last && last.dataset.kind === "execute") {
      last.firstChild.textContent = at.toFixed(2) + " s";
      last.lastChild.textContent = line;
      continue;
    }
    const li = el("li");
    li.dataset.kind = kind;
    li.dataset.event = e.kind.event;
    li.append(el("span", "t", at.toFixed(2) + " s"), el("span", "k", kind), el("span", null, line));
    log.append(li);
    last = li;
  }
  log.scrollTop = log.scrollHeight;

  // The picture.
  const view = $("view");
  if (s.picture) {
    if (view.dataset.src !== s.picture.src) {
      view.dataset.src = s.picture.src;
      view.src = s.picture.src;
    }
    view.hidden = false;
    $("noview").hidden = true;
    text($("caption"), s.picture.caption);
  } else {
    view.hidden = true;
    $("noview").hidden = false;
  }

  // The review panel.
  const live = mode === "live" && !s.closed;
  const pending = live && s.pending != null ? s.reviews.get(s.pending).view : null;
  const box = $("review");
  const latest = [...s.reviews.values()].pop();
  if (pending) {
    box.hidden = false;
    box.dataset.review = pending.id;
    text($("review-title"), `Check step ${pending.step_id} (attempt ${pending.attempt}, review ${pending.round}): is this right?`);
    text($("review-text"), pending.text);
    text($("review-why"), pending.rationale ? "why: " + pending.rationale : "");
    if (shownReview !== pending.id) {
      text($("review-note"), pending.round > 1 ? "Corrected: check the new mask." : "");
      shownReview = pending.id;
      marker = null;
      stopPainting();
    }
    for (const b of ["approve", "reject", "paint"]) $(b).disabled = false;
  } else if (latest && latest.resolved) {
    box.hidden = false;
    box.dataset.review = latest.view.id;
    text($("review-title"), `Step ${latest.view.step_id}, review ${latest.view.round}: answered`);
    text($("review-text"), latest.view.text);
    text($("review-why"), "");
    const r = latest.resolved;
    text($("review-note"), `${r.verdict}${r.detail ? " (" + r.detail + ")" : ""} — by ${r.by === tab ? "you" : r.by}`);
    for (const b of ["approve", "reject", "paint"]) $(b).disabled = true;
    stopPainting();
  } else {
    box.hidden = true;
  }
  box.dataset.state = pending ? "waiting" : latest && latest.resolved ? "answered" : "none";

  // The numbered objects over a waiting review's picture.
  const marks = $("marks");
  marks.replaceChildren();
  if (pending && s.picture && s.picture.review === pending) {
    for (const m of pending.marks || []) {
      const d = el("div", m.zone ? "mark zone" : "mark", String(m.number));
      d.title = m.name;
      d.style.left = (m.x / pending.width * 100) + "%";
      d.style.top = (m.y / pending.height * 100) + "%";
      marks.append(d);
    }
  }

  const mk = $("marker");
  if (marker && pending) {
    mk.hidden = false;
    mk.style.left = (marker.x / pending.width * 100) + "%";
    mk.style.top = (marker.y / pending.height * 100) + "%";
  } else mk.hidden = true;

  $("pause").disabled = !live;
  $("stop").disabled = !live;
  $("say").disabled = !live;
  $("chat").hidden = mode === "look-back";
  $("pause").hidden = mode === "look-back";
  $("stop").hidden = mode === "look-back";
  text($("pause"), paused ? "Resume arm" : "Pause arm");
  document.body.dataset.closed = s.closed ? "yes" : "no";
  document.body.dataset.messages = String(msgs.length);
  if (mode === "look-back") {
    const tl = $("timeline");
    tl.hidden = false;
    const scrub = $("scrub");
    scrub.max = String(msgs.length);
    if (upto === Infinity) scrub.value = String(msgs.length);
    const e = s.events[s.events.length - 1];
    text($("scrub-at"), e ? secs(e.at).toFixed(2) + " s" : "start");
  }
  lastRendered = n;
}

let queued = false;
function later() {
  if (queued) return;
  queued = true;
  requestAnimationFrame(() => { queued = false; render(); });
}

// --- the stream -----------------------------------------------------------------------------

function connect() {
  const es = new EventSource(api("/api/stream"));
  es.onopen = () => { const c = $("conn"); text(c, "live"); c.className = "pill ok"; };
  es.onerror = () => {
    const c = $("conn");
    if (closed) { es.close(); return; }
    text(c, "reconnecting…"); c.className = "pill bad";
  };
  es.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (msgs.length && m.seq <= msgs[msgs.length - 1].seq) return;
    window.aceStats.received++;
    if (m.sent_ms >= loadedAt) window.aceStats.latencies.push(Date.now() - m.sent_ms);
    msgs.push(m);
    if (m.type === "hello") { mode = m.mode; artifacts = new Set(m.artifacts); }
    if (m.type === "event" && m.event.kind.event === "grounded" && m.event.kind.artifact) {
      // Live runs learn of pictures as they are written.
      artifacts.add(m.event.kind.artifact.replace(/^masks\//, "overlays/"));
      const a = m.event.kind.artifact.replace(/^masks\//, "overlays/").replace(/-ground\.png$/, "-verify.png");
      artifacts.add(a);
    }
    if (m.type === "pause-asked") paused = m.paused;
    if (m.type === "closed") {
      closed = true;
      es.close();
      const c = $("conn"); text(c, mode === "live" ? "run over" : "look-back"); c.className = "pill";
    }
    later();
  };
}

// --- what a person does ---------------------------------------------------------------------

function note(s) { text($("review-note"), s); }

function currentReview() {
  const box = $("review");
  return box.dataset.state === "waiting" ? Number(box.dataset.review) : null;
}

async function answer(body) {
  const id = currentReview();
  if (id == null) return;
  try {
    await post(`/api/review/${id}`, Object.assign({ tab }, body));
  } catch (err) {
    note("not taken: " + err.message);
  }
}

function approve() { answer({ verdict: "approve" }); }

function reject() {
  const fb = $("feedback").value.trim();
  if (!fb) { note("Say what is wrong first (the planner reads it)."); $("feedback").focus(); return; }
  $("feedback").value = "";
  answer({ verdict: "reject", feedback: fb });
}

function pictureSize() {
  const id = currentReview();
  const s = fold(msgs.length);
  const r = id != null && s.reviews.get(id);
  return r ? [r.view.width, r.view.height] : null;
}

function toPixel(ev) {
  const size = pictureSize();
  if (!size) return null;
  const rect = $("view").getBoundingClientRect();
  const x = (ev.clientX - rect.left) / rect.width * size[0];
  const y = (ev.clientY - rect.top) / rect.height * size[1];
  return [Math.max(0, Math.min(size[0] - 0.01, x)), Math.max(0, Math.min(size[1] - 0.01, y))];
}

$("view").addEventListener("load", () => {
  const v = $("view");
  if (v.naturalHeight > 0) $("frame").style.setProperty("--aspect", String(v.naturalWidth / v.naturalHeight));
});

$("view").addEventListener("click", (ev) => {
  if (painting || currentReview() == null) return;
  const p = toPixel(ev);
  if (!p) return;
  marker = { x: p[0], y: p[1] };
  render();
  // Shift-click says "not this object" whatever the mode.
  const mode = ev.shiftKey ? "not" : clickMode;
  const what = { pick: "the object", place: "the place", not: "without the object" }[mode];
  note(`re-grounding ${what} at (${p[0].toFixed(0)}, ${p[1].toFixed(0)})…`);
  answer({ verdict: "correct", [mode]: p });
});

document.querySelectorAll('input[name="clickmode"]').forEach((r) =>
  r.addEventListener("change", () => { clickMode = r.value; }));

$("approve").addEventListener("click", approve);
$("reject").addEventListener("click", reject);
$("feedback").addEventListener("keydown", (ev) => { if (ev.key === "Enter") { ev.preventDefault(); reject(); } });

$("chat").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const t = $("say").value.trim();
  if (!t) return;
  try { await post("/api/say", { text: t }); $("say").value = ""; }
  catch (err) { $("say").placeholder = "not sent: " + err.message; }
});

$("pause").addEventListener("click", async () => {
  try { await post("/api/pause", { paused: !paused }); } catch (err) { note(err.message); }
});

$("stop").addEventListener("click", async () => {
  try { await post("/api/stop"); text($("conn"), "stopping…"); } catch (err) { note(err.message); }
});

document.addEventListener("keydown", (ev) => {
  const typing = ev.target instanceof HTMLInputElement && ev.target.type === "text";
  if (typing || ev.ctrlKey || ev.metaKey || ev.altKey) return;
  if (ev.key === "a" || ev.key === "A") { ev.preventDefault(); approve(); }
  else if (ev.key === "r" || ev.key === "R") { ev.preventDefault(); $("feedback").focus(); }
  else if (ev.key === "p" || ev.key === "P") { clickMode = "pick"; document.querySelector('input[value="pick"]').checked = true; }
  else if (ev.key === "l" || ev.key === "L") { clickMode = "place"; document.querySelector('input[value="place"]').checked = true; }
  else if (ev.key === "n" || ev.key === "N") { clickMode = "not"; document.querySelector('input[value="not"]').checked = true; }
  else if (/^[1-9]$/.test(ev.key)) {
    // An object's number: it is the one to pick (or, in "not this object" mode, not it).
    const id = currentReview();
    const r = id != null && fold(msgs.length).reviews.get(id);
    const m = r && (r.view.marks || []).find((x) => x.number === Number(ev.key));
    if (!m) return;
    // A place's number says where it goes; an object's what to pick (or not).
    const mode = m.zone ? "place" : clickMode === "not" ? "not" : "pick";
    marker = { x: m.x, y: m.y };
    note(`${mode} ${m.number} (${m.name})…`);
    answer({ verdict: "correct", [mode]: [m.x, m.y] });
  }
});

// Painting: the mask at the camera's size, brushed with the pick value, the place value or 0.
function stopPainting() {
  painting = null;
  $("paint-canvas").hidden = true;
  $("painter").hidden = true;
}

$("paint").addEventListener("click", () => {
  const id = currentReview();
  const size = pictureSize();
  if (id == null || !size) return;
  const img = new Image();
  img.onload = () => {
    const c = $("paint-canvas");
    c.width = size[0]; c.height = size[1];
    const g = c.getContext("2d");
    g.drawImage(img, 0, 0);
    const px = g.getImageData(0, 0, size[0], size[1]).data;
    const data = new Uint8Array(size[0] * size[1]);
    for (let i = 0; i < data.length; i++) data[i] = px[i * 4];
    painting = { id, size, data };
    c.hidden = false;
    $("painter").hidden = false;
    redrawPaint();
    note("Paint the pick region (orange) and the place region (cyan), then “Use this mask”.");
  };
  img.src = api(`/api/review/${id}/mask.png`);
});

function redrawPaint() {
  if (!painting) return;
  const [w, h] = painting.size;
  const c = $("paint-canvas");
  const g = c.getContext("2d");
  const im = g.createImageData(w, h);
  for (let i = 0; i < w * h; i++) {
    const v = painting.data[i];
    const col = v === 127 ? [255, 140, 0, 255] : v === 255 ? [0, 200, 255, 255] : [0, 0, 0, 0];
    im.data.set(col, i * 4);
  }
  g.putImageData(im, 0, 0);
}

let brushing = false;
function brush(ev) {
  if (!painting || !brushing) return;
  const rect = $("paint-canvas").getBoundingClientRect();
  const [w, h] = painting.size;
  const cx = Math.floor((ev.clientX - rect.left) / rect.width * w);
  const cy = Math.floor((ev.clientY - rect.top) / rect.height * h);
  const r = Number($("brush-size").value);
  const v = Number(document.querySelector('input[name="brush"]:checked').value);
  for (let y = cy - r; y <= cy + r; y++) for (let x = cx - r; x <= cx + r; x++) {
    if (x < 0 || y < 0 || x >= w || y >= h || (x - cx) ** 2 + (y - cy) ** 2 > r * r) continue;
    painting.data[y * w + x] = v;
  }
  redrawPaint();
}
$("paint-canvas").addEventListener("pointerdown", (ev) => { brushing = true; brush(ev); });
$("paint-canvas").addEventListener("pointermove", brush);
window.addEventListener("pointerup", () => { brushing = false; });
$("paint-cancel").addEventListener("click", () => { stopPainting(); note(""); });

// The mask on the wire is the journal's run-length text: "WxH:v*n v*n …" (0, p = pick, P = place).
function rle(data, w, h) {
  const sym = (v) => (v === 127 ? "p" : v === 255 ? "P" : "0");
  const runs = [];
  let cur = data[0], n = 0;
  for (let i = 0; i < data.length; i++) {
    if (data[i] === cur) { n++; continue; }
    runs.push(sym(cur) + "*" + n);
    cur = data[i]; n = 1;
  }
  runs.push(sym(cur) + "*" + n);
  return `${w}x${h}:` + runs.join(" ");
}

$("paint-send").addEventListener("click", () => {
  if (!painting) return;
  const [w, h] = painting.size;
  const mask = { rle: rle(painting.data, w, h), provenance: "human-edit", confidence: 1, frame_id: 0 };
  stopPainting();
  answer({ verdict: "mask", mask });
});

$("scrub").addEventListener("input", () => {
  const v = Number($("scrub").value);
  upto = v >= msgs.length ? Infinity : v;
  render();
});

connect();
render();
