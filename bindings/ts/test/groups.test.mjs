// Particle groups (spec section 16) on archives made by test/groups-writer.mjs from the vectors:
// the group list (surface first, named by a Kind 0 PGRP or "surface"), ids, attributes, the
// frames of interior / carried groups (float64 skinning of the rest positions plus Step q of the
// PBLK, rounded once) and of static ones; each constraint of 16.1, 16.2 and the chunk order of
// section 3 gives its code; every prefix is TRUNCATED; the streaming and the range-request
// readers give the same group frames.
import { test } from "node:test";
import assert from "node:assert/strict";
import {
  Skinner, StretchSkinError, loadDraco, openArchive, openArchiveStream, openArchiveUrl,
} from "../dist/src/index.js";
import { rawZstd, withResidual } from "./residual-writer.mjs";
import { assemble, chunksOf, pblk, pgrp, skin1, withGroups } from "./groups-writer.mjs";
import { memoryFetch } from "./remote-fetch.mjs";
import { manifest, readVector } from "./vectors.mjs";

const draco = await loadDraco();
const vector = (path) => readVector(manifest().find((r) => r.path === path));
const worm = vector("valid/worm-100.ssk");
const minimal = vector("valid/minimal.ssk");
const open = (bytes, opts = {}) => openArchive(bytes, { dracoModule: draco, ...opts });
const N = (await open(worm)).rig.vertexCount;
const B = (await open(worm)).rig.boneCount;

const wave = (s) => (c, e, f) => Math.round(s * Math.sin(0.3 * e + c) * Math.cos(0.1 * f)) + ((e + c) % 3) - 1;
const wormResidual = withResidual(worm, { maxError: 1e-3, vertexCount: N, block: (b) => ({ step: 1e-4, predictor: b % 3, spatial: b % 2, q: wave(30) }), checksum: true });

/** Groups of the test archive: a Kind 0 PGRP, an interior, a carried and a static group. */
const GROUPS = [
  { kind: 0, name: "cuticle", count: N, maxError: 1e-3, attribute: Array.from({ length: N }, (_, i) => i % 7) },
  { kind: 1, name: "muscle", count: 40, maxError: 2e-3, ids: Array.from({ length: 40 }, (_, e) => 100000 + e),
    attribute: Array.from({ length: 40 }, (_, e) => 2.5 + e), step: 1e-3, rest: (c, e) => 50 * e + 7 * c, bone: (e) => e % B },
  { kind: 2, name: "liquid", count: 9, maxError: 5e-4, ids: Array.from({ length: 9 }, (_, e) => 200000 + 3 * e),
    attribute: null, step: 5e-4, rest: (c, e) => -30 * e + c, bone: (e) => (3 * e) % B },
  { kind: 3, name: "walls", count: 5, maxError: 1e-2, ids: [400000, 300000, 300001, 300002, 300003], attribute: null,
    step: 1e-2, rest: (c, e) => (c + 1) * (e - 2) * 100 },
];
const MOTION = (g, c, e, f) => Math.round(20 * Math.sin(e + c + g)) * (f % 4) - c;
const STEP = (g) => 1e-4 * (g + 1);
const grouped = (groups = GROUPS, opts = {}) => withGroups(wormResidual, { groups, motion: MOTION, step: STEP, ...opts });
const wormGroups = grouped();

/** Decode all frames of all groups, the way the conformance test does. */
async function decodeAll(bytes) {
  const a = await open(bytes);
  for (let f = 0; f < a.frameCount; f++) for (let g = 0; g < a.groups.length; g++) a.groupPositions(g, f);
  return a;
}

async function rejects(bytes, codeName, match) {
  await assert.rejects(decodeAll(bytes), (e) => {
    assert.ok(e instanceof StretchSkinError, `expected a StretchSkinError, got ${e && e.stack}`);
    assert.equal(e.codeName, codeName, e.message);
    if (match) assert.match(e.message, match);
    return true;
  });
}

