// fixture-service web page: upload a part (STL, STEP, OBJ, PLY, 3MF, GLB), set up and submit a job, follow it through
// server-sent events, and show the fixture and its regions in 3-D. No build step: plain ES
// modules and the vendored three.js (see vendor/README.md).
//
// Index conventions (README, "The result"): the uploaded STL is drawn as non-indexed geometry
// in file order, so a raycast's faceIndex is the file's face index (what `fixed` and
// `forbidden.faces` take); the contact mesh is drawn the same way, so its triangle k is
// candidate k (what region.candidates lists).
//
// window.fixtureState exposes what the page shows, for tests and for curious users.

import * as THREE from "./vendor/three.module.min.js";
import { OrbitControls } from "./vendor/OrbitControls.js";
import { STLLoader } from "./vendor/STLLoader.js";

// --- palette: the same as fixture_core/export.py ---------------------------------------------
const BASE = ["#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1",
  "#ff9da7"];
const NEUTRAL = [170, 170, 170];
const OUTSIDE = [196, 196, 196];  // the contact mesh outside every region: light, so regions stand out
const FORBIDDEN = [90, 40, 40];
const PHASES = ["load", "contact_set", "feasibility", "search", "optimize", "regions",
  "upper_bound", "artefacts"];

function hsvToRgb(h, s, v) {
  const i = Math.floor(h * 6), f = h * 6 - i, p = v * (1 - s), q = v * (1 - f * s),
    t = v * (1 - (1 - f) * s);
  const [r, g, b] = [[v, t, p], [q, v, p], [p, v, t], [p, q, v], [t, p, v], [v, p, q]][i % 6];
  return [Math.round(r * 255), Math.round(g * 255), Math.round(b * 255)];
}

export function contactColor(i) {
  if (i < BASE.length) {
    const h = BASE[i];
    return [1, 3, 5].map((k) => parseInt(h.slice(k, k + 2), 16));
  }
  return hsvToRgb((0.11 + (i - BASE.length) * 0.618033988749895) % 1, 0.65, 0.9);
}

const css = (rgb) => `rgb(${rgb[0]},${rgb[1]},${rgb[2]})`;

// --- state -------------------------------------------------------------------------------------
const state = {
  ready: false,
  mode: "upload",          // "upload" (GET /) or "view" (GET /v1/jobs/{id}/view)
  meshId: null,
  faceCount: 0,
  fixed: [],               // file face indices
  fixedPoints: [],         // fixed contacts given as points (view page: the job's params)
  fixedShown: null,        // the text of the fixed list
  regionRows: [],          // the region table: {contact, fixed, area, maxMove} per contact
  outlinedRegions: 0,      // regions drawn with an outline
  focused: null,           // the contact the camera was last turned onto (region table click)
  forbidden: [],
  jobId: null,
  jobStatus: null,         // queued | running | succeeded | failed | cancelled
  progress: null,
  events: [],              // names of the SSE events received for the current job
  markers: 0,              // contact spheres drawn
  arrows: 0,               // normal arrows drawn
  coloredRegions: 0,       // regions with at least one coloured triangle
  coloredTriangles: 0,
  regions: 0,
  contacts: 0,
  quality: null,
  qualityRatio: null,
  fixtureCount: null,
  warnings: [],
  alpha: null,
  errors: [],
  renders: 0,
};
window.fixtureState = state;

const $ = (id) => document.getElementById(id);

// --- three.js scene ----------------------------------------------------------------------------
const canvas = $("canvas");
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f5f7);
const camera = new THREE.PerspectiveCamera(40, 1, 0.001, 1000);
camera.up.set(0, 0, 1);  // CAD parts are usually Z-up
camera.position.set(1, -1.5, 1);
scene.add(camera);
scene.add(new THREE.HemisphereLight(0xffffff, 0x666666, 1.6));
const headlight = new THREE.DirectionalLight(0xffffff, 1.6);
headlight.position.set(0.5, 1, 1);
camera.add(headlight);
const controls = new OrbitControls(camera, canvas);
controls.enableDamping = false;
controls.addEventListener("change", requestRender);

const partGroup = new THREE.Group();    // the uploaded part and the picks
const resultGroup = new THREE.Group();  // the contact mesh, markers and arrows
scene.add(partGroup, resultGroup);
let partMesh = null;
let pickMarkers = new THREE.Group();
partGroup.add(pickMarkers);
let partSize = 1;

let renderPending = false;
function requestRender() {
  if (renderPending) return;
  renderPending = true;
  requestAnimationFrame(() => {
    renderPending = false;
    renderer.render(scene, camera);
    state.renders += 1;
  });
}

function resize() {
  const el = $("viewport");
  const w = Math.max(1, el.clientWidth), h = Math.max(1, el.clientHeight);
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  requestRender();
}
new ResizeObserver(resize).observe($("viewport"));

