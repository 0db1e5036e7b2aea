/**
 * One zstd frame, checked against the size the structure implies (spec sections 1 and 12).
 *
 * "Wherever this document says what a zstd frame decompresses to, a decoder MUST check the
 * declared content size against that expectation before it decompresses, and MUST report
 * CORRUPT if they differ, if the payload holds anything after the frame, or if decompression
 * fails." The frame header and block headers are parsed here (RFC 8878 section 3.1.1), so every
 * check of a frame is made before anything is decompressed, in this order: the expected size
 * against the caller's limit (LIMIT); the header (magic, reserved bit, no dictionary,
 * Frame_Content_Size present: CORRUPT); Frame_Content_Size against the expected size (CORRUPT);
 * Window_Size at most 2^23 (LIMIT); from Version_Minor 2 on, the content checksum present
 * (CORRUPT); the frame filling the payload exactly (CORRUPT). Then the frame is decompressed by
 * the reference zstd library compiled to WebAssembly (the `zstddec` package), which fails on a
 * frame that produces more than it declares and verifies the content checksum when there is one
 * (a mismatch is a failure), so this decoder accepts and rejects the same frames as the Python
 * and C decoders (libzstd).
 *
 * Two ways to decompress: {@link decompressExact}, libzstd's one-shot ZSTD_decompress into a
 * buffer of exactly the expected size (zstddec gives no error code: a failed ZSTD_decompress
 * comes back as an empty array, so the size of the result is what is checked); and
 * {@link FrameStream}, libzstd's ZSTD_decompressStream (`zstddec/stream`) read in bounded slices,
 * for frames too large to hold at once.
 */
import { ZSTDDecoder } from "zstddec";
import { ZSTDDecoder as ZSTDStreamDecoder } from "zstddec/stream";
import { CorruptError, LimitError } from "./errors.js";
import { Limits, MAX_ZSTD_WINDOW, VERSION_MINOR_CHECKSUM } from "./layout.js";

let decoder: ZSTDDecoder | undefined;
let streamDecoder: ZSTDStreamDecoder | undefined;
let ready: Promise<void> | undefined;

/** Instantiate the zstd wasm modules (once); `openArchive` awaits it. */
export function loadZstd(): Promise<void> {
  if (!ready) {
    const d = new ZSTDDecoder(), s = new ZSTDStreamDecoder();
    ready = Promise.all([d.init(), s.init()]).then(() => { decoder = d; streamDecoder = s; });
  }
  return ready;
}

/** Where a frame is and what it must hold. */
export interface FrameSpec {
  /** The decompressed size the structure implies. */
  expected: number;
  /** File offset of the frame's first byte. */
  offset: number;
  /** The structure, for messages ("FBLK 3"). */
  where: string;
  limits: Limits;
  /** Version_Minor of the file: from VERSION_MINOR_CHECKSUM on, the checksum is required. */
  minor: number;
}

const MAGIC = [0x28, 0xb5, 0x2f, 0xfd];

/**
 * Every check of spec section 1 that the frame's bytes allow before decompressing, in the order
 * of the module's header; throws the first failure.
 */