test("the group list: the surface first (named by the Kind 0 PGRP), then the PGRP chunks in file order", async () => {
  const a = await open(wormGroups, { verify: true });
  assert.deepEqual(a.version, [1, 3]);
  assert.deepEqual(a.groups.map((g) => [g.name, g.kind, g.count, g.maxError]),
    GROUPS.map((g) => [g.name, g.kind, g.count, g.maxError]));
  assert.deepEqual([...a.groups[0].ids], Array.from({ length: N }, (_, i) => i), "surface ids 0..N-1 without META source ids");
  for (const [k, g] of GROUPS.entries()) {
    if (k) assert.deepEqual([...a.groups[k].ids], g.ids);
    assert.deepEqual(a.groups[k].attribute && [...a.groups[k].attribute], g.attribute && g.attribute.map(Math.fround));
  }
});

test("group frames: float64 skinning of the rest positions + Step q of the PBLK, rounded once; static positions", async () => {
  const a = await open(wormGroups);
  for (const f of [0, 1, 31, 32, 63, 64, 99]) {
    assert.deepEqual(a.groupPositions(0, f), a.positions(f), "group 0 is the surface");
    assert.deepEqual(a.groupPositions("cuticle", f), a.positions(f));
    for (const g of [1, 2]) {
      const G = GROUPS[g], rest = Float32Array.from({ length: 3 * G.count }, (_, k) => G.step * G.rest(k % 3, Math.floor(k / 3)));
      const sk = new Skinner(rest, Uint16Array.from({ length: G.count }, (_, e) => G.bone(e)),
        new Uint16Array(G.count).fill(255), 255, 1);
      const p = sk.prediction(a.boneMatrices(f)), lf = f - a.stream.firstFrames[a.blockOf(f)];
      const want = Float32Array.from(p, (x, k) => x + STEP(g) * MOTION(g, k % 3, Math.floor(k / 3), lf));
      assert.deepEqual(a.groupPositions(g, f), want, `group ${g} frame ${f}`);
      assert.deepEqual(a.groupPositions(G.name, f), want);
    }
    const W = GROUPS[3];
    assert.deepEqual(a.groupPositions(3, f), Float32Array.from({ length: 15 }, (_, k) => W.step * W.rest(k % 3, Math.floor(k / 3))));
  }
  const frames = a.groupFrames("muscle", 30, 34);
  assert.equal(frames.length, 4 * 40 * 3);
  assert.deepEqual(frames.subarray(2 * 120, 3 * 120), a.groupPositions(1, 32));
  assert.deepEqual(a.frames(), a.groupFrames(0), "the surface's frames");
  assert.throws(() => a.groupPositions("nope", 0), RangeError);
  assert.throws(() => a.groupPositions(4, 0), RangeError);
});

test("without a Kind 0 PGRP the surface is 'surface', no attribute, RSDL's bound; an archive without groups lists the surface", async () => {
  const a = await open(grouped(GROUPS.slice(1)), { verify: true });
  assert.deepEqual(a.groups.map((g) => g.name), ["surface", "muscle", "liquid", "walls"]);
  assert.equal(a.groups[0].attribute, null);
  assert.equal(a.groups[0].maxError, 1e-3);
  const plain = await open(worm);
  assert.deepEqual(plain.groups.map((g) => [g.name, g.kind, g.count, g.maxError]), [["surface", 0, N, null]]);
});

/** The test archive's chunks, edited by `edit(chunks)`. */
const edited = (edit, groups = GROUPS) => grouped(groups, { edit });
const withGroup = (k, change) => GROUPS.map((g, i) => (i === k ? { ...g, ...change } : g));
const firstPblk = (cs) => cs.findIndex((c) => c.type === "PBLK");

