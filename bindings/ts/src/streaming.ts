/**
 * Playing an archive while it downloads (spec section 3, informative: "everything before the
 * first FBLK is needed once, then blocks arrive in frame order").
 *
 * `openArchiveStream(response)` reads a fetch Response, a ReadableStream or an async iterable
 * of byte chunks; it resolves as soon as META..STRM (and RSDL, for an archive with a residual
 * layer) have arrived and are decoded, which is known at the first FBLK's chunk header, and
 * keeps reading in the background: `framesAvailable` grows block by block (a block counts once
 * its FBLK and, with a residual layer, its RBLK have arrived: the RBLK follows its FBLK),
 * `complete` resolves once SEND has been read and checked (or rejects with the error that ended
 * the stream). Chunks are scanned with the same steps 1-6 as `openArchive`, interleaved with
 * the payload checks as the spec allows a streaming decoder.
 */
import { Archive, OpenOptions } from "./archive.js";
import { loadDraco } from "./bindpose.js";
import { resolveLimits } from "./layout.js";
import { ChunkScanner } from "./reader.js";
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

  /** @internal */
  _grow(complete: boolean): void {
    this.checkBlocks(complete);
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

/** The bytes received so far, in a buffer that doubles as they arrive. */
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

/** One download: its chunks, what has arrived, the chunk scan over it. */
interface Download {
  it: AsyncGenerator<Uint8Array>;
  got: Received;
  scanner: ChunkScanner;
  total: number | undefined;
  opts: StreamOptions;
}

/** Read until META..STRM, and RSDL when there is one, are in (or the stream ends). */
async function readHead(d: Download): Promise<void> {
  for (;;) {
    const { done, value } = await d.it.next();
    if (done) {
      d.scanner.advance(d.got.bytes(), true);
      return;
    }
    d.got.append(value);
    d.scanner.advance(d.got.bytes(), false);
    if (d.scanner.headComplete) return;
    d.opts.onProgress?.(d.got.length, d.total, undefined);
  }
}

/** Read the rest, block by block, into the opened archive, to the end of the stream (bytes after
 * SEND are CORRUPT). */
async function readRest(d: Download, a: StreamingArchive): Promise<void> {
  try {
    if (!d.scanner.done) {
      for (let r = await d.it.next(); !r.done; r = await d.it.next()) {
        d.got.append(r.value);
        a.received = d.got.length;
        d.scanner.advance(d.got.bytes(), false);
        a._grow(false);
        d.opts.onProgress?.(d.got.length, d.total, a);
      }
      d.scanner.advance(d.got.bytes(), true);
    }
    a._grow(true);
    d.opts.onProgress?.(d.got.length, d.total, a);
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
  const d: Download = { it: chunksOf(src), got: new Received(total), scanner: new ChunkScanner(limits), total, opts };
  let a: StreamingArchive;
  try {
    await readHead(d);
    a = new StreamingArchive(draco, d.scanner, d.got.bytes, limits, opts.window);
  } catch (e) {
    await stop(d);
    throw e;
  }
  a.received = d.got.length;
  opts.onProgress?.(d.got.length, total, a);
  a.complete = readRest(d, a);
  a.complete.catch(() => undefined);   // the caller may not await it; the error is kept in `error`
  return a;
}
