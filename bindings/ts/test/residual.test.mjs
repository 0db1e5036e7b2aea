// The residual layer (spec section 15) on archives made by test/residual-writer.mjs from the
// 1.0 vectors, with integers chosen here: every Predictor x Spatial combination and plane
// width decodes to the known Step q in the input's vertex order; the prediction is the 1.0
// archive's skin; each constraint of 15.1, 15.2 and of the chunk order of section 3 gives its
// code; every prefix is TRUNCATED; a residual archive streams block by block.
import { test } from "node:test";
import assert from "node:assert/strict";
import { openArchive, openArchiveStream, Skinner, StretchSkinError, loadDraco } from "../dist/src/index.js";
import { assemble, blockFrames, chunksOf, concat, rawZstd, rblk, rsdl, withResidual } from "./residual-writer.mjs";
import { manifest, readVector } from "./vectors.mjs";

const draco = await loadDraco();
const vector = (path) => readVector(manifest().find((r) => r.path === path));
const worm = vector("valid/worm-100.ssk");
const split = vector("valid/sibernetic-split.ssk");
const minimal = vector("valid/minimal.ssk");
const skinOnly = await openArchive(worm, { dracoModule: draco });
const N = skinOnly.rig.vertexCount;
const open = (bytes, opts = {}) => openArchive(bytes, { dracoModule: draco, ...opts });

/** A smooth field with a vertex-to-vertex wobble, |q| up to about 70000 (plane widths 4). */
const field = (scale) => (c, e, f) => Math.round(scale * Math.sin(0.013 * e + c) * Math.cos(0.07 * f)) + ((e * 7 + c) % 5) - 2;

/** worm-100's 4 blocks with Predictor b mod 3, Spatial b mod 2, widths from 1 to 4 bytes. */
const SCALES = [40, 300, 70000, 0];
const wormBlocks = (b) => ({ step: 1e-4 * (b + 1), predictor: b % 3, spatial: b % 2, q: field(SCALES[b]) });
const wormResidual = withResidual(worm, { maxError: 1e-3, vertexCount: N, block: wormBlocks });

/** Decode all frames, the way the conformance test does. */
async function decodeAll(bytes) {
  const a = await open(bytes);
  for (let f = 0; f < a.frameCount; f++) a.positions(f);
  return a;
}

/** `bytes` must fail with `codeName`; returns the error. */
async function rejects(bytes, codeName, match) {
  let err;
  await assert.rejects(decodeAll(bytes), (e) => {
    assert.ok(e instanceof StretchSkinError, `expected a StretchSkinError, got ${e && e.stack}`);
    assert.equal(e.codeName, codeName, e.message);
    if (match) assert.match(e.message, match);
    err = e;
    return true;
  });
  return err;
}

test("every Predictor x Spatial and plane width decodes to the known Step q, input vertex order", async () => {
  const a = await open(wormResidual, { verify: true });
  assert.deepEqual(a.version, [1, 1]);
  assert.equal(a.maxError, 1e-3);
  assert.equal(a.hasResidual, true);
  const sigma = a.rig.storageOrder;
  assert.ok(sigma.some((v, e) => v !== e), "the storage order is not the identity");
  const res = a.residuals(), per = 3 * N;
  for (let f = 0; f < a.frameCount; f++) {
    const b = a.blockOf(f), { step, q } = wormBlocks(b), lf = f - a.stream.firstFrames[b];
    for (let e = 0; e < N; e++) {
      for (let c = 0; c < 3; c++) {
        const got = res[f * per + 3 * sigma[e] + c], want = Math.fround(step * q(c, e, lf));
        if (got !== want) assert.fail(`frame ${f} storage position ${e} coordinate ${c}: ${got}, expected ${want}`);
      }
    }
  }
  assert.ok(res.some((v) => Math.abs(v) > 6), "the widest block's residuals reach beyond 2^16 steps");
});

