// Decode + CPU skinning speed in Node against the Python reference decoder, in the same run.
// Not a test. Each side opens the archive from bytes in memory and decodes every frame, R
// times (a fresh open each time, so blocks are decoded, not taken from a cache); the time per
// run is the median. The round trip is checked: the frames of both decoders are compared with
// each other and with the vector's expected positions.
//   node bench/decode_speed.mjs [path/to/file.ssk] [repeats]
import { spawnSync } from "node:child_process";
import { mkdtempSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { openArchive, loadDraco } from "../dist/src/index.js";
import { VECTORS } from "../test/vectors.mjs";

const file = resolve(process.argv[2] ?? join(VECTORS, "valid", "worm-100.ssk"));
const repeats = Number(process.argv[3] ?? 20);
const python = process.env.PYTHON ?? resolve(VECTORS, "..", "..", ".venv", "bin", "python");
const bytes = new Uint8Array(readFileSync(file));
const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];

// --- TypeScript -----------------------------------------------------------------------------
const draco = await loadDraco();
let frames, F, N;
const tsOpen = [], tsAll = [], tsMotion = [];
for (let r = 0; r < repeats + 2; r++) {
  const t0 = performance.now();
  const a = await openArchive(bytes, { dracoModule: draco });
  const t1 = performance.now();
  F = a.frameCount; N = a.rig.vertexCount;
  const out = a.frames(0, F);
  const t2 = performance.now();
  const b = await openArchive(bytes, { dracoModule: draco });
  const t3 = performance.now();
  for (let f = 0; f < F; f++) b.boneMatrices(f);
  const t4 = performance.now();
  if (r >= 2) { tsOpen.push(t1 - t0); tsAll.push(t2 - t1); tsMotion.push(t4 - t3); }   // 2 warm-up runs
  frames = out;
}

// --- Python, timed inside Python ------------------------------------------------------------
const dir = mkdtempSync(join(tmpdir(), "ssk-bench-"));
const pyOut = join(dir, "py.f32");
const script = `
import json, sys, time, statistics
import numpy as np
import stretchskin
data = open(sys.argv[1], "rb").read()
reps = int(sys.argv[3])
opens, alls, motions = [], [], []
for r in range(reps + 2):
    t0 = time.perf_counter(); a = stretchskin.open(data); t1 = time.perf_counter()
    out = a.frames(0, a.frame_count); t2 = time.perf_counter()
    b = stretchskin.open(data); t3 = time.perf_counter()
    b.bone_matrices(0, b.frame_count); t4 = time.perf_counter()
    if r >= 2:
        opens.append(t1 - t0); alls.append(t2 - t1); motions.append(t4 - t3)
out.astype("<f4").tofile(sys.argv[2])
import numpy
print(json.dumps({"open": statistics.median(opens) * 1e3, "all": statistics.median(alls) * 1e3,
                  "motion": statistics.median(motions) * 1e3, "numpy": numpy.__version__}))
`;
const py = spawnSync(python, ["-c", script, file, pyOut, String(repeats)], { encoding: "utf8" });
if (py.status !== 0) throw new Error(`python failed:\n${py.stderr}`);
const p = JSON.parse(py.stdout.trim().split("\n").pop());
const pb = readFileSync(pyOut);
const pyFrames = new Float32Array(pb.buffer.slice(pb.byteOffset, pb.byteOffset + pb.byteLength));
rmSync(dir, { recursive: true, force: true });

// --- round trip -----------------------------------------------------------------------------
if (pyFrames.length !== frames.length) throw new Error(`python gave ${pyFrames.length} floats, TypeScript ${frames.length}`);
let diff = 0;
for (let i = 0; i < frames.length; i++) diff = Math.max(diff, Math.abs(frames[i] - pyFrames[i]));
let expDiff = NaN;
const manifestRow = readFileSync(join(VECTORS, "manifest.tsv"), "utf8").split("\n")
  .map((l) => l.split("\t")).find((c) => resolve(VECTORS, c[0]) === file);
if (manifestRow && manifestRow[1] === "ok") {
  const e = readFileSync(file.replace(/\.ssk$/, ".expected.f32"));
  const exp = new Float32Array(e.buffer.slice(e.byteOffset, e.byteOffset + e.byteLength));
  const list = manifestRow[4].split(",").map(Number), per = 3 * N;
  expDiff = 0;
  list.forEach((f, k) => {
    for (let i = 0; i < per; i++) expDiff = Math.max(expDiff, Math.abs(frames[f * per + i] - exp[k * per + i]));
  });
}

const row = (who, open, all, motion) =>
  `${who.padEnd(12)} ${open.toFixed(2).padStart(9)} ${all.toFixed(2).padStart(10)} ${(F / (all / 1e3)).toFixed(0).padStart(11)} ${(F / (motion / 1e3)).toFixed(0).padStart(12)}`;
console.log(`${file.split("/").pop()}: F=${F} N=${N}, median of ${repeats} runs, node ${process.versions.node}, numpy ${p.numpy}`);
console.log(`${"decoder".padEnd(12)} ${"open ms".padStart(9)} ${"frames ms".padStart(10)} ${"frames/s".padStart(11)} ${"motion f/s".padStart(12)}`);
console.log(row("typescript", median(tsOpen), median(tsAll), median(tsMotion)));
console.log(row("python", p.open, p.all, p.motion));
console.log(`ratio ts/py frames/s: ${(p.all / median(tsAll)).toFixed(2)}; round trip: max |ts - py| = ${diff.toExponential(2)}, max |ts - expected| = ${Number.isNaN(expDiff) ? "n/a" : expDiff.toExponential(2)}`);
if (!(diff <= 1e-3)) { console.error("round trip FAILED"); process.exit(1); }
