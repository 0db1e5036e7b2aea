/**
 * Playing an archive while it downloads (spec section 3, informative: "everything before the
 * first FBLK is needed once, then blocks arrive in frame order").
 *
 * `openArchiveStream(response)` reads a fetch Response, a ReadableStream or an async iterable
 * of byte chunks; it resolves as soon as META..STRM (and RSDL, for an archive with a residual
 * layer, and its PGRP chunks) have arrived and are decoded, which is known at the first FBLK's
 * chunk header, and keeps reading in the background: `framesAvailable` grows block by block (a
 * block counts once its FBLK and, with a residual layer, its RBLK and PBLK chunks have arrived:
 * they follow the FBLK), and the frames of every group come with it (`groupPositions`),
 * `complete` resolves once SEND has been read and checked (or rejects with the error that ended
 * the stream). Chunks are scanned with the same steps 1-6 as `openArchive`, interleaved with
 * the payload checks as the spec allows a streaming decoder. What arrives is kept, but for the
 * payload of a large ancillary chunk, which is read through (its CRC computed as it passes)
 * and dropped: the bytes kept are segments of the file between such chunks.
 */
import { Archive, BlockChunks, OpenOptions } from "./archive.js";
import { loadDraco } from "./bindpose.js";
import { CHUNK_CRC_SIZE, CHUNK_TYPE_SIZE, crc32, resolveLimits } from "./layout.js";
import { ChunkRef, ChunkScanner, chunkEnd, payloadOffset } from "./reader.js";
import { loadZstd } from "./zstd.js";

export type ByteSource = Response | ReadableStream<Uint8Array> | AsyncIterable<Uint8Array>;

export interface StreamOptions extends OpenOptions {
  /** Called after each received chunk of bytes with (bytes so far, total if known). */
  onProgress?: (received: number, total: number | undefined, archive: StreamingArchive | undefined) => void;
}

/** An archive whose frame blocks may still be arriving. */
export class StreamingArchive extends Archive {
  /** Resolves when the whole archive has arrived and its chunk table is checked. */
  complete!: Promise<void>;
  /** Bytes received so far. */
  received = 0;
  /** Set when the stream failed after the archive was opened. */
  error: unknown;
  /** @internal The bytes kept, set by openArchiveStream. */
  _segments!: Segment[];

  /** @internal */
  _grow(complete: boolean): void {
    this.checkBlocks(complete);
  }

  protected override blockChunks(block: number): BlockChunks | undefined {
    const c = super.blockChunks(block);
    if (!c) return undefined;
    // the segment holding the block's FBLK holds its RBLK and PBLK chunks too: nothing comes between them
    const at = c.fblk.offset;
    let seg = this._segments[0];
    for (const g of this._segments) if (g.base <= at) seg = g;
    return { ...c, bytes: seg.got.bytes(), base: seg.base };
  }
}

async function* chunksOf(src: ByteSource): AsyncGenerator<Uint8Array> {
  const stream = typeof Response !== "undefined" && src instanceof Response ? src.body : src;
  if (!stream) return;
  if (typeof (stream as ReadableStream).getReader === "function") {
    const reader = (stream as ReadableStream<Uint8Array>).getReader();
    try {
      for (;;) {
        const { done, value } = await reader.read();
        if (done) return;
        if (value && value.length) yield value;
      }
    } finally {
      reader.releaseLock();
    }
  } else {
    for await (const c of stream as AsyncIterable<Uint8Array>) yield c;
  }
}

/** Bytes received, in a buffer that doubles as they arrive. */
class Received {
  private buf: Uint8Array;
  length = 0;

  constructor(total: number | undefined) {
    // pre-size from Content-Length, but never trust it for more than 64 MiB (the buffer grows)
    this.buf = new Uint8Array(total && total > 0 ? Math.min(total, 64 << 20) : 1 << 16);
  }

  append(c: Uint8Array): void {
    if (this.length + c.length > this.buf.length) {
      let cap = this.buf.length * 2;
      while (cap < this.length + c.length) cap *= 2;
      const nb = new Uint8Array(cap);
      nb.set(this.buf.subarray(0, this.length));
      this.buf = nb;
    }
    this.buf.set(c, this.length);
    this.length += c.length;
  }

  readonly bytes = () => this.buf.subarray(0, this.length);
}

/** Bytes kept from file offset `base` on, up to an ancillary chunk that was skipped. */
interface Segment {
  base: number;
  got: Received;
}

/** An ancillary chunk whose payload is larger than this is read through, not held (spec section 3:
 * its CRC is computed as its bytes pass). */
const SKIP_ABOVE = 1 << 16;

/** An ancillary chunk being read through: its CRC so far, the bytes of it still to come, and its
 * CRC field's bytes as they come. */
interface Skip {
  ref: ChunkRef;
  crc: number;
  left: number;
  stored: number[];
}

/** One download: its chunks, the bytes kept, the chunk scan over them. */
class Download {
  readonly segments: Segment[];
  private skip: Skip | undefined;
  received = 0;

  constructor(readonly it: AsyncGenerator<Uint8Array>, readonly scanner: ChunkScanner, readonly total: number | undefined,
              readonly opts: StreamOptions) {
    this.segments = [{ base: 0, got: new Received(total) }];
  }

  private get last(): Segment {
    return this.segments[this.segments.length - 1];
  }

