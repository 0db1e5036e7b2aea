/**
 * META chunk: the metadata map (spec section 4).
 *
 * Takes the CRC-checked payload; gives the map as a plain object with the defaults applied
 * (`t0 = 0` with `dt`, `unit = "unit"`). The payload is read by msgpack.ts, which also gives the
 * msgpack type of every top-level value. Validation is table-driven: {@link KEYS} has one row
 * per key of the spec's key table, in its order (type, required, range, limit); one checker,
 * {@link checkKey}, applies a row; the rule of the paragraph after the table (distinct frame
 * times with `dt`) follows. "Keys not in this table MUST be ignored."
 */
import { CorruptError, LimitError } from "./errors.js";
import { DT_MIN_RATIO, HARD_LIMITS, Limits } from "./layout.js";
import { MSG_TYPE_NAMES, MsgType, MsgpackError, TopValue, decodeMap } from "./msgpack.js";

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

/** The value types of the key table: "int" a msgpack integer; "float" a msgpack float or integer
 * whose value is finite. */
type Type = "int" | "float" | "str" | "map";

/** One row of the key table of spec section 4. */
interface Key {
  key: string;
  /** The value's type, or each element's when `length` is set ("array of F floats"). */
  type: Type;
  /** An array of this many elements (undefined: any number). */
  length?: (m: Metadata) => number | undefined;
  /** "MUST". */
  required?: boolean;
  /** "one of dt, times": exactly one of the two is present. */
  oneOf?: string;
  /** "MAY, only with dt". */
  onlyWith?: string;
  /** "MAY, not with source_ids". */
  notWith?: string;
  /** The value when the key is absent (applied only where the key is allowed). */
  default?: unknown;
  /** What the message says was expected. */
  expected: (m: Metadata) => string;
  /** "outside its range": false when the (well-typed) value is. */
  range?: (v: any, entry: TopValue, m: Metadata) => boolean;
  /** The limit of a count (spec section 12): above it is LIMIT. */
  limit?: keyof Limits;
}

const count = (key: string, limit: keyof Limits): Key => ({
  key, type: "int", required: true, limit, expected: () => "an integer >= 1", range: (v: number) => v >= 1,
});
const vec3 = (key: string): Key => ({
  key, type: "float", length: () => 3, expected: () => "an array of 3 finite numbers",
});

/** The key table of spec section 4, in its order. */
export const KEYS: readonly Key[] = [
  count("vertex_count", "maxVertices"),
  count("face_count", "maxFaces"),
  count("bone_count", "maxBones"),
  count("frame_count", "maxFrames"),
  { key: "dt", type: "float", oneOf: "times", expected: () => "a finite number > 0", range: (v: number) => v > 0 },
  { key: "t0", type: "float", onlyWith: "dt", default: 0, expected: () => "a finite number" },
  {
    key: "times", type: "float", length: (m) => m.frame_count, oneOf: "dt",
    expected: (m) => `an array of ${m.frame_count} finite numbers, strictly increasing`, range: increasing,
  },
  { key: "unit", type: "str", default: "unit", expected: () => "a string" },
  { key: "unit_m", type: "float", expected: () => "a finite number > 0", range: (v: number) => v > 0 },
  vec3("gravity"),
  vec3("up"),
  { key: "producer", type: "str", expected: () => "a string" },
  { key: "encoder", type: "map", expected: () => "a map" },
  { key: "stretch", type: "map", expected: () => "a map" },
  {
    key: "source_ids", type: "int", length: (m) => m.vertex_count,
    expected: (m) => `an array of ${m.vertex_count} integers`,
  },
  {
    key: "source_id_runs", type: "int", length: () => undefined, notWith: "source_ids",
    expected: (m) => `[start, count, ...] pairs with counts >= 1 summing to ${m.vertex_count}`, range: runs,
  },
  {
    key: "bone_names", type: "str", length: (m) => m.bone_count, expected: (m) => `an array of ${m.bone_count} strings`,
  },
];

/** "times values are compared as the numbers they are (an integer with a float exactly), not
 * after conversion to float64": strictly increasing. */
function increasing(v: number[], entry: TopValue): boolean {
  const exact = (i: number) => entry.big?.get(i) ?? v[i];
  for (let i = 1; i < v.length; i++) if (compare(exact(i), exact(i - 1)) <= 0) return false;
  return true;
}

/** -1, 0, 1 as a < b, a == b, a > b, exactly (a bigint is an integer beyond 2^53, a number is finite). */
export function compare(a: number | bigint, b: number | bigint): number {
  if (typeof a === "number" && typeof b === "number") return a < b ? -1 : a > b ? 1 : 0;
  if (typeof a === "bigint" && typeof b === "bigint") return a < b ? -1 : a > b ? 1 : 0;
  if (typeof a === "number") return -compare(b, a);
  // a bigint against a finite number b: against floor(b), then its fraction decides a tie
  const fl = Math.floor(b as number), bi = BigInt(fl);
  if (a !== bi) return a < bi ? -1 : 1;
  return fl < (b as number) ? -1 : 0;
}

