// Streaming: an archive opens from its first bytes and frames become playable block by block; a
// large ancillary chunk passes without being kept.
import { test } from "node:test";
import assert from "node:assert/strict";
import { openArchive, openArchiveStream, StretchSkinError } from "../dist/src/index.js";
import { assemble, chunksOf } from "./residual-writer.mjs";
import { manifest, readVector } from "./vectors.mjs";

const row = manifest().find((r) => r.path === "valid/worm-100.ssk");

/** A ReadableStream giving `bytes` in pieces of `size`, pausing between them. */
function slowStream(bytes, size, gate) {
  let at = 0;
  return new ReadableStream({
    async pull(ctl) {
      if (gate) await gate(at);
      if (at >= bytes.length) return ctl.close();
      ctl.enqueue(bytes.slice(at, at + size));
      at += size;
    },
  });
}

test("worm-100 plays while it downloads", async () => {
  const bytes = readVector(row);
  const full = await openArchive(bytes);
  const seen = [];
  let release;
  const held = new Promise((r) => (release = r));
  // hold the stream at the start of the last block until the test has decoded earlier frames
  const lastBlock = full.stream.blockOffsets[full.stream.blockCount - 1];
  const s = await openArchiveStream(slowStream(bytes, 997, async (at) => { if (at + 997 > lastBlock) await held; }), {
    onProgress: (n, _t, a) => a && seen.push(a.framesAvailable),
  });
  assert.equal(s.frameCount, full.frameCount);
  const deadline = Date.now() + 10000;
  while (s.framesAvailable < full.stream.firstFrames[1] && Date.now() < deadline) {
    await new Promise((r) => setTimeout(r, 1));
  }
  assert.ok(s.framesAvailable >= full.stream.firstFrames[1], "the first block arrived");
  assert.ok(s.framesAvailable < s.frameCount, "some frames not yet there");
  assert.deepEqual(s.positions(0), full.positions(0));
  assert.throws(() => s.positions(s.frameCount - 1), RangeError);
  release();
  await s.complete;
  assert.equal(s.framesAvailable, s.frameCount);
  assert.deepEqual(s.positions(s.frameCount - 1), full.positions(full.frameCount - 1));
  assert.ok(seen.some((n) => n > 0 && n < s.frameCount), `frames grew block by block: ${seen}`);
});

test("a stream cut off in a block rejects `complete` with TRUNCATED", async () => {
  const bytes = readVector(row);
  const s = await openArchiveStream(slowStream(bytes.subarray(0, bytes.length - 100), 4096));
  await assert.rejects(s.complete, (e) => e instanceof StretchSkinError && e.code === 4);
  assert.ok(s.framesAvailable > 0);
});

test("a stream cut off before the first block rejects the open with TRUNCATED", async () => {
  const bytes = readVector(row);
  const full = await openArchive(bytes);
  const cut = full.stream.blockOffsets[0] - 3;
  await assert.rejects(openArchiveStream(slowStream(bytes.subarray(0, cut), 512)),
    (e) => e instanceof StretchSkinError && e.code === 4);
});

test("a large ancillary chunk is read through, not kept: CRC checked, frames as from memory", async () => {
  const { header, chunks } = chunksOf(readVector(row));
  const pad = (n, seed) => ({ type: "zpad", payload: Uint8Array.from({ length: n }, (_, i) => (i * seed) & 0xff) });
  const at = (cs, t, k) => cs.map((c, i) => [c, i]).filter(([c]) => c.type === t)[k][1];
  let cs = [...chunks];
  cs.splice(at(cs, "FBLK", 0), 0, pad(300000, 7));
  cs.splice(at(cs, "FBLK", 2), 0, pad(200001, 13), pad(100, 3));
  const bytes = assemble(header, cs);
  const full = await openArchive(bytes);
  for (const size of [4093, 1 << 16, 1 << 20]) {
    const s = await openArchiveStream(slowStream(bytes, size));
    await s.complete;
    assert.deepEqual(s.frames(), full.frames(), `pieces of ${size}`);
    const kept = s._segments.reduce((a, g) => a + g.got.length, 0);
    assert.equal(kept, bytes.length - 300012 - 200013, `kept ${kept} bytes, pieces of ${size}`);
  }
  // one payload byte of the large chunk changed, its CRC not: CHECKSUM, as from memory
  const bad = bytes.slice();
  bad[full.chunks.find((c) => c.type === "zpad").offset + 8 + 250000] ^= 1;
  await assert.rejects(openArchive(bad), (e) => e.codeName === "CHECKSUM");
  await assert.rejects(openArchiveStream(slowStream(bad, 4093)), (e) => e.codeName === "CHECKSUM" && /chunk zpad/.test(e.message));
  // cut inside it: TRUNCATED with openArchive's message
  const cut = bytes.subarray(0, full.chunks.find((c) => c.type === "zpad").offset + 100000);
  const want = await openArchive(cut).catch((e) => e);
  await assert.rejects(openArchiveStream(slowStream(cut, 4093)), (e) => e.codeName === "TRUNCATED" && e.message === want.message);
});
