/**
 * The stretchskin viewer: opens a .ssk (file picker, drag and drop, URL or ?src=), plays it
 * with GPU skinning (three/index.ts), shows frame, bytes per frame, the stretching-model
 * parameters, and overlays a ground truth (.npz or raw .f32 frames) with the per-vertex error
 * as a colour map. An archive with a residual layer (format 1.1) is shown exactly: the residual
 * is added after GPU skinning (three/index.ts; a checkbox shows the skin alone), and its
 * magnitude |Step q| per vertex can be shown as a colour map instead of the error. A URL is
 * read with range requests (src/remote.ts): the part before the first block at once, then the
 * block of each frame shown, with a loading state while it arrives (and the next block fetched
 * ahead while playing); from a server without range support it is streamed whole instead, and
 * plays while it downloads. An archive with particle groups (format 1.3) shows the surface
 * translucent and every other group as points, one colour a group, each with a checkbox. Test
 * hooks live on `window.__ssk`.
 */
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import {
  Archive, loadDraco, openArchive, openArchiveStream, openArchiveUrl, RemoteArchive, RemoteSourceError, StreamingArchive,
} from "../src/index.js";
import { SkinnedArchive } from "../three/index.js";
import { readBackSkinnedPositions } from "../three/readback.js";
import { groundTruthFromNpz } from "./npz.js";

const $ = <T extends HTMLElement = HTMLElement>(id: string) => document.getElementById(id) as T;

interface Hooks {
  state: "idle" | "loading" | "ready" | "error";
  frame: number;
  /** True while the block of a frame asked for is being fetched (an archive read by range requests). */
  loading: boolean;
  framesShown: number;
  renderedFrames: number;
  fps: number;
  errors: string[];
  archive?: Archive;
  player?: SkinnedArchive;
  gtMaxError?: number;
  /** Largest |Step q| (Euclidean, per vertex) of the frame shown; undefined without a residual layer. */
  residualMax?: number;
  /** What the mesh colours show. */
  colourMap: "none" | "error" | "residual";
  /** The particle groups drawn as points (all groups but the surface): name, colour, shown. */
  groups: { name: string; colour: string; visible: boolean; count: number }[];
  /** The positions the points of group `g` (an index into archive.groups, >= 1) show. */
  groupPoints: (g: number) => Float32Array;
  /** Tick or untick group `g`'s checkbox, as a user would. */
  setGroupVisible: (g: number, on: boolean) => void;
  THREE: typeof THREE;
  bench: (n: number, opts?: { render?: boolean; pose?: boolean }) => { frames: number; ms: number; fps: number };
  setPlaying: (p: boolean) => void;
  showFrame: (f: number) => void;
  /** Tick or untick "add the residual" / "colour by residual magnitude", as a user would. */
  setResidualApplied: (on: boolean) => void;
  setResidualMap: (on: boolean) => void;
}
const hooks: Hooks = {
  state: "idle", frame: -1, loading: false, framesShown: 0, renderedFrames: 0, fps: 0, errors: [], colourMap: "none", THREE,
  bench: () => ({ frames: 0, ms: 0, fps: 0 }), setPlaying: () => undefined, showFrame: () => undefined,
  setResidualApplied: () => undefined, setResidualMap: () => undefined, groups: [],
  groupPoints: () => new Float32Array(0), setGroupVisible: () => undefined,
};
(window as unknown as { __ssk: Hooks }).__ssk = hooks;
/** Skinned positions of the shown frame read back from the GPU (three/readback.ts). */
(hooks as unknown as { gpuReadback: () => Float32Array }).gpuReadback = () => {
  if (!player) throw new Error("no archive");
  const bg = scene.background;
  const out = readBackSkinnedPositions(renderer, player);
  scene.background = bg;
  return out;
};

function fail(e: unknown) {
  const msg = e instanceof Error ? e.message : String(e);
  hooks.errors.push(msg);
  hooks.state = hooks.archive ? hooks.state : "error";
  $("error").textContent = msg;
  console.error(msg);
}
window.addEventListener("error", (ev) => fail(ev.error ?? ev.message));
window.addEventListener("unhandledrejection", (ev) => fail(ev.reason));

