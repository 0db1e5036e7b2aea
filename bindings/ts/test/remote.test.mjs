// Random access over HTTP range requests (src/remote.ts): a local Range server on 127.0.0.1
// (tools/range-server.mjs) counts what it sends while a 30 MB archive (the real worm's blocks
// repeated, by tools/make_remote_archive.py, written to a temporary folder) is opened and one
// frame in its middle decoded; the bytes are those of the parts named below and nothing else,
// and the frame is the local decoder's. Servers that break range access give a
// RemoteSourceError. Faults in a block, or at the end of the file, give the local decoder's code
// (a payload's fault from the block alone, chunks that disagree with the index by a scan of the
// file in full); so does every vector of the conformance manifest, and every proper prefix of a
// valid vector is TRUNCATED.
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { RemoteSourceError, StretchSkinError, openArchive, openArchiveUrl } from "../dist/src/index.js";
import { CHUNK_HEAD_SIZE, CHUNK_OVERHEAD, crc32 } from "../dist/src/layout.js";
import { rangeServer } from "../tools/range-server.mjs";
import { memoryFetch } from "./remote-fetch.mjs";
import { manifest, readVector } from "./vectors.mjs";

const ROOT = resolve(dirname(fileURLToPath(import.meta.url)), "..", "..", "..");
const PYTHON = process.env.PYTHON ?? join(ROOT, ".venv", "bin", "python");
const MB = 30;

let dir, file, bytes, local, mid;

before(async () => {
  dir = mkdtempSync(join(tmpdir(), "ssk-remote-"));
  file = join(dir, "big.ssk");
  const r = spawnSync(PYTHON, [join(ROOT, "tools", "make_remote_archive.py"), file, "--mb", String(MB), "--residual"],
    { encoding: "utf8" });
  assert.equal(r.status, 0, `make_remote_archive.py: ${r.stderr}`);
  bytes = new Uint8Array(readFileSync(file));
  local = await openArchive(bytes);
  mid = local.frameCount >> 1;
});

after(() => rmSync(dir, { recursive: true, force: true }));

/** The code of the StretchSkinError that `fn` throws (0 when it does not throw). */
async function codeOf(fn) {
  try {
    await fn();
    return 0;
  } catch (e) {
    if (e instanceof StretchSkinError) return e.code;
    throw e;
  }
}

const sameFloats = (a, b) => a.length === b.length && a.every((v, i) => Object.is(v, b[i]));

test("a middle frame of a 30 MB archive: only the head, the SEND chunk and its block are sent", async () => {
  const srv = await rangeServer({ "/big.ssk": file });
  try {
    assert.ok(bytes.length > 25e6 && local.hasResidual && local.stream.blockCount > 1000, `${bytes.length} bytes`);
    const r = await openArchiveUrl(srv.url("/big.ssk"));
    const head = local.stream.blockOffsets[0];          // header, META, BIND, BONE, SKIN, STRM, RSDL
    const atOpen = srv.stats.bytes, openRequests = srv.stats.requests;
    // the first 64 KiB, then up to block 0 (STRM's index says where it is), then SEND
    assert.equal(openRequests, 3);
    // the head and the first FBLK's chunk header (where the scan of the head stops), SEND
    assert.equal(atOpen, head + CHUNK_HEAD_SIZE + CHUNK_OVERHEAD);
    const b = r.blockOf(mid), [start, end] = r.blockRange(b);
    await r.load(mid);
    assert.deepEqual(srv.stats.ranges.at(-1), [start, end], "one request for the block");
    const block = end - start;
    assert.equal(block, local.chunks.filter((c) => c.offset >= start && c.offset < end)
      .reduce((a, c) => a + c.length + CHUNK_OVERHEAD, 0), "the block's bytes are its FBLK and RBLK chunks");
    assert.equal(srv.stats.bytes, head + CHUNK_HEAD_SIZE + CHUNK_OVERHEAD + block);
    assert.equal(r.bytesReceived, srv.stats.bytes);
    // the parts, from the local decoder's chunk table
    const part = (t) => local.chunks.filter((c) => c.type === t).reduce((a, c) => a + c.length + CHUNK_OVERHEAD, 0);
    const parts = { header: 12, META: part("META"), rig: part("BIND") + part("BONE") + part("SKIN"),
      index: part("STRM"), RSDL: part("RSDL"), block, SEND: CHUNK_OVERHEAD };
    assert.equal(parts.header + parts.META + parts.rig + parts.index + parts.RSDL, head);
    const wire = srv.wireBytes();
    assert.ok(wire - srv.stats.bytes <= 400 * srv.stats.requests, `HTTP headers: ${wire - srv.stats.bytes} bytes`);
    console.log(`# ${bytes.length} bytes, ${local.stream.blockCount} blocks; frame ${mid}: sent ${srv.stats.bytes} body bytes ` +
      `(${(srv.stats.bytes / bytes.length * 100).toFixed(3)}% of the file) in ${srv.stats.requests} requests, ${wire} on ` +
      `the wire; parts ${JSON.stringify(parts)} + the first FBLK's 8-byte chunk header`);
    // the frame is the local decoder's, bit for bit
    assert.ok(sameFloats(r.positions(mid), local.positions(mid)), "positions");
    assert.ok(sameFloats(r.skinPositions(mid), local.skinPositions(mid)), "skinPositions");
    assert.ok(sameFloats(r.residual(mid), local.residual(mid)), "residual");
    assert.deepEqual(r.motion(mid), local.motion(mid));
    assert.equal(r.bytesPerFrame(mid), local.bytesPerFrame(mid));
    // a frame of another block is not at hand until loaded
    const far = local.stream.firstFrames[b + 3];
    assert.equal(r.isLoaded(far), false);
    assert.throws(() => r.positions(far), /block \d+ is not loaded/);
    assert.ok(sameFloats(await r.loadFrames(far - 2, far + 2), local.frames(far - 2, far + 2)));
    assert.equal(srv.stats.requests, openRequests + 1 + 2, "a request for each block");
  } finally {
    await srv.close();
  }
});