function fitView(object) {
  const box = new THREE.Box3().setFromObject(object);
  if (box.isEmpty()) return;
  const center = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3()).length() || 1;
  partSize = size;
  const dir = new THREE.Vector3(1, -1.4, 0.9).normalize();
  camera.near = size / 1000;
  camera.far = size * 100;
  camera.position.copy(center).addScaledVector(dir, size * 1.5);
  camera.updateProjectionMatrix();
  controls.target.copy(center);
  controls.update();
  requestRender();
}

function geometryFromStl(buffer) {
  const geometry = new STLLoader().parse(buffer);  // non-indexed, triangles in file order
  if (geometry.index) throw new Error("expected non-indexed STL geometry");
  geometry.deleteAttribute("color");
  geometry.computeVertexNormals();
  const n = geometry.attributes.position.count;
  geometry.setAttribute("color", new THREE.BufferAttribute(new Float32Array(3 * n), 3));
  return geometry;
}

function paintTriangles(geometry, colorOf) {
  const colors = geometry.attributes.color.array;
  const triangles = geometry.attributes.position.count / 3;
  for (let t = 0; t < triangles; t++) {
    const c = colorOf(t);
    for (let k = 0; k < 3; k++) {
      colors.set([c[0] / 255, c[1] / 255, c[2] / 255], 9 * t + 3 * k);
    }
  }
  geometry.attributes.color.needsUpdate = true;
}

function surfaceMaterial() {
  return new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.75, metalness: 0.05,
    side: THREE.DoubleSide, polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1 });
}

function disposeGroup(group) {
  for (const child of [...group.children]) {
    group.remove(child);
    child.traverse((o) => {
      if (o.geometry) o.geometry.dispose();
      if (o.material) o.material.dispose();
    });
  }
}

// --- the uploaded part and picking -------------------------------------------------------------
function showPart(buffer, fit = true) {
  if (partMesh) {
    partGroup.remove(partMesh);
    partMesh.geometry.dispose();
  }
  const geometry = geometryFromStl(buffer);
  partMesh = new THREE.Mesh(geometry, surfaceMaterial());
  partGroup.add(partMesh);
  repaintPart();
  if (fit) fitView(partMesh);
  return geometry.attributes.position.count / 3;
}

function repaintPart() {
  if (!partMesh) return;
  const forbidden = new Set(state.forbidden);
  paintTriangles(partMesh.geometry, (t) => (forbidden.has(t) ? FORBIDDEN : NEUTRAL));
  disposeGroup(pickMarkers);
  const pos = partMesh.geometry.attributes.position;
  const radius = 0.015 * partSize;
  for (const face of state.fixed) {
    const c = new THREE.Vector3();
    for (let k = 0; k < 3; k++) c.add(new THREE.Vector3().fromBufferAttribute(pos, 3 * face + k));
    c.multiplyScalar(1 / 3);
    const m = new THREE.Mesh(new THREE.SphereGeometry(radius, 16, 12),
      new THREE.MeshStandardMaterial({ color: 0x111111 }));
    m.position.copy(c);
    pickMarkers.add(m);
  }
  showPickLists();
  requestRender();
}

// The fixed and forbidden lists under the form: picked faces, and on the view page the job's
// own (fixed contacts given as points too, which picking cannot make).
function showPickLists() {
  const fixed = [...state.fixed.map(String), ...state.fixedPoints.map(
    (p) => `point (${p.map((x) => Number(x).toPrecision(4)).join(", ")})`)];
  $("fixed-list").textContent = fixed.length ? fixed.join(", ") : "none";
  $("forbidden-list").textContent = state.forbidden.length ? state.forbidden.join(", ") : "none";
  state.fixedShown = $("fixed-list").textContent;
}

function showPartView() {
  partGroup.visible = true;
  resultGroup.visible = false;
  requestRender();
}

function togglePick(face, kind) {
  const list = state[kind], other = state[kind === "fixed" ? "forbidden" : "fixed"];
  const at = list.indexOf(face);
  if (at >= 0) {
    list.splice(at, 1);
  } else {
    if (other.includes(face)) return showError(`face ${face} is already ${kind === "fixed" ? "forbidden" : "fixed"}`);
    if (kind === "fixed" && list.length >= Math.min(6, Number($("contacts").value) - 1)) {
      return showError("at most 6 fixed contacts, and fewer than the number of contacts");
    }
    list.push(face);
  }
  clearError();
  repaintPart();
}

let downAt = null;
canvas.addEventListener("pointerdown", (e) => { downAt = [e.clientX, e.clientY]; });
canvas.addEventListener("pointerup", async (e) => {
  const mode = document.querySelector("input[name=pick]:checked").value;
  if (!downAt || mode === "orbit" || e.button !== 0) return;
  if (Math.hypot(e.clientX - downAt[0], e.clientY - downAt[1]) > 4) return;  // a drag
  if (!partMesh) {
    if (!(await loadPartOfMesh())) return;
  }
  showPartView();
  const rect = canvas.getBoundingClientRect();
  const ndc = new THREE.Vector2(((e.clientX - rect.left) / rect.width) * 2 - 1,
    -((e.clientY - rect.top) / rect.height) * 2 + 1);
  const raycaster = new THREE.Raycaster();
  raycaster.setFromCamera(ndc, camera);
  const hit = raycaster.intersectObject(partMesh, false)[0];
  if (hit) togglePick(hit.faceIndex, mode);
});