// --- scene ----------------------------------------------------------------------------------
const params = new URLSearchParams(location.search);
const view = $("view");
// ?aa=0 turns antialiasing off (software renderers are much faster without MSAA)
const renderer = new THREE.WebGLRenderer({ antialias: params.get("aa") !== "0" });
renderer.setPixelRatio(window.devicePixelRatio);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1d2026);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.8);
sun.position.set(1, 2, 1.5);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 1e6);
const controls = new OrbitControls(camera, renderer.domElement);
const world = new THREE.Group();          // archive axes -> three.js axes (up = +y)
scene.add(world);

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
}
window.addEventListener("resize", resize);
resize();

// --- state ----------------------------------------------------------------------------------
let archive: Archive | undefined;
let player: SkinnedArchive | undefined;
let playing = false;
let playTime = 0;             // archive time of the playhead, seconds
let shown = -1;
let gt: { frames: Float32Array[]; map: Map<number, number> } | undefined;
let gtPoints: THREE.Points | undefined;
let wanted = -1;              // a frame whose block is being fetched, shown when it arrives
let cpu = new Float32Array(0);
let residual = new Float32Array(0);
let dracoModule: unknown;
/** The points of each particle group but the surface: [group index, its Points]. */
let groupPoints: [number, THREE.Points][] = [];
/** One colour a group (the surface is drawn translucent in its own colour). */
const GROUP_COLOURS = [0x4fc3f7, 0xff8a65, 0x9ccc65, 0xba68c8, 0xffd54f, 0x4db6ac, 0xf06292, 0x7986cb];

async function draco() {
  if (!dracoModule) {
    const wasm = await (await fetch("./draco_decoder.wasm")).arrayBuffer();
    dracoModule = await loadDraco({ dracoWasm: wasm });
  }
  return dracoModule;
}

function available(): number {
  return archive ? archive.framesAvailable : 0;
}

function describe(a: Archive, size: number | undefined) {
  const r = a.rig, m = a.metadata, h = a.stream;
  const rows: [string, string][] = [
    ["vertices / faces", `${r.vertexCount} / ${r.faceCount}`],
    ["bones / influences", `${r.boneCount} / ${r.influences}${r.influences > 4 ? " (GPU: 4 largest)" : ""}`],
    ["frames / blocks", `${a.frameCount} / ${h.blockCount}`],
    ["scale", h.scaleMode ? `per-axis, step ${h.scaleStep.toExponential(3)}` : "none"],
    ["steps (rot, trans)", `${h.rotationStep.toExponential(3)} rad, ${h.translationStep.toExponential(3)}`],
    ["residual", a.maxError !== null ? `every coordinate within ${a.maxError.toExponential(3)} ${m.unit}`
      : "none (skin only, no bound)"],
    ["unit", `${m.unit}${m.unit_m ? ` (${m.unit_m} m)` : ""}`],
    ["file size", size ? `${size} bytes${a instanceof RemoteArchive ? " (range requests)" : ""}` : "(streaming)"],
    ["particle groups", a.groups.length > 1 ? a.groups.map((g) => `${g.name} (${g.count})`).join(", ") : "surface only"],
    ["producer", String(m.producer ?? "-")],
    ["format", `${a.version[0]}.${a.version[1]}`],
  ];
  $("info").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${escapeHtml(v)}</td></tr>`).join("");
  $("stretch").textContent = m.stretch
    ? Object.entries(m.stretch).map(([k, v]) => `${k}: ${formatValue(v)}`).join("\n")
    : "(none in this archive)";
}

/** Short text of a metadata value: numbers to 4 digits, long arrays summarised, bytes counted. */
function formatValue(v: unknown, depth = 0): string {
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : Number.isFinite(v) ? v.toPrecision(4) : String(v);
  if (v instanceof Uint8Array) return `<${v.length} bytes>`;
  if (Array.isArray(v)) {
    if (v.length > 6 && v.every((x) => typeof x === "number")) {
      const lo = Math.min(...v), hi = Math.max(...v);
      return `[${v.length} numbers, ${formatValue(lo)} .. ${formatValue(hi)}]`;
    }
    return `[${v.map((x) => formatValue(x, depth + 1)).join(", ")}]`;
  }
  if (v && typeof v === "object") {
    if (depth > 2) return "{...}";
    return `{${Object.entries(v).map(([k, x]) => `${k}: ${formatValue(x, depth + 1)}`).join(", ")}}`;
  }
  return String(v);
}

function escapeHtml(s: string) {
  return s.replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]!));
}

/** Points for every group but the surface, a checkbox each; the surface translucent when there are any. */
function installGroups(a: Archive, radius: number) {
  for (const [, p] of groupPoints) { world.remove(p); p.geometry.dispose(); (p.material as THREE.Material).dispose(); }
  groupPoints = [];
  hooks.groups = [];
  const list = $("groups");
  list.innerHTML = "";
  $("groups-section").classList.toggle("hidden", a.groups.length < 2);
  if (a.groups.length < 2) return;
  const mat = player!.mesh.material as THREE.MeshStandardMaterial;
  mat.transparent = true;
  mat.opacity = 0.35;
  mat.depthWrite = false;
  const kinds = ["surface", "interior", "carried", "static"];
  a.groups.forEach((g, i) => {
    if (i === 0) return;
    const colour = GROUP_COLOURS[(i - 1) % GROUP_COLOURS.length];
    const geom = new THREE.BufferGeometry();
    geom.setAttribute("position", new THREE.BufferAttribute(new Float32Array(3 * g.count), 3));
    const points = new THREE.Points(geom, new THREE.PointsMaterial({ color: colour, size: radius / 60 }));
    points.name = `group:${g.name}`;
    points.frustumCulled = false;
    world.add(points);
    groupPoints.push([i, points]);
    const hex = `#${colour.toString(16).padStart(6, "0")}`;
    hooks.groups.push({ name: g.name, colour: hex, visible: true, count: g.count });
    const label = document.createElement("label");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.checked = true;
    box.id = `group-${i}`;
    box.addEventListener("change", () => {
      points.visible = box.checked;
      hooks.groups[i - 1].visible = box.checked;
    });
    const dot = document.createElement("span");
    dot.textContent = "\u25cf";
    dot.style.color = hex;
    label.append(box, " ", dot, ` ${g.name} (${kinds[g.kind]}, ${g.count})`);
    list.appendChild(label);
  });
}