test("blocks are fetched once while cached, least recently used dropped first", async () => {
  const log = [];
  const r = await openArchiveUrl("mem:big", { fetch: memoryFetch(bytes, log), cacheBlocks: 2 });
  await assert.rejects(openArchiveUrl("mem:big", { fetch: memoryFetch(bytes), cacheBytes: 0 }), RangeError);
  const first = (b) => local.stream.firstFrames[b];
  const fetched = () => log.length;
  const n0 = fetched();
  await Promise.all([r.load(first(10)), r.load(first(10) + 1), r.loadBlock(10)]);
  assert.equal(fetched(), n0 + 1, "concurrent loads of one block share one request");
  await r.loadBlock(11);
  await r.loadBlock(10);                 // cached: 10 is now the most recently used
  await r.loadBlock(12);                 // drops 11
  assert.equal(fetched(), n0 + 3);
  assert.ok(r.isLoaded(first(10)) && r.isLoaded(first(12)) && !r.isLoaded(first(11)));
  await r.loadBlock(11);
  assert.equal(fetched(), n0 + 4);
  assert.throws(() => r.loadBlock(local.stream.blockCount), RangeError);
  // a byte bound: the block in use is kept even when it alone is beyond it
  const s = await openArchiveUrl("mem:big", { fetch: memoryFetch(bytes, log), cacheBytes: 1 });
  await s.loadBlock(10);
  await s.loadBlock(11);
  assert.ok(s.isLoaded(first(11)) && !s.isLoaded(first(10)));
});