for (const radio of document.querySelectorAll("input[name=pick]")) {
  radio.addEventListener("change", async () => {
    if (radio.value !== "orbit" && radio.checked) {
      if (partMesh || (await loadPartOfMesh())) showPartView();
    }
  });
}
$("clear-picks").addEventListener("click", () => {
  state.fixed = [];
  state.fixedPoints = [];
  state.forbidden = [];
  repaintPart();
});

// --- HTTP ------------------------------------------------------------------------------------
// The API key (only needed when the service has keys) lives in this tab's sessionStorage.
try {
  $("api_key").value = sessionStorage.getItem("fixture-api-key") || "";
  $("api_key").addEventListener("change", () => sessionStorage.setItem("fixture-api-key",
    $("api_key").value.trim()));
} catch (_) { /* storage disabled: the field still works for this page */ }
function headers(extra = {}) {
  const key = $("api_key").value.trim();
  return key ? { ...extra, "X-API-Key": key } : extra;
}

// A shared view link (a job's view_url) carries a signed token that opens that one job
// without an API key: every call about that job, and its download links, take it along.
const viewToken = new URLSearchParams(location.search).get("token");
const viewJobMatch = /^\/v1\/jobs\/([^/]+)\/view\/?$/.exec(location.pathname);
const viewJobPrefix = viewJobMatch ? `/v1/jobs/${viewJobMatch[1]}` : null;

function withToken(path) {
  if (!viewToken || !viewJobPrefix || $("api_key").value.trim()) return path;
  if (path !== viewJobPrefix && !path.startsWith(viewJobPrefix + "/")) return path;
  return `${path}${path.includes("?") ? "&" : "?"}token=${encodeURIComponent(viewToken)}`;
}

async function api(path, options = {}) {
  const response = await fetch(withToken(path),
    { ...options, headers: headers(options.headers || {}) });
  if (!response.ok) {
    let detail = `${response.status} ${response.statusText}`;
    try {
      const body = await response.json();
      detail = body.detail || body.title || detail;
      if (body.errors) detail += "\n" + body.errors.map((x) => `${x.field}: ${x.detail}`).join("\n");
    } catch (_) { /* not JSON */ }
    throw new Error(detail);
  }
  return response;
}

function showError(message) {
  const el = $("error");
  el.textContent = String(message);
  el.hidden = false;
  state.errors.push(String(message));
}
function clearError() { $("error").hidden = true; }

// --- upload ------------------------------------------------------------------------------------
// The raw body's type names the format (the service also reads signatures and file names).
const UPLOAD_TYPES = { stl: "model/stl", stp: "model/step", step: "model/step", obj: "model/obj",
  ply: "model/ply", "3mf": "model/3mf", glb: "model/gltf-binary" };
const DROP_TEXT = "Drop a part here (STL, STEP, OBJ, PLY, 3MF, GLB), or click to choose a file";

async function handleFile(file) {
  clearError();
  try {
    let buffer = await file.arrayBuffer();
    $("drop-text").textContent = `${file.name} (${(file.size / 1024).toFixed(0)} kB): uploading…`;
    const ext = file.name.includes(".") ? file.name.split(".").pop().toLowerCase() : "";
    const response = await api("/v1/meshes", { method: "POST", body: buffer,
      headers: { "Content-Type": UPLOAD_TYPES[ext] || "application/octet-stream" } });
    const mesh = await response.json();
    if (mesh.format !== "binary" && mesh.format !== "ascii") {
      // Not an STL: draw the service's tessellation, whose facet k is face k.
      buffer = await (await api(`/v1/meshes/${mesh.id}/triangles.stl`)).arrayBuffer();
    }
    state.meshId = mesh.id;
    state.faceCount = mesh.triangles;
    state.fixed = [];
    state.fixedPoints = [];
    state.forbidden = [];
    disposeGroup(resultGroup);
    showPartView();
    const drawn = showPart(buffer);
    if (drawn !== mesh.triangles) {
      showError(`the page read ${drawn} triangles but the service ${mesh.triangles}: picking is off`);
    }
    $("drop-text").textContent = file.name;
    const bb = mesh.bounding_box;
    const size = bb.max.map((v, i) => (v - bb.min[i]).toPrecision(4)).join(" × ");
    $("mesh-info").textContent = `${mesh.triangles} triangles, ${size}` +
      (mesh.units ? ` ${mesh.units}` : "") + (mesh.watertight ? ", watertight" : ", not watertight") +
      (mesh.brep_faces ? `, STEP with ${mesh.brep_faces.length} B-rep faces` : "") +
      (mesh.warnings.length ? `. ${mesh.warnings.map(warningText).join(" ")}` : "");
    $("submit").disabled = false;
  } catch (err) {
    $("drop-text").textContent = DROP_TEXT;
    showError(`upload failed: ${err.message}`);
  }
}