test("chunk order (spec section 3): PGRP and PBLK places and counts", async () => {
  // a PGRP in a file without RSDL
  const plain = chunksOf(worm);
  const at = plain.chunks.findIndex((c) => c.type === "STRM") + 1;
  plain.chunks.splice(at, 0, { type: "PGRP", payload: pgrp(GROUPS[3]) });
  await rejects(assemble(plain.header, plain.chunks), "CHUNK_ORDER", /PGRP/);
  // a PGRP after the first FBLK
  await rejects(edited((cs) => { cs.splice(firstPblk(cs) + 2, 0, { type: "PGRP", payload: pgrp({ ...GROUPS[3], name: "late" }) }); return cs; }),
    "CHUNK_ORDER", /PGRP/);
  // an RBLK followed by fewer PBLK chunks, or more, or an ancillary chunk among them
  await rejects(edited((cs) => { cs.splice(firstPblk(cs), 1); return cs; }), "CHUNK_ORDER", /PBLK/);
  await rejects(edited((cs) => { cs.splice(firstPblk(cs), 0, cs[firstPblk(cs)]); return cs; }), "CHUNK_ORDER", /PBLK/);
  await rejects(edited((cs) => { cs.splice(firstPblk(cs) + 1, 0, { type: "teXt", payload: new Uint8Array(3) }); return cs; }), "CHUNK_ORDER");
  await rejects(edited((cs) => { cs.splice(firstPblk(cs), 0, { type: "teXt", payload: new Uint8Array(3) }); return cs; }), "CHUNK_ORDER");
  // an ancillary chunk after the last PBLK of a block is fine
  await decodeAll(edited((cs) => { cs.splice(firstPblk(cs) + 2, 0, { type: "teXt", payload: new Uint8Array(3) }); return cs; }));
  // a PBLK in a file whose groups do not move
  await rejects(edited((cs) => { cs.splice(cs.findIndex((c) => c.type === "RBLK") + 1, 0, { type: "PBLK", payload: new Uint8Array(4) }); return cs; }, [GROUPS[3]]),
    "CHUNK_ORDER");
  // the count follows Kind, read after the CRC check: an unassigned Kind counts as not moving
  await rejects(edited((cs) => { cs.find((c) => c.type === "PGRP" && c.payload[0] === 2).payload[0] = 9; return cs; }), "CHUNK_ORDER");
  // an empty PGRP counts as Kind 0, then its payload is CORRUPT
  await rejects(edited((cs) => { cs.splice(cs.findIndex((c) => c.type === "PGRP"), 0, { type: "PGRP", payload: new Uint8Array(0) }); return cs; }, GROUPS.slice(1)),
    "CORRUPT");
});

test("at most 255 PGRP chunks (LIMIT)", async () => {
  const many = (k) => Array.from({ length: k }, (_, i) => ({ ...GROUPS[3], name: `s${i}`, count: 1, ids: [500000 + i] }));
  const a = await open(grouped(many(255)), { verify: true });
  assert.equal(a.groups.length, 256);
  await rejects(grouped(many(256)), "LIMIT", /255/);
});