/** The group points of the frame shown. */
function updateGroups(f: number) {
  for (const [g, points] of groupPoints) {
    const attr = points.geometry.getAttribute("position") as THREE.BufferAttribute;
    archive!.groupPositions(g, f, attr.array as Float32Array);
    attr.needsUpdate = true;
  }
}
hooks.groupPoints = (g) => {
  const p = groupPoints.find(([i]) => i === g);
  if (!p) throw new Error(`no points for group ${g}`);
  return (p[1].geometry.getAttribute("position").array as Float32Array).slice();
};
hooks.setGroupVisible = (g, on) => setCheckbox(`group-${g}`, on);

function install(a: Archive, size?: number) {
  if (player) {
    world.remove(player.mesh);
    player.dispose();
  }
  if (gtPoints) { world.remove(gtPoints); gtPoints.geometry.dispose(); gtPoints = undefined; }
  gt = undefined;
  archive = a;
  hooks.archive = a;
  wanted = -1;
  setLoading("");
  const applied = $<HTMLInputElement>("applyres");
  applied.disabled = !a.hasResidual;
  $<HTMLInputElement>("resmap").disabled = !a.hasResidual;
  player = new SkinnedArchive(a, { residual: applied.checked });
  hooks.player = player;
  cpu = new Float32Array(a.rig.vertexCount * 3);
  residual = new Float32Array(a.rig.vertexCount * 3);
  hooks.residualMax = undefined;
  $("s-res").textContent = a.hasResidual ? "-" : "(no residual layer)";
  // up axis: META up, else minus gravity, else +y
  const up = a.metadata.up ?? (a.metadata.gravity ? a.metadata.gravity.map((x) => -x) : [0, 1, 0]);
  world.quaternion.setFromUnitVectors(new THREE.Vector3(...(up as [number, number, number])).normalize(),
    new THREE.Vector3(0, 1, 0));
  world.add(player.mesh);
  // frame the rest pose
  const box = new THREE.Box3().setFromBufferAttribute(player.mesh.geometry.getAttribute("position") as THREE.BufferAttribute);
  box.applyMatrix4(new THREE.Matrix4().makeRotationFromQuaternion(world.quaternion));
  const center = box.getCenter(new THREE.Vector3()), sizeV = box.getSize(new THREE.Vector3());
  const radius = sizeV.length() / 2;
  controls.target.copy(center);
  camera.position.copy(center).add(new THREE.Vector3(0.9, 0.6, 1.1).normalize().multiplyScalar(radius * 2.4));
  camera.near = radius / 100; camera.far = radius * 100;
  camera.updateProjectionMatrix();
  controls.update();
  installGroups(a, radius);
  describe(a, size);
  playTime = a.time(0);
  shown = -1;
  hooks.framesShown = 0;
  $<HTMLInputElement>("scrub").max = String(a.frameCount - 1);
  showFrame(0);
  hooks.state = "ready";
  $("drop").classList.add("hidden");
  $("error").textContent = "";
}