const drop = $("drop");
$("file").addEventListener("change", (e) => { if (e.target.files[0]) handleFile(e.target.files[0]); });
for (const el of [drop, $("viewport")]) {
  el.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
  el.addEventListener("dragleave", () => drop.classList.remove("over"));
  el.addEventListener("drop", (e) => {
    e.preventDefault();
    drop.classList.remove("over");
    const file = e.dataTransfer && e.dataTransfer.files[0];
    if (file) handleFile(file);
  });
}

async function loadPartOfMesh() {
  // On the view page the uploaded part is fetched only when needed (picking faces).
  if (!state.meshId) return false;
  try {
    const response = await api(`/v1/meshes/${state.meshId}/triangles.stl`);
    state.faceCount = showPart(await response.arrayBuffer(), false);
    return true;
  } catch (err) {
    showError(`the part's mesh is not available: ${err.message}`);
    return false;
  }
}

// --- jobs --------------------------------------------------------------------------------------
function formParams() {
  const num = (id) => Number($(id).value);
  const body = {
    mesh_id: state.meshId, contacts: num("contacts"), alpha: num("alpha"),
    restarts: num("restarts"), target_candidates: num("target_candidates"), seed: num("seed"),
    min_distance: num("min_distance"),
    fixed: [...state.fixed, ...state.fixedPoints.map((point) => ({ point }))],
  };
  if (state.forbidden.length) body.forbidden = { faces: [...state.forbidden] };
  return body;
}

let lastParams = null;  // the params of the job on show, for the alpha slider

async function submit(body) {
  clearError();
  try {
    const response = await api("/v1/jobs", { method: "POST", body: JSON.stringify(body),
      headers: { "Content-Type": "application/json" } });
    const job = await response.json();
    followJob(job.id);
  } catch (err) {
    showError(`the job was not accepted: ${err.message}`);
  }
}

$("job-form").addEventListener("submit", (e) => {
  e.preventDefault();
  if (!state.meshId) return showError("upload a part first");
  submit(formParams());
});

$("cancel").addEventListener("click", async () => {
  if (!state.jobId) return;
  try {
    await api(`/v1/jobs/${state.jobId}:cancel`, { method: "POST" });
  } catch (err) {
    showError(`cancel failed: ${err.message}`);
  }
});

let stream = null;  // AbortController of the current event stream

function setStatus(status) {
  state.jobStatus = status;
  $("cancel").hidden = !(status === "queued" || status === "running");
  $("submit").disabled = !state.meshId || status === "queued" || status === "running";
}

function showProgress(p) {
  state.progress = p;
  const phase = p.phase || "";
  const q = p.best_quality == null ? "" : `, best quality ${p.best_quality.toFixed(4)}`;
  $("status-line").textContent = `${state.jobStatus || "running"}: ${phase}` +
    (p.iteration ? ` (iteration ${p.iteration})` : "") + q;
  $("progress-bar").value = Math.max(0, PHASES.indexOf(phase)) + 1;
}

function followJob(jobId) {
  if (stream) stream.abort();
  state.jobId = jobId;
  state.events = [];
  state.progress = null;
  setStatus("queued");
  $("progress-section").hidden = false;
  $("status-line").textContent = "queued";
  $("progress-bar").value = 0;
  const controller = new AbortController();
  stream = controller;
  readEvents(jobId, controller.signal).catch((err) => {
    if (!controller.signal.aborted) showError(`lost the job's event stream: ${err.message}`);
  });
}

// Server-sent events read with fetch (unlike EventSource it can send the API key header).
async function readEvents(jobId, signal) {
  for (let attempt = 0; attempt < 30; attempt++) {
    const response = await api(`/v1/jobs/${jobId}/events`, { signal,
      headers: { Accept: "text/event-stream" } });
    const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
    let buffer = "";
    for (;;) {
      const { value, done } = await reader.read();
      if (done) break;
      buffer += value.replace(/\r\n?/g, "\n");
      let cut;
      while ((cut = buffer.indexOf("\n\n")) >= 0) {
        const block = buffer.slice(0, cut);
        buffer = buffer.slice(cut + 2);
        let name = "message", data = "";
        for (const line of block.split("\n")) {
          if (line.startsWith(":")) continue;  // keep-alive comment
          const [field, ...rest] = line.split(":");
          const text = rest.join(":").replace(/^ /, "");
          if (field === "event") name = text;
          else if (field === "data") data += text;
        }
        if (!data) continue;
        if (await onEvent(jobId, name, JSON.parse(data))) return;
      }
    }
    // The stream closed without an end event (a restart, a proxy): reconnect.
    await new Promise((resolve) => setTimeout(resolve, 1000));
  }
  throw new Error("gave up reconnecting");
}

