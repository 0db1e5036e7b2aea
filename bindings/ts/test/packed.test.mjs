// Packed residual planes (spec section 15.2, version 1.4): RBLK payloads built by hand here and
// by test/residual-writer.mjs, decoded by residual.ts's parseRblk whole and streamed (window.ts):
// the field bits (LSB-first, b = 4 the low nibble first), escapes to the list of wider values,
// Width 0 escape lists, the head's Packing and Escapes checks in the spec's order, and each fault
// of the planes (padding bits, the escape count, cap + x beyond 2^32); then whole archives with
// packed RBLK, PBLK and PGRP Positions decode as their byte-plane twins do.
import { test } from "node:test";
import assert from "node:assert/strict";
import { StretchSkinError, loadDraco, openArchive } from "../dist/src/index.js";
import { resolveLimits } from "../dist/src/layout.js";
import { parseRblk } from "../dist/src/residual.js";
import { loadZstd } from "../dist/src/zstd.js";
import { bytePlanes, concat, packFields, packedPlane, rawZstd, rblk, withResidual } from "./residual-writer.mjs";
import { withGroups } from "./groups-writer.mjs";
import { manifest, readVector } from "./vectors.mjs";

await loadZstd();
const draco = await loadDraco();
const OFFSET = 1000;
/** Whole-block decoding, and every block streamed keeping one frame or a few at a time. */
const POLICIES = [undefined, { streamAbove: 0, windowBytes: 1 }, { streamAbove: 0, windowBytes: 1000 }];
const WHOLE = { streamAbove: 1 << 30, windowBytes: 1 << 30 };

/**
 * An RBLK payload by hand: its head (Predictor, Spatial, Width, Packing; Escapes written when
 * `escapes` is given), then one zstd frame (with its checksum) of `data`; `cut` drops payload
 * bytes from that offset on.
 */
function payload({ n = 1, step = 1, predictor = 0, spatial = 0, widths = [0, 0, 0], packing = [0, 0, 0], escapes, data, cut }) {
  const head = new Uint8Array(escapes ? 36 : 24), dv = new DataView(head.buffer);
  dv.setUint32(0, 0, true);
  dv.setUint32(4, n, true);
  dv.setFloat64(8, step, true);
  head[16] = predictor;
  head[17] = spatial;
  head.set(widths, 18);
  head.set(packing, 21);
  escapes?.forEach((m, c) => dv.setUint32(24 + 4 * c, m, true));
  const p = concat([head, rawZstd(data, true)]);
  return cut === undefined ? p : p.subarray(0, cut);
}

/** parseRblk of a block of `n` frames and `N` vertices (identity storage order) as q[f][e][c]. */
function decode(p, { N, n = 1, policy, limits, lo = 0 }) {
  const sigma = Uint32Array.from({ length: N }, (_, e) => e);
  const r = parseRblk(p, OFFSET, 0, n, N, sigma, 1, resolveLimits(limits), 4, lo, policy ?? WHOLE);
  const out = [];
  for (let f = 0; f < r.frames; f++) {
    out.push(Array.from({ length: N }, (_, e) => [0, 1, 2].map((c) => r.q[(f * N + e) * 3 + c])));
  }
  return { lo: r.lo, q: out };
}

/** Every frame of the block, decoded under each policy: all the same; gives q[f][e][c]. */
function decodeEvery(p, opts) {
  const whole = decode(p, opts).q;
  for (const policy of POLICIES.slice(1)) {
    const got = [];
    for (let f = 0; f < (opts.n ?? 1);) {
      const r = decode(p, { ...opts, policy, lo: f });
      got.push(...r.q);
      f += r.q.length;
    }
    assert.deepEqual(got, whole, `streamed ${JSON.stringify(policy)}`);
  }
  return whole;
}