test("PGRP payload constraints (spec 16.1) give their codes", async () => {
  const cases = [
    [withGroup(1, { kind: 4 }), "RESERVED", /Kind 4/],
    [withGroup(1, { head: { nameSize: 0 } }), "CORRUPT", /Name_Size/],
    [withGroup(1, { name: "m".repeat(65) }), "CORRUPT", /Name_Size/],
    [withGroup(1, { head: { reserved: 1 } }), "RESERVED", /Reserved/],
    [withGroup(3, { count: 0, ids: [] }), "CORRUPT", /Count/],
    [withGroup(3, { count: 2 ** 24 + 1, raw: { ids: new Uint8Array(0), positions: new Uint8Array(0) } }), "LIMIT", /Count/],
    [withGroup(0, { count: N - 1 }), "CORRUPT", /Count must equal N/],
    [withGroup(1, { maxError: 0 }), "CORRUPT", /Max_Error/],
    [withGroup(1, { maxError: Infinity }), "CORRUPT", /Max_Error/],
    [withGroup(1, { maxError: 2 ** 49 }), "CORRUPT", /Max_Error/],
    [withGroup(0, { maxError: 2e-3 }), "CORRUPT", /RSDL/],
    [withGroup(1, { name: "mus\x1fcle" }), "CORRUPT", /below 0x20/],
    [withGroup(1, { name: Uint8Array.of(0x6d, 0xff, 0x6d) }), "CORRUPT", /UTF-8/],
    [withGroup(2, { name: "muscle" }), "CORRUPT", /named 'muscle'/],
    [withGroup(0, { raw: { ids: rawZstd(new Uint8Array(4 * N), true) } }), "CORRUPT", /Ids field must be empty/],
    [withGroup(1, { raw: { ids: rawZstd(new Uint8Array(4 * 39), true) } }), "CORRUPT", /Ids/],
    [withGroup(1, { attribute: [...GROUPS[1].attribute.slice(1), NaN] }), "CORRUPT", /attribute/],
    [withGroup(1, { raw: { positions: new Uint8Array(0) } }), "CORRUPT", /RBLK/],
    [withGroup(1, { raw: { weights: new Uint8Array(0) } }), "CORRUPT", /SKIN/],
    [withGroup(3, { raw: { weights: skin1(5, () => 0) } }), "CORRUPT", /Weights field must be empty/],
    [withGroup(1, { raw: { weights: skin1(40, () => B) } }), "CORRUPT", /bone/],
    [withGroup(1, { tail: Uint8Array.of(0) }), "CORRUPT", /after the Weights/],
    [withGroup(3, { maxError: 2 ** 48, step: 2 ** 49, rest: () => 2 ** 20 }), "CORRUPT", /2\^48/],
    // "at most one PGRP has Kind 0, and it is the first PGRP chunk"
    [[GROUPS[1], GROUPS[0]], "CORRUPT", /first PGRP/],
    // "Without a Kind 0 PGRP the surface group is named surface (and no other group may have that name)"
    [[{ ...GROUPS[1], name: "surface" }], "CORRUPT", /surface/],
    // ids distinct across groups, the surface's included
    [withGroup(2, { ids: [100003, ...GROUPS[2].ids.slice(1)] }), "CORRUPT", /id 100003/],
    [withGroup(3, { ids: [N - 1, ...GROUPS[3].ids.slice(1)] }), "CORRUPT", new RegExp(`id ${N - 1}`)],
    [withGroup(3, { ids: [300000, ...GROUPS[3].ids.slice(1)] }), "CORRUPT", /id 300000/],
  ];
  for (const [groups, code, match] of cases) await rejects(grouped(groups), code, match);
  await decodeAll(grouped([{ ...GROUPS[0], name: "surface" }, GROUPS[1]]));   // a Kind 0 PGRP may be named surface
  await decodeAll(grouped([GROUPS[0], { ...GROUPS[1], name: "surface" }].map((g, i) => (i ? g : { ...g, name: "skin" }))));
  // a Size beyond the bytes left; a field's Size cut off
  const cut = pgrp(GROUPS[3]);
  for (const [k, match] of [[5, /Positions declares \d+ bytes, \d+ are left/], [4, /ends before the Size of Weights/]]) {
    await rejects(edited((cs) => { cs.find((c) => c.type === "PGRP" && c.payload[0] === 3).payload = cut.subarray(0, cut.length - k); return cs; }),
      "CORRUPT", match);
  }
});

test("PBLK constraints (spec 16.2) and its CRC give their codes", async () => {
  const pblks = (cs) => cs.filter((c) => c.type === "PBLK");
  await rejects(edited((cs) => { pblks(cs)[4].payload[0] = 2; return cs; }), "CORRUPT", /Group 2, expected 1/);
  await rejects(edited((cs) => { pblks(cs)[3].payload[4] ^= 1; return cs; }), "CORRUPT", /declares frames/);
  await rejects(edited((cs) => { pblks(cs)[2].payload = new Uint8Array(3); return cs; }), "CORRUPT", /PBLK/);
  await rejects(edited((cs) => { pblks(cs)[1].payload[4 + 16] = 3; return cs; }), "RESERVED", /Predictor/);
  // a PBLK's CRC: checked before its payload is used
  const good = wormGroups;
  const { chunks } = chunksOf(good);
  let at = 12;
  for (const c of chunks) { if (c.type === "PBLK") break; at += 12 + c.payload.length; }
  const bad = good.slice();
  bad[at + 8 + 6] ^= 0x40;
  await rejects(bad, "CHECKSUM");
  const a = await open(bad);
  a.positions(0);               // the surface does not read the PBLK
  assert.throws(() => a.groupPositions(1, 0), (e) => e.codeName === "CHECKSUM");
  assert.throws(() => a.groupPositions(1, 1), (e) => e.codeName === "CHECKSUM", "the same error again");
});