export function checkFrame(d: Uint8Array, s: FrameSpec): void {
  const { expected, offset, where, limits } = s;
  const bad = (m: string, at = offset): never => { throw new CorruptError(`${where}: ${m}`, { offset: at }); };
  if (expected > limits.maxDecompressed) {
    throw new LimitError(`${where}: ${expected} decompressed bytes exceed the limit ${limits.maxDecompressed}`, { offset });
  }
  // Frame header (RFC 8878 3.1.1.1): magic, Frame_Header_Descriptor, [Window_Descriptor],
  // [Dictionary_ID], [Frame_Content_Size].
  if (d.length < MAGIC.length + 1 || MAGIC.some((m, i) => d[i] !== m)) bad("expected a zstd frame (magic 28 b5 2f fd)");
  const fhd = d[MAGIC.length];
  const fcsFlag = fhd >> 6, single = (fhd >> 5) & 1, reserved = (fhd >> 3) & 1;
  const checksum = (fhd >> 2) & 1, dictFlag = fhd & 3;
  if (reserved) bad("zstd frame header has its reserved bit set");
  const dictBytes = [0, 1, 2, 4][dictFlag];
  const fcsBytes = fcsFlag === 0 ? single : 1 << fcsFlag;
  let p = MAGIC.length + 1;
  const headerEnd = p + (single ? 0 : 1) + dictBytes + fcsBytes;
  if (headerEnd > d.length) bad("the zstd frame header is cut off");
  let windowSize = 0;
  if (!single) {
    const wd = d[p++];
    const base = 2 ** (10 + (wd >> 3));
    windowSize = base + (base / 8) * (wd & 7);
  }
  let dictId = 0;
  for (let i = 0; i < dictBytes; i++) dictId += d[p + i] * 2 ** (8 * i);
  p += dictBytes;
  // "Dictionary_ID must be absent or 0"
  if (dictId !== 0) bad(`the zstd frame needs dictionary ${dictId}`);
  if (fcsBytes === 0) bad("the zstd frame header has no Frame_Content_Size");
  let fcs = 0;
  for (let i = 0; i < fcsBytes; i++) fcs += d[p + i] * 2 ** (8 * i);
  if (fcsFlag === 1) fcs += 256;
  p += fcsBytes;
  if (fcs !== expected) bad(`the zstd frame declares ${fcs} bytes, expected ${expected}`);
  // "for a single-segment frame Window_Size is its Frame_Content_Size"
  if (single) windowSize = fcs;
  if (windowSize > MAX_ZSTD_WINDOW) {
    throw new LimitError(`${where}: the zstd frame's Window_Size ${windowSize} exceeds ${MAX_ZSTD_WINDOW} bytes`, { offset });
  }
  if (!checksum && s.minor >= VERSION_MINOR_CHECKSUM) {
    bad(`the zstd frame has no content checksum, required from specification 1.${VERSION_MINOR_CHECKSUM} ` +
      `(the file is version 1.${s.minor})`);
  }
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
  if (p !== d.length) {
    bad(`expected one zstd frame filling the payload, found ${d.length - p} bytes after it`, offset + p);
  }
}

/** Decompress the one zstd frame `data`, which must declare and hold exactly `s.expected` bytes. */
export function decompressExact(data: Uint8Array, s: FrameSpec): Uint8Array {
  checkFrame(data, s);
  if (!decoder) throw new Error("zstd: await loadZstd() first");
  let out: Uint8Array;
  try {
    out = decoder.decode(data, s.expected);
  } catch (e) {
    throw new CorruptError(`${s.where}: the zstd frame does not decompress (${(e as Error).message})`, { offset: s.offset });
  }
  if (out.length !== s.expected) {
    throw new CorruptError(`${s.where}: the zstd frame does not decompress to its declared ${s.expected} bytes ` +
      "(corrupt data or a wrong checksum)", { offset: s.offset });
  }
  return out;
}

/** Compressed bytes handed to libzstd at a time (each slice is copied into its heap). */
const INPUT_SLICE = 1 << 20;
const EMPTY: Uint8Array = new Uint8Array(0);

/**
 * The decompressed bytes of one zstd frame, read front to back in pieces of at most libzstd's
 * block size (128 KiB): memory is the window (at most 2^23 bytes, checked before) and a block,
 * whatever the frame's size. The frame is checked as by {@link decompressExact} first; reads past
 * what it produces, and a failure of libzstd (corrupt data, a wrong checksum) are CORRUPT.
 * {@link finish} reads the rest, so that the checksum at the frame's end is verified and libzstd
 * frees its context.
 *
 * zstddec's streaming generator reports no error: after a failure libzstd returns without
 * consuming input or producing output, and the generator calls it again. A call that produces
 * nothing and leaves input unconsumed is therefore the failure; it is seen as a second empty
 * output before the generator asks for more input. The generator is then abandoned, and its
 * context (about the window's size) stays in the wasm heap: zstddec gives no way to free it.
 */