/** `f` must throw a StretchSkinError `codeName` (under every policy); returns the first error. */
function throwsCode(f, codeName, match) {
  let first;
  for (const policy of POLICIES) {
    assert.throws(() => f(policy), (e) => {
      assert.ok(e instanceof StretchSkinError, `expected a StretchSkinError, got ${e && e.stack}`);
      assert.equal(e.codeName, codeName, e.message);
      if (match) assert.match(e.message, match);
      first ??= e;
      return true;
    }, `policy ${JSON.stringify(policy)}`);
  }
  return first;
}

const unzigzag = (u) => (u % 2 ? -(u + 1) / 2 : u / 2);
const u32s = (...a) => { const b = new Uint8Array(4 * a.length); const dv = new DataView(b.buffer); a.forEach((v, i) => dv.setUint32(4 * i, v, true)); return b; };

test("1-bit fields: bit i is bit i mod 8 of byte floor(i / 8); an escape takes the next value of the list", () => {
  // N 3, n 3: 9 fields in 2 bytes, 7 padding bits; the fields 1 0 1 1 0 0 1 0 1 (element order)
  // hold 5 escapes (elements 0, 2, 3, 6, 8), x = 0, 5, 2, 200, 7 in that order (Width 1)
  const s = [1, 0, 1, 1, 0, 0, 1, 0, 1], xs = [0, 5, 2, 200, 7];
  const fields = Uint8Array.of(0b01001101, 0b00000001);
  assert.deepEqual(packFields(s, 1), fields, "the writer's fields are the spec's");
  const data = concat([fields, Uint8Array.from(xs)]);
  const p = payload({ n: 3, widths: [1, 0, 0], packing: [1, 0, 0], escapes: [5, 0, 0], data });
  const q = decodeEvery(p, { N: 3, n: 3 });
  const u = [1, 0, 6, 3, 0, 0, 201, 0, 8];
  for (let e = 0; e < 3; e++) for (let f = 0; f < 3; f++) assert.deepEqual(q[f][e], [unzigzag(u[e * 3 + f]), 0, 0], `e ${e} f ${f}`);
});

test("4-bit fields: the lower element is the byte's low nibble; 2-bit fields; 2- and 4-byte escape lists", () => {
  // main parts: plane 0, b 4: fields 1, 2, 15 (escape), 3: bytes 0x21 0x3f; plane 1, b 2: fields
  // 3, 0, 3, 2: one byte 0b10110011; plane 2, b 0: byte planes of Width 1: 4 5 6 7; then the escape
  // lists: plane 0's x = 0x10203 (Width 4), plane 1's x = 0x1234, 0 (Width 2)
  const data = concat([Uint8Array.of(0x21, 0x3f), Uint8Array.of(0b10110011), Uint8Array.of(4, 5, 6, 7),
    Uint8Array.of(0x03, 0x02, 0x01, 0x00), Uint8Array.of(0x34, 0x00, 0x12, 0x00)]);
  const p = payload({ n: 2, widths: [4, 2, 1], packing: [4, 2, 0], escapes: [1, 2, 0], data });
  const q = decodeEvery(p, { N: 2, n: 2 });
  const u = [[1, 2, 15 + 0x10203, 3], [3 + 0x1234, 0, 3, 2], [4, 5, 6, 7]];
  for (let e = 0; e < 2; e++) for (let f = 0; f < 2; f++) {
    assert.deepEqual(q[f][e], u.map((pl) => unzigzag(pl[e * 2 + f])), `e ${e} f ${f}`);
  }
});

test("an escape list of Width 0 holds no bytes and every x is 0: u = cap", () => {
  for (const b of [1, 2, 4]) {
    const cap = 2 ** b - 1, s = [cap, 0, cap, 1 % cap, cap];
    const p = payload({ n: 5, widths: [0, 0, 0], packing: [0, b, 0], escapes: [0, 3, 0], data: packFields(s, b) });
    const q = decodeEvery(p, { N: 1, n: 5 });
    assert.deepEqual(q.map((r) => r[0][1]), s.map(unzigzag), `b ${b}`);
  }
});

