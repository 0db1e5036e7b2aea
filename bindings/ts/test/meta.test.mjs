// META (spec section 4) on hand-made msgpack payloads: the rules the conformance vectors do not
// reach, where a differential run against the Python and C decoders found the TypeScript one
// apart (nested integer and nil keys, exact comparison of `times`, timestamp extensions, an
// unknown `__proto__` key), and the table's order against the spec's.
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { KEYS, parseMeta } from "../dist/src/meta.js";
import { HARD_LIMITS, resolveLimits } from "../dist/src/layout.js";
import { CorruptError, LimitError } from "../dist/src/index.js";

// --- a msgpack writer that says which type each value is -------------------------------------
const cat = (...parts) => {
  const out = new Uint8Array(parts.reduce((a, p) => a + p.length, 0));
  let at = 0;
  for (const p of parts) { out.set(p, at); at += p.length; }
  return out;
};
const be = (bytes, v) => {
  const b = new Uint8Array(bytes), dv = new DataView(b.buffer);
  if (bytes === 1) dv.setUint8(0, v); else if (bytes === 2) dv.setUint16(0, v); else dv.setUint32(0, v);
  return b;
};
const str = (s) => {
  const u = new TextEncoder().encode(s);
  return u.length < 32 ? cat([0xa0 | u.length], u) : cat([0xd9, u.length], u);
};
const int = (v) => {
  if (typeof v === "bigint") {
    const b = new Uint8Array(9), dv = new DataView(b.buffer);
    if (v < 0n) { b[0] = 0xd3; dv.setBigInt64(1, v); } else { b[0] = 0xcf; dv.setBigUint64(1, v); }
    return b;
  }
  if (v >= 0 && v < 128) return new Uint8Array([v]);
  if (v >= 0 && v < 2 ** 32) return cat([0xce], be(4, v));
  const b = new Uint8Array(5); b[0] = 0xd2; new DataView(b.buffer).setInt32(1, v); return b;
};
const f64 = (v) => { const b = new Uint8Array(9); b[0] = 0xcb; new DataView(b.buffer).setFloat64(1, v); return b; };
const f32 = (v) => { const b = new Uint8Array(5); b[0] = 0xca; new DataView(b.buffer).setFloat32(1, v); return b; };
const nil = () => new Uint8Array([0xc0]);
const bool = (v) => new Uint8Array([v ? 0xc3 : 0xc2]);
const bin = (bytes) => cat([0xc4, bytes.length], bytes);
const ext = (type, data) => ({ 1: [0xd4], 2: [0xd5], 4: [0xd6], 8: [0xd7], 16: [0xd8] }[data.length]
  ? cat({ 1: [0xd4], 2: [0xd5], 4: [0xd6], 8: [0xd7], 16: [0xd8] }[data.length], [type & 0xff], data)
  : cat([0xc7, data.length, type & 0xff], data));
const arr = (...items) => cat(items.length < 16 ? [0x90 | items.length] : [0xdc, ...be(2, items.length)], ...items);
/** A map from [key bytes, value bytes] pairs (keys of any type). */
const map = (...pairs) => cat(pairs.length < 16 ? [0x80 | pairs.length] : [0xde, ...be(2, pairs.length)], ...pairs.flat());
const BASE = [[str("vertex_count"), int(3)], [str("face_count"), int(1)], [str("bone_count"), int(1)],
  [str("frame_count"), int(2)]];
/** A valid META with dt, plus `pairs`. */
const meta = (...pairs) => map(...BASE, [str("dt"), f64(0.5)], ...pairs);
/** A valid META with times, plus `pairs`. */
const timed = (times, ...pairs) => map(...BASE, [str("times"), arr(...times)], ...pairs);

const parse = (payload, limits) => parseMeta(payload, 100, resolveLimits(limits));
const rejects = (payload, cls, pattern, limits) => assert.throws(() => parse(payload, limits), (e) => {
  assert.ok(e instanceof cls, `${cls.name} expected, got ${e?.constructor?.name}: ${e?.message}`);
  if (pattern) assert.match(e.message, pattern);
  assert.ok(e.offset >= 100, "the offset is in the file");
  return true;
});