async function openBytes(bytes: Uint8Array) {
  hooks.state = "loading";
  const a = await openArchive(bytes, { dracoModule: await draco() });
  install(a, bytes.length);
}

/** Open `url` with range requests; from a server that does not answer them, stream it whole. */
async function openUrl(url: string) {
  hooks.state = "loading";
  try {
    const a = await openArchiveUrl(url, { dracoModule: await draco() });
    install(a, a.size);
    showArrived(a);
    return;
  } catch (e) {
    if (!(e instanceof RemoteSourceError && (e.reason === "no-range" || e.reason === "range"))) throw e;
    console.info(`${e.message}; streaming the whole file instead`);
  }
  const res = await fetch(url);
  if (!res.ok) throw new Error(`GET ${url}: HTTP ${res.status}`);
  const a: StreamingArchive = await openArchiveStream(res, {
    dracoModule: await draco(),
    onProgress: (n, total) => { $("s-arrived").textContent = `${n}${total ? ` / ${total}` : ""} bytes`; },
  });
  install(a);
  a.complete.then(() => describe(a, a.received), fail);
}

/** Bytes received from the server of an archive read by range requests. */
function showArrived(a: RemoteArchive) {
  $("s-arrived").textContent = `${a.bytesReceived} of ${a.size} bytes, ${a.requests} range requests`;
}

function setLoading(text: string) {
  hooks.loading = text !== "";
  $("loading").textContent = text;
  $("loading").classList.toggle("hidden", !hooks.loading);
}

/** Fetch the block of frame `f` and show `f` when it arrives, unless another frame was asked
 * for meanwhile. */
function fetchFrame(a: RemoteArchive, f: number) {
  wanted = f;
  const b = a.blockOf(f), [start, end] = a.blockRange(b);
  setLoading(`loading block ${b} (${end - start} bytes) for frame ${f}`);
  a.load(f).then(() => {
    if (archive !== a) return;
    showArrived(a);
    if (wanted !== f) return;
    wanted = -1;
    setLoading("");
    showFrame(f);
  }, (e) => {
    if (archive !== a) return;
    wanted = -1;
    setLoading("");
    fail(e);
  });
}

/** While playing, the next block is fetched ahead. */
function fetchAhead(a: RemoteArchive, f: number) {
  const next = a.blockOf(f) + 1;
  if (next >= a.stream.blockCount || a.isLoaded(a.stream.firstFrames[next])) return;
  a.loadBlock(next).then(() => { if (archive === a) showArrived(a); }, fail);
}

// --- frames ---------------------------------------------------------------------------------
function frameAt(t: number): number {
  const a = archive!;
  const m = a.metadata;
  let f: number;
  if (m.dt) f = Math.floor((t - m.t0!) / m.dt + 1e-9);
  else {
    const ts = m.times!;
    let lo = 0, hi = ts.length - 1;
    while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (ts[mid] <= t) lo = mid; else hi = mid - 1; }
    f = lo;
  }
  return Math.max(0, Math.min(a.frameCount - 1, f));
}