async function onEvent(jobId, name, data) {
  if (jobId !== state.jobId) return true;  // a newer job is on show
  state.events.push(name);
  if (name === "status") {
    setStatus(data.status);
    $("status-line").textContent = data.status;
  } else if (name === "progress") {
    showProgress(data);
  } else if (name === "end") {
    setStatus(data.status);
    if (data.status === "succeeded") {
      $("status-line").textContent = "succeeded";
      $("progress-bar").value = PHASES.length;
      await showResult(jobId);
    } else {
      $("status-line").textContent = data.status || "deleted";
      if (data.error) showError(`${data.error.title}: ${data.error.detail}`);
    }
    return true;
  }
  return false;
}

// --- the result --------------------------------------------------------------------------------
function fixtureCountText(raw) {
  // fixture_count may exceed 2^53: read its digits from the JSON text, not from a Number.
  const m = /"fixture_count"\s*:\s*(-?\d+)/.exec(raw);
  if (!m) return "—";
  return m[1].length > 15 ? `${m[1].slice(0, 4)}… (${m[1].length} digits)` :
    Number(m[1]).toLocaleString("en");
}

async function showResult(jobId) {
  try {
    const jobResponse = await api(`/v1/jobs/${jobId}`);
    let raw = await jobResponse.text();
    const job = JSON.parse(raw);
    if (job.result == null && job.result_url) {
      // Too large to be embedded in the job (result_inline_max_bytes): fetch it as a file.
      raw = await (await api(`/v1/jobs/${jobId}/result`)).text();
      job.result = JSON.parse(raw);
    }
    const meshResponse = await api(`/v1/jobs/${jobId}/contact-mesh.stl`);
    const buffer = await meshResponse.arrayBuffer();
    if (jobId !== state.jobId) return;
    onShow = { job, buffer };
    renderResult(job, buffer, raw);
  } catch (err) {
    showError(`could not show the result: ${err.message}`);
  }
}

// An arrow along +y whose tip is at the origin (as in fixture_core/export.py).
function makeArrow(length, radius, color) {
  const material = new THREE.MeshStandardMaterial({ color, roughness: 0.5 });
  const head = 0.35 * length;
  const shaft = new THREE.Mesh(new THREE.CylinderGeometry(0.35 * radius, 0.35 * radius,
    length - head, 12), material);
  shaft.position.y = -head - (length - head) / 2;
  const cone = new THREE.Mesh(new THREE.ConeGeometry(radius, head, 16), material);
  cone.position.y = -head / 2;
  const arrow = new THREE.Group();
  arrow.add(shaft, cone);
  return arrow;
}

// Each region's boundary (edges of one of its triangles only) as a band in its colour, in
// the plane of the boundary triangle and just outside it, lifted a little off the surface and
// unlit, so that even a region of a few small triangles stands out; a faint copy drawn
// through the part shows the regions on the far side, as the ghosts do for the markers.
function regionOutlines(geometry, regions, triangles, size) {
  const pos = geometry.attributes.position.array;
  const lift = 0.0015 * size, width = 0.01 * size;
  const group = new THREE.Group();
  group.name = "region_outlines";
  const v = (i) => new THREE.Vector3(pos[i], pos[i + 1], pos[i + 2]);
  let drawn = 0;
  for (const region of regions) {
    const count = new Map(), where = new Map();
    for (const t of region.candidates) {
      if (!(t >= 0 && t < triangles)) continue;
      for (let k = 0; k < 3; k++) {
        const a = 9 * t + 3 * k, b = 9 * t + 3 * ((k + 1) % 3), c = 9 * t + 3 * ((k + 2) % 3);
        const ka = `${pos[a]},${pos[a + 1]},${pos[a + 2]}`, kb = `${pos[b]},${pos[b + 1]},${pos[b + 2]}`;
        const key = ka < kb ? `${ka}|${kb}` : `${kb}|${ka}`;
        count.set(key, (count.get(key) || 0) + 1);
        where.set(key, [a, b, c]);
      }
    }
    const band = [];
    for (const [key, n] of count) {
      if (n !== 1) continue;
      const [ia, ib, ic] = where.get(key);
      const a = v(ia), b = v(ib), c = v(ic);
      const normal = new THREE.Vector3().subVectors(b, a).cross(new THREE.Vector3().subVectors(c, a));
      if (normal.lengthSq() === 0) continue;
      normal.normalize();
      const out = new THREE.Vector3().subVectors(b, a).cross(normal).normalize();
      if (out.dot(new THREE.Vector3().subVectors(c, a)) > 0) out.negate();  // away from c
      const lifted = normal.clone().multiplyScalar(lift);
      const a0 = a.clone().add(lifted), b0 = b.clone().add(lifted);
      const a1 = a0.clone().addScaledVector(out, width), b1 = b0.clone().addScaledVector(out, width);
      for (const p of [a0, b0, b1, a0, b1, a1]) band.push(p.x, p.y, p.z);
    }
    if (!band.length) continue;
    drawn += 1;
    const edges = new THREE.BufferGeometry();
    edges.setAttribute("position", new THREE.Float32BufferAttribute(band, 3));
    const color = new THREE.Color(css(contactColor(region.contact).map((x) => Math.round(0.8 * x))));
    const solid = new THREE.Mesh(edges, new THREE.MeshBasicMaterial({ color,
      side: THREE.DoubleSide }));
    solid.name = `region_${region.contact}_outline`;
    const ghost = new THREE.Mesh(edges, new THREE.MeshBasicMaterial({ color,
      side: THREE.DoubleSide, transparent: true, opacity: 0.3, depthTest: false,
      depthWrite: false }));
    ghost.renderOrder = 1;
    group.add(solid, ghost);
  }
  group.userData.regions = drawn;
  return group;
}