// a small file for the prefixes: minimal.ssk with a residual layer and one group of each kind
const tiny = withGroups(withResidual(minimal, { maxError: 1e-2, vertexCount: 3, block: () => ({ step: 1e-3, q: (c, e) => e - c }), checksum: true }), {
  groups: [{ ...GROUPS[1], count: 2, ids: [10, 11], attribute: [1, 2], bone: () => 0 },
    { ...GROUPS[3], count: 1, ids: [12] }],
  motion: (g, c, e) => c - e,
});

test("every proper prefix of an archive with groups is TRUNCATED", async () => {
  const a = await decodeAll(tiny);
  assert.equal(a.groups.length, 3);
  for (let n = 0; n < tiny.length; n++) {
    let err;
    try { await decodeAll(tiny.subarray(0, n)); } catch (e) { err = e; }
    assert.ok(err instanceof StretchSkinError && err.code === 4, `prefix of ${n} bytes: ${err ? err.message : "no error"}`);
  }
});

/** All frames of every group of `a`. */
const allFrames = (a) => a.groups.map((_, g) => a.groupFrames(g));

test("the streaming reader gives the group frames block by block", async () => {
  const want = allFrames(await open(wormGroups));
  async function* pieces() { for (let i = 0; i < wormGroups.length; i += 997) yield wormGroups.subarray(i, i + 997); }
  const s = await openArchiveStream(pieces(), { dracoModule: draco });
  assert.deepEqual(s.groups.map((g) => g.name), GROUPS.map((g) => g.name));
  await s.complete;
  assert.deepEqual(allFrames(s), want);
  // a fault in a PBLK of the stream: its code when the block is decoded
  const bad = edited((cs) => { cs.filter((c) => c.type === "PBLK")[4].payload[0] = 7; return cs; });
  async function* badPieces() { yield bad; }
  const t = await openArchiveStream(badPieces(), { dracoModule: draco });
  await t.complete;
  assert.throws(() => t.groupFrames(1), (e) => e.codeName === "CORRUPT");
});

test("the range-request reader loads a block with its PBLK chunks and gives the group frames", async () => {
  const log = [];
  const r = await openArchiveUrl("mem://groups.ssk", { dracoModule: draco, fetch: memoryFetch(wormGroups, log), firstRequestBytes: 4096 });
  const local = await open(wormGroups);
  assert.deepEqual(r.groups.map((g) => g.name), GROUPS.map((g) => g.name));
  assert.ok(!r.isLoaded(64));
  assert.deepEqual(await r.loadGroupFrames("liquid", 60, 70), local.groupFrames(2, 60, 70));
  assert.deepEqual(r.groupPositions(1, 65), local.groupPositions(1, 65));
  assert.deepEqual(await r.loadFrames(0, 3), local.frames(0, 3));
  // a block whose PBLK is missing: the file scanned in full gives openArchive's code
  const missing = edited((cs) => { cs.splice(cs.findIndex((c) => c.type === "PBLK"), 1); return cs; });
  const code = async (fn) => { try { await fn(); return "none"; } catch (e) { return e.codeName; } };
  assert.equal(await code(async () => {
    const m = await openArchiveUrl("mem://m.ssk", { dracoModule: draco, fetch: memoryFetch(missing), firstRequestBytes: 4096 });
    await m.load(0);
  }), "CHUNK_ORDER");
});