test("a minimal META decodes, with the defaults t0 = 0 and unit = 'unit'", () => {
  const m = parse(meta());
  assert.deepEqual({ ...m }, { vertex_count: 3, face_count: 1, bone_count: 1, frame_count: 2, dt: 0.5, t0: 0, unit: "unit" });
  const t = parse(timed([f64(0), f64(0.25)]));
  assert.deepEqual(t.times, [0, 0.25]);
  assert.equal(t.t0, undefined);
});

test("nested maps may have integer and nil keys", () => {
  const m = parse(meta([str("encoder"), map([int(1), str("one")], [nil(), str("none")], [int(-5), int(2)],
    [int(2n ** 63n), bool(true)], [str("s"), map([int(0), nil()])])]));
  assert.deepEqual({ ...m.encoder }, { 1: "one", null: "none", "-5": 2, "9223372036854775808": true, s: { 0: null } });
});

test("float, bool, bin, ext, array and map keys are CORRUPT at any depth; the top level has string keys only", () => {
  for (const [name, key] of [["float", f64(1.5)], ["float", f32(1.5)], ["bool", bool(true)], ["bin", bin([1])],
    ["ext", ext(5, new Uint8Array([1, 2]))], ["an array or a map", arr(int(1))], ["an array or a map", map()]]) {
    rejects(meta([str("encoder"), map([key, int(1)])]), CorruptError, new RegExp(`a map key is (a )?${name}`));
    rejects(meta([str("x"), arr(map([key, int(1)]))]), CorruptError, /a map key is/);
  }
  rejects(map(...BASE, [str("dt"), f64(0.5)], [int(1), int(1)]), CorruptError, /expected string keys, found an int key/);
  rejects(map(...BASE, [str("dt"), f64(0.5)], [nil(), int(1)]), CorruptError, /expected string keys, found a nil key/);
});

test("times are compared as the numbers they are, an integer against a float exactly", () => {
  const two53 = 2 ** 53;
  // float 2^53 < integer 2^53 + 1, which float64 would round to 2^53
  assert.deepEqual(parse(timed([f64(two53), int(2n ** 53n + 1n)])).times, [two53, two53]);
  assert.ok(parse(timed([int(2n ** 53n + 1n), f64(two53 + 2)])));
  assert.ok(parse(timed([int(-(2n ** 62n)), int(2n ** 62n)])));
  // two integers that float64 would make equal: 2^53 < 2^53 + 1
  assert.deepEqual(parse(timed([int(2n ** 53n), int(2n ** 53n + 1n)])).times, [two53, two53]);
  assert.ok(parse(timed([f64(0.5), int(1)])));
  rejects(timed([int(2n ** 53n), f64(two53)]), CorruptError, /'times' expected an array of 2 finite numbers, strictly increasing/);
  rejects(timed([f64(two53 + 2), int(2n ** 53n + 1n)]), CorruptError, /strictly increasing/);
  rejects(timed([int(2n ** 60n + 1n), int(2n ** 60n)]), CorruptError, /strictly increasing/);
  rejects(timed([int(1), f64(1)]), CorruptError, /strictly increasing/);
  rejects(timed([f64(0), f64(Infinity)]), CorruptError, /finite/);
  rejects(timed([f64(0)]), CorruptError, /an array of 2/);
});