let shown = null;  // the result on show, for focusing on one contact

// Turn the camera onto contact i and its region (a click on its row of the region table):
// regions are often small against the part, this shows one up close.
function focusContact(i) {
  if (!shown || !shown.contacts[i]) return;
  const box = new THREE.Box3();
  box.expandByPoint(new THREE.Vector3(...shown.contacts[i].point));
  const region = shown.regions.find((r) => r.contact === i);
  const pos = shown.geometry.attributes.position;
  for (const t of region ? region.candidates : []) {
    if (!(t >= 0 && t < shown.triangles)) continue;
    for (let k = 0; k < 3; k++) box.expandByPoint(new THREE.Vector3().fromBufferAttribute(pos, 3 * t + k));
  }
  const center = box.getCenter(new THREE.Vector3());
  const extent = Math.max(box.getSize(new THREE.Vector3()).length(), 0.08 * shown.size);
  // Look from outside the part: against the contact's normal (which points into the part).
  const normal = new THREE.Vector3(...shown.contacts[i].normal).normalize().negate();
  const side = new THREE.Vector3(0.3, -0.3, 0.4);
  camera.position.copy(center).addScaledVector(normal.add(side).normalize(), 2.5 * extent);
  controls.target.copy(center);
  controls.update();
  state.focused = i;
  requestRender();
}

function renderResult(job, buffer, raw) {
  const result = job.result;
  const contacts = result.fixture.contacts;
  const regions = result.icr.regions;
  const keepCamera = resultGroup.children.length > 0;
  disposeGroup(resultGroup);

  const geometry = geometryFromStl(buffer);  // triangle k = candidate k
  const triangles = geometry.attributes.position.count / 3;
  const owner = new Int32Array(triangles).fill(-1);
  for (const region of regions) {
    for (const c of region.candidates) if (c >= 0 && c < triangles) owner[c] = region.contact;
  }
  paintTriangles(geometry, (t) => (owner[t] >= 0 ? contactColor(owner[t]) : OUTSIDE));
  const surface = new THREE.Mesh(geometry, surfaceMaterial());
  surface.name = "contact_mesh";
  resultGroup.add(surface);

  geometry.computeBoundingBox();
  const size = geometry.boundingBox.getSize(new THREE.Vector3()).length() || 1;
  partSize = size;
  const outlines = regionOutlines(geometry, regions, triangles, size);
  resultGroup.add(outlines);
  shown = { geometry, contacts, regions, triangles, size };
  const markers = new THREE.Group(), arrows = new THREE.Group();
  contacts.forEach((c, i) => {
    const color = new THREE.Color(css(contactColor(i)));
    const point = new THREE.Vector3(...c.point);
    const normal = new THREE.Vector3(...c.normal).normalize();
    const sphere = new THREE.Mesh(new THREE.SphereGeometry(0.014 * size, 20, 14),
      new THREE.MeshStandardMaterial({ color, roughness: 0.4 }));
    sphere.position.copy(point);
    sphere.name = `contact_${i}`;
    markers.add(sphere);
    // The normal points into the part: the arrow stands outside and pushes along it.
    const arrow = makeArrow(0.09 * size, 0.012 * size, color);
    arrow.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), normal);
    arrow.position.copy(point);  // the tip touches the contact point
    arrow.name = `contact_${i}_arrow`;
    arrows.add(arrow);
  });
  // Faint copies drawn through the part, so that contacts on the far side show too.
  const ghosts = new THREE.Group();
  for (const object of [...markers.children, ...arrows.children]) {
    const ghost = object.clone();
    ghost.traverse((o) => {
      if (o.material) {
        o.material = new THREE.MeshBasicMaterial({ color: o.material.color, transparent: true,
          opacity: 0.3, depthTest: false, depthWrite: false });
      }
    });
    ghost.renderOrder = 1;
    ghosts.add(ghost);
  }
  ghosts.name = "hidden_contacts";
  resultGroup.add(markers, arrows, ghosts);
  resultGroup.visible = true;
  partGroup.visible = false;
  if (!keepCamera || state.mode === "view") fitView(surface);
  requestRender();

  const colored = new Set();
  let coloredTriangles = 0;
  for (let t = 0; t < triangles; t++) if (owner[t] >= 0) { colored.add(owner[t]); coloredTriangles++; }
  Object.assign(state, {
    outlinedRegions: outlines.userData.regions,
    markers: markers.children.length, arrows: arrows.children.length,
    coloredRegions: colored.size, coloredTriangles, regions: regions.length,
    contacts: contacts.length, quality: result.fixture.quality,
    qualityRatio: result.quality_ratio, fixtureCount: fixtureCountText(raw),
    warnings: result.warnings, alpha: result.icr.alpha, meshId: job.mesh_id,
  });
  lastParams = { ...job.params, mesh_id: job.mesh_id };
  fillSummary(job, result, triangles);
}

