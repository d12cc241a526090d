// hwangmod annotate ui: the page. Plain JS, no library. Talks to the JSON API under /api/ (see
// docs/real-data.md). Pixels are those of the original photo with OpenCV pixel centres: image pixel i
// covers canvas [panX + i*zoom, panX + (i+1)*zoom) and is centred at u = i. Model points are mm in the
// model frame, picked by the server from its render of the model (a position buffer).
"use strict";

const S = {
  config: null, images: [], cur: -1, insts: [], active: 0, sel: null, drafts: {},
  view: { yaw: 30, pitch: 20, zoom: 1, size: 384 }, render: null,
  img: { zoom: 1, panX: 0, panY: 0 }, photo: null, inflight: 0, timers: 0, status: "",
};
window.hwangmodUI = S; // the browser tests read the state and the coordinate maps below

const COLOURS = ["#ffb020", "#4fd1ff", "#ff5ec4", "#9dff5e", "#ffffff", "#b48cff"];
const $ = (id) => document.getElementById(id);
const photo = $("photo"), marks = $("modelMarks"), modelImg = $("modelImg");
let modelBusy = false, modelAgain = false;

async function api(method, path, body) {
  S.inflight++;
  try {
    const r = await fetch(path, {
      method, headers: body ? { "Content-Type": "application/json" } : {},
      body: body ? JSON.stringify(body) : undefined,
    });
    let j = null;
    try { j = await r.json(); } catch (e) { j = { error: `HTTP ${r.status}` }; }
    if (!r.ok) throw new Error(j.error || `HTTP ${r.status}`);
    return j;
  } finally { S.inflight--; }
}

function setStatus(text, kind) {
  S.status = text;
  const el = $("status");
  el.textContent = text;
  el.className = "status " + (kind || "");
}

S.idle = () => S.inflight === 0 && S.timers === 0 && !modelBusy && S.photo !== null && S.photo.complete;

// ------------------------------------------------------------------ coordinates

S.toImage = (cx, cy) => [(cx - S.img.panX) / S.img.zoom - 0.5, (cy - S.img.panY) / S.img.zoom - 0.5];
S.toCanvas = (u, v) => [S.img.panX + (u + 0.5) * S.img.zoom, S.img.panY + (v + 0.5) * S.img.zoom];
S.projectModel = (X) => { // model point (mm) -> view pixel of the current model render
  const r = S.render; if (!r) return null;
  const c = [0, 1, 2].map((i) => r.R[i][0] * X[0] + r.R[i][1] * X[1] + r.R[i][2] * X[2] + r.t[i]);
  if (c[2] <= 0) return null;
  return [r.K[0][0] * c[0] / c[2] + r.K[0][2], r.K[1][1] * c[1] / c[2] + r.K[1][2]];
};

function fitImage() {
  const W = S.config.width, H = S.config.height;
  const cw = photo.clientWidth, ch = photo.clientHeight;
  const z = Math.min(cw / W, ch / H);
  S.img = { zoom: z, panX: (cw - W * z) / 2, panY: (ch - H * z) / 2 };
}

function zoomAt(cx, cy, f) {
  const z = Math.min(Math.max(S.img.zoom * f, 0.05), 64);
  const u = (cx - S.img.panX) / S.img.zoom, v = (cy - S.img.panY) / S.img.zoom;
  S.img = { zoom: z, panX: cx - u * z, panY: cy - v * z };
  drawPhoto();
}

// ------------------------------------------------------------------ instances and pairs

function newInstance(obj_id) {
  return { obj_id: obj_id ?? S.config.objects[0].obj_id, px: [], mp: [], result: null, error: "", used: [], seq: 0 };
}

function trim(inst) {
  while (inst.px.length && inst.px[inst.px.length - 1] == null && inst.mp[inst.px.length - 1] == null) inst.px.pop();
  while (inst.mp.length && inst.mp[inst.mp.length - 1] == null && inst.px[inst.mp.length - 1] == null) inst.mp.pop();
}

function firstFree(arr) { const k = arr.findIndex((x) => x == null); return k < 0 ? arr.length : k; }