test("servers that break range access give a RemoteSourceError", async () => {
  const remoteError = (reason) => (e) => e instanceof RemoteSourceError && e.reason === reason;
  // a server without Range support: HTTP 200 and the whole file
  const plain = await rangeServer({ "/big.ssk": file }, { ignoreRange: true });
  try {
    await assert.rejects(openArchiveUrl(plain.url("/big.ssk")), (e) => remoteError("no-range")(e) &&
      /does not support range requests/.test(e.message) && e.status === 200);
    await assert.rejects(openArchiveUrl(plain.url("/missing.ssk")), remoteError("status"));
  } finally {
    await plain.close();
  }
  // bodies shorter or longer than the range their Content-Range names (no Content-Length)
  for (const delta of [-1, 1]) {
    const bad = await rangeServer({ "/big.ssk": file }, { bodyDelta: delta });
    try {
      await assert.rejects(openArchiveUrl(bad.url("/big.ssk")), (e) => remoteError("length")(e) && e.range[0] === 0);
    } finally {
      await bad.close();
    }
  }
  // answers altered on their way: a Content-Range that is not the range asked for, a file that
  // changes size after the open, a Content-Length that is not the range's
  const altered = (change) => async (url, init) => {
    const res = await memoryFetch(bytes)(url, init);
    const h = new Headers(res.headers);
    change(h, new Headers(init.headers).get("range"));
    return new Response(res.body, { status: res.status, headers: h });
  };
  await assert.rejects(openArchiveUrl("mem:", { fetch: altered((h) => h.set("content-range", "bytes 1-65536/" + bytes.length)) }),
    remoteError("range"));
  await assert.rejects(openArchiveUrl("mem:", { fetch: altered((h) => h.delete("content-range")) }),
    (e) => remoteError("range")(e) && /Access-Control-Expose-Headers/.test(e.message));
  await assert.rejects(openArchiveUrl("mem:", { fetch: altered((h) => h.set("content-length", "7")) }), remoteError("length"));
  let opened = false;
  const r = await openArchiveUrl("mem:", {
    fetch: altered((h) => { if (opened) h.set("content-range", h.get("content-range").replace(/\/\d+$/, "/" + (bytes.length + 1))); }),
  });
  opened = true;
  await assert.rejects(r.load(mid), remoteError("changed"));
  await assert.rejects(openArchiveUrl("mem:", { fetch: async () => { throw new TypeError("fetch failed"); } }),
    remoteError("network"));
});

/** A copy of the archive with `edit(copy, chunks)` applied; `fix(at, len)` recomputes the CRC of
 * the chunk at `at` whose payload is `len` bytes. */
function damaged(edit) {
  const copy = bytes.slice();
  const dv = new DataView(copy.buffer);
  const fix = (at) => {
    const len = dv.getUint32(at + 4, true);
    dv.setUint32(at + CHUNK_HEAD_SIZE + len, crc32(copy.subarray(at + CHUNK_HEAD_SIZE, at + CHUNK_HEAD_SIZE + len),
      crc32(copy.subarray(at, at + 4))), true);
  };
  const b = local.blockOf(mid), [fblk, rblk] = local.chunks.filter((c) => c.offset >= local.stream.blockOffsets[b]).slice(0, 2);
  return edit({ copy, dv, fix, fblk: fblk.offset, rblk: rblk.offset, fblkLength: fblk.length, rblkLength: rblk.length }) ?? copy;
}