function fmt(x, digits = 4) { return x == null ? "—" : Number(x).toFixed(digits); }
/** Four significant digits, grouped: region areas and distances span many magnitudes. */
function sig(x) { return Number(x).toLocaleString("en", { maximumSignificantDigits: 4 }); }

/** A warning's text: an object {code, message, ...}, or a string in older results. */
function warningText(w) {
  return typeof w === "string" ? w : w.message;
}

function fillSummary(job, result, triangles) {
  const dl = $("summary");
  dl.replaceChildren();
  const rows = [
    ["quality Q", fmt(result.fixture.quality)],
    ["upper limit", fmt(result.upper_bound)],
    ["Q / Q_upper", result.quality_ratio == null ? "—" : `${(100 * result.quality_ratio).toFixed(1)} %`],
    ["regions at α", `${result.icr.alpha} (each ≥ ${fmt(result.icr.min_quality)})`],
    ["fixtures", state.fixtureCount],
    ["candidates", triangles.toLocaleString("en")],
    ["time", result.stats && result.stats.seconds ? `${fmt(result.stats.seconds.total, 2)} s` : "—"],
  ];
  for (const [k, v] of rows) {
    const dt = document.createElement("dt"), dd = document.createElement("dd");
    dt.textContent = k;
    dd.textContent = v;
    dd.id = `summary-${k.replace(/[^a-z]+/gi, "-").toLowerCase()}`;
    dl.append(dt, dd);
  }
  const bySize = new Map(result.icr.regions.map((r) => [r.contact, r]));
  // Sizes in the model's units: the result frame names them when the file or the upload
  // did (frame.units); the service computes area and max_move, the page only shows them.
  const units = (result.frame && result.frame.units) || null;
  $("regions-area-head").textContent = `area (${units ? `${units}²` : "units²"})`;
  $("regions-move-head").textContent = `may move (${units || "units"})`;
  const tbody = document.querySelector("#regions tbody");
  tbody.replaceChildren();
  state.regionRows = [];
  const fixedFaces = [];
  result.fixture.contacts.forEach((c, i) => {
    const tr = document.createElement("tr");
    const r = bySize.get(i);
    if (c.fixed) fixedFaces.push(c.face);
    const swatch = document.createElement("span");
    swatch.className = c.fixed ? "swatch fixed" : "swatch";
    swatch.style.background = css(contactColor(i));  // CSSOM, allowed by the page's CSP
    const area = r && r.area != null ? sig(r.area) : "—";
    const move = r && r.max_move != null ? sig(r.max_move) : "—";
    const cells = [swatch, `${i}${c.fixed ? " (fixed)" : ""}`, String(c.face),
      c.fixed ? "fixed" : r ? `${r.size} candidate${r.size === 1 ? "" : "s"}, ${r.faces.length} face${r.faces.length === 1 ? "" : "s"}` : "—",
      c.fixed ? "—" : area, c.fixed ? "—" : move];
    const names = ["swatch", "contact", "face", "region", "area", "move"];
    cells.forEach((cell, k) => {
      const td = document.createElement("td");
      td.className = `region-${names[k]}`;
      td.append(cell);
      tr.append(td);
    });
    if (c.fixed) tr.className = "fixed";
    tr.title = "show this contact up close";
    tr.addEventListener("click", () => focusContact(i));
    tbody.append(tr);
    state.regionRows.push({ contact: i, fixed: Boolean(c.fixed), face: c.face,
      area: c.fixed ? "—" : area, maxMove: c.fixed ? "—" : move });
  });
  // The job's fixed contacts as the solver placed them (faces of the uploaded file).
  $("fixed-contacts").textContent = fixedFaces.length ?
    `Fixed contacts: ${fixedFaces.length} (face${fixedFaces.length === 1 ? "" : "s"} ${fixedFaces.join(", ")})` :
    "Fixed contacts: none";
  const ul = $("warnings");
  ul.replaceChildren(...result.warnings.map((w) => {
    const li = document.createElement("li");
    if (typeof w === "string") {  // results stored before warnings were objects
      li.textContent = w;
      return li;
    }
    const code = document.createElement("code");
    code.textContent = w.code;
    li.dataset.code = w.code;
    li.append(code, ` ${w.message}`);
    return li;
  }));
  const id = job.id;
  const links = [["result.glb", "GLB"], ["result.ply", "PLY"], ["regions.csv", "regions CSV"],
    ["contact-mesh.stl", "contact mesh"], ["view", "link to this view"]];
  $("downloads").replaceChildren(...links.map(([path, label]) => {
    const a = document.createElement("a");
    a.href = withToken(`/v1/jobs/${id}/${path}`);
    a.textContent = label;
    return a;
  }));
  if (job.view_url) {
    // The shareable link: opens this view without an API key until it expires.
    const a = document.createElement("a");
    a.href = job.view_url;
    a.id = "share-link";
    a.textContent = "shareable link";
    $("downloads").append(a);
  }
  const slider = $("alpha-slider");
  slider.value = String(result.icr.alpha);
  $("alpha-out").value = String(result.icr.alpha);
  $("result-section").hidden = false;
  $("result-section").scrollIntoView({ block: "start" });
  if (state.mode === "view") history.replaceState(null, "", withToken(`/v1/jobs/${id}/view`));
}