test("frames = float64 prediction + Step q rounded once; skinFrames = the 1.0 archive's frames", async () => {
  const a = await open(wormResidual);
  assert.deepEqual(a.skinFrames(), skinOnly.frames(), "the prediction is the skin of the same FBLK chunks");
  const sk = new Skinner(a.rig.vertices, a.rig.weightIndices, a.rig.quantizedWeights, a.rig.weightMax, a.rig.influences);
  const sigma = a.rig.storageOrder;
  let differs = 0;
  for (const f of [0, 31, 32, 63, 64, 95, 96, 99]) {
    const p = sk.prediction(a.boneMatrices(f));
    const b = a.blockOf(f), { step, q } = wormBlocks(b), lf = f - a.stream.firstFrames[b];
    const got = a.positions(f), skin = a.skinPositions(f), r = a.residual(f);
    for (let e = 0; e < N; e++) {
      for (let c = 0; c < 3; c++) {
        const k = 3 * sigma[e] + c;
        assert.equal(got[k], Math.fround(p[k] + step * q(c, e, lf)), `frame ${f} vertex ${sigma[e]}`);
        if (got[k] !== Math.fround(skin[k] + r[k])) differs++;
      }
    }
  }
  console.log(`# ${differs} coordinates where rounding the skin and the residual separately would differ`);
});

test("an archive without a residual layer: maxError null, residuals zero, positions the skin", async () => {
  assert.equal(skinOnly.maxError, null);
  assert.equal(skinOnly.hasResidual, false);
  assert.ok(skinOnly.residuals(10, 12).every((v) => v === 0));
  assert.deepEqual(skinOnly.skinPositions(40), skinOnly.positions(40));
  assert.throws(() => skinOnly.residual(100), RangeError);
});

test("bytesPerFrame counts the RBLK chunk too", async () => {
  const a = await open(wormResidual);
  const r = a.chunks.filter((c) => c.type === "RBLK");
  assert.equal(r.length, 4);
  assert.equal(a.bytesPerFrame(0), skinOnly.bytesPerFrame(0) + (r[0].length + 12) / 32);
});

test("the storage order of split and loose vertices (sibernetic-split)", async () => {
  const ref = await open(split);
  const n = ref.rig.vertexCount;
  const q = (c, e, f) => 1000 * e + 100 * c + f;
  const a = await open(withResidual(split, { maxError: 0.5, vertexCount: n, block: () => ({ step: 1, predictor: 2, spatial: 1, q }) }));
  const sigma = a.rig.storageOrder;
  for (let f = 0; f < a.frameCount; f++) {
    const r = a.residual(f), lf = f - a.stream.firstFrames[a.blockOf(f)];
    for (let e = 0; e < n; e++) for (let c = 0; c < 3; c++) assert.equal(r[3 * sigma[e] + c], q(c, e, lf));
  }
});

// --- faults: one each -------------------------------------------------------------------
const mN = 3;
/** minimal.ssk (1 frame, 1 block) with a residual, `rsdlPayload` and RBLK options overridable. */
function minimalResidual({ rsdlPayload = rsdl(0.5), block = {}, chunks } = {}) {
  const { header, chunks: cs } = chunksOf(minimal);
  const out = [];
  for (const ch of cs) {
    out.push(ch);
    if (ch.type === "STRM") out.push({ type: "RSDL", payload: rsdlPayload });
    if (ch.type === "FBLK") {
      const { first, n } = blockFrames(ch.payload);
      out.push({ type: "RBLK", payload: rblk({ first, n, vertexCount: mN, step: 0.25, q: (c, e) => e - c, ...block }) });
    }
  }
  header[9] = 1;
  return assemble(header, chunks ? chunks(out) : out);
}

test("a minimal residual archive decodes; Step = 2 Max_Error is allowed", async () => {
  const a = await decodeAll(minimalResidual({ block: { step: 1 } }));
  const want = new Float32Array(9);
  a.rig.storageOrder.forEach((i, e) => { for (let c = 0; c < 3; c++) want[3 * i + c] = e - c; });
  assert.deepEqual(a.residual(0), want);
});