/** "every count >= 1, the counts sum to N" (and an even number of ints). */
function runs(v: number[], _entry: TopValue, m: Metadata): boolean {
  if (v.length % 2 !== 0) return false;
  let sum = 0;
  for (let i = 1; i < v.length; i += 2) {
    if (v[i] < 1) return false;
    sum += v[i];           // counts beyond 2^53 make the sum exceed any N, rounded or not
  }
  return sum === m.vertex_count;
}

/** Whether `t` (a msgpack type) and the value meet a type of the table. */
function typeOk(want: Type, t: number, v: unknown): boolean {
  switch (want) {
    case "int": return t === MsgType.int;
    case "float": return (t === MsgType.int || t === MsgType.float) && Number.isFinite(v);
    case "str": return t === MsgType.str;
    case "map": return t === MsgType.map;
  }
}

/** A short text of a value for a message (arrays and strings cut). */
function show(v: unknown, entry?: TopValue): string {
  if (entry) return `${MSG_TYPE_NAMES[entry.type]} ${show(v)}`;
  if (Array.isArray(v)) {
    const head = v.slice(0, 6).map((x) => show(x)).join(", ");
    return `[${head}${v.length > 6 ? `, ... (${v.length} elements)` : ""}]`;
  }
  if (typeof v === "string") return JSON.stringify(v.length > 40 ? v.slice(0, 40) + "..." : v);
  if (v instanceof Uint8Array) return `<${v.length} bytes>`;
  if (v && typeof v === "object" && !(v instanceof Date)) return "{...}";
  return String(v);
}

/** Apply one row of the table to the map `m` (defaults are set on it). */
function checkKey(row: Key, m: Metadata, entries: Map<string, TopValue>, limits: Limits, offset: number): void {
  const has = (k: string) => entries.has(k);
  const entry = entries.get(row.key);
  if (row.oneOf && has(row.key) === has(row.oneOf)) {
    throw new CorruptError(`META: expected exactly one of '${row.key}' and '${row.oneOf}'`, { offset });
  }
  if (row.onlyWith && entry && !has(row.onlyWith)) {
    throw new CorruptError(`META: '${row.key}' is only allowed with '${row.onlyWith}'`, { offset: offset + entry.at });
  }
  if (row.notWith && entry && has(row.notWith)) {
    throw new CorruptError(`META: '${row.notWith}' and '${row.key}' exclude each other`, { offset: offset + entry.at });
  }
  if (!entry) {
    if (row.required) throw new CorruptError(`META: required key '${row.key}' is missing`, { offset });
    if (row.default !== undefined && (!row.onlyWith || has(row.onlyWith))) m[row.key] = row.default;
    return;
  }
  const v = entry.value;
  const bad = () => new CorruptError(`META: key '${row.key}' expected ${row.expected(m)}, found ${show(v, entry)}`,
    { offset: offset + entry.at });
  if (row.length) {
    const n = row.length(m);
    if (entry.type !== MsgType.array || (n !== undefined && (v as unknown[]).length !== n)) throw bad();
    const el = entry.elements!, arr = v as unknown[];
    for (let i = 0; i < arr.length; i++) if (!typeOk(row.type, el[i], arr[i])) throw bad();
  } else if (!typeOk(row.type, entry.type, v)) {
    throw bad();
  }
  if (row.range && !row.range(v, entry, m)) throw bad();
  if (row.limit && (v as number) > limits[row.limit]) {
    throw new LimitError(`META: ${row.key} = ${entry.exact ?? v} exceeds the limit ${limits[row.limit]}`,
      { offset: offset + entry.at });
  }
}

/** "With dt, t0 + dt (F - 1) (in float64) MUST be finite and dt >= 2^-40 max(|t0|, |t0 + dt (F - 1)|),
 * so that the frame times are distinct in float64 (CORRUPT)." */
function checkFrameTimes(m: Metadata, offset: number): void {
  if (m.dt === undefined) return;
  const t0 = m.t0 as number, dt = m.dt, frames = m.frame_count;
  const end = t0 + dt * (frames - 1);
  if (!Number.isFinite(end) || dt < DT_MIN_RATIO * Math.max(Math.abs(t0), Math.abs(end))) {
    throw new CorruptError(`META: dt = ${dt} is too small against t0 = ${t0} for ${frames} distinct frame times ` +
      "(spec: dt >= 2^-40 max(|t0|, |t0 + dt (F-1)|))", { offset });
  }
}

/** Decode and validate the metadata map (spec section 4). */
export function parseMeta(payload: Uint8Array, offset: number, limits: Limits): Metadata {
  let decoded;
  try {
    decoded = decodeMap(payload, HARD_LIMITS.maxDepth, limits.maxDepth);
  } catch (e) {
    if (!(e instanceof MsgpackError)) throw e;
    const where = { offset: offset + e.at };
    if (e.limit) throw new LimitError(`META: ${e.message}`, where);
    throw new CorruptError(`META: ${e.message}`, where);
  }
  const m = decoded.map as Metadata;
  for (const row of KEYS) checkKey(row, m, decoded.entries, limits, offset);
  checkFrameTimes(m, offset);
  return m;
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
