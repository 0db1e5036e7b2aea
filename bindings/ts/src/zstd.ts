/**
 * One zstd frame, checked against the size the structure implies (spec section 1).
 *
 * "Wherever this document says what a zstd frame decompresses to, a decoder MUST check the
 * declared content size against that expectation before it decompresses, and MUST report
 * CORRUPT if they differ, if the payload holds anything after the frame, or if decompression
 * fails." The frame header and block headers are parsed here (RFC 8878 section 3.1.1), so the
 * frame's end is known before decompression. The frame is then decompressed by the reference
 * zstd library compiled to WebAssembly (the `zstddec` package: libzstd's one-shot
 * ZSTD_decompress into a buffer of exactly the expected size, which fails on a frame that
 * produces more, checks the content checksum when there is one, and reports corruption), so
 * this decoder accepts and rejects the same frames as the Python and C decoders (libzstd).
 * zstddec gives no error code: a failed ZSTD_decompress comes back as an empty array, so the
 * size of the result is what is checked.
 */
import { ZSTDDecoder } from "zstddec";
import { CorruptError, LimitError } from "./errors.js";
import { Limits } from "./layout.js";

let decoder: ZSTDDecoder | undefined;
let ready: Promise<void> | undefined;

/** Instantiate the zstd wasm module (once); `openArchive` awaits it. */
export function loadZstd(): Promise<void> {
  if (!ready) {
    const d = new ZSTDDecoder();
    ready = d.init().then(() => { decoder = d; });
  }
  return ready;
}

interface FrameInfo {
  contentSize: number;
  windowSize: number;
  frameEnd: number;
}

/** Parse the frame header and walk the block headers (RFC 8878 3.1.1). */
function frameInfo(d: Uint8Array, where: string, offset: number): FrameInfo {
  const bad = (m: string): never => { throw new CorruptError(`${where}: ${m}`, { offset }); };
  if (d.length < 6 || d[0] !== 0x28 || d[1] !== 0xb5 || d[2] !== 0x2f || d[3] !== 0xfd) {
    bad("expected a zstd frame (magic 28 b5 2f fd)");
  }
  const fhd = d[4];
  const fcsFlag = fhd >> 6, single = (fhd >> 5) & 1, reserved = (fhd >> 3) & 1;
  const checksum = (fhd >> 2) & 1, dictFlag = fhd & 3;
  if (reserved) bad("zstd frame header has its reserved bit set");
  let p = 5;
  let windowSize = 0;
  if (!single) {
    const wd = d[p++];
    const exp = wd >> 3, mant = wd & 7;
    const base = 2 ** (10 + exp);
    windowSize = base + (base / 8) * mant;
  }
  const dictBytes = [0, 1, 2, 4][dictFlag];
  let dictId = 0;
  for (let i = 0; i < dictBytes; i++) dictId += (d[p + i] ?? 0) * 2 ** (8 * i);
  p += dictBytes;
  if (dictId !== 0) bad(`the zstd frame needs dictionary ${dictId}`);
  const fcsBytes = fcsFlag === 0 ? single : 1 << fcsFlag;
  if (fcsBytes === 0) bad("the zstd frame header has no Frame_Content_Size");
  if (p + fcsBytes > d.length) bad("the zstd frame header is cut off");
  let fcs = 0;
  for (let i = 0; i < fcsBytes; i++) fcs += d[p + i] * 2 ** (8 * i);
  if (fcsFlag === 1) fcs += 256;
  p += fcsBytes;
  if (single) windowSize = fcs;
  // Blocks: 3-byte header, Last_Block bit 0, Block_Type bits 1-2, Block_Size bits 3-23.
  for (;;) {
    if (p + 3 > d.length) bad("the zstd frame ends inside a block header");
    const h = d[p] | (d[p + 1] << 8) | (d[p + 2] << 16);
    p += 3;
    const last = h & 1, btype = (h >> 1) & 3, bsize = h >>> 3;
    if (btype === 3) bad("a zstd block of the reserved type 3");
    p += btype === 1 ? 1 : bsize;
    if (p > d.length) bad("the zstd frame ends inside a block");
    if (last) break;
  }
  if (checksum) p += 4;
  if (p > d.length) bad("the zstd frame ends inside its checksum");
  return { contentSize: fcs, windowSize, frameEnd: p };
}

/** Decompress the one zstd frame `data`, which must declare and hold exactly `expected` bytes. */
export function decompressExact(data: Uint8Array, expected: number, offset: number, where: string,
                                limits: Limits): Uint8Array {
  if (expected > limits.maxDecompressed) {
    throw new LimitError(`${where}: ${expected} decompressed bytes exceed the limit ${limits.maxDecompressed}`,
      { offset });
  }
  const info = frameInfo(data, where, offset);
  if (info.contentSize !== expected) {
    throw new CorruptError(`${where}: the zstd frame declares ${info.contentSize} bytes, expected ${expected}`,
      { offset });
  }
  if (info.frameEnd !== data.length) {
    throw new CorruptError(
      `${where}: expected one zstd frame filling the payload, found ${data.length - info.frameEnd} bytes after it`,
      { offset: offset + info.frameEnd });
  }
  if (!decoder) throw new Error("zstd: await loadZstd() first");
  let out: Uint8Array;
  try {
    out = decoder.decode(data, expected);
  } catch (e) {
    throw new CorruptError(`${where}: the zstd frame does not decompress (${(e as Error).message})`, { offset });
  }
  if (out.length !== expected) {
    throw new CorruptError(`${where}: the zstd frame does not decompress to its declared ${expected} bytes`, { offset });
  }
  return out;
}