test("RSDL: length, Max_Error, Reserved", async () => {
  await rejects(minimalResidual({ rsdlPayload: rsdl(0.5).subarray(0, 15) }), "CORRUPT", /RSDL: expected 16 bytes/);
  for (const m of [0, -1, NaN, Infinity]) await rejects(minimalResidual({ rsdlPayload: rsdl(m) }), "CORRUPT", /Max_Error/);
  await rejects(minimalResidual({ rsdlPayload: rsdl(0.5, 1) }), "RESERVED", /RSDL: Reserved/);
});

test("RBLK header: each field's constraint and code, in the spec's order", async () => {
  const cases = [
    [{ first: 1 }, "CORRUPT", /declares frames 1\+1, its FBLK 0\+1/],
    [{ n: 2 }, "CORRUPT", /declares frames 0\+2/],
    [{ step: 0 }, "CORRUPT", /Step/],
    [{ step: NaN }, "CORRUPT", /Step/],
    [{ step: 1.0000001 }, "CORRUPT", /at most 2 Max_Error/],
    [{ predictor: 3 }, "RESERVED", /Predictor 3/],
    [{ spatial: 2 }, "RESERVED", /Spatial 2/],
    [{ widths: [1, 3, 1] }, "CORRUPT", /plane 1 has Width 3/],
    [{ packing: [0, 0, 3] }, "RESERVED", /RBLK: plane 2 has Packing 3/],
    [{ packing: [8, 0, 0] }, "RESERVED", /RBLK: plane 0 has Packing 8/],
    // two faults: the earlier field of the table is reported
    [{ step: -1, predictor: 9 }, "CORRUPT", /Step/],
    [{ spatial: 5, widths: [7, 0, 0] }, "RESERVED", /Spatial 5/],
    [{ widths: [3, 0, 0], packing: [3, 0, 0] }, "CORRUPT", /plane 0 has Width 3/],
  ];
  for (const [block, code, re] of cases) await rejects(minimalResidual({ block }), code, re);
});

test("RBLK payload: short header, zstd size, bytes after the frame, CRC checked when decoded", async () => {
  const withRblk = (f) => minimalResidual({ chunks: (cs) => cs.map((c) => (c.type === "RBLK" ? { ...c, payload: f(c.payload) } : c)) });
  await rejects(withRblk((p) => p.subarray(0, 23)), "CORRUPT", /at least 24 bytes/);
  // a frame of one byte more than sum_c Width[c] N n, then one byte after a good frame
  await rejects(withRblk((p) => concat([p.subarray(0, 24), rawZstd(new Uint8Array(p.length - 24 - 16 + 1))])), "CORRUPT",
    /declares \d+ bytes, expected/);
  await rejects(withRblk((p) => concat([p, Uint8Array.of(0)])), "CORRUPT", /after it/);
  const bad = minimalResidual();
  const at = bad.length - 12 - 5;              // the last byte of RBLK's CRC (SEND follows)
  bad[at] ^= 1;
  const a = await open(bad);                   // scanning postpones RBLK's CRC (spec 3, step 5)
  assert.throws(() => a.positions(0), (e) => e.codeName === "CHECKSUM" && /chunk RBLK/.test(e.message));
  assert.throws(() => a.residual(0), (e) => e.codeName === "CHECKSUM");
  await assert.rejects(open(bad, { verify: true }), (e) => e.codeName === "CHECKSUM");
});