test("a timestamp extension (type -1) must be well formed: 4, 8 or 12 bytes, nanoseconds < 1e9", () => {
  const ts8 = (ns, sec) => { const b = new Uint8Array(8), dv = new DataView(b.buffer); dv.setBigUint64(0, (BigInt(ns) << 34n) | BigInt(sec)); return b; };
  const ts12 = (ns, sec) => { const b = new Uint8Array(12), dv = new DataView(b.buffer); dv.setUint32(0, ns); dv.setBigInt64(4, BigInt(sec)); return b; };
  const m = parse(meta([str("when"), ext(-1, ts8(999_999_999, 1_700_000_000))], [str("t4"), ext(-1, new Uint8Array(4))],
    [str("t12"), ext(-1, ts12(5e8, -1))]));
  assert.equal(m.when.getTime(), 1_700_000_000_999);
  assert.equal(m.t4.getTime(), 0);
  assert.equal(m.t12.getTime(), -500);
  rejects(meta([str("when"), ext(-1, ts8(1e9, 0))]), CorruptError, /timestamp with 1000000000 nanoseconds/);
  rejects(meta([str("when"), ext(-1, ts12(1e9, 0))]), CorruptError, /timestamp with 1000000000 nanoseconds/);
  rejects(meta([str("when"), ext(-1, new Uint8Array(5))]), CorruptError, /timestamp extension of 5 bytes/);
  rejects(meta([str("e"), map([str("deep"), arr(ext(-1, ts8(2 ** 30 - 1, 0)))])]), CorruptError, /nanoseconds/);
  // other extension types are any bytes
  assert.deepEqual(parse(meta([str("x"), ext(7, new Uint8Array([1, 2, 3]))])).x, { type: 7, data: new Uint8Array([1, 2, 3]) });
});

test("unknown keys are ignored, __proto__ included (an own property, the prototype untouched)", () => {
  const m = parse(meta([str("__proto__"), map([str("polluted"), bool(true)])], [str("constructor"), int(1)],
    [str("zzz"), arr(bin([1]), nil())]));
  assert.equal(Object.getPrototypeOf(m), Object.prototype);
  assert.equal(m.polluted, undefined);
  assert.equal({}.polluted, undefined);
  assert.deepEqual(Object.getOwnPropertyDescriptor(m, "__proto__").value, { polluted: true });
  assert.equal(parse(meta([str("__proto__"), int(5)])).vertex_count, 3);
  const nested = parse(meta([str("stretch"), map([str("__proto__"), int(1)])])).stretch;
  assert.equal(Object.getOwnPropertyDescriptor(nested, "__proto__").value, 1);
});

test("known keys: types, ranges, pairs and the last of a repeated key", () => {
  rejects(map(...BASE.slice(1), [str("dt"), f64(0.5)]), CorruptError, /required key 'vertex_count' is missing/);
  rejects(map([str("vertex_count"), f64(3)], ...BASE.slice(1), [str("dt"), f64(0.5)]), CorruptError, /'vertex_count' expected an integer >= 1, found float 3/);
  rejects(map([str("vertex_count"), bool(true)], ...BASE.slice(1), [str("dt"), f64(0.5)]), CorruptError, /found bool true/);
  rejects(map([str("vertex_count"), int(0)], ...BASE.slice(1), [str("dt"), f64(0.5)]), CorruptError);
  rejects(map([str("vertex_count"), int(2n ** 64n - 1n)], ...BASE.slice(1), [str("dt"), f64(0.5)]), LimitError,
    /vertex_count = 18446744073709551615 exceeds the limit 16777216/);
  rejects(meta(), LimitError, /bone_count = 1 exceeds the limit 0/, { maxBones: 0 });
  rejects(map(...BASE), CorruptError, /exactly one of 'dt' and 'times'/);
  rejects(timed([f64(0), f64(1)], [str("dt"), f64(1)]), CorruptError, /exactly one of 'dt' and 'times'/);
  rejects(timed([f64(0), f64(1)], [str("t0"), f64(1)]), CorruptError, /'t0' is only allowed with 'dt'/);
  rejects(meta([str("t0"), f64(2 ** 60)]), CorruptError, /dt = 0.5 is too small against t0/);
  rejects(meta([str("unit_m"), int(0)]), CorruptError, /unit_m/);
  rejects(meta([str("up"), arr(f64(0), f64(1))]), CorruptError, /'up' expected an array of 3 finite numbers/);
  rejects(meta([str("gravity"), arr(f64(0), f64(NaN), f64(0))]), CorruptError, /gravity/);
  rejects(meta([str("unit"), int(1)]), CorruptError, /'unit' expected a string/);
  rejects(meta([str("encoder"), arr()]), CorruptError, /'encoder' expected a map/);
  rejects(meta([str("source_ids"), arr(int(0), int(1), f64(2))]), CorruptError, /source_ids/);
  assert.deepEqual(parse(meta([str("source_ids"), arr(int(7), int(8), int(9))])).source_ids, [7, 8, 9]);
  assert.deepEqual(parse(meta([str("source_id_runs"), arr(int(10), int(2), int(0), int(1))])).source_id_runs, [10, 2, 0, 1]);
  rejects(meta([str("source_id_runs"), arr(int(10), int(3), int(0), int(0))]), CorruptError, /counts >= 1 summing to 3/);
  rejects(meta([str("source_id_runs"), arr(int(0), int(2n ** 60n))]), CorruptError, /summing to 3/);
  rejects(meta([str("source_ids"), arr(int(7), int(8), int(9))], [str("source_id_runs"), arr(int(0), int(3))]),
    CorruptError, /'source_ids' and 'source_id_runs' exclude each other/);
  rejects(meta([str("bone_names"), arr(str("a"), str("b"))]), CorruptError, /an array of 1 strings/);
  // "If a key of the top-level map repeats, the last value counts."
  assert.equal(parse(meta([str("vertex_count"), int(5)])).vertex_count, 5);
  assert.equal(parse(map([str("vertex_count"), str("x")], ...BASE, [str("dt"), f64(0.5)])).vertex_count, 3);
});

