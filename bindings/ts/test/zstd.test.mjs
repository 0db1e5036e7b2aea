// zstd frames (spec sections 1 and 12, specification 1.2): the checks before decompression in
// their order, the content checksum verified by libzstd (one-shot and streaming), the streaming
// reader giving the one-shot bytes.
import { test } from "node:test";
import assert from "node:assert/strict";
import { ArrayCursor, FrameStream, checkFrame, decompressExact, loadZstd } from "../dist/src/zstd.js";
import { MAX_ZSTD_WINDOW, VERSION_MINOR_CHECKSUM, resolveLimits } from "../dist/src/layout.js";
import { CorruptError, LimitError } from "../dist/src/index.js";
import { manifest, readVector } from "./vectors.mjs";

await loadZstd();
const limits = resolveLimits();

/** The SKIN chunk's zstd frame of a valid vector and its expected size (N K (Index_Size + Weight_Size)). */
function skinFrame(path) {
  const b = readVector(manifest().find((r) => r.path === path));
  const dv = new DataView(b.buffer, b.byteOffset, b.byteLength);
  for (let o = 12; o + 8 <= b.length; o += 12 + dv.getUint32(o + 4, true)) {
    if (String.fromCharCode(...b.subarray(o, o + 4)) !== "SKIN") continue;
    const p = b.subarray(o + 8, o + 8 + dv.getUint32(o + 4, true));
    const frame = p.slice(4);
    const fhd = frame[4];
    const single = (fhd >> 5) & 1, fcsBytes = [single, 2, 4, 8][fhd >> 6];
    const at = 5 + (single ? 0 : 1);
    let fcs = 0;
    for (let i = 0; i < fcsBytes; i++) fcs += frame[at + i] * 2 ** (8 * i);
    if (fhd >> 6 === 1) fcs += 256;
    return { frame, expected: fcs };
  }
  throw new Error("no SKIN chunk");
}

const spec = (expected, over = {}) => ({ expected, offset: 1000, where: "TEST", limits, minor: VERSION_MINOR_CHECKSUM, ...over });
const corrupt = (pattern) => (e) => e instanceof CorruptError && pattern.test(e.message) && e.offset >= 1000;

/** A frame with raw blocks: `fhd` Frame_Header_Descriptor, optional window descriptor, FCS, data. */
function rawFrame({ fhd, wd, fcs, data, dict = [] }) {
  const fcsBytes = [((fhd >> 5) & 1), 2, 4, 8][fhd >> 6];
  const head = [0x28, 0xb5, 0x2f, 0xfd, fhd, ...(wd === undefined ? [] : [wd]), ...dict];
  const v = fhd >> 6 === 1 ? fcs - 256 : fcs;
  for (let i = 0; i < fcsBytes; i++) head.push(Math.floor(v / 2 ** (8 * i)) & 0xff);
  const block = (data.length << 3) | 1;          // raw, last
  return new Uint8Array([...head, block & 0xff, (block >> 8) & 0xff, block >> 16, ...data]);
}

test("the valid vectors' frames have their checksum, and it is verified: one bit of it flipped is CORRUPT", () => {
  const { frame, expected } = skinFrame("valid/worm-100.ssk");
  assert.equal((frame[4] >> 2) & 1, 1, "Content_Checksum_Flag");
  const good = decompressExact(frame, spec(expected));
  assert.equal(good.length, expected);
  for (const k of [1, 2, 3, 4]) {
    const bad = frame.slice();
    bad[bad.length - k] ^= 0x10;
    assert.throws(() => decompressExact(bad, spec(expected)), corrupt(/does not decompress/));
    const s = new FrameStream(bad, spec(expected));
    assert.throws(() => { s.skip(expected); s.finish(); }, corrupt(/does not decompress/));
  }
});

test("a FrameStream reads the one-shot bytes, in reads of any size", () => {
  const { frame, expected } = skinFrame("valid/worm-100.ssk");
  const whole = decompressExact(frame, spec(expected));
  for (const k of [1, 7, 4093, 1 << 17, expected]) {
    const s = new FrameStream(frame, spec(expected)), c = new ArrayCursor(whole);
    for (let at = 0; at < expected; at += k) {
      const n = Math.min(k, expected - at);
      assert.deepEqual(s.read(n), c.read(n), `reads of ${k} at ${at}`);
    }
    s.finish();
    assert.equal(s.position, expected);
  }
  const s = new FrameStream(frame, spec(expected));
  assert.throws(() => s.read(expected + 1), corrupt(/ends after \d+ of its/));
});

test("without the checksum a frame is CORRUPT from Version_Minor 2 on, accepted before", () => {
  const data = [1, 2, 3, 4, 5];
  const f = rawFrame({ fhd: 0x20, fcs: data.length, data });          // single segment, 1-byte FCS, no checksum
  assert.throws(() => checkFrame(f, spec(5)), corrupt(/no content checksum, required from specification 1\.2/));
  for (const minor of [0, 1]) assert.deepEqual(decompressExact(f, spec(5, { minor })), new Uint8Array(data));
});