test("RBLK values: the 2^30 running sum (checked as it runs) and |q| <= 2^28, with the vertex", async () => {
  const Q = 2 ** 28;
  // y[0] = 2^28 (q fine); y[1] = 2^31 - 1 raw: the running sum is beyond 2^30 at vertex 1
  const sum = await rejects(minimalResidual({
    block: { spatial: 1, widths: [4, 0, 0], q: (c, e) => (c === 0 && e === 0 ? Q : 0), u: { c: 0, e: 1, f: 0, value: 2 ** 32 - 2 } },
  }), "CORRUPT", /running sum over the vertices reaches 2415919103, beyond 2\^30/);
  assert.equal(sum.vertex, 1);
  assert.match(sum.message, /vertex 1\)$/);
  // the running sum at exactly 2^30 is allowed, and the q check then fails (Predictor 0: q = y)
  const q = await rejects(minimalResidual({
    block: { spatial: 1, widths: [0, 0, 4], q: (c, e) => (c === 2 ? [Q, 4 * Q, 0][e] : 0) },
  }), "CORRUPT", /plane 2 value exceeds 2\^28/);
  assert.equal(q.vertex, 1);
  await decodeAll(minimalResidual({ block: { spatial: 0, predictor: 1, q: (c, e) => (c === 1 && e === 2 ? -Q : 0) } }));
  await rejects(minimalResidual({ block: { q: (c, e) => (c === 1 && e === 2 ? -Q - 1 : 0) } }), "CORRUPT", /plane 1/);
});

test("maxDecompressed bounds each zstd frame, not what a block decodes to", async () => {
  // block 0: its RBLK frame holds sum(Width) N n bytes, fewer than its decoded integers (12 N n)
  const { chunks } = chunksOf(wormResidual);
  const payload = (t) => chunks.find((c) => c.type === t).payload;
  const [r, f, k] = [payload("RBLK"), payload("FBLK"), payload("SKIN")];
  const n = 32, B = skinOnly.rig.boneCount;
  const rblkSize = (r[18] + r[19] + r[20]) * N * n;
  const sizes = [rblkSize, f.subarray(10, 10 + f[9]).reduce((a, w) => a + w, 0) * B * n, N * k[0] * (k[1] + k[2])];
  const limit = Math.max(...sizes);
  assert.ok(12 * N * n > limit, `decoded ${12 * N * n} bytes against frames of at most ${limit}`);
  const a = await open(wormResidual, { limits: { maxDecompressed: limit } });
  assert.equal(a.positions(0).length, 3 * N);
  await assert.rejects(async () => (await open(wormResidual, { limits: { maxDecompressed: rblkSize - 1 } })).positions(0),
    (e) => e.codeName === "LIMIT" && new RegExp(`RBLK at frame 0: ${rblkSize} decompressed bytes exceed the limit`).test(e.message));
});

test("chunk order: RSDL and RBLK where spec section 3 puts them, CHUNK_ORDER elsewhere", async () => {
  const anc = { type: "tEXt", payload: Uint8Array.of(1, 2, 3) };
  const move = (f) => minimalResidual({ chunks: f });
  const idx = (cs, t) => cs.findIndex((c) => c.type === t);
  const insertAt = (cs, i, ch) => [...cs.slice(0, i), ch, ...cs.slice(i)];
  const drop = (cs, t) => cs.filter((c) => c.type !== t);
  const cases = [
    ["RBLK in a file without RSDL", (cs) => drop(cs, "RSDL"), /expected chunk FBLK or SEND, found RBLK/],
    ["FBLK not followed by its RBLK", (cs) => drop(cs, "RBLK"), /expected chunk RBLK right after its FBLK, found SEND/],
    ["an ancillary chunk between FBLK and RBLK", (cs) => insertAt(cs, idx(cs, "RBLK"), anc), /found ancillary tEXt/],
    ["RSDL twice", (cs) => insertAt(cs, idx(cs, "RSDL"), cs[idx(cs, "RSDL")]), /expected chunk PGRP or FBLK, found RSDL/],
    ["RSDL before STRM", (cs) => { const r = cs[idx(cs, "RSDL")]; const d = drop(cs, "RSDL"); return insertAt(d, idx(d, "STRM"), r); },
      /expected chunk STRM, found RSDL/],
    ["RSDL after the FBLK", (cs) => { const r = cs[idx(cs, "RSDL")]; const d = drop(cs, "RSDL"); return insertAt(d, idx(d, "FBLK") + 1, r); },
      /expected chunk FBLK or SEND, found RSDL/],
    ["RBLK twice", (cs) => insertAt(cs, idx(cs, "RBLK"), cs[idx(cs, "RBLK")]), /expected chunk FBLK or SEND, found RBLK/],
    ["RBLK before its FBLK", (cs) => { const r = cs[idx(cs, "RBLK")]; const d = drop(cs, "RBLK"); return insertAt(d, idx(d, "FBLK"), r); },
      /expected chunk PGRP or FBLK, found RBLK/],
  ];
  for (const [what, f, re] of cases) {
    const e = await rejects(move(f), "CHUNK_ORDER", re);
    assert.ok(e.offset > 12, `${what}: offset ${e.offset}`);
  }
  // ancillary chunks between STRM and RSDL, RSDL and FBLK, and RBLK and SEND are allowed
  for (const after of ["STRM", "RSDL", "RBLK"]) {
    const a = await decodeAll(move((cs) => insertAt(cs, idx(cs, after) + 1, anc)));
    assert.equal(a.maxError, 0.5, `an ancillary chunk after ${after}`);
  }
});

