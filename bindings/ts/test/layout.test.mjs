// layout.ts holds every constant of the format: it agrees with the Python package's
// container/layout.py, no other file of src/ types a format literal, and the prediction of
// predict.ts follows the table of spec section 9.
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync, readdirSync, statSync } from "node:fs";
import { dirname, join, relative } from "node:path";
import { fileURLToPath } from "node:url";
import * as L from "../dist/src/layout.js";
import { unpredict, unzigzag } from "../dist/src/predict.js";

const HERE = dirname(fileURLToPath(import.meta.url));
const SRC = join(HERE, "..", "src");
const LAYOUT_PY = join(HERE, "..", "..", "..", "codec", "src", "stretchskin", "container", "layout.py");

/** NAME = value of layout.py's simple assignments (ints, 1 << n, 2.0 ** n, tuples, dicts, bytes). */
function pythonConstants(text) {
  const out = {};
  const value = (expr) => {
    expr = expr.replace(/#.*$/, "").trim();
    let m;
    if ((m = /^(\d+)\s*<<\s*(\d+)$/.exec(expr))) return Number(m[1]) * 2 ** Number(m[2]);
    if ((m = /^([\d.]+)\s*\*\*\s*(-?\d+)$/.exec(expr))) return Number(m[1]) ** Number(m[2]);
    if (/^-?[\d.]+(e-?\d+)?$/.test(expr)) return Number(expr);
    if ((m = /^\((.*)\)$/.exec(expr))) return m[1].split(",").filter((s) => s.trim()).map((s) => value(s));
    if ((m = /^\{(.*)\}$/.exec(expr))) {
      return Object.fromEntries(m[1].split(",").filter((s) => s.trim()).map((kv) => kv.split(":").map((s) => value(s))));
    }
    if ((m = /^struct\.Struct\("<([^"]+)"\)$/.exec(expr))) {       // size of a little-endian struct
      const size = { B: 1, H: 2, I: 4, i: 4, Q: 8, f: 4, d: 8, s: 1 };
      return [...m[1].matchAll(/(\d*)([A-Za-z])/g)].reduce((a, [, n, c]) => a + (n ? Number(n) : 1) * size[c], 0);
    }
    if ((m = /^b"(.*)"$/.exec(expr))) {
      return [...m[1].matchAll(/\\x([0-9a-f]{2})|\\r|\\n|(.)/g)].map(([t, hex, ch]) =>
        hex ? parseInt(hex, 16) : t === "\\r" ? 13 : t === "\\n" ? 10 : ch.charCodeAt(0));
    }
    return undefined;
  };
  for (const line of text.split("\n")) {
    const m = /^([A-Z_][A-Z0-9_]*(?:\s*,\s*[A-Z_][A-Z0-9_]*)*)\s*=\s*(.+)$/.exec(line);
    if (!m) continue;
    const names = m[1].split(",").map((s) => s.trim());
    if (names.length === 1) out[names[0]] = value(m[2]);
    else m[2].split(",").forEach((v, i) => { out[names[i]] = value(v); });
  }
  for (const m of text.matchAll(/^\s+(max_[a-z_]+): int = (.+)$/gm)) out[m[1]] = value(m[2]);
  return out;
}

test("layout.ts agrees with the Python package's container/layout.py", () => {
  const py = pythonConstants(readFileSync(LAYOUT_PY, "utf8"));
  const same = (pyName, ts) => {
    assert.notEqual(py[pyName], undefined, `layout.py defines ${pyName}`);
    assert.deepEqual(ts, py[pyName], pyName);
  };
  same("SIGNATURE", [...L.SIGNATURE]);
  same("VERSION_MAJOR", L.VERSION_MAJOR);
  same("VERSION_MINOR", L.VERSION_MINOR);
  assert.equal(L.HEADER_SIZE, L.SIGNATURE.length + py.HEADER);
  assert.equal(L.CHUNK_HEAD_SIZE, py.CHUNK_HEAD);
  assert.equal(L.CHUNK_CRC_SIZE, py.CHUNK_CRC);
  assert.equal(L.CHUNK_OVERHEAD, py.CHUNK_HEAD + py.CHUNK_CRC);
  same("BONE_RECORD", L.BONE_RECORD_SIZE);
  same("LOOSE_RECORD", L.LOOSE_RECORD_SIZE);
  same("SKIN_HEAD", L.SKIN_HEAD_SIZE);
  same("STRM_HEAD", L.STRM_HEAD_SIZE);
  same("STRM_ENTRY", L.STRM_ENTRY_SIZE);
  same("FBLK_HEAD", L.FBLK_HEAD_SIZE);
  same("SCALE_NONE", L.SCALE_NONE);
  same("SCALE_AXIS", L.SCALE_AXIS);
  same("PREDICTOR_NONE", L.PREDICTOR_NONE);
  same("PREDICTOR_PREVIOUS", L.PREDICTOR_PREVIOUS);
  same("PREDICTOR_LINEAR", L.PREDICTOR_LINEAR);
  assert.deepEqual(L.PREDICTORS, [L.PREDICTOR_NONE, L.PREDICTOR_PREVIOUS, L.PREDICTOR_LINEAR]);
  same("PLANE_WIDTHS", [...L.PLANE_WIDTHS]);
  same("QMAX", L.QMAX);
  same("MAX_LOG_SCALE", L.MAX_LOG_SCALE);
  same("MAX_MAGNITUDE", L.MAX_MAGNITUDE);
  same("MAX_INFLUENCES", L.MAX_INFLUENCES);
  same("INDEX_SIZES", [...L.INDEX_SIZES]);
  same("WEIGHT_MAX", { ...L.WEIGHT_MAX });
  same("MAX_U8_BONES", L.MAX_U8_BONES);
  // the residual layer (spec sections 2, 3 and 15)
  same("VERSION_MINOR_CHECKSUM", L.VERSION_MINOR_CHECKSUM);
  same("MAX_ZSTD_WINDOW", L.MAX_ZSTD_WINDOW);
  same("RSDL", [...L.RSDL].map((c) => c.charCodeAt(0)));
  same("RBLK", [...L.RBLK].map((c) => c.charCodeAt(0)));
  same("RSDL_PAYLOAD", L.RSDL_SIZE);
  same("RBLK_HEAD", L.RBLK_HEAD_SIZE);
  same("SPATIAL_NONE", L.SPATIAL_NONE);
  same("SPATIAL_PREVIOUS", L.SPATIAL_PREVIOUS);
  assert.deepEqual(L.SPATIALS, [L.SPATIAL_NONE, L.SPATIAL_PREVIOUS]);
  same("RESIDUAL_SUM_MAX", L.RESIDUAL_SUM_MAX);
  assert.equal(L.RSDL_FIELD.reserved + L.RSDL_RESERVED_SIZE, L.RSDL_SIZE);
  assert.equal(L.RBLK_FIELD.widths + L.RBLK_PLANES, L.RBLK_FIELD.packing);
  assert.equal(L.RBLK_FIELD.packing + L.RBLK_PLANES, L.RBLK_HEAD_SIZE);
  assert.equal(L.RBLK_FIELD.data, L.RBLK_HEAD_SIZE);
  // packed residual planes (spec sections 2 and 15.2, version 1.4)
  same("VERSION_MINOR_PACKED", L.VERSION_MINOR_PACKED);
  same("PACKINGS", [...L.PACKINGS]);
  same("RBLK_ESCAPES", L.RBLK_ESCAPES_SIZE);
  assert.equal(L.PACKINGS[0], L.PACKING_BYTES);
  assert.deepEqual([L.RBLK_FIELD.escapes, L.RBLK_ESCAPES_SIZE], [L.RBLK_HEAD_SIZE, L.RBLK_PLANES * L.RBLK_ESCAPE_SIZE]);
  assert.deepEqual([L.RBLK_FIELD.packedData, L.RBLK_PACKED_HEAD_SIZE], [36, 36]);
  assert.deepEqual([L.BYTE_BITS, L.BYTE_VALUES, L.U32_END], [8, 256, 2 ** 32]);
  assert.deepEqual([...L.FIXED_ORDER], ["META", "BIND", "BONE", "SKIN", "STRM"]);
  assert.deepEqual([...L.CRITICAL_TYPES], [...L.FIXED_ORDER, "RSDL", "PGRP", "FBLK", "RBLK", "PBLK", "SEND"]);
  assert.deepEqual([...L.LAZY_TYPES], ["FBLK", "RBLK", "PBLK"]);
  // particle groups (spec sections 2, 12 and 16)
  same("VERSION_MINOR_GROUPS", L.VERSION_MINOR_GROUPS);
  same("PGRP", [...L.PGRP].map((c) => c.charCodeAt(0)));
  same("PBLK", [...L.PBLK].map((c) => c.charCodeAt(0)));
  same("PGRP_HEAD", L.PGRP_FIELD.name);
  same("FIELD_SIZE", L.PGRP_SIZE_SIZE);
  same("PBLK_HEAD", L.PBLK_FIELD.residual);
  same("KIND_SURFACE", L.KIND_SURFACE);
  same("KIND_INTERIOR", L.KIND_INTERIOR);
  same("KIND_CARRIED", L.KIND_CARRIED);
  same("KIND_STATIC", L.KIND_STATIC);
  assert.deepEqual([...L.MOVING_KINDS], [L.KIND_INTERIOR, L.KIND_CARRIED]);
  same("MAX_GROUPS", L.MAX_GROUPS);
  same("MAX_GROUP_COUNT", L.MAX_GROUP_COUNT);
  same("MAX_GROUP_NAME", L.MAX_GROUP_NAME);
  assert.deepEqual([L.PGRP_FIELD.name, L.PGRP_FIELD.reserved + L.PGRP_RESERVED_SIZE], [16, L.PGRP_FIELD.count]);
  assert.deepEqual([...L.KINDS], [L.KIND_SURFACE, L.KIND_INTERIOR, L.KIND_CARRIED, L.KIND_STATIC]);
  for (const [py_, ts] of [["max_chunk_length", "maxChunkLength"], ["max_vertices", "maxVertices"],
    ["max_faces", "maxFaces"], ["max_bones", "maxBones"], ["max_frames", "maxFrames"],
    ["max_block_frames", "maxBlockFrames"], ["max_decompressed", "maxDecompressed"], ["max_depth", "maxDepth"]]) {
    same(py_, L.HARD_LIMITS[ts]);
  }
  assert.deepEqual({ ...L.PLANES }, { [L.SCALE_NONE]: 6, [L.SCALE_AXIS]: 9 });
  for (let b = 0; b < 3; b++) assert.equal(L.strmEntryOffset(b), 36 + 16 * b, "spec section 8: 36 + 16 b");
});

/** The code of every .ts file of src/ but layout.ts, comments removed (zstd.ts, which reads the
 * zstd format of RFC 8878, left out). */
function codeOutsideLayout() {
  const files = [];
  const walk = (d) => readdirSync(d).forEach((f) => {
    const p = join(d, f);
    if (statSync(p).isDirectory()) walk(p);
    else if (p.endsWith(".ts") && !p.endsWith(".d.ts") && f !== "layout.ts" && f !== "zstd.ts") files.push(p);
  });
  walk(SRC);
  return files.map((p) => [relative(SRC, p),
    readFileSync(p, "utf8").replace(/\/\*[\s\S]*?\*\//g, "").replace(/(^|[^:"'`])\/\/.*$/gm, "$1")]);
}

test("no file of src/ but layout.ts types a constant of the format", () => {
  const patterns = [
    [/\bpredictor\s*(>=?|<=?|===?|!==?)\s*\d/, "a Predictor value (layout.ts PREDICTORS)"],
    [/\b2\s*\*\*\s*-?\d+/, "a power of two (QMAX, MAX_MAGNITUDE, DT_MIN_RATIO, the limits)"],
    [/\b(36|4096|65535|65536|16777216)\b/, "a size, a count limit or W_max"],
    [/\b1e-3\b/, "ORIENTATION_TOLERANCE"],
    [/(?<![\w.])(255|256)(?![\w.])/, "W_max or MAX_U8_BONES"],
  ];
  const found = [];
  for (const [file, code] of codeOutsideLayout()) {
    code.split("\n").forEach((line, i) => {
      for (const [re, what] of patterns) if (re.test(line)) found.push(`${file}:${i + 1}: ${what}: ${line.trim()}`);
    });
  }
  assert.deepEqual(found, []);
});

test("predict.ts: the prediction table of spec section 9, in exact integers", () => {
  const run = (p, xs) => { const x = Float64Array.from(xs); const bad = unpredict(p, x, x.length); return [bad, [...x]]; };
  assert.deepEqual(run(L.PREDICTOR_NONE, [5, -2, 0, 1]), [-1, [5, -2, 0, 1]]);
  assert.deepEqual(run(L.PREDICTOR_PREVIOUS, [5, 2, 2, 3]), [-1, [5, 7, 9, 12]]);
  // the Python package's example: residuals [5, 2, 0, 1] of q = [5, 7, 9, 12] (linear)
  assert.deepEqual(run(L.PREDICTOR_LINEAR, [5, 2, 0, 1]), [-1, [5, 7, 9, 12]]);
  assert.deepEqual(run(L.PREDICTOR_LINEAR, []), [-1, []]);
  assert.deepEqual(run(L.PREDICTOR_LINEAR, [3]), [-1, [3]]);
  // "Every q MUST satisfy |q| <= 2^28": the first frame beyond it
  assert.equal(run(L.PREDICTOR_NONE, [0, L.QMAX, -L.QMAX - 1])[0], 2);
  assert.equal(run(L.PREDICTOR_PREVIOUS, [L.QMAX, 0, 1])[0], 2);
  assert.equal(run(L.PREDICTOR_LINEAR, [L.QMAX + 1])[0], 0);
  assert.equal(run(L.PREDICTOR_LINEAR, [0, L.QMAX, 0])[0], 2);           // q = 0, 2^28, 2^29
  assert.equal(run(L.PREDICTOR_LINEAR, [0, 2 ** 31, -(2 ** 31)])[0], 1);  // d beyond 2 QMAX at once
  assert.deepEqual(run(L.PREDICTOR_LINEAR, [L.QMAX, -L.QMAX, -L.QMAX])[1], [L.QMAX, 0, -L.QMAX]);
  for (const p of [-1, 3, 255]) assert.throws(() => run(p, [1]), RangeError);
  assert.deepEqual([0, 1, 2, 3, 4, 2 ** 32 - 1, 2 ** 32 - 2].map(unzigzag), [0, -1, 1, -2, 2, -(2 ** 31), 2 ** 31 - 1]);
});
