// Shared helpers: the conformance manifest (tests/vectors/manifest.tsv) and the tolerance of
// spec section 10.
import { existsSync, readFileSync, readdirSync } from "node:fs";
import { createHash } from "node:crypto";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

export const VECTORS = join(dirname(fileURLToPath(import.meta.url)), "..", "..", "..", "tests", "vectors");

/** Rows of a manifest.tsv (tests/vectors/, or `dir`: an archived version's):
 * {path, expect, code, error, frames: number[] | null, tau: number[] | null, sha256, description, dir}.
 * `tau` is the manifest's column of that name (tau_f of each listed frame, spec section 10), read
 * by name from the header; null where the manifest has none (the archived 1.0 and 1.1 ones). */
export function manifest(dir = VECTORS) {
  const lines = readFileSync(join(dir, "manifest.tsv"), "utf8").split("\n").filter((l) => l.trim());
  const head = lines[0].split("\t");
  for (const col of ["path", "expect", "code", "error", "frames", "sha256", "description"]) {
    if (!head.includes(col)) throw new Error(`${dir}/manifest.tsv: no column ${col}`);
  }
  return lines.slice(1).map((l) => {
    const cells = l.split("\t");
    const r = Object.fromEntries(head.map((h, i) => [h, cells[i]]));
    const list = (v) => (v === undefined || v === "-" ? null : v.split(",").map(Number));
    return { ...r, dir, code: Number(r.code), frames: list(r.frames), tau: list(r.tau) };
  });
}

/** The manifests of the archived format versions (tests/vectors/archive/MAJOR.MINOR/). */
export function archivedManifests() {
  const root = join(VECTORS, "archive");
  return readdirSync(root).sort().map((v) => ({ version: v, rows: manifest(join(root, v)) }));
}

export function readVector(row) {
  const bytes = new Uint8Array(readFileSync(join(row.dir ?? VECTORS, row.path)));
  const sha = createHash("sha256").update(bytes).digest("hex");
  if (sha !== row.sha256) throw new Error(`${row.path}: sha256 ${sha}, the manifest says ${row.sha256}`);
  return bytes;
}

export function readExpected(row) {
  const p = join(row.dir ?? VECTORS, row.path.replace(/\.ssk$/, ".expected.f32"));
  const b = readFileSync(p);
  return new Float32Array(b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength));
}

/** The sidecars of a valid vector with particle groups (NAME.groups.json, NAME.groups.f32): its
 * groups in decoder list order, the surface first, and for each listed frame, in order, for each
 * group after the surface, [G][3] positions; null for a vector without groups. */
export function readGroups(row) {
  const base = join(row.dir ?? VECTORS, row.path.replace(/\.ssk$/, ".groups"));
  if (!existsSync(`${base}.json`)) return null;
  const { groups } = JSON.parse(readFileSync(`${base}.json`, "utf8"));
  const b = readFileSync(`${base}.f32`);
  return { groups, frames: new Float32Array(b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength)) };
}

/** D: diagonal of the bounding box of the rest positions. */
export function bboxDiagonal(v) {
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < v.length; i += 3) {
    for (let c = 0; c < 3; c++) {
      lo[c] = Math.min(lo[c], v[i + c]);
      hi[c] = Math.max(hi[c], v[i + c]);
    }
  }
  return Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
}

/** Largest |got - want| and tau_f = 1e-5 D + 1e-6 (X_f + T_f) for one frame (spec section 10);
 * T_f, the largest |t_j - A_j p_j| of the frame, from {@link largestTranslation} (0 if not given).
 * The formula is for manifests without a `tau` column (the archived versions'). */
export function frameError(got, want, D, T = 0) {
  let err = 0, xf = 0;
  for (let i = 0; i < want.length; i++) {
    err = Math.max(err, Math.abs(got[i] - want[i]));
    xf = Math.max(xf, Math.abs(want[i]));
  }
  return { err, tau: 1e-5 * D + 1e-6 * (xf + T) };
}

/** T_f: the largest absolute entry of the columns t_j - A_j p_j of bone matrices [B * 12]. */
export function largestTranslation(m) {
  let t = 0;
  for (let o = 0; o < m.length; o += 4) t = Math.max(t, Math.abs(m[o + 3]));
  return t;
}

const f32 = new Float32Array(1), i32 = new Int32Array(f32.buffer);
/** A float32 as an integer that counts representable values in order (-0 and +0 both 0). */
function ordinal(x) {
  f32[0] = x;
  const i = i32[0];
  return i < 0 ? -(i & 0x7fffffff) : i;
}

/** Largest distance between got[i] and want[i] in float32 ulps (representable values apart),
 * with the index where it is reached. */
export function ulpDistance(got, want) {
  let worst = 0, at = -1;
  for (let i = 0; i < want.length; i++) {
    const d = Math.abs(ordinal(got[i]) - ordinal(want[i]));
    if (!(d <= worst)) { worst = d; at = i; }
  }
  return { ulps: worst, at };
}