test("every proper prefix of a residual archive is TRUNCATED", async () => {
  const bytes = minimalResidual({ block: { predictor: 2, spatial: 1 } });
  for (let n = 0; n < bytes.length; n++) {
    let err;
    try { await decodeAll(bytes.subarray(0, n)); } catch (e) { err = e; }
    assert.ok(err instanceof StretchSkinError && err.code === 4, `prefix of ${n} bytes: ${err ? err.message : "no error"}`);
  }
});

/** A ReadableStream of `bytes` in pieces of `size`, each piece awaiting `gate(at)` first. */
function gatedStream(bytes, size, gate) {
  let at = 0;
  return new ReadableStream({
    async pull(ctl) {
      await gate(at);
      if (at >= bytes.length) return ctl.close();
      ctl.enqueue(bytes.slice(at, at + size));
      at += size;
    },
  });
}

test("a residual archive streams block by block: a block plays once its RBLK is in", async () => {
  const full = await open(wormResidual);
  const refs = full.chunks, rblk1 = refs.filter((c) => c.type === "RBLK")[1];
  // hold the download in the middle of block 1's RBLK
  let release;
  const held = new Promise((r) => (release = r));
  const hold = rblk1.offset + 20;
  const s = await openArchiveStream(gatedStream(wormResidual, 4096, async (at) => { if (at >= hold) await held; }),
    { dracoModule: draco });
  assert.equal(s.maxError, 1e-3);
  const deadline = Date.now() + 10000;
  while (s.received < hold && Date.now() < deadline) await new Promise((r) => setTimeout(r, 1));
  assert.equal(s.framesAvailable, full.stream.firstFrames[1], "block 0 in; block 1's FBLK in but not its RBLK");
  assert.deepEqual(s.positions(31), full.positions(31));
  assert.throws(() => s.positions(32), RangeError);
  release();
  await s.complete;
  assert.equal(s.framesAvailable, 100);
  assert.deepEqual(s.frames(), full.frames());
});

test("a 1.0 archive streams as before: it opens at the first FBLK's header", async () => {
  const first = skinOnly.stream.blockOffsets[0];
  let release;
  const held = new Promise((r) => (release = r));
  const s = await openArchiveStream(gatedStream(worm, 4, async (at) => { if (at >= first + 8) await held; }),
    { dracoModule: draco });
  assert.equal(s.maxError, null);
  assert.equal(s.framesAvailable, 0);
  assert.ok(s.received < first + 8 + 4, `opened with ${s.received} bytes, the first FBLK at ${first}`);
  release();
  await s.complete;
  assert.deepEqual(s.positions(99), skinOnly.positions(99));
});
