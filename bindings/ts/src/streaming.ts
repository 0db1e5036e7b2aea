/**
 * Playing an archive while it downloads (spec section 3, informative: "everything before the
 * first FBLK is needed once, then blocks arrive in frame order").
 *
 * `openArchiveStream(response)` reads a fetch Response, a ReadableStream or an async iterable
 * of byte chunks; it resolves as soon as META..STRM have arrived and are decoded, and keeps
 * reading in the background: `framesAvailable` grows block by block, `complete` resolves once
 * SEND has been read and checked (or rejects with the error that ended the stream). Chunks are
 * scanned with the same steps 1-6 as `openArchive`, interleaved with the payload checks as the
 * spec allows a streaming decoder.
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

/** Open an archive from a stream of bytes; resolves once the part before the first block is in. */
export async function openArchiveStream(src: ByteSource, opts: StreamOptions = {}): Promise<StreamingArchive> {
  const limits = resolveLimits(opts.limits);
  const [draco] = await Promise.all([loadDraco(opts), loadZstd()]);
  const lengthHeader = typeof Response !== "undefined" && src instanceof Response ? src.headers.get("content-length") : null;
  const total = lengthHeader ? Number(lengthHeader) : undefined;
  // pre-size from Content-Length, but never trust it for more than 64 MiB (the buffer grows)
  let buf = new Uint8Array(total && total > 0 ? Math.min(total, 64 << 20) : 1 << 16);
  let len = 0;
  const scanner = new ChunkScanner(limits);
  const bytes = () => buf.subarray(0, len);
  const it = chunksOf(src);
  let archive: StreamingArchive | undefined;

  const append = (c: Uint8Array) => {
    if (len + c.length > buf.length) {
      let cap = buf.length * 2;
      while (cap < len + c.length) cap *= 2;
      const nb = new Uint8Array(cap);
      nb.set(buf.subarray(0, len));
      buf = nb;
    }
    buf.set(c, len);
    len += c.length;
  };
  // Read until META..STRM are in (or the stream ends).
  try {
    await readHead();
  } catch (e) {
    await it.return(undefined).catch(() => undefined);     // stop the download
    throw e;
  }
  async function readHead() {
    for (;;) {
      const { done, value } = await it.next();
      if (done) {
        scanner.advance(bytes(), true);
        break;
      }
      append(value);
      scanner.advance(bytes(), false);
      if (scanner.headComplete) break;
      opts.onProgress?.(len, total, undefined);
    }
  }
  try {
    archive = new StreamingArchive(draco, scanner, bytes, limits);
  } catch (e) {
    await it.return(undefined).catch(() => undefined);
    throw e;
  }
  archive.received = len;
  const a = archive;
  opts.onProgress?.(len, total, a);
  a.complete = (async () => {
    try {
      if (!scanner.done) {
        for (;;) {
          const { done, value } = await it.next();
          if (done) {
            scanner.advance(bytes(), true);
            a._grow(true);
            break;
          }
          append(value);
          a.received = len;
          scanner.advance(bytes(), false);
          a._grow(false);
          opts.onProgress?.(len, total, a);
        }
      } else {
        a._grow(true);
      }
      opts.onProgress?.(len, total, a);
    } catch (e) {
      a.error = e;
      await it.return(undefined).catch(() => undefined);
      throw e;
    }
  })();
  a.complete.catch(() => undefined);   // the caller may not await it; the error is kept in `error`
  return a;
}