export class FrameStream {
  /** Decompressed bytes read so far. */
  position = 0;
  private readonly pieces: Generator<Uint8Array>;
  private piece: Uint8Array = EMPTY;
  private at = 0;
  private produced = 0;
  private pulls = 0;
  private emptyAt = -1;
  private scratch: Uint8Array = EMPTY;

  constructor(private readonly data: Uint8Array, private readonly s: FrameSpec) {
    checkFrame(data, s);
    if (!streamDecoder) throw new Error("zstd: await loadZstd() first");
    this.pieces = streamDecoder.decodeStreaming(this.input());
  }

  private *input(): Generator<Uint8Array> {
    for (let i = 0; i < this.data.length; i += INPUT_SLICE) {
      this.pulls++;
      yield this.data.subarray(i, i + INPUT_SLICE);
    }
  }

  private corrupt(m: string): CorruptError {
    return new CorruptError(`${this.s.where}: the zstd frame ${m}`, { offset: this.s.offset });
  }

  /** The next piece of output, or undefined at the frame's end. */
  private nextPiece(): Uint8Array | undefined {
    for (;;) {
      let r: IteratorResult<Uint8Array>;
      try {
        r = this.pieces.next();
      } catch (e) {
        throw this.corrupt(`does not decompress (${(e as Error).message})`);
      }
      if (r.done) return undefined;
      const out = r.value;
      if (out.length > 0) {
        this.produced += out.length;
        if (this.produced > this.s.expected) throw this.corrupt(`produces more than its declared ${this.s.expected} bytes`);
        this.emptyAt = -1;
        return out;
      }
      if (this.emptyAt === this.pulls) throw this.corrupt("does not decompress (corrupt data or a wrong checksum)");
      this.emptyAt = this.pulls;
    }
  }

  /** The next `k` bytes (a view valid until the next read). */
  read(k: number): Uint8Array {
    if (this.piece.length - this.at >= k) {
      this.at += k;
      this.position += k;
      return this.piece.subarray(this.at - k, this.at);
    }
    if (this.scratch.length < k) this.scratch = new Uint8Array(k);
    for (let got = 0; got < k;) {
      if (this.at === this.piece.length) {
        const p = this.nextPiece();
        if (!p) throw this.corrupt(`ends after ${this.produced} of its ${this.s.expected} bytes`);
        this.piece = p;
        this.at = 0;
      }
      const n = Math.min(k - got, this.piece.length - this.at);
      this.scratch.set(this.piece.subarray(this.at, this.at + n), got);
      this.at += n;
      got += n;
    }
    this.position += k;
    return this.scratch.subarray(0, k);
  }

  /** Read and drop `k` bytes. */
  skip(k: number): void {
    for (let left = k; left > 0;) {
      if (this.at === this.piece.length) {
        const p = this.nextPiece();
        if (!p) throw this.corrupt(`ends after ${this.produced} of its ${this.s.expected} bytes`);
        this.piece = p;
        this.at = 0;
      }
      const n = Math.min(left, this.piece.length - this.at);
      this.at += n;
      left -= n;
    }
    this.position += k;
  }

  /** Read the frame to its end: the checksum verified, exactly the declared size produced. */
  finish(): void {
    while (this.nextPiece());
    if (this.produced !== this.s.expected) {
      throw this.corrupt(`produces ${this.produced} bytes, it declares ${this.s.expected}`);
    }
    this.piece = EMPTY;
    this.at = 0;
  }
}

/** Decompressed bytes read front to back: a {@link FrameStream}, or a whole frame in memory. */
export interface ByteCursor {
  /** The next `k` bytes (a view valid until the next read). */
  read(k: number): Uint8Array;
  /** Read and drop `k` bytes. */
  skip(k: number): void;
}

/** A {@link ByteCursor} over bytes in memory, from `position` on. */
export class ArrayCursor implements ByteCursor {
  constructor(private readonly data: Uint8Array, public position = 0) {}

  read(k: number): Uint8Array {
    this.position += k;
    return this.data.subarray(this.position - k, this.position);
  }

  skip(k: number): void {
    this.position += k;
  }
}