test("cap + x: the largest below 2^32 passes that check (then |q| fails), one more is refused first", () => {
  for (const b of [1, 2, 4]) {
    const cap = 2 ** b - 1, s = [0, cap];
    const at = (x) => payload({ widths: [4, 0, 0], packing: [b, 0, 0], escapes: [1, 0, 0], data: concat([packFields(s, b), u32s(x)]) });
    throwsCode((policy) => decode(at(2 ** 32 - 1 - cap), { N: 2, policy }), "CORRUPT", /plane 0 value exceeds 2\^28/);
    const e = throwsCode((policy) => decode(at(2 ** 32 - cap), { N: 2, policy }), "CORRUPT",
      new RegExp(`plane 0 \\(Packing ${b}\\): escape 0 is ${2 ** 32 - cap}: cap \\+ x = ${cap} \\+ ${2 ** 32 - cap} is not below 2\\^32`));
    assert.equal(e.vertex, 1);
    throwsCode((policy) => decode(at(2 ** 32 - 1), { N: 2, policy }), "CORRUPT", /not below 2\^32/);
    // the largest zigzag value within |q| <= 2^28 by an escape: u = 2^29
    const ok = decode(at(2 ** 29 - cap), { N: 2 }).q;
    assert.deepEqual(ok[0].map((r) => r[0]), [0, 2 ** 28]);
  }
});

test("the padding bits after the last field MUST be 0", () => {
  // b 1: 9 fields, bits 9..15 padding; b 2: 3 fields, bits 6, 7; b 4: 3 fields, the high nibble of byte 1
  const cases = [[1, 9, [0x00, 0x80]], [1, 9, [0x00, 0x02]], [2, 3, [0x40]], [4, 3, [0x00, 0x10]]];
  for (const [b, count, fields] of cases) {
    const p = payload({ n: count, packing: [0, 0, b], escapes: [0, 0, 0], data: Uint8Array.from(fields) });
    throwsCode((policy) => decode(p, { N: 1, n: count, policy }), "CORRUPT", /plane 2 \(Packing \d\): the padding bits after the last field/);
    const clean = Uint8Array.from(fields);
    clean[clean.length - 1] = 0;
    decodeEvery(payload({ n: count, packing: [0, 0, b], escapes: [0, 0, 0], data: clean }), { N: 1, n: count });
  }
  // fields that fill their last byte have no padding
  decodeEvery(payload({ n: 8, packing: [1, 0, 0], escapes: [0, 0, 0], data: Uint8Array.of(0) }), { N: 1, n: 8 });
});

test("the number of escape fields MUST equal M[c]: more fields, or fewer, than Escapes says", () => {
  const s = [1, 0, 1, 1];                         // b 1: 3 escapes
  const data = (m, w) => concat([packFields(s, 1), bytePlanes(Array.from({ length: m }, (_, j) => j + 1), w)]);
  for (const w of [0, 1, 2]) {
    const many = throwsCode((policy) => decode(payload({ n: 4, widths: [0, w, 0], packing: [0, 1, 0], escapes: [0, 2, 0],
      data: data(2, w) }), { N: 1, n: 4, policy }), "CORRUPT", /plane 1 \(Packing 1\): more escape fields than its Escapes value 2/);
    assert.equal(many.frame, 3, "the third escape, at frame 3");
    throwsCode((policy) => decode(payload({ n: 4, widths: [0, w, 0], packing: [0, 1, 0], escapes: [0, 4, 0], data: data(4, w) }),
      { N: 1, n: 4, policy }), "CORRUPT", /plane 1 \(Packing 1\): 3 escape fields, its Escapes value is 4/);
    const q = decodeEvery(payload({ n: 4, widths: [0, w, 0], packing: [0, 1, 0], escapes: [0, 3, 0], data: data(3, w) }), { N: 1, n: 4 });
    assert.deepEqual(q.map((r) => r[0][1]), (w ? [2, 0, 3, 4] : [1, 0, 1, 1]).map(unzigzag), `Width ${w}`);
  }
});