// The alpha slider: the same fixture's regions at a new alpha. Only Algorithm 3 runs
// (POST /v1/jobs/{id}/regions, milliseconds on the job's stored arrays): the fixture, the
// contact mesh and its candidate numbers stay the job's, so the mesh already shown is reused.
// A job finished before the service stored what that needs (404) is solved again instead:
// the seed makes the search repeat exactly.
let onShow = null;  // {job, buffer} of the job on show, for the slider
let sliderSeq = 0;  // only the latest slider move is drawn
$("alpha-slider").addEventListener("input", (e) => { $("alpha-out").value = e.target.value; });
$("alpha-slider").addEventListener("change", async (e) => {
  if (!lastParams) return;
  const alpha = Number(e.target.value);
  if (alpha === state.alpha) return;
  $("alpha").value = String(alpha);
  const on = onShow;
  if (!on || on.job.id !== state.jobId) return submit({ ...lastParams, alpha });
  const seq = ++sliderSeq;
  clearError();
  try {
    const response = await fetch(`/v1/jobs/${on.job.id}/regions`, { method: "POST",
      headers: headers({ "Content-Type": "application/json" }),
      body: JSON.stringify({ alpha }) });
    if (response.status === 404) return submit({ ...lastParams, alpha });
    const raw = await response.text();
    if (!response.ok) throw new Error(JSON.parse(raw).detail || response.statusText);
    if (seq !== sliderSeq || on.job.id !== state.jobId) return;  // superseded
    const regions = JSON.parse(raw);
    state.regionsUrl = regions.url;
    const job = { ...on.job, result: { ...on.job.result, icr: regions.icr } };
    renderResult(job, on.buffer, raw);
    onShow = on;  // the job's own result stays the base of the next move
  } catch (err) {
    showError(`could not compute the regions at alpha ${alpha}: ${err.message}`);
  }
});

// For tests and scripted use: up to n faces of the uploaded part that a click at (x, y), in
// client pixels, would pick (the face is the first thing under that pixel).
state.visibleFaces = function visibleFaces(n = 1, stride = 7) {
  if (!partMesh || !partGroup.visible) return [];
  const rect = canvas.getBoundingClientRect();
  const pos = partMesh.geometry.attributes.position;
  const raycaster = new THREE.Raycaster();
  const out = [];
  for (let f = 0; f < pos.count / 3 && out.length < n; f += stride) {
    const c = new THREE.Vector3();
    for (let k = 0; k < 3; k++) c.add(new THREE.Vector3().fromBufferAttribute(pos, 3 * f + k));
    c.multiplyScalar(1 / 3);
    const ndc = c.clone().project(camera);
    if (Math.abs(ndc.x) > 0.9 || Math.abs(ndc.y) > 0.9) continue;
    const x = Math.round(rect.left + ((ndc.x + 1) / 2) * rect.width);
    const y = Math.round(rect.top + ((1 - ndc.y) / 2) * rect.height);
    const exact = new THREE.Vector2(((x - rect.left) / rect.width) * 2 - 1,
      -((y - rect.top) / rect.height) * 2 + 1);
    raycaster.setFromCamera(exact, camera);
    const hit = raycaster.intersectObject(partMesh, false)[0];
    if (hit && hit.faceIndex === f) out.push({ face: f, x, y });
  }
  return out;
};

// --- start -------------------------------------------------------------------------------------
function start() {
  const m = /^\/v1\/jobs\/([^/]+)\/view\/?$/.exec(location.pathname);
  resize();
  if (m) {
    state.mode = "view";
    document.body.classList.add("view");
    $("upload-section").hidden = true;
    const jobId = decodeURIComponent(m[1]);
    api(`/v1/jobs/${jobId}`).then((r) => r.json()).then((job) => {
      state.meshId = job.mesh_id;
      for (const k of ["contacts", "alpha", "restarts", "target_candidates", "seed", "min_distance"]) {
        if (job.params[k] != null) $(k).value = String(job.params[k]);
      }
      for (const f of job.params.fixed || []) if (Number.isInteger(f)) state.fixed.push(f);
      else if (f && Number.isInteger(f.face)) state.fixed.push(f.face);
      else if (f && Array.isArray(f.point)) state.fixedPoints.push(f.point);
      state.forbidden = [...((job.params.forbidden || {}).faces || [])];
      showPickLists();
      followJob(jobId);
    }).catch((err) => showError(`job ${jobId}: ${err.message}`));
  }
  state.ready = true;
}

start();