function pairsOf(inst) {
  const out = [], used = [];
  const n = Math.max(inst.px.length, inst.mp.length);
  for (let k = 0; k < n; k++) {
    if (inst.px[k] != null && inst.mp[k] != null) { out.push({ model: inst.mp[k], pixel: inst.px[k] }); used.push(k); }
  }
  return { pairs: out, used };
}

function activeInst() { return S.insts[S.active]; }

function changed(i) { S.drafts[S.images[S.cur].name] = S.insts; scheduleSolve(i ?? S.active); drawAll(); }

const solveTimers = {};
function scheduleSolve(i) {
  if (solveTimers[i]) { clearTimeout(solveTimers[i]); S.timers--; }
  S.timers++;
  solveTimers[i] = setTimeout(() => { S.timers--; delete solveTimers[i]; solve(i); }, 120);
}

async function solve(i) {
  const inst = S.insts[i]; if (!inst) return;
  const { pairs, used } = pairsOf(inst);
  const seq = ++inst.seq;
  if (!pairs.length) { inst.result = null; inst.error = ""; inst.used = []; drawAll(); return; }
  const name = S.images[S.cur].name;
  try {
    const r = await api("POST", "/api/solve", { image: name, instances: [{ obj_id: inst.obj_id, pairs }] });
    if (seq !== inst.seq || S.insts[i] !== inst) return;
    inst.result = r.instances[0]; inst.error = ""; inst.used = used;
  } catch (e) {
    if (seq !== inst.seq || S.insts[i] !== inst) return;
    inst.result = null; inst.error = e.message; inst.used = used;
  }
  drawAll();
}

// ------------------------------------------------------------------ drawing

function resizeCanvas(c) {
  const w = c.clientWidth, h = c.clientHeight, d = window.devicePixelRatio || 1;
  if (c.width !== Math.round(w * d) || c.height !== Math.round(h * d)) { c.width = Math.round(w * d); c.height = Math.round(h * d); }
  const ctx = c.getContext("2d"); ctx.setTransform(d, 0, 0, d, 0, 0); return ctx;
}

function marker(ctx, x, y, label, fill, selected) { // a numbered point: its centre is the exact position
  ctx.beginPath(); ctx.arc(x, y, selected ? 7 : 5, 0, 2 * Math.PI);
  ctx.lineWidth = 3; ctx.strokeStyle = "#000"; ctx.stroke();
  ctx.lineWidth = 1.5; ctx.strokeStyle = selected ? "#fff" : fill; ctx.stroke();
  ctx.fillStyle = fill; ctx.fillRect(x - 1, y - 1, 2, 2);
  ctx.font = "bold 13px sans-serif"; ctx.lineWidth = 3; ctx.strokeStyle = "#000";
  ctx.strokeText(String(label), x + 7, y - 7); ctx.fillStyle = "#fff"; ctx.fillText(String(label), x + 7, y - 7);
}

