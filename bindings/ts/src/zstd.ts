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
let libzstd: Libzstd | undefined;
let ready: Promise<void> | undefined;

/**
 * Instantiate the zstd wasm modules (once); `openArchive` awaits it. zstddec/stream hands its
 * instance to `_init` (declared in its types), where it is taken for {@link FrameStream}: its
 * own generator copies every output piece to a new array (garbage that the JS engine lets grow
 * to tens of MB) and cannot free its context after a failure.
 */
export function loadZstd(): Promise<void> {
  if (!ready) {
    const d = new ZSTDDecoder(), s = new ZSTDStreamDecoder(), init = s._init;
    s._init = (r) => {
      libzstd = r.instance.exports as unknown as Libzstd;
      init(r);
    };
    ready = Promise.all([d.init(), s.init()]).then(() => {
      if (!libzstd) throw new Error("zstd: zstddec/stream was initialised before loadZstd, its instance is out of reach");
      decoder = d;
    });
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
const EMPTY: Uint8Array = new Uint8Array(0);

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

/**
 * The functions of libzstd's WebAssembly build in `zstddec/stream` that {@link FrameStream}
 * calls itself (its size_t is 32 bits: an error code, `(size_t)-code`, reads as `-code`).
 */
interface Libzstd {
  memory: WebAssembly.Memory;
  malloc(size: number): number;
  free(ptr: number): void;
  ZSTD_createDCtx(): number;
  ZSTD_freeDCtx(dctx: number): number;
  ZSTD_decompressStream(dctx: number, output: number, input: number): number;
}

/** libzstd's ZSTD_error_memory_allocation: the wasm heap could not grow, not a fault of the file. */
const ZSTD_ERROR_MEMORY = 64;
const ZSTD_ERRORS: Record<number, string> = { 20: "corrupted data", 22: "wrong content checksum" };

/** The wasm heap as bytes and words, views renewed when the memory has grown (its buffer changes). */
let heapBytes = new Uint8Array(0);
let heapWords = new DataView(heapBytes.buffer);
function heap(z: Libzstd): DataView {
  if (heapBytes.buffer !== z.memory.buffer) {
    heapBytes = new Uint8Array(z.memory.buffer);
    heapWords = new DataView(z.memory.buffer);
  }
  return heapWords;
}

/** What one stream holds in the wasm heap, freed by {@link FrameStream.close} or, for a stream
 * dropped unclosed, when it is collected. */
interface Held { dctx: number; mem: number }
const release = (h: Held) => { libzstd!.ZSTD_freeDCtx(h.dctx); libzstd!.free(h.mem); };
const unclosed = new FinalizationRegistry<Held>(release);

/** Compressed bytes copied into the wasm heap at a time, and decompressed bytes taken per call
 * (libzstd's block size, ZSTD_DStreamOutSize). */
const INPUT_SLICE = 1 << 16;
const OUTPUT_SLICE = 1 << 17;
/** ZSTD_inBuffer and ZSTD_outBuffer: { pointer, size, pos }, 4 bytes each. */
const BUFFER_STRUCT = 12;
const SIZE = 4, POS = 8;

/**
 * The decompressed bytes of one zstd frame, read front to back: libzstd's ZSTD_decompressStream
 * called on its own context, the compressed bytes copied in INPUT_SLICE at a time and the output
 * read from the wasm heap in place. Memory is the context, whose buffer is the frame's window (at
 * most 2^23 bytes, checked before; libzstd allocates it at the first call), and the two slices,
 * whatever the frame's size; no array is made per piece. The frame is checked as by {@link decompressExact} first; reads past what
 * it produces, and a failure of libzstd (corrupt data, a wrong checksum) are CORRUPT.
 * {@link finish} reads the rest, so that the checksum at the frame's end is verified. The context
 * is freed by {@link finish}, by a failure of the stream, or by {@link close} for a stream given up.
 */
export class FrameStream {
  /** Decompressed bytes read so far. */
  position = 0;
  private readonly z: Libzstd;
  private held: Held | undefined;
  /** The output not yet read: heap offsets at..end of the stream's output slice (offsets, not a
   * view: another stream's call may grow the memory and detach a view). */
  private at = 0;
  private end = 0;
  private fed = 0;
  private produced = 0;
  private ended = false;
  private scratch: Uint8Array = EMPTY;

  constructor(private readonly data: Uint8Array, private readonly s: FrameSpec) {
    checkFrame(data, s);
    if (!libzstd) throw new Error("zstd: await loadZstd() first");
    const z = this.z = libzstd;
    const dctx = z.ZSTD_createDCtx(), mem = dctx && z.malloc(2 * BUFFER_STRUCT + INPUT_SLICE + OUTPUT_SLICE);
    if (!mem) {
      if (dctx) z.ZSTD_freeDCtx(dctx);
      throw new Error("zstd: the wasm heap cannot hold another stream");
    }
    this.held = { dctx, mem };
    unclosed.register(this, this.held, this);
    const h = heap(z), inBuf = mem + 2 * BUFFER_STRUCT;
    h.setUint32(mem, inBuf, true);
    h.setUint32(mem + SIZE, 0, true);
    h.setUint32(mem + POS, 0, true);
    h.setUint32(mem + BUFFER_STRUCT, inBuf + INPUT_SLICE, true);
    h.setUint32(mem + BUFFER_STRUCT + SIZE, OUTPUT_SLICE, true);
  }

  private corrupt(m: string): CorruptError {
    this.close();
    return new CorruptError(`${this.s.where}: the zstd frame ${m}`, { offset: this.s.offset });
  }

  /** Decompress the next piece of output into the output slice (at..end); false at the frame's end. */
  private nextPiece(): boolean {
    const z = this.z;
    for (;;) {
      if (this.ended) return false;
      if (!this.held) throw new Error("zstd: the stream is closed");
      const { dctx, mem } = this.held, inStruct = mem, outStruct = mem + BUFFER_STRUCT;
      const inBuf = mem + 2 * BUFFER_STRUCT, outBuf = inBuf + INPUT_SLICE;
      let h = heap(z);
      if (h.getUint32(inStruct + POS, true) === h.getUint32(inStruct + SIZE, true) && this.fed < this.data.length) {
        const slice = this.data.subarray(this.fed, this.fed + INPUT_SLICE);
        heapBytes.set(slice, inBuf);
        h.setUint32(inStruct + SIZE, slice.length, true);
        h.setUint32(inStruct + POS, 0, true);
        this.fed += slice.length;
      }
      h.setUint32(outStruct + POS, 0, true);
      const ret = z.ZSTD_decompressStream(dctx, outStruct, inStruct);
      if (ret < 0) {
        if (-ret === ZSTD_ERROR_MEMORY) {
          this.close();
          throw new Error("zstd: the wasm heap cannot hold the frame's window");
        }
        throw this.corrupt(`does not decompress (${ZSTD_ERRORS[-ret] ?? `libzstd error ${-ret}`})`);
      }
      this.ended = ret === 0;    // "0 when a frame is completely decoded and fully flushed"
      h = heap(z);               // (the call may have grown the memory)
      const n = h.getUint32(outStruct + POS, true);
      if (n === 0) {
        // with room for output, libzstd produced nothing: it wants input the payload lacks
        const rest = h.getUint32(inStruct + SIZE, true) - h.getUint32(inStruct + POS, true);
        if (!this.ended && rest === 0 && this.fed === this.data.length) {
          throw this.corrupt(`ends after ${this.produced} of its ${this.s.expected} bytes`);
        }
        continue;
      }
      this.produced += n;
      if (this.produced > this.s.expected) throw this.corrupt(`produces more than its declared ${this.s.expected} bytes`);
      this.at = outBuf;
      this.end = outBuf + n;
      return true;
    }
  }

  /** Take `k` bytes: copied to `into` when it is given. */
  private take(k: number, into?: Uint8Array): void {
    for (let got = 0; got < k;) {
      if (this.at === this.end && !this.nextPiece()) {
        throw this.corrupt(`ends after ${this.produced} of its ${this.s.expected} bytes`);
      }
      const n = Math.min(k - got, this.end - this.at);
      if (into) {
        heap(this.z);
        into.set(heapBytes.subarray(this.at, this.at + n), got);
      }
      this.at += n;
      got += n;
    }
    this.position += k;
  }

  /** The next `k` bytes (a view valid until the next read of this stream). They are copied out
   * of the wasm heap, whose buffer another stream's call may replace. */
  read(k: number): Uint8Array {
    if (this.scratch.length < k) this.scratch = new Uint8Array(k);
    const out = this.scratch.subarray(0, k);
    this.take(k, out);
    return out;
  }

  /** Read and drop `k` bytes. */
  skip(k: number): void {
    this.take(k);
  }

  /** Read the frame to its end: the checksum verified, exactly the declared size produced; the
   * stream is closed. */
  finish(): void {
    while (this.nextPiece());
    if (this.produced !== this.s.expected) {
      throw this.corrupt(`produces ${this.produced} bytes, it declares ${this.s.expected}`);
    }
    this.close();
  }

  /** Free the stream's context and buffers (again: nothing); it reads no more. */
  close(): void {
    if (!this.held) return;
    release(this.held);
    unclosed.unregister(this);
    this.held = undefined;
    this.at = this.end = 0;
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