test("the encoding: one map filling the payload, lengths within it, depth <= 32, UTF-8", () => {
  rejects(cat(meta(), [0xc0]), CorruptError, /1 bytes follow the msgpack map/);
  rejects(arr(int(1)), CorruptError, /expected a msgpack map, found array/);
  rejects(meta().subarray(0, 20), CorruptError, /runs past the end of the payload/);
  rejects(meta([str("x"), new Uint8Array([0xc1])]), CorruptError, /0xc1 is not msgpack/);
  rejects(meta([str("x"), new Uint8Array([0xa2, 0xc3, 0x28])]), CorruptError, /not valid UTF-8/);
  rejects(meta([new Uint8Array([0xa2, 0xff, 0xfe]), int(1)]), CorruptError, /not valid UTF-8/);
  rejects(meta([str("x"), new Uint8Array([0xdd, 0xff, 0xff, 0xff, 0xff])]), CorruptError, /container of 4294967295 entries/);
  rejects(meta([str("x"), new Uint8Array([0xdb, 0x7f, 0xff, 0xff, 0xff])]), CorruptError, /runs past the end/);
  // depth: the top-level map is 1, a value in it 2; 30 arrays around a scalar reach 32
  const nest = (k) => { let v = int(1); for (let i = 0; i < k; i++) v = arr(v); return v; };
  assert.ok(parse(meta([str("deep"), nest(30)])));
  rejects(meta([str("deep"), nest(31)]), CorruptError, new RegExp(`nesting deeper than ${HARD_LIMITS.maxDepth}`));
  rejects(meta([str("deep"), nest(5)]), LimitError, /nesting deeper than the limit 4/, { maxDepth: 4 });
});

test("the table has the keys of the spec's key table, in its order", () => {
  const spec = readFileSync(join(dirname(fileURLToPath(import.meta.url)), "..", "..", "..", "format-spec", "spec.md"), "utf8");
  const section = spec.slice(spec.indexOf("## 4 META"), spec.indexOf("## 5 BIND"));
  const keys = [...section.matchAll(/^\| `([a-z0-9_]+)` \|/gm)].map((m) => m[1]);
  assert.ok(keys.length >= 17, `found ${keys.length} keys in spec section 4`);
  assert.deepEqual(KEYS.map((k) => k.key), keys);
});
