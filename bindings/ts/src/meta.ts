/**
 * META chunk: the metadata map (spec section 4).
 *
 * Takes the CRC-checked payload; gives the map as a plain object with the defaults applied
 * (`t0 = 0` with `dt`, `unit = "unit"`). The payload is decoded with @msgpack/msgpack; since a
 * JavaScript number does not say whether msgpack stored an integer or a float ("int means a
 * msgpack integer (not a boolean, not a float)"), the top-level values' msgpack type bytes are
 * read separately by {@link topLevelKinds}, which also rejects strings that are not UTF-8
 * (@msgpack/msgpack would replace the bad bytes).
 */
import { decode } from "@msgpack/msgpack";
import { CorruptError, LimitError } from "./errors.js";
import { Limits, HARD_LIMITS } from "./layout.js";

export interface Metadata {
  vertex_count: number;
  face_count: number;
  bone_count: number;
  frame_count: number;
  dt?: number;
  t0?: number;
  times?: number[];
  unit: string;
  unit_m?: number;
  gravity?: number[];
  up?: number[];
  producer?: string;
  encoder?: Record<string, unknown>;
  stretch?: Record<string, unknown>;
  source_ids?: number[];
  source_id_runs?: number[];
  bone_names?: string[];
  [key: string]: unknown;
}

type Kind = "int" | "float" | "other";

const UTF8 = new TextDecoder("utf-8", { fatal: true });

/** Kind of the msgpack object starting at `p` and the offset after it (iterative skip). */
function skip(d: Uint8Array, p: number): [Kind, number] {
  const dv = new DataView(d.buffer, d.byteOffset, d.byteLength);
  let pending = 1;
  let kind: Kind | undefined;
  while (pending > 0) {
    if (p >= d.length) throw new RangeError("msgpack object cut off");
    const b = d[p++];
    pending--;
    let k: Kind = "other";
    let len = 0, items = 0;
    if (b <= 0x7f || b >= 0xe0) k = "int";
    else if (b <= 0x8f) items = 2 * (b & 0x0f);
    else if (b <= 0x9f) items = b & 0x0f;
    else if (b <= 0xbf) len = b & 0x1f;
    else switch (b) {
      case 0xc0: case 0xc2: case 0xc3: break;
      case 0xc4: len = d[p]; p += 1; break;
      case 0xc5: len = dv.getUint16(p); p += 2; break;
      case 0xc6: len = dv.getUint32(p); p += 4; break;
      case 0xc7: len = d[p] + 1; p += 1; break;
      case 0xc8: len = dv.getUint16(p) + 1; p += 2; break;
      case 0xc9: len = dv.getUint32(p) + 1; p += 4; break;
      case 0xca: k = "float"; len = 4; break;
      case 0xcb: k = "float"; len = 8; break;
      case 0xcc: case 0xd0: k = "int"; len = 1; break;
      case 0xcd: case 0xd1: k = "int"; len = 2; break;
      case 0xce: case 0xd2: k = "int"; len = 4; break;
      case 0xcf: case 0xd3: k = "int"; len = 8; break;
      case 0xd4: len = 2; break;
      case 0xd5: len = 3; break;
      case 0xd6: len = 5; break;
      case 0xd7: len = 9; break;
      case 0xd8: len = 17; break;
      case 0xd9: len = d[p]; p += 1; break;
      case 0xda: len = dv.getUint16(p); p += 2; break;
      case 0xdb: len = dv.getUint32(p); p += 4; break;
      case 0xdc: items = dv.getUint16(p); p += 2; break;
      case 0xdd: items = dv.getUint32(p); p += 4; break;
      case 0xde: items = 2 * dv.getUint16(p); p += 2; break;
      case 0xdf: items = 2 * dv.getUint32(p); p += 4; break;
      default: throw new RangeError(`msgpack type byte 0x${b.toString(16)} is never used`);
    }
    if (kind === undefined) kind = k;
    // msgpack str is UTF-8: reject invalid UTF-8 as the Python decoder does
    if ((b >= 0xa0 && b <= 0xbf) || (b >= 0xd9 && b <= 0xdb)) {
      if (p + len > d.length) throw new RangeError("msgpack string longer than the payload");
      UTF8.decode(d.subarray(p, p + len));
    }
    p += len;
    if (items > d.length) throw new RangeError("msgpack container longer than the payload");
    pending += items;
  }
  return [kind!, p];
}

