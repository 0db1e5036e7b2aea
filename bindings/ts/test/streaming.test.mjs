// Streaming: an archive opens from its first bytes and frames become playable block by block.
import { test } from "node:test";
import assert from "node:assert/strict";
import { openArchive, openArchiveStream, StretchSkinError } from "../dist/src/index.js";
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