test("RBLK head: Packing RESERVED after Width, then the length for Escapes, then Escapes, then the zstd frame", () => {
  const good = { n: 2, widths: [1, 0, 0], packing: [2, 0, 0], escapes: [1, 0, 0], data: concat([Uint8Array.of(0b0011), Uint8Array.of(9)]) };
  const fails = (over, code, re) => throwsCode((policy) => decode(payload({ ...good, ...over }), { N: 1, n: 2, policy }), code, re);
  assert.deepEqual(decode(payload(good), { N: 1, n: 2 }).q.map((r) => r[0][0]), [unzigzag(12), 0]);
  for (const b of [3, 5, 8, 255]) fails({ packing: [0, b, 0] }, "RESERVED", new RegExp(`plane 1 has Packing ${b}, expected 0, 1, 2, 4`));
  fails({ widths: [3, 0, 0], packing: [9, 0, 0] }, "CORRUPT", /plane 0 has Width 3/);         // Width first
  fails({ predictor: 7, packing: [9, 0, 0] }, "RESERVED", /Predictor 7/);
  fails({ packing: [2, 0, 6], cut: 24 }, "RESERVED", /Packing 6/);                               // Packing before the length
  for (const cut of [24, 30, 35]) fails({ cut }, "CORRUPT", /needs the Escapes field, expected at least 36 bytes/);
  fails({ escapes: [1, 1, 0] }, "CORRUPT", /plane 1 has Packing 0 and Escapes 1, expected 0/);
  fails({ escapes: [1, 0, 2 ** 32 - 1] }, "CORRUPT", /plane 2 has Packing 0 and Escapes 4294967295/);
  fails({ escapes: [3, 0, 0] }, "CORRUPT", /plane 0 declares 3 escapes, more than its N n = 2 fields/);
  // S[0] = ceil(2 * 2 / 8) + 1 * M: a frame of one byte more or less is refused by its size
  fails({ data: concat([good.data, Uint8Array.of(0)]) }, "CORRUPT", /declares 3 bytes, expected 2/);
  fails({ escapes: [2, 0, 0] }, "CORRUPT", /declares 2 bytes, expected 3/);
  // without any packing there are no Escapes: the frame starts at 24
  fails({ packing: [0, 0, 0], escapes: [0, 0, 0] }, "CORRUPT", /expected a zstd frame/);
  // the decompressed size against the limit comes after Escapes, and counts S[c]
  fails({ escapes: [3, 0, 0] }, "CORRUPT", /more than its N n/);
  throwsCode((policy) => decode(payload(good), { N: 1, n: 2, policy, limits: { maxDecompressed: 1 } }), "LIMIT",
    /2 decompressed bytes exceed the limit 1/);
  // the content checksum, read at the frame's end, streamed or not
  const damaged = payload(good);
  damaged[damaged.length - 1] ^= 1;
  throwsCode((policy) => decode(damaged, { N: 1, n: 2, policy }), "CORRUPT", /checksum/);
  // the fault's offset: the field at fault
  const e = fails({ escapes: [3, 0, 0] }, "CORRUPT");
  assert.equal(e.offset, OFFSET + 24);
  assert.equal(fails({ packing: [0, 0, 3] }, "RESERVED").offset, OFFSET + 23);
});

/** A smooth field with a vertex-to-vertex wobble and rare large values (escapes of every width). */
const field = (scale) => (c, e, f) => Math.round(scale * Math.sin(0.013 * e + c) * Math.cos(0.07 * f)) + ((e * 7 + c) % 5) - 2 +
  ((e * 31 + f * 7 + c) % 97 === 0 ? (c + 1) * 50000 : 0);

