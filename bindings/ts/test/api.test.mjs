// The public API: caller limits, random access by frame, motion, errors' offsets.
import { test } from "node:test";
import assert from "node:assert/strict";
import { openArchive, ErrorCode, LimitError, StretchSkinError } from "../dist/src/index.js";
import { manifest, readVector } from "./vectors.mjs";

const worm = readVector(manifest().find((r) => r.path === "valid/worm-100.ssk"));
const scaled = readVector(manifest().find((r) => r.path === "valid/worm-scaled.ssk"));

test("a caller's lower limit gives LIMIT; a limit above the hard one is refused", async () => {
  await assert.rejects(openArchive(worm, { limits: { maxVertices: 100 } }), (e) => e instanceof LimitError && e.code === 7);
  await assert.rejects(openArchive(worm, { limits: { maxChunkLength: 1000 } }), (e) => e.code === ErrorCode.LIMIT);
  await assert.rejects(openArchive(worm, { limits: { maxBones: 5000 } }), RangeError);
  const a = await openArchive(worm, { limits: { maxBlockFrames: 32 } });
  assert.equal(a.frameCount, 100);
  await assert.rejects(openArchive(worm, { limits: { maxBlockFrames: 16 } }), (e) => e.code === 7);
});

test("random access gives the same frames as sequential decoding", async () => {
  const seq = await openArchive(worm);
  const all = seq.frames();
  const per = seq.rig.vertexCount * 3;
  const rnd = await openArchive(worm);
  for (const f of [99, 0, 64, 63, 31, 96, 32, 1, 95, 33]) {
    assert.deepEqual(rnd.positions(f), all.subarray(f * per, (f + 1) * per), `frame ${f}`);
  }
  assert.throws(() => rnd.positions(100), RangeError);
  assert.throws(() => rnd.positions(-1), RangeError);
  assert.throws(() => rnd.positions(1.5), TypeError);
});

test("motion(i): unit rotations, scales with Scale_Mode 1, matrices = [A | t - A p]", async () => {
  const a = await openArchive(scaled, { verify: true });
  const B = a.rig.boneCount;
  const m = a.motion(7);
  assert.equal(m.rotations.length, 4 * B);
  assert.equal(m.matrices.length, 12 * B);
  assert.ok(m.scales && m.scales.length === 3 * B);
  for (let j = 0; j < B; j++) {
    const q = m.rotations.subarray(4 * j, 4 * j + 4);
    assert.ok(Math.abs(Math.hypot(...q) - 1) < 1e-12);
    // pivot maps to t_j: M_j [p_j; 1] = t_j
    const M = m.matrices.subarray(12 * j, 12 * j + 12), p = a.rig.pivots.subarray(3 * j, 3 * j + 3);
    for (let r = 0; r < 3; r++) {
      const v = M[4 * r] * p[0] + M[4 * r + 1] * p[1] + M[4 * r + 2] * p[2] + M[4 * r + 3];
      assert.ok(Math.abs(v - m.translations[3 * j + r]) < 1e-9);
    }
  }
  assert.equal((await openArchive(worm)).motion(0).scales, null);
});

test("errors carry the code, its name and the byte offset", async () => {
  const bad = worm.slice();
  bad[20] ^= 1;                              // inside META's payload: its CRC no longer matches
  await assert.rejects(openArchive(bad), (e) => {
    assert.ok(e instanceof StretchSkinError);
    assert.equal(e.code, 5);
    assert.equal(e.codeName, "CHECKSUM");
    assert.equal(typeof e.offset, "number");
    assert.match(e.message, /^\[CHECKSUM\] chunk META: CRC-32 stored 0x[0-9a-f]{8}, computed 0x[0-9a-f]{8} \(at byte offset \d+\)$/);
    return true;
  });
});