  /** Take a piece of the stream and scan as far as it allows; `final` at the stream's end. The
   * piece is scanned SKIP_ABOVE bytes at a time, so that a larger chunk is never whole in the
   * buffer when the scan reaches it. */
  take(piece: Uint8Array | undefined, final: boolean): void {
    if (!piece) return this.scan(undefined, final);
    this.received += piece.length;
    for (let at = 0; at < piece.length; at += SKIP_ABOVE) {
      this.scan(piece.subarray(at, at + SKIP_ABOVE), final && at + SKIP_ABOVE >= piece.length);
    }
  }

  private scan(piece: Uint8Array | undefined, final: boolean): void {
    for (;;) {
      if (this.skip) {
        piece = this.skipThrough(piece);
        if (this.skip) {
          if (final) this.scanner.cutOff(this.skip.ref.length + CHUNK_CRC_SIZE - this.skip.left);
          return;
        }
      }
      if (piece) this.last.got.append(piece);
      piece = undefined;
      const seg = this.last;
      if (this.scanner.advance(seg.got.bytes(), final, seg.base)) return;
      const anc = this.scanner.pendingAncillary;
      if (!anc || anc.length <= SKIP_ABOVE) return;
      this.startSkip(anc);
    }
  }

  /** Read an ancillary chunk through from here: the bytes of it at hand leave the segment. */
  private startSkip(ref: ChunkRef): void {
    const seg = this.last, from = payloadOffset(ref) - seg.base;
    const have = seg.got.bytes().subarray(from);
    const payloadHave = have.subarray(0, Math.min(have.length, ref.length));
    const typeBytes = seg.got.bytes().subarray(ref.offset - seg.base, ref.offset - seg.base + CHUNK_TYPE_SIZE);
    this.skip = { ref, crc: crc32(payloadHave, crc32(typeBytes)), left: ref.length + CHUNK_CRC_SIZE - have.length, stored: [] };
    // (step 4 left it pending: fewer than Length + 4 of its bytes are in)
    this.skip.stored.push(...have.subarray(payloadHave.length));
    seg.got.length = ref.offset - seg.base;
    this.segments.push({ base: chunkEnd(ref), got: new Received(undefined) });
  }

  /** Feed `piece` to the chunk being read through; gives what follows the chunk. */
  private skipThrough(piece: Uint8Array | undefined): Uint8Array | undefined {
    const k = this.skip!;
    if (piece && k.left > 0) {
      const n = Math.min(k.left, piece.length);
      const payloadLeft = Math.max(0, k.left - CHUNK_CRC_SIZE);
      const p = piece.subarray(0, Math.min(n, payloadLeft));
      k.crc = crc32(p, k.crc);
      k.stored.push(...piece.subarray(p.length, n));
      k.left -= n;
      piece = piece.subarray(n);
    }
    if (k.left > 0) return piece;
    const stored = new DataView(Uint8Array.from(k.stored).buffer).getUint32(0, true);
    this.skip = undefined;
    this.scanner.skipped(stored, k.crc);
    return piece;
  }
}

/** Read until META..STRM, and RSDL and PGRP chunks when there are, are in: at the first FBLK's
 * chunk header (or the stream's end). */
async function readHead(d: Download): Promise<void> {
  for (;;) {
    const { done, value } = await d.it.next();
    d.take(done ? undefined : value, !!done);
    if (done || d.scanner.headComplete) return;
    d.opts.onProgress?.(d.received, d.total, undefined);
  }
}

/** Read the rest, block by block, into the opened archive, to the end of the stream (bytes after
 * SEND are CORRUPT). */
async function readRest(d: Download, a: StreamingArchive): Promise<void> {
  try {
    if (!d.scanner.done) {
      for (let r = await d.it.next(); !r.done; r = await d.it.next()) {
        d.take(r.value, false);
        a.received = d.received;
        a._grow(false);
        d.opts.onProgress?.(d.received, d.total, a);
      }
      d.take(undefined, true);
    }
    a._grow(true);
    d.opts.onProgress?.(d.received, d.total, a);
  } catch (e) {
    a.error = e;
    await stop(d);
    throw e;
  }
}

/** Stop the download. */
const stop = (d: Download) => d.it.return(undefined).catch(() => undefined);

/** Open an archive from a stream of bytes; resolves once the part before the first block is in. */
export async function openArchiveStream(src: ByteSource, opts: StreamOptions = {}): Promise<StreamingArchive> {
  const limits = resolveLimits(opts.limits);
  const [draco] = await Promise.all([loadDraco(opts), loadZstd()]);
  const lengthHeader = typeof Response !== "undefined" && src instanceof Response ? src.headers.get("content-length") : null;
  const total = lengthHeader ? Number(lengthHeader) : undefined;
  const d = new Download(chunksOf(src), new ChunkScanner(limits), total, opts);
  let a: StreamingArchive;
  try {
    await readHead(d);
    a = new StreamingArchive(draco, d.scanner, () => d.segments[d.segments.length - 1].got.bytes(), limits, opts.window);
  } catch (e) {
    await stop(d);
    throw e;
  }
  a._segments = d.segments;
  a.received = d.received;
  opts.onProgress?.(d.received, total, a);
  a.complete = readRest(d, a);
  a.complete.catch(() => undefined);   // the caller may not await it; the error is kept in `error`
  return a;
}