test("packed planes of every b, Predictor and Spatial decode to the q of byte planes, whole and streamed", () => {
  const N = 37, n = 5;
  const packings = [[1, 2, 4], [4, 0, 1], [2, 2, 2], [0, 4, 0], [4, 4, 4], [1, 1, 1]];
  let k = 0;
  for (const packing of packings) {
    for (const scale of [0.4, 3, 40]) {
      const predictor = k % 3, spatial = k % 2, q = field(scale);
      k++;
      const opts = { first: 0, n, vertexCount: N, step: 1, predictor, spatial, q, checksum: true };
      const want = decode(rblk(opts), { N, n }).q;
      const got = decodeEvery(rblk({ ...opts, packing }), { N, n });
      assert.deepEqual(got, want, `packing ${packing} scale ${scale} predictor ${predictor} spatial ${spatial}`);
    }
  }
});

test("planes larger than a read slice: fields and escape lists over many slices, whole and streamed", () => {
  // 20000 x 8 elements: 20000 bytes of 1-bit fields and 80000 of 4-bit ones, over 16 KiB; escapes in the tens of thousands
  const N = 20000, n = 8, q = (c, e, f) => ((e * 13 + f * 5 + c) % 7) - 3 + ((e + f) % 11 === 0 ? 40000 * (c + 1) : 0);
  const opts = { first: 0, n, vertexCount: N, step: 1, predictor: 1, spatial: 0, q, checksum: true };
  const want = decode(rblk(opts), { N, n }).q;
  // [4, 0, 4]: 4-byte escape lists around a plane of 4 byte planes, more streams than are held at once
  for (const packing of [[1, 4, 2], [4, 0, 4]]) {
    const p = rblk({ ...opts, packing });
    const M = new DataView(p.buffer, p.byteOffset).getUint32(24, true);
    assert.ok(M > 16384, `${M} escapes in plane 0, more than a slice`);
    if (packing[1] === 0) assert.deepEqual([...p.subarray(18, 21)], [4, 4, 4]);
    for (const policy of [undefined, { streamAbove: 0, windowBytes: 1 << 20 }]) {
      const got = [];
      for (let f = 0; f < n;) { const r = decode(p, { N, n, policy, lo: f }); got.push(...r.q); f += r.q.length; }
      assert.deepEqual(got, want, `${packing} ${JSON.stringify(policy)}`);
    }
  }
});

test("Data: the main parts of all planes first, then the packed planes' escape lists", () => {
  // plane 0 b 1 (fields 1 0 1, x = 7, 8), plane 1 byte planes of Width 2 (u = 258, 3, 4), plane 2
  // b 2 (fields 3 1 0, x = 0x0102 in 2 byte planes)
  const data = concat([Uint8Array.of(0b101), Uint8Array.of(2, 3, 4, 1, 0, 0), Uint8Array.of(0b000111),
    Uint8Array.of(7, 8), Uint8Array.of(0x02, 0x01)]);
  const p = payload({ n: 3, widths: [1, 2, 2], packing: [1, 0, 2], escapes: [2, 0, 1], data });
  const q = decodeEvery(p, { N: 1, n: 3 });
  const u = [[8, 0, 9], [258, 3, 4], [3 + 0x102, 1, 0]];
  assert.deepEqual(q.map((r) => r[0]), [0, 1, 2].map((f) => u.map((pl) => unzigzag(pl[f]))));
});

test("packedPlane: escapes in element order, the list's width from its largest x", () => {
  const { main, list, m, w } = packedPlane([0, 3, 1, 7, 300, 2], 2), bytes = concat([main, list]);
  assert.deepEqual([m, w], [3, 2]);
  // fields 0 3 1 3 3 2, LSB-first: byte 0 = 0 | 3 << 2 | 1 << 4 | 3 << 6, byte 1 = 3 | 2 << 2; then the
  // list x = 0, 4, 297 as 2 byte planes
  assert.deepEqual([...bytes], [0b11011100, 0b1011, 0, 4, 41, 0, 0, 1]);
});