/** For each top-level key, the msgpack kind of its value, and of each element when it is an array. */
function topLevelKinds(d: Uint8Array): Map<string, { kind: Kind; elements?: Kind[] }> {
  const out = new Map<string, { kind: Kind; elements?: Kind[] }>();
  const dv = new DataView(d.buffer, d.byteOffset, d.byteLength);
  const b = d[0];
  let p = 1, n: number;
  if (b >= 0x80 && b <= 0x8f) n = b & 0x0f;
  else if (b === 0xde) { n = dv.getUint16(1); p = 3; }
  else if (b === 0xdf) { n = dv.getUint32(1); p = 5; }
  else return out;
  for (let i = 0; i < n; i++) {
    const keyStart = p;
    const [, afterKey] = skip(d, p);
    const key = decode(d.subarray(keyStart, afterKey));
    const valueStart = afterKey;
    const [kind, end] = skip(d, valueStart);
    let elements: Kind[] | undefined;
    const a = d[valueStart];
    if ((a >= 0x90 && a <= 0x9f) || a === 0xdc || a === 0xdd) {
      let q = valueStart + 1, count: number;
      if (a <= 0x9f) count = a & 0x0f;
      else if (a === 0xdc) { count = dv.getUint16(q); q += 2; }
      else { count = dv.getUint32(q); q += 4; }
      elements = new Array(count);
      for (let e = 0; e < count; e++) {
        const [ek, next] = skip(d, q);
        elements[e] = ek;
        q = next;
      }
    }
    if (typeof key === "string") out.set(key, { kind, elements });
    p = end;
  }
  return out;
}

/** Nesting depth of a decoded object, iteratively (no recursion on hostile input). */
function depth(obj: unknown, limit: number): number {
  const stack: [unknown, number][] = [[obj, 1]];
  let deepest = 1;
  while (stack.length) {
    const [item, d] = stack.pop()!;
    if (d > deepest) deepest = d;
    if (deepest > limit) return deepest;
    if (Array.isArray(item)) for (const v of item) stack.push([v, d + 1]);
    else if (item instanceof Map) for (const [k, v] of item) stack.push([k, d + 1], [v, d + 1]);
    else if (item && typeof item === "object" && !(item instanceof Uint8Array)) {
      for (const v of Object.values(item)) stack.push([v, d + 1]);
    }
  }
  return deepest;
}

const isFiniteNumber = (v: unknown): v is number => typeof v === "number" && Number.isFinite(v);
const isMap = (v: unknown): v is Record<string, unknown> =>
  !!v && typeof v === "object" && !Array.isArray(v) && !(v instanceof Uint8Array);