function drawPhoto() {
  const ctx = resizeCanvas(photo);
  ctx.clearRect(0, 0, photo.clientWidth, photo.clientHeight);
  if (!S.photo || !S.photo.complete || !S.config) return;
  const { zoom, panX, panY } = S.img;
  ctx.imageSmoothingEnabled = zoom < 2;
  ctx.drawImage(S.photo, panX, panY, S.config.width * zoom, S.config.height * zoom);
  S.insts.forEach((inst, i) => {
    const col = COLOURS[i % COLOURS.length], act = i === S.active;
    const res = inst.result;
    if (res) {
      const ov = res.overlay;
      ctx.lineWidth = act ? 1.5 : 1; ctx.strokeStyle = col; ctx.setLineDash(act ? [] : [4, 3]);
      for (const c of ov.contours) {
        ctx.beginPath();
        c.forEach((p, j) => { const q = S.toCanvas(p[0], p[1]); j ? ctx.lineTo(q[0], q[1]) : ctx.moveTo(q[0], q[1]); });
        ctx.closePath(); ctx.stroke();
      }
      ctx.setLineDash([]);
      if (ov.axes.length === 4) {
        const o = S.toCanvas(...ov.axes[0]);
        ["#ff2020", "#20e020", "#2060ff"].forEach((c, k) => {
          const q = S.toCanvas(...ov.axes[k + 1]);
          ctx.strokeStyle = c; ctx.lineWidth = 3; ctx.beginPath(); ctx.moveTo(o[0], o[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
        });
      }
      ctx.strokeStyle = "#ff4040"; ctx.lineWidth = 1;
      ov.projected.forEach((p, j) => { // the error vector of each pair: clicked -> reprojected
        const k = inst.used[j]; if (inst.px[k] == null) return;
        const a = S.toCanvas(...inst.px[k]), b = S.toCanvas(p[0], p[1]);
        ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
        ctx.strokeRect(b[0] - 2, b[1] - 2, 4, 4);
      });
    }
    inst.px.forEach((p, k) => {
      if (p == null) return;
      const q = S.toCanvas(p[0], p[1]);
      marker(ctx, q[0], q[1], k + 1, act ? col : "rgba(200,200,200,0.7)", act && S.sel && S.sel.k === k);
    });
  });
}

function drawMarks() {
  const n = S.view.size;
  marks.style.width = modelImg.style.width = n + "px";
  marks.style.height = modelImg.style.height = n + "px";
  $("modelBox").style.width = n + "px"; $("modelBox").style.height = n + "px";
  const ctx = resizeCanvas(marks);
  ctx.clearRect(0, 0, n, n);
  const inst = activeInst(); if (!inst || !S.render || S.render.obj_id !== inst.obj_id) return;
  const col = COLOURS[S.active % COLOURS.length];
  inst.mp.forEach((X, k) => {
    if (X == null) return;
    const p = S.projectModel(X); if (!p) return;
    const f = n / S.render.view.size; // a half-size render while turning is shown at full size
    marker(ctx, (p[0] + 0.5) * f, (p[1] + 0.5) * f, k + 1, col, S.sel && S.sel.k === k);
  });
}

function fmt(a, d) { return a == null ? "-" : a.map((x) => x.toFixed(d)).join(", "); }

function drawSide() {
  const box = $("instances"); box.innerHTML = "";
  S.insts.forEach((inst, i) => {
    const d = document.createElement("div");
    d.className = "inst" + (i === S.active ? " active" : "");
    d.style.borderLeft = `4px solid ${COLOURS[i % COLOURS.length]}`;
    const sel = document.createElement("select");
    for (const o of S.config.objects) {
      const op = document.createElement("option"); op.value = o.obj_id; op.textContent = `obj ${o.obj_id} (${o.class})`;
      if (o.obj_id === inst.obj_id) op.selected = true; sel.appendChild(op);
    }
    sel.onchange = () => { inst.obj_id = Number(sel.value); S.active = i; changed(i); updateModel(); };
    const del = document.createElement("button"); del.textContent = "x"; del.title = "remove this fruit";
    del.onclick = (e) => { e.stopPropagation(); S.insts.splice(i, 1); if (!S.insts.length) S.insts.push(newInstance());
      S.active = Math.min(S.active, S.insts.length - 1); S.drafts[S.images[S.cur].name] = S.insts; drawAll(); updateModel(); };
    const info = document.createElement("div");
    const n = pairsOf(inst).pairs.length;
    if (inst.error) { info.className = "err"; info.textContent = inst.error; }
    else if (inst.result) {
      const e = inst.result.errors_px;
      info.className = "res"; info.textContent = `${n} pairs: RMS ${inst.result.rms_px.toFixed(2)} px, max ${Math.max(...e).toFixed(2)} px`;
    } else info.textContent = `${n} pairs`;
    d.append(`fruit ${i + 1} `, sel, " ", del, info);
    d.onclick = (e) => { if (e.target === sel) return; if (S.active !== i) { S.active = i; S.sel = null; drawAll(); updateModel(); } };
    box.appendChild(d);
  });
  const inst = activeInst(), tb = document.querySelector("#pairs tbody"); tb.innerHTML = "";
  if (!inst) return;
  const n = Math.max(inst.px.length, inst.mp.length);
  for (let k = 0; k < n; k++) {
    const tr = document.createElement("tr");
    if (S.sel && S.sel.k === k) tr.className = "sel";
    const j = inst.result ? inst.used.indexOf(k) : -1;
    const err = j >= 0 ? inst.result.errors_px[j].toFixed(2) : "-";
    [String(k + 1), fmt(inst.px[k], 1), fmt(inst.mp[k], 1), err].forEach((t) => { const td = document.createElement("td"); td.textContent = t; tr.appendChild(td); });
    tr.onclick = () => { S.sel = { k, kind: "pair" }; drawAll(); };
    tb.appendChild(tr);
  }
  const line = $("solveLine");
  if (inst.error) { line.textContent = inst.error; line.className = "status error"; }
  else if (inst.result) { line.textContent = `fruit ${S.active + 1}: RMS ${inst.result.rms_px.toFixed(2)} px`; line.className = "status ok"; }
  else { line.textContent = "click points on the photo and on the model (they pair by number)"; line.className = "status"; }
}

function drawList() {
  const ol = $("images"); ol.innerHTML = "";
  S.images.forEach((im, i) => {
    const li = document.createElement("li");
    li.textContent = im.name; li.title = im.status; li.dataset.name = im.name;
    li.className = im.status + (i === S.cur ? " current" : "");
    li.onclick = () => loadImage(i);
    ol.appendChild(li);
  });
}

function drawAll() { drawPhoto(); drawMarks(); drawSide(); }

// ------------------------------------------------------------------ the model pane

function modelSize() { // the square view that fits the pane, in steps of 32 px
  const pane = $("modelPane");
  const n = Math.min(pane.clientWidth - 16, pane.clientHeight - 40);
  return Math.max(128, Math.min(768, 32 * Math.floor(n / 32)));
}

async function updateModel() {
  const inst = activeInst(); if (!inst) return;
  S.view.size = modelSize();
  if (modelBusy) { modelAgain = true; return; }
  modelBusy = true;
  const v = S.view, obj = inst.obj_id;
  const size = mdrag && mdrag.moved ? 32 * Math.round(v.size / 64) : v.size; // half size while turning: faster
  try {
    const r = await api("GET", `/api/model/${obj}?yaw=${v.yaw}&pitch=${v.pitch}&zoom=${v.zoom}&size=${size}`);
    r.obj_id = obj;
    await new Promise((ok) => { modelImg.onload = ok; modelImg.onerror = ok; modelImg.src = r.png; });
    S.render = r;
  } catch (e) { setStatus(e.message, "error"); }
  modelBusy = false;
  drawMarks();
  if (modelAgain) { modelAgain = false; updateModel(); }
}

let mdrag = null;
marks.addEventListener("mousedown", (e) => {
  if (e.button !== 0) return;
  mdrag = { x0: e.clientX, y0: e.clientY, yaw0: S.view.yaw, pitch0: S.view.pitch, moved: false };
});
window.addEventListener("mousemove", (e) => {
  if (!mdrag) return;
  const dx = e.clientX - mdrag.x0, dy = e.clientY - mdrag.y0;
  if (!mdrag.moved && Math.hypot(dx, dy) < 3) return;
  mdrag.moved = true;
  S.view.yaw = ((mdrag.yaw0 + dx * 0.5) % 360 + 540) % 360 - 180;
  S.view.pitch = Math.min(89, Math.max(-89, mdrag.pitch0 + dy * 0.5));
  updateModel();
});
window.addEventListener("mouseup", async (e) => {
  if (!mdrag) return;
  const d = mdrag; mdrag = null;
  if (d.moved) { updateModel(); return; } // the full-size render of the final view
  if (e.target !== marks) return;
  const rect = marks.getBoundingClientRect();
  const x = Math.floor(e.clientX - rect.left), y = Math.floor(e.clientY - rect.top); // view pixel i covers [i, i+1)
  const inst = activeInst(), r = S.render;
  if (!inst || !r || r.obj_id !== inst.obj_id || r.view.size !== S.view.size) return;
  try {
    const p = await api("POST", "/api/pick", { obj_id: inst.obj_id, view: r.view, pixel: [x, y] });
    const k = S.sel && S.sel.kind !== "px" && inst.mp[S.sel.k] == null ? S.sel.k : firstFree(inst.mp);
    inst.mp[k] = p.model; S.sel = { k, kind: "mp" };
    changed();
  } catch (err) { setStatus(err.message, "error"); }
});
marks.addEventListener("wheel", (e) => {
  e.preventDefault();
  S.view.zoom = Math.min(20, Math.max(0.2, S.view.zoom * Math.pow(1.15, -Math.sign(e.deltaY))));
  updateModel();
}, { passive: false });

// ------------------------------------------------------------------ the photo pane

let pdrag = null;
function hitPoint(cx, cy) {
  const inst = activeInst(); if (!inst) return -1;
  let best = -1, bd = 8;
  inst.px.forEach((p, k) => {
    if (p == null) return;
    const q = S.toCanvas(p[0], p[1]); const d = Math.hypot(q[0] - cx, q[1] - cy);
    if (d < bd) { bd = d; best = k; }
  });
  return best;
}
function local(e) { const r = photo.getBoundingClientRect(); return [e.clientX - r.left, e.clientY - r.top]; }

photo.addEventListener("mousedown", (e) => {
  if (e.button !== 0) return;
  const [cx, cy] = local(e), k = hitPoint(cx, cy);
  if (k >= 0) { S.sel = { k, kind: "px" }; pdrag = { point: k, moved: false }; drawAll(); return; }
  pdrag = { x0: cx, y0: cy, panX: S.img.panX, panY: S.img.panY, moved: false };
});
photo.addEventListener("mousemove", (e) => {
  if (!pdrag) return;
  const [cx, cy] = local(e);
  if (pdrag.point !== undefined) {
    pdrag.moved = true; activeInst().px[pdrag.point] = S.toImage(cx, cy); drawPhoto(); return;
  }
  if (!pdrag.moved && Math.hypot(cx - pdrag.x0, cy - pdrag.y0) < 3) return;
  pdrag.moved = true;
  S.img.panX = pdrag.panX + cx - pdrag.x0; S.img.panY = pdrag.panY + cy - pdrag.y0; drawPhoto();
});
photo.addEventListener("mouseup", (e) => {
  if (!pdrag) return;
  const d = pdrag; pdrag = null;
  const [cx, cy] = local(e), inst = activeInst();
  if (d.point !== undefined) { if (d.moved) { inst.px[d.point] = S.toImage(cx, cy); changed(); } return; }
  if (d.moved) return;
  const k = S.sel && S.sel.kind !== "px" && inst.px[S.sel.k] == null ? S.sel.k : firstFree(inst.px);
  inst.px[k] = S.toImage(cx, cy); S.sel = { k, kind: "px" };
  changed();
});
photo.addEventListener("contextmenu", (e) => {
  e.preventDefault();
  const [cx, cy] = local(e), k = hitPoint(cx, cy);
  if (k >= 0) { activeInst().px[k] = null; trim(activeInst()); S.sel = null; changed(); }
});
photo.addEventListener("wheel", (e) => {
  e.preventDefault();
  const [cx, cy] = local(e);
  zoomAt(cx, cy, Math.pow(1.25, -Math.sign(e.deltaY)));
}, { passive: false });

// ------------------------------------------------------------------ images, save, skip

async function refreshList() { S.images = (await api("GET", "/api/images")).images; drawList(); }

async function loadImage(i) {
  if (i < 0 || i >= S.images.length) return;
  S.cur = i; S.sel = null;
  const name = S.images[i].name;
  $("imageName").textContent = `${name} (${i + 1}/${S.images.length})`;
  drawList();
  const img = new Image();
  S.inflight++;
  const loaded = new Promise((ok) => { img.onload = ok; img.onerror = ok; });
  img.src = `/api/image/${encodeURIComponent(name)}`;
  await loaded; S.inflight--;
  if (S.cur !== i) return;
  S.photo = img;
  let insts = S.drafts[name];
  if (!insts) {
    insts = [];
    try {
      const lab = await api("GET", `/api/labels/${encodeURIComponent(name)}`);
      for (const e of lab.instances) {
        const inst = newInstance(e.obj_id);
        inst.px = e.pairs.map((p) => p.pixel); inst.mp = e.pairs.map((p) => p.model);
        insts.push(inst);
      }
    } catch (e) { setStatus(e.message, "error"); }
    if (!insts.length) insts.push(newInstance());
  }
  if (S.cur !== i) return;
  S.insts = insts; S.active = 0;
  fitImage();
  insts.forEach((_, j) => scheduleSolve(j));
  setStatus(S.images[i].status);
  drawAll(); updateModel();
}

async function save() {
  const name = S.images[S.cur].name;
  const instances = S.insts.map((inst) => ({ obj_id: inst.obj_id, pairs: pairsOf(inst).pairs })).filter((e) => e.pairs.length);
  if (!instances.length) { setStatus("nothing to save: no complete pairs", "error"); return; }
  setStatus("saving ...");
  try {
    const r = await api("POST", "/api/save", { image: name, instances });
    setStatus(`saved ${S.config.split}/${String(r.scene_id).padStart(6, "0")} image ${r.im_id} (${r.instances.length} fruit)`, "ok");
    delete S.drafts[name];
    await refreshList();
  } catch (e) { setStatus(e.message, "error"); }
}

async function skip() {
  const im = S.images[S.cur];
  try {
    await api("POST", "/api/skip", { image: im.name, skipped: im.status !== "skipped" });
    await refreshList();
    setStatus(S.images[S.cur].status);
  } catch (e) { setStatus(e.message, "error"); }
}

function deleteSelected() {
  const inst = activeInst(); if (!inst || !S.sel) return;
  const k = S.sel.k;
  if (S.sel.kind !== "mp") inst.px[k] = null;
  if (S.sel.kind !== "px") inst.mp[k] = null;
  trim(inst); S.sel = null; changed();
}

function addInstance() {
  S.insts.push(newInstance(activeInst() ? activeInst().obj_id : undefined));
  S.active = S.insts.length - 1; S.sel = null; S.drafts[S.images[S.cur].name] = S.insts; drawAll(); updateModel();
}

window.addEventListener("keydown", (e) => {
  if (e.target.tagName === "SELECT" || e.target.tagName === "INPUT") return;
  const k = e.key;
  if (k === "n" || k === "ArrowRight") loadImage(S.cur + 1);
  else if (k === "p" || k === "ArrowLeft") loadImage(S.cur - 1);
  else if (k === "s") save();
  else if (k === "k") skip();
  else if (k === "a") addInstance();
  else if (k === "Delete" || k === "Backspace") deleteSelected();
  else if (k === "+" || k === "=") zoomAt(photo.clientWidth / 2, photo.clientHeight / 2, 1.25);
  else if (k === "-") zoomAt(photo.clientWidth / 2, photo.clientHeight / 2, 0.8);
  else if (k === "0") { fitImage(); drawPhoto(); }
  else if (k === "Tab") { e.preventDefault(); S.active = (S.active + 1) % S.insts.length; S.sel = null; drawAll(); updateModel(); }
  else return;
  if (k !== "Tab") e.preventDefault();
});
$("prev").onclick = () => loadImage(S.cur - 1);
$("next").onclick = () => loadImage(S.cur + 1);
$("save").onclick = save;
$("skip").onclick = skip;
$("addInstance").onclick = addInstance;
window.addEventListener("resize", () => { drawAll(); if (S.view.size !== modelSize()) updateModel(); });

S.loadImage = loadImage;

async function init() {
  try {
    S.config = await api("GET", "/api/config");
    await refreshList();
    if (!S.images.length) { setStatus("no images in the folder", "error"); return; }
    const first = S.images.findIndex((im) => im.status === "unlabelled");
    await loadImage(first < 0 ? 0 : first);
  } catch (e) { setStatus(e.message, "error"); }
}
init();