function showFrame(f: number) {
  if (!archive || !player) return;
  const avail = available();
  if (avail === 0) return;                  // no block has arrived yet
  f = Math.max(0, Math.min(f, avail - 1));
  if (f === shown) return;
  if (archive instanceof RemoteArchive) {
    if (!archive.isLoaded(f)) {
      if (wanted !== f) fetchFrame(archive, f);
      return;
    }
    if (playing) fetchAhead(archive, f);
  }
  player.setFrame(f);
  updateGroups(f);
  shown = f;
  hooks.frame = f;
  hooks.framesShown++;
  $("s-frame").textContent = `${f} / ${archive.frameCount - 1}`;
  $("s-time").textContent = `${archive.time(f).toFixed(4)} s`;
  $("s-bpf").textContent = `${archive.bytesPerFrame(f).toFixed(1)} (block ${archive.blockOf(f)})`;
  $<HTMLInputElement>("scrub").value = String(f);
  updateOverlay();
}
hooks.showFrame = (f) => { playTime = archive ? archive.time(f) : 0; showFrame(f); };

// --- ground truth overlay -------------------------------------------------------------------
/** Turbo-like colour map, t in [0, 1]. */
function colour(t: number, out: number[], at: number) {
  const stops = [[0x30, 0x12, 0x3b], [0x46, 0x86, 0xfb], [0x1a, 0xe4, 0xb6], [0xa2, 0xfc, 0x3c],
    [0xfa, 0xbb, 0x39], [0xe4, 0x46, 0x0a], [0x7a, 0x04, 0x03]];
  const x = Math.max(0, Math.min(1, t)) * (stops.length - 1);
  const i = Math.min(Math.floor(x), stops.length - 2), u = x - i;
  for (let c = 0; c < 3; c++) out[at + c] = (stops[i][c] * (1 - u) + stops[i + 1][c] * u) / 255;
}

/** The overlay of the frame shown: ground-truth points and error, residual magnitude, colours. */
function updateOverlay() {
  if (!archive || !player) return;
  const error = groundTruthError();
  const res = residualMagnitude();
  const map = res && $<HTMLInputElement>("resmap").checked ? res : error;
  hooks.colourMap = map === undefined ? "none" : map === res ? "residual" : "error";
  paint(map?.values, map?.max ?? 0);
}

/** Per-vertex |decoded - ground truth| of the frame shown (the positions the mesh shows: with
 * the residual or the skin alone), the ground-truth points; undefined without a ground truth. */
function groundTruthError(): { values: Float32Array; max: number } | undefined {
  const a = archive!, geom = player!.mesh.geometry;
  const k = gt?.map.get(shown);
  if (!gt || k === undefined) {
    if (gtPoints) gtPoints.visible = false;
    $("s-err").textContent = gt ? `(no ground truth for frame ${shown})` : "-";
    return undefined;
  }
  const truth = gt.frames[k];
  if (player!.residualApplied || !a.hasResidual) a.positions(shown, cpu);
  else a.skinPositions(shown, cpu);
  const n = a.rig.vertexCount;
  const err = new Float32Array(n);
  let max = 0;
  for (let i = 0; i < n; i++) {
    const dx = cpu[3 * i] - truth[3 * i], dy = cpu[3 * i + 1] - truth[3 * i + 1], dz = cpu[3 * i + 2] - truth[3 * i + 2];
    err[i] = Math.sqrt(dx * dx + dy * dy + dz * dz);
    if (err[i] > max) max = err[i];
  }
  hooks.gtMaxError = max;
  if (!gtPoints) {
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(3 * n), 3));
    const box = new THREE.Box3().setFromBufferAttribute(geom.getAttribute("position") as THREE.BufferAttribute);
    gtPoints = new THREE.Points(g, new THREE.PointsMaterial({ color: 0xff5fd2, size: box.getSize(new THREE.Vector3()).length() / 400 }));
    gtPoints.frustumCulled = false;
    world.add(gtPoints);
  }
  const gp = gtPoints.geometry.getAttribute("position") as THREE.BufferAttribute;
  (gp.array as Float32Array).set(truth);
  gp.needsUpdate = true;
  gtPoints.visible = $<HTMLInputElement>("showgt").checked;
  $("s-err").textContent = `${max.toExponential(3)} ${a.metadata.unit}`;
  $("s-scale").textContent = `0 .. ${max.toExponential(2)}`;
  return { values: err, max };
}