test("the checks come in the order of specification 1.2", () => {
  const data = [9, 9];
  // expected size above the caller's limit: LIMIT before anything else (a broken magic here)
  assert.throws(() => checkFrame(new Uint8Array([0, 0, 0, 0, 0]), spec(10, { limits: resolveLimits({ maxDecompressed: 9 }) })),
    (e) => e instanceof LimitError);
  assert.throws(() => checkFrame(new Uint8Array([0x28, 0xb5, 0x2f, 0xfc, 0x20, 2]), spec(2)), corrupt(/magic/));
  assert.throws(() => checkFrame(rawFrame({ fhd: 0x28, fcs: 2, data }), spec(2)), corrupt(/reserved bit/));
  assert.throws(() => checkFrame(rawFrame({ fhd: 0x21, fcs: 2, data, dict: [7] }), spec(2)), corrupt(/dictionary 7/));
  assert.deepEqual(checkFrame(rawFrame({ fhd: 0x21, fcs: 2, data, dict: [0] }), spec(2, { minor: 1 })), undefined,
    "Dictionary_ID 0 is no dictionary");
  assert.throws(() => checkFrame(rawFrame({ fhd: 0x00, wd: 0, fcs: 0, data }), spec(2)), corrupt(/no Frame_Content_Size/));
  // a window of 2^24 (exponent 14) with a wrong FCS: the FCS first, then the window
  const big = rawFrame({ fhd: 0x40, wd: 14 << 3, fcs: 300, data });
  assert.throws(() => checkFrame(big, spec(301)), corrupt(/declares 300 bytes, expected 301/));
  assert.throws(() => checkFrame(big, spec(300)), (e) => e instanceof LimitError && /Window_Size 16777216 exceeds 8388608/.test(e.message));
  // a window of exactly 2^23 passes that check and fails the checksum one (minor 2), then the end
  const edge = rawFrame({ fhd: 0x40, wd: 13 << 3, fcs: 300, data });
  assert.equal(2 ** (10 + 13), MAX_ZSTD_WINDOW);
  assert.throws(() => checkFrame(edge, spec(300)), corrupt(/no content checksum/));
  assert.throws(() => checkFrame(edge.subarray(0, edge.length - 1), spec(300, { minor: 1 })), corrupt(/frame ends inside a block/));
  // single segment: Window_Size is Frame_Content_Size
  const single = rawFrame({ fhd: 0xa0, fcs: MAX_ZSTD_WINDOW + 1, data });
  assert.throws(() => checkFrame(single, spec(MAX_ZSTD_WINDOW + 1)), (e) => e instanceof LimitError && /Window_Size 8388609/.test(e.message));
  // bytes after the frame
  const f = rawFrame({ fhd: 0x20, fcs: 2, data });
  assert.throws(() => checkFrame(new Uint8Array([...f, 0]), spec(2, { minor: 1 })), (e) => e instanceof CorruptError &&
    /1 bytes after it/.test(e.message) && e.offset === 1000 + f.length);
});

/** A frame of raw blocks with an 8 MiB window, so that libzstd's context holds an 8 MiB buffer:
 * 2^23 + 1 bytes of `data`, then a content checksum that is wrong (libzstd checks it last). */
function windowFrame() {
  const size = MAX_ZSTD_WINDOW + 1, data = new Uint8Array(size).map((_, i) => (i * 7) & 0xff);
  const parts = [Uint8Array.of(0x28, 0xb5, 0x2f, 0xfd, 0xc4, 13 << 3)];   // 8-byte FCS, checksum; 2^(10+13)
  const fcs = new Uint8Array(8);
  new DataView(fcs.buffer).setBigUint64(0, BigInt(size), true);
  parts.push(fcs);
  for (let at = 0; at < size; at += 1 << 17) {
    const n = Math.min(1 << 17, size - at), h = (n << 3) | (at + n >= size ? 1 : 0);
    parts.push(Uint8Array.of(h & 0xff, (h >> 8) & 0xff, h >> 16), data.subarray(at, at + n));
  }
  parts.push(Uint8Array.of(1, 2, 3, 4));
  const frame = new Uint8Array(parts.reduce((a, p) => a + p.length, 0));
  parts.reduce((at, p) => (frame.set(p, at), at + p.length), 0);
  return { frame, data, expected: size };
}

/** Memory outside the JS heap and its array buffers: the wasm heaps, which never shrink. */
const wasmBytes = () => { const m = process.memoryUsage(); return m.external - m.arrayBuffers; };

test("a stream that fails, or is closed midway, frees its context: failing again and again does not grow the heap", () => {
  const { frame, data, expected } = windowFrame();
  const once = new FrameStream(frame, spec(expected));
  assert.throws(() => once.finish(), corrupt(/does not decompress \(wrong content checksum\)/));
  const before = wasmBytes();
  for (let i = 0; i < 24; i++) {
    const s = new FrameStream(frame, spec(expected));
    if (i % 2) {
      assert.throws(() => s.finish(), corrupt(/wrong content checksum/));
      assert.throws(() => s.read(1), /closed/, "a failed stream reads no more");
    } else {
      assert.deepEqual(s.read(5), data.subarray(0, 5));
      s.close();
    }
  }
  // 24 contexts left behind would be 24 x 8 MiB
  assert.ok(wasmBytes() - before < 16 << 20, `the heap grew by ${wasmBytes() - before} bytes`);
});

test("a stream's bytes survive the wasm memory growing under it (other streams' windows)", () => {
  const { frame, data, expected } = windowFrame();
  const a = new FrameStream(frame, spec(expected));
  assert.deepEqual(a.read(3), data.subarray(0, 3));
  // each of these allocates its 8 MiB window at its first read
  const others = Array.from({ length: 12 }, () => new FrameStream(frame, spec(expected)));
  for (const s of others) s.skip(1);
  assert.deepEqual(a.read(1 << 18), data.subarray(3, 3 + (1 << 18)), "the piece read before the growth");
  for (const s of others) s.close();
  a.close();
});