test("a damaged block, or a damaged end of file, gives the local decoder's code", async () => {
  const strm = local.chunks.find((c) => c.type === "STRM").offset;
  const b = local.blockOf(mid), head = local.stream.blockOffsets[0], fblk = () => local.stream.blockOffsets[b];
  // [what, code, whether the remote reader scans the whole file for it, edit]: a fault of a
  // block's payload is found by decoding the block; chunks that disagree with the index, or an
  // end that is not SEND, make the reader scan the whole file, as openArchive does
  const cases = [
    ["a byte of the FBLK payload", 5, false, ({ copy, fblk }) => { copy[fblk + CHUNK_HEAD_SIZE + 20] ^= 1; }],
    ["a byte of the RBLK payload", 5, false, ({ copy, rblk }) => { copy[rblk + CHUNK_HEAD_SIZE + 30] ^= 1; }],
    ["FBLK Predictor 7 (CRC recomputed)", 3, false, ({ copy, fix, fblk }) => { copy[fblk + CHUNK_HEAD_SIZE + 8] = 7; fix(fblk); }],
    ["FBLK First_Frame + 1 (CRC recomputed)", 6, false, ({ dv, fix, fblk }) => {
      dv.setUint32(fblk + CHUNK_HEAD_SIZE, dv.getUint32(fblk + CHUNK_HEAD_SIZE, true) + 1, true); fix(fblk); }],
    ["RBLK Step -1 (CRC recomputed)", 6, false, ({ dv, fix, rblk }) => {
      dv.setFloat64(rblk + CHUNK_HEAD_SIZE + 8, -1, true); fix(rblk); }],
    ["RBLK made ancillary (rBLK, CRC recomputed)", 9, true, ({ copy, fix, rblk }) => { copy[rblk] = 0x72; fix(rblk); }],
    ["RBLK type byte not a letter", 6, true, ({ copy, rblk }) => { copy[rblk + 1] = 0x31; }],
    ["FBLK Length + 1", 6, true, ({ dv, fblk, fblkLength }) => { dv.setUint32(fblk + 4, fblkLength + 1, true); }],
    ["RBLK Length past the block's end", 6, true, ({ dv, rblk, rblkLength }) => {
      dv.setUint32(rblk + 4, rblkLength + 1000, true); }],
    ["Block_Offset of the middle block + 1 (CRC recomputed)", 6, true, ({ dv, fix }) => {
      const at = strm + CHUNK_HEAD_SIZE + 36 + 16 * local.blockOf(mid);
      dv.setUint32(at, dv.getUint32(at, true) + 1, true); fix(strm); }],
    ["the file cut in the middle block", 4, true, ({ copy, rblk }) => copy.subarray(0, rblk + 5)],
    ["the file cut in its last block", 4, true, ({ copy }) => copy.subarray(0, copy.length - 40)],
    ["one byte after SEND", 6, true, ({ copy }) => { const c = new Uint8Array(copy.length + 1); c.set(copy); return c; }],
    ["SEND's CRC", 5, true, ({ copy }) => { copy[copy.length - 1] ^= 1; }],
  ];
  for (const [what, code, full, edit] of cases) {
    const copy = damaged(edit);
    const localCode = await codeOf(async () => (await openArchive(copy)).positions(mid));
    const log = [];
    const remoteCode = await codeOf(async () => {
      const r = await openArchiveUrl("mem:", { fetch: memoryFetch(copy, log) });
      await r.load(mid);
      r.positions(mid);
    });
    assert.equal(localCode, code, `${what}: local`);
    assert.equal(remoteCode, localCode, `${what}: remote`);
    // a scan in full reads up to the fault at least (all of the file for its end)
    const fetched = log.reduce((a, [s, e]) => a + e - s, 0), [start, end] = [fblk(), local.stream.blockOffsets[b + 1]];
    assert.equal(fetched, full ? fetched : head + CHUNK_HEAD_SIZE + CHUNK_OVERHEAD + end - start, what);
    assert.equal(fetched > copy.length / 3, full, `${what}: ${fetched} of ${copy.length} bytes fetched`);
  }
  // over HTTP as well: a damaged block is CHECKSUM when its frame is loaded, and stays unloaded
  const path = join(dir, "damaged.ssk");
  writeFileSync(path, damaged(({ copy, fblk }) => { copy[fblk + CHUNK_HEAD_SIZE + 20] ^= 1; }));
  const srv = await rangeServer({ "/d.ssk": path });
  try {
    const r = await openArchiveUrl(srv.url("/d.ssk"));
    await assert.rejects(r.load(mid), (e) => e instanceof StretchSkinError && e.codeName === "CHECKSUM");
    assert.equal(r.isLoaded(mid), false);
    await r.load(0);
    assert.ok(sameFloats(r.positions(0), local.positions(0)), "the other blocks decode");
  } finally {
    await srv.close();
  }
});

test("every vector of the manifest gives its code through range requests, in any request size (the frames of every group)", async () => {
  for (const row of manifest()) {
    const v = readVector(row);
    for (const firstRequestBytes of [1, 16, 64 << 10]) {
      const log = [];
      let frames;
      const code = await codeOf(async () => {
        const r = await openArchiveUrl("mem:", { fetch: memoryFetch(v, log), firstRequestBytes, cacheBlocks: 1 });
        frames = [];
        for (let g = 0; g < r.groups.length; g++) frames.push(await r.loadGroupFrames(g));
      });
      assert.equal(code, row.expect === "ok" ? 0 : row.code, `${row.path} (first request ${firstRequestBytes} bytes)`);
      if (row.expect !== "ok") continue;
      const a = await openArchive(v);
      assert.equal(frames.length, a.groups.length, row.path);
      frames.forEach((got, g) => assert.ok(sameFloats(got, a.groupFrames(g)), `${row.path}: group ${g}`));
    }
  }
});

test("every proper prefix of a valid vector is TRUNCATED through range requests", async () => {
  for (const path of ["valid/minimal.ssk", "valid/residual-split.ssk"]) {
    const v = readVector(manifest().find((r) => r.path === path));
    for (let n = 0; n < v.length; n++) {
      const code = await codeOf(async () => {
        const r = await openArchiveUrl("mem:", { fetch: memoryFetch(v.subarray(0, n)), firstRequestBytes: 64 });
        await r.loadFrames();
      });
      assert.equal(code, 4, `${path}: the first ${n} bytes`);
    }
  }
});