/** Per-vertex |Step q| of the frame shown; undefined without a residual layer. */
function residualMagnitude(): { values: Float32Array; max: number } | undefined {
  const a = archive!;
  if (!a.hasResidual) return undefined;
  a.residual(shown, residual);
  const n = a.rig.vertexCount;
  const mag = new Float32Array(n);
  let max = 0;
  for (let i = 0; i < n; i++) {
    mag[i] = Math.hypot(residual[3 * i], residual[3 * i + 1], residual[3 * i + 2]);
    if (mag[i] > max) max = mag[i];
  }
  hooks.residualMax = max;
  $("s-res").textContent = `${max.toExponential(3)} ${a.metadata.unit}${player!.residualApplied ? "" : " (not added)"}`;
  $("s-resscale").textContent = `0 .. ${max.toExponential(2)}`;
  return { values: mag, max };
}

/** Vertex colours from `values` on the colour map scaled to 0 .. max; the plain colour without. */
function paint(values: Float32Array | undefined, max: number) {
  const mat = player!.mesh.material as THREE.MeshStandardMaterial;
  if (!values) {
    if (mat.vertexColors) { mat.vertexColors = false; mat.color.set(0xd9c6a5); mat.needsUpdate = true; }
    return;
  }
  const geom = player!.mesh.geometry, n = values.length;
  let col = geom.getAttribute("color") as THREE.BufferAttribute | undefined;
  if (!col) { col = new THREE.BufferAttribute(new Float32Array(3 * n), 3); geom.setAttribute("color", col); }
  const arr = col.array as unknown as number[];
  for (let i = 0; i < n; i++) colour(max > 0 ? values[i] / max : 0, arr, 3 * i);
  col.needsUpdate = true;
  if (!mat.vertexColors) { mat.vertexColors = true; mat.color.set(0xffffff); mat.needsUpdate = true; }
}

function loadGroundTruth(name: string, bytes: Uint8Array) {
  if (!archive) throw new Error("open an archive first");
  const n = archive.rig.vertexCount, per = 3 * n;
  let all: Float32Array;
  let count: number;
  if (name.endsWith(".npz")) {
    const truth = groundTruthFromNpz(bytes, n, name);
    all = truth.data;
    count = truth.frames;
  } else {
    if (bytes.length % (4 * per) !== 0) throw new Error(`${name}: ${bytes.length} bytes is not a whole number of [${n}, 3] float32 frames`);
    all = new Float32Array(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength));
    count = bytes.length / (4 * per);
  }
  const list = $<HTMLInputElement>("gtframes").value.split(",").map((s) => s.trim()).filter(Boolean).map(Number);
  const idx = list.length ? list : Array.from({ length: count }, (_, i) => i);
  if (idx.length !== count) throw new Error(`${name} holds ${count} frames, the frame list names ${idx.length}`);
  gt = { frames: idx.map((_, k) => all.subarray(k * per, (k + 1) * per)), map: new Map(idx.map((f, k) => [f, k])) };
  const f = shown; shown = -1; showFrame(f);
}
(hooks as unknown as { loadGroundTruth: typeof loadGroundTruth }).loadGroundTruth = loadGroundTruth;