/** Decode and validate the metadata map (spec section 4). */
export function parseMeta(payload: Uint8Array, offset: number, limits: Limits): Metadata {
  const n = payload.length;
  const where = { offset };
  let meta: unknown;
  let kinds: Map<string, { kind: Kind; elements?: Kind[] }>;
  try {
    // "a string, binary or array longer than the payload ... is CORRUPT".
    meta = decode(payload, {
      maxStrLength: n, maxBinLength: n, maxArrayLength: n, maxMapLength: n, maxExtLength: n,
      mapKeyConverter: (key: unknown) => {
        if (typeof key !== "string") throw new TypeError(`expected string keys, found key ${String(key)}`);
        return key;
      },
    });
    kinds = topLevelKinds(payload);
  } catch (e) {
    throw new CorruptError(`META: expected one msgpack map, the payload does not decode (${(e as Error).message})`,
      where);
  }
  if (!isMap(meta)) {
    throw new CorruptError(`META: expected a msgpack map, found ${Array.isArray(meta) ? "an array" : typeof meta}`,
      where);
  }
  if (depth(meta, HARD_LIMITS.maxDepth) > HARD_LIMITS.maxDepth) {
    throw new CorruptError(`META: nesting deeper than ${HARD_LIMITS.maxDepth}`, where);
  }
  const m = meta as Record<string, unknown>;
  const bad = (key: string, want: string): never => {
    throw new CorruptError(`META: key '${key}' expected ${want}, found ${JSON.stringify(m[key]) ?? String(m[key])}`,
      where);
  };
  const isInt = (key: string) => kinds.get(key)?.kind === "int" && Number.isInteger(m[key]);
  const counts: [string, number, number, number][] = [
    ["vertex_count", 1, 2 ** 24, limits.maxVertices],
    ["face_count", 1, 2 ** 25, limits.maxFaces],
    ["bone_count", 1, 4096, limits.maxBones],
    ["frame_count", 1, 2 ** 28, limits.maxFrames],
  ];
  for (const [key, lo, hi, lim] of counts) {
    if (!(key in m)) throw new CorruptError(`META: required key '${key}' is missing`, where);
    const v = m[key] as number;
    if (!isInt(key) || v < lo) bad(key, `an integer >= ${lo}`);
    const limit = Math.min(hi, lim);
    if (v > limit) throw new LimitError(`META: ${key} = ${v} exceeds the limit ${limit}`, where);
  }
  const frames = m.frame_count as number;
  const hasDt = "dt" in m, hasTimes = "times" in m;
  // "Having both dt and times, or neither, is CORRUPT."
  if (hasDt === hasTimes) throw new CorruptError("META: expected exactly one of 'dt' and 'times'", where);
  if (hasDt) {
    if (!isFiniteNumber(m.dt) || m.dt <= 0) bad("dt", "a finite number > 0");
    if (!("t0" in m)) m.t0 = 0;
    if (!isFiniteNumber(m.t0)) bad("t0", "a finite number");
    // "t0 + dt (F - 1) (in float64) MUST be finite and dt >= 2^-40 max(|t0|, |t0 + dt (F - 1)|)"
    const t0 = m.t0 as number, dt = m.dt as number;
    const end = t0 + dt * (frames - 1);
    if (!Number.isFinite(end) || dt < 2 ** -40 * Math.max(Math.abs(t0), Math.abs(end))) {
      throw new CorruptError(`META: dt = ${dt} is too small against t0 = ${t0} for ${frames} distinct frame times ` +
        "(spec: dt >= 2^-40 max(|t0|, |t0 + dt (F-1)|))", where);
    }
  } else {
    if ("t0" in m) throw new CorruptError("META: 't0' is only allowed with 'dt'", where);
    const t = m.times;
    if (!Array.isArray(t) || t.length !== frames || !t.every(isFiniteNumber)) {
      bad("times", `an array of ${frames} finite numbers`);
    }
    const ts = t as number[];
    for (let i = 1; i < ts.length; i++) if (!(ts[i] > ts[i - 1])) bad("times", "strictly increasing times");
  }
  if (!("unit" in m)) m.unit = "unit";
  for (const [key, test, want] of [
    ["unit", (v: unknown) => typeof v === "string", "a string"],
    ["producer", (v: unknown) => typeof v === "string", "a string"],
    ["encoder", isMap, "a map"],
    ["stretch", isMap, "a map"],
  ] as [string, (v: unknown) => boolean, string][]) {
    if (key in m && !test(m[key])) bad(key, want);
  }
  if ("unit_m" in m && (!isFiniteNumber(m.unit_m) || m.unit_m <= 0)) bad("unit_m", "a finite number > 0");
  for (const key of ["gravity", "up"]) {
    if (key in m) {
      const v = m[key];
      if (!Array.isArray(v) || v.length !== 3 || !v.every(isFiniteNumber)) bad(key, "an array of 3 finite numbers");
    }
  }
  if ("source_ids" in m) {
    const v = m.source_ids;
    const el = kinds.get("source_ids")?.elements;
    if (!Array.isArray(v) || v.length !== m.vertex_count || !el || !el.every((k) => k === "int")) {
      bad("source_ids", `an array of ${m.vertex_count} integers`);
    }
  }
  if ("source_id_runs" in m) {
    // "array of 2R ints", "MAY, not with source_ids", "every count >= 1, the counts sum to N"
    if ("source_ids" in m) throw new CorruptError("META: 'source_ids' and 'source_id_runs' exclude each other", where);
    const v = m.source_id_runs;
    const el = kinds.get("source_id_runs")?.elements;
    let ok = Array.isArray(v) && v.length % 2 === 0 && !!el && el.every((k) => k === "int");
    if (ok) {
      let sum = 0;
      for (let i = 1; i < (v as number[]).length; i += 2) {
        const c = (v as number[])[i];
        if (c < 1) ok = false;
        sum += c;
      }
      if (sum !== m.vertex_count) ok = false;
    }
    if (!ok) bad("source_id_runs", `[start, count, ...] pairs with counts >= 1 summing to ${m.vertex_count}`);
  }
  if ("bone_names" in m) {
    const v = m.bone_names;
    if (!Array.isArray(v) || v.length !== m.bone_count || !v.every((x) => typeof x === "string")) {
      bad("bone_names", `an array of ${m.bone_count} strings`);
    }
  }
  return m as Metadata;
}

/** Per-vertex source indices from `source_ids` or `source_id_runs`, or undefined. */
export function sourceIds(meta: Metadata): Float64Array | undefined {
  if (meta.source_ids) return Float64Array.from(meta.source_ids);
  const runs = meta.source_id_runs;
  if (!runs) return undefined;
  const out = new Float64Array(meta.vertex_count);
  let at = 0;
  for (let r = 0; r < runs.length; r += 2) for (let i = 0; i < runs[r + 1]; i++) out[at++] = runs[r] + i;
  return out;
}