// --- whole archives ----------------------------------------------------------------------
const vector = (path) => readVector(manifest().find((r) => r.path === path));
const worm = vector("valid/worm-100.ssk");
const N = (await openArchive(worm, { dracoModule: draco })).rig.vertexCount;
const B = (await openArchive(worm, { dracoModule: draco })).rig.boneCount;
const SCALES = [0.5, 3, 70, 0];
const PACKS = [[1, 1, 1], [2, 4, 0], [4, 4, 4], [1, 2, 4]];
const wormBlocks = (pack) => (b) => ({ step: 1e-4 * (b + 1), predictor: b % 3, spatial: (b + 1) % 2, q: field(SCALES[b]),
  ...(pack ? { packing: PACKS[b] } : {}) });
const plain = withResidual(worm, { maxError: 1e-3, vertexCount: N, block: wormBlocks(false), checksum: true });
const packed = withResidual(worm, { maxError: 1e-3, vertexCount: N, block: wormBlocks(true), checksum: true, minor: 4 });

async function frames(bytes, window) {
  const a = await openArchive(bytes, { dracoModule: draco, window, verify: !window });
  const out = [];
  for (let f = 0; f < a.frameCount; f++) out.push([a.positions(f), ...a.groups.slice(1).map((_, g) => a.groupPositions(g + 1, f))]);
  return out;
}

test("worm-100 with packed RBLK planes: the frames of its byte-plane twin, whole and streamed", async () => {
  assert.ok(packed.length < plain.length, `packed ${packed.length} bytes, byte planes ${plain.length}`);
  const a = await openArchive(packed, { dracoModule: draco });
  assert.deepEqual(a.version, [1, 4]);
  const want = await frames(plain);
  assert.deepEqual(await frames(packed), want);
  for (const window of POLICIES.slice(1)) assert.deepEqual(await frames(packed, window), want, JSON.stringify(window));
});

test("packed PBLK residuals and PGRP Positions: the groups' frames of the byte-plane twin", async () => {
  const groups = (pack) => [
    { kind: 1, name: "muscle", count: 40, maxError: 2e-3, ids: Array.from({ length: 40 }, (_, e) => 100000 + e), attribute: null,
      step: 1e-3, rest: (c, e) => 50 * e + 7 * c, bone: (e) => e % B, packing: pack ? [4, 2, 1] : undefined },
    { kind: 3, name: "walls", count: 5, maxError: 1e-2, ids: [400000, 300000, 300001, 300002, 300003], attribute: null,
      step: 1e-2, rest: (c, e) => (c + 1) * (e - 2) * 100, packing: pack ? [1, 4, 2] : undefined },
  ];
  const motion = (g, c, e, f) => Math.round(20 * Math.sin(e + c + g)) * (f % 4) - c + (e === 7 && f === 3 ? 9000 : 0);
  const make = (pack) => withGroups(pack ? packed : plain, { groups: groups(pack), motion, step: () => 1e-4,
    packing: () => (pack ? [2, 1, 4] : undefined), minor: pack ? 4 : 3 });
  const want = await frames(make(false));
  assert.deepEqual(await frames(make(true)), want);
  for (const window of POLICIES.slice(1)) assert.deepEqual(await frames(make(true), window), want, JSON.stringify(window));
  // a fault in a PBLK's packed plane is CORRUPT like any fault of its planes
  const bad = withGroups(packed, { groups: groups(true), motion, step: () => 1e-4, minor: 4,
    packing: () => [2, 1, 4], edit: (cs) => cs.map((ch, i) => {
      if (ch.type !== "PBLK" || i !== cs.findIndex((c) => c.type === "PBLK")) return ch;
      const p = ch.payload.slice();
      new DataView(p.buffer).setUint32(4 + 24, 2 ** 20, true);       // M[0] beyond G n = 40 * 32
      return { ...ch, payload: p };
    }) });
  await assert.rejects((async () => { const a = await openArchive(bad, { dracoModule: draco }); a.groupPositions(1, 0); })(),
    (e) => e instanceof StretchSkinError && e.codeName === "CORRUPT" && /declares 1048576 escapes, more than its N n = 1280/.test(e.message));
});