// --- UI -------------------------------------------------------------------------------------
function setPlaying(p: boolean) {
  playing = p;
  $("play").textContent = p ? "Pause" : "Play";
}
hooks.setPlaying = setPlaying;
$("play").addEventListener("click", () => setPlaying(!playing));
$("scrub").addEventListener("input", () => hooks.showFrame(Number($<HTMLInputElement>("scrub").value)));
$("showgt").addEventListener("change", () => updateOverlay());
$("applyres").addEventListener("change", () => {
  if (player) player.residualApplied = $<HTMLInputElement>("applyres").checked;
  updateOverlay();
});
$("resmap").addEventListener("change", () => updateOverlay());
/** Set a checkbox as a click would, firing its change handler. */
function setCheckbox(id: string, on: boolean) {
  const box = $<HTMLInputElement>(id);
  if (box.checked !== on) { box.checked = on; box.dispatchEvent(new Event("change")); }
}
hooks.setResidualApplied = (on) => setCheckbox("applyres", on);
hooks.setResidualMap = (on) => setCheckbox("resmap", on);
$("file").addEventListener("change", async () => {
  const f = $<HTMLInputElement>("file").files?.[0];
  if (f) openBytes(new Uint8Array(await f.arrayBuffer())).catch(fail);
});
$("gt").addEventListener("change", async () => {
  const f = $<HTMLInputElement>("gt").files?.[0];
  if (f) try { loadGroundTruth(f.name, new Uint8Array(await f.arrayBuffer())); } catch (e) { fail(e); }
});
$("load").addEventListener("click", () => openUrl($<HTMLInputElement>("url").value).catch(fail));
view.addEventListener("dragover", (e) => { e.preventDefault(); view.classList.add("dragging"); });
view.addEventListener("dragleave", () => view.classList.remove("dragging"));
view.addEventListener("drop", async (e) => {
  e.preventDefault();
  view.classList.remove("dragging");
  const f = e.dataTransfer?.files?.[0];
  if (!f) return;
  const bytes = new Uint8Array(await f.arrayBuffer());
  try {
    if (/\.(npz|f32|bin)$/.test(f.name)) loadGroundTruth(f.name, bytes);
    else await openBytes(bytes);
  } catch (err) { fail(err); }
});
window.addEventListener("keydown", (e) => {
  if (e.target instanceof HTMLInputElement && e.target.type === "text") return;
  if (e.key === " ") { setPlaying(!playing); e.preventDefault(); }
  if (e.key === "ArrowRight") hooks.showFrame(shown + 1);
  if (e.key === "ArrowLeft") hooks.showFrame(shown - 1);
});

// --- loop -----------------------------------------------------------------------------------
let last = performance.now(), fpsCount = 0, fpsStart = last;
function tick(now: number) {
  const dt = Math.min((now - last) / 1000, 0.25);
  last = now;
  if (archive && playing && available() > 0) {
    playTime += dt * Number($<HTMLSelectElement>("speed").value);
    const endTime = archive.time(archive.frameCount - 1);
    const t0 = archive.time(0);
    if (playTime > endTime + (archive.metadata.dt ?? 0)) {
      if ($<HTMLInputElement>("loop").checked) playTime = t0; else { playTime = endTime; setPlaying(false); }
    }
    let f = frameAt(playTime);
    if (f >= available()) { f = available() - 1; playTime = archive.time(f); }   // wait for the download
    try { showFrame(f); } catch (e) { fail(e); setPlaying(false); }
    if (f !== shown && shown >= 0) playTime = archive.time(shown);   // wait for the block's fetch
  } else if (archive && shown < 0 && available() > 0) {
    showFrame(frameAt(playTime));           // the first block of a download has arrived
  }
  controls.update();
  renderer.render(scene, camera);
  hooks.renderedFrames++;
  fpsCount++;
  if (now - fpsStart >= 1000) {
    hooks.fps = (fpsCount * 1000) / (now - fpsStart);
    $("s-fps").textContent = hooks.fps.toFixed(1);
    fpsCount = 0; fpsStart = now;
  }
  requestAnimationFrame(tick);
}
requestAnimationFrame(tick);

/** Render `n` frames back to back, each synchronised with the GPU (a 1-pixel read-back). */
hooks.bench = (n: number, opts: { render?: boolean; pose?: boolean } = {}) => {
  if (!archive || !player) throw new Error("no archive");
  const gl = renderer.getContext();
  const px = new Uint8Array(4);
  const render = opts.render ?? true, pose = opts.pose ?? true;
  const t0 = performance.now();
  for (let i = 0; i < n; i++) {
    if (pose) player.setFrame(i % available());
    if (render) {
      renderer.render(scene, camera);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    }
  }
  const ms = performance.now() - t0;
  shown = -1;
  return { frames: n, ms, fps: (n * 1000) / ms };
};

// --- start ----------------------------------------------------------------------------------
const src = params.get("src");
if (src) {
  $<HTMLInputElement>("url").value = src;
  openUrl(src).then(() => { if (params.get("autoplay") !== "0") setPlaying(true); }).catch(fail);
}
