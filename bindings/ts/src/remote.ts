/**
 * Random access to a remote archive over HTTP range requests (spec section 3, informative: "The
 * block index in STRM gives random access (for example with HTTP range requests): the bytes
 * from Block_Offset of block b to Block_Offset of block b+1 (or to SEND) hold its FBLK and, with
 * a residual layer, its RBLK and PBLK chunks").
 *
 * `openArchiveUrl(url)` fetches, with `Range: bytes=a-b` requests, everything before block 0
 * (signature, header, META, BIND, BONE, SKIN, STRM with the block index, RSDL, ancillary
 * chunks, and the PGRP chunks of particle groups) and the file's last 12 bytes, and gives a {@link RemoteArchive}: the same object as
 * `openArchive`'s, whose `load(f)` fetches the one block that holds frame `f`. It never walks
 * the chunk heads of the blocks (that would be one request per block): the index says where
 * each block lies.
 *
 * Checks, in this order, with the codes of `openArchive` (spec section 13):
 * - at open: the signature and header, and steps 1-6 of "Reading a chunk" for every chunk before
 *   block 0 (CRCs included); the index: Block_Count entries, Block_Offset of block 0 where the
 *   scan of those chunks stopped (at an FBLK's chunk header), offsets increasing, the last one
 *   leaving room for a chunk before SEND; the SEND chunk as the file's last 12 bytes; then the
 *   payloads of META .. RSDL and the index's other constraints (sections 4-8, 15.1), as
 *   `openArchive` parses them;
 * - at the first use of a block (`load`): steps 1-6 over its bytes alone, which must be its FBLK
 *   at Block_Offset, its RBLK right after with a residual layer, its PBLK chunks (one per group
 *   of Kind 1 or 2) right after that, then only ancillary chunks (CRCs checked) up to the next
 *   block (or SEND); then the CRCs of FBLK, RBLK and PBLK and their payloads (sections 9, 15.2
 *   and 16.2), before `load` resolves. Group frames come as the surface's: `load(f)`, then
 *   `groupPositions(g, f)`, or `loadGroupFrames`.
 * A file whose chunks disagree with its index (a check of the index or of a block's chunks
 * fails), that does not end with SEND, or whose chunks before block 0 fail a payload check, is
 * then scanned in full, fetched a window at a time, and checked as `openArchive` checks it, so
 * that its fault has `openArchive`'s code; only such a file costs a whole download. A file that the first request brings whole is opened as
 * `openArchive` opens it.
 *
 * A server that does not answer with exactly the bytes asked for (HTTP 200 for a ranged request,
 * another status, a Content-Range or a body that is not the range asked for, a file that changed
 * between requests) gives a {@link RemoteSourceError}, never a wrong frame.
 *
 * Fetched blocks are kept in a least-recently-used cache (`cacheBlocks`, `cacheBytes`).
 */
import { Archive, BlockChunks, OpenOptions } from "./archive.js";
import { DracoDecoderModule, loadDraco } from "./bindpose.js";
import { CorruptError, StretchSkinError } from "./errors.js";
import {
  CHUNK_HEAD_SIZE, CHUNK_OVERHEAD, CHUNK_TYPE_SIZE, Limits, SEND, STRM, STRM_ENTRY_FIELD, crc32, resolveLimits,
  strmEntryOffset, view,
} from "./layout.js";
import { ChunkScanner, payloadOffset } from "./reader.js";
import { listedBlockOffsets } from "./stream.js";
import type { WindowPolicy } from "./window.js";
import { loadZstd } from "./zstd.js";

export interface RemoteOptions extends OpenOptions {
  /** The fetch to use (default: the global one). */
  fetch?: typeof fetch;
  /** Headers sent with every request (e.g. Authorization); Range is set per request. */
  headers?: Record<string, string>;
  signal?: AbortSignal;
  /** Bytes asked for by the first request, which also gives the file size (default 64 KiB);
   * what the chunks before block 0 need beyond it is asked for chunk by chunk. */
  firstRequestBytes?: number;
  /** Blocks whose bytes are kept, least recently used dropped first (default 256; the block in
   * use is always kept) ... */
  cacheBlocks?: number;
  /** ... and the bytes they may hold together (default 64 MiB). */
  cacheBytes?: number;
}

/** What was wrong with a server's answer. */
export type RemoteFailure = "no-range" | "status" | "range" | "length" | "changed" | "network";

/** The server's answer is not the bytes asked for; `reason` says how. Not a fault of the file:
 * file faults are {@link StretchSkinError}s. */
export class RemoteSourceError extends Error {
  constructor(readonly reason: RemoteFailure, message: string, readonly url: string,
              /** The bytes asked for, `start..end-1`. */
              readonly range: readonly [number, number], readonly status?: number, options?: { cause?: unknown }) {
    super(`${url}: bytes ${range[0]}-${range[1] - 1}: ${message}`, options);
    this.name = "RemoteSourceError";
  }
}

const DEFAULT_FIRST_REQUEST = 64 << 10;
const DEFAULT_CACHE_BLOCKS = 1 << 8;
const DEFAULT_CACHE_BYTES = 64 << 20;
/** Bytes fetched per request while a file is scanned in full (only a file whose chunks disagree
 * with its block index, or that does not end with SEND). */
const FULL_SCAN_WINDOW = 1 << 20;
const CONTENT_RANGE = /^bytes (\d+)-(\d+)\/(\d+|\*)$/;
const UNSATISFIED_RANGE = /^bytes \*\/(\d+)$/;
const HTTP_PARTIAL = 206;
const HTTP_UNSATISFIABLE = 416;

/** Ranges of one URL, each answer checked; the first one gives the file size. */
export class RangeSource {
  /** File size, -1 before the first answer. */
  size = -1;
  /** Body bytes received and requests made. */
  bytesReceived = 0;
  requests = 0;
  private etag: string | null = null;

  constructor(readonly url: string, private readonly fetchFn: typeof fetch,
              private readonly headers: Record<string, string> = {}, private readonly signal?: AbortSignal) {}

  /** Bytes `start..end-1` of the file; the first request may get fewer when the file is shorter. */
  async get(start: number, end: number): Promise<Uint8Array> {
    const range: [number, number] = [start, end];
    const fail = (reason: RemoteFailure, m: string, status?: number, cause?: unknown) =>
      new RemoteSourceError(reason, m, this.url, range, status, { cause });
    let res: Response;
    this.requests++;
    try {
      res = await this.fetchFn(this.url, {
        headers: { ...this.headers, range: `bytes=${start}-${end - 1}`, "accept-encoding": "identity" },
        signal: this.signal,
      });
    } catch (e) {
      throw fail("network", `the request failed: ${e instanceof Error ? e.message : String(e)}`, undefined, e);
    }
    if (res.status !== HTTP_PARTIAL) {
      await res.body?.cancel().catch(() => undefined);
      if (res.status === HTTP_UNSATISFIABLE && this.size < 0) {
        // an empty file: `bytes */0`
        const m = UNSATISFIED_RANGE.exec(res.headers.get("content-range") ?? "");
        if (m && Number(m[1]) <= start) { this.size = Number(m[1]); return new Uint8Array(0); }
      }
      if (res.ok) {
        throw fail("no-range", `asked for a range, the server sent HTTP ${res.status} (the whole file): it does not ` +
          "support range requests", res.status);
      }
      throw fail("status", `HTTP ${res.status} ${res.statusText}`, res.status);
    }
    const expect = this.checkHeaders(res, start, end, fail);
    const body = await readBody(res, expect, fail);
    this.bytesReceived += body.length;
    return body;
  }

  /** The length that a 206 answer's body must have, after its Content-Range, ETag and Content-Length. */
  private checkHeaders(res: Response, start: number, end: number,
                       fail: (r: RemoteFailure, m: string) => RemoteSourceError): number {
    const header = res.headers.get("content-range");
    const m = CONTENT_RANGE.exec(header ?? "");
    if (!m || m[3] === "*") {
      throw fail("range", `HTTP 206 with Content-Range ${JSON.stringify(header)}, expected "bytes A-B/SIZE"` +
        (header === null ? " (cross-origin: the server must list Content-Range in Access-Control-Expose-Headers)" : ""));
    }
    const total = Number(m[3]), etag = res.headers.get("etag");
    if (this.size < 0) {
      this.size = total;
      this.etag = etag;
    } else if (total !== this.size || (etag !== null && this.etag !== null && etag !== this.etag)) {
      throw fail("changed", `the file changed since it was opened (size ${this.size} -> ${total}, ETag ` +
        `${this.etag} -> ${etag})`);
    }
    const last = Math.min(end, this.size) - 1;
    if (Number(m[1]) !== start || Number(m[2]) !== last) {
      throw fail("range", `expected Content-Range bytes ${start}-${last}/${this.size}, found ${header}`);
    }
    const expect = last + 1 - start, length = res.headers.get("content-length");
    if (length !== null && Number(length) !== expect) {
      throw fail("length", `expected ${expect} bytes, Content-Length says ${length}`);
    }
    return expect;
  }
}

/** The body of `res`, which must be exactly `expect` bytes (read no further than that). */
async function readBody(res: Response, expect: number,
                        fail: (r: RemoteFailure, m: string, s?: number, cause?: unknown) => RemoteSourceError) {
  const out = new Uint8Array(expect);
  let at = 0;
  if (!res.body) throw fail("length", `expected ${expect} bytes, the answer has no body`);
  const reader = res.body.getReader();
  try {
    for (;;) {
      const { done, value } = await reader.read();
      if (done) break;
      if (at + value.length > expect) {
        await reader.cancel().catch(() => undefined);
        throw fail("length", `expected ${expect} bytes, the server sent more`);
      }
      out.set(value, at);
      at += value.length;
    }
  } catch (e) {
    if (e instanceof RemoteSourceError) throw e;
    throw fail("network", `the answer broke off after ${at} of ${expect} bytes`, undefined, e);
  }
  if (at !== expect) throw fail("length", `expected ${expect} bytes, the server sent ${at}`);
  return out;
}

function concat(a: Uint8Array, b: Uint8Array): Uint8Array {
  const out = new Uint8Array(a.length + b.length);
  out.set(a);
  out.set(b, a.length);
  return out;
}

/** Once the first entry of STRM's index is in `bytes`, where it puts block 0, unchecked
 * (parseStrm and the archive check it), with the FBLK's chunk header: how far to fetch, when
 * that is at most `most` bytes beyond what the scan needs anyway; else 0. */
function blockZeroHint(scanner: ChunkScanner, bytes: Uint8Array, most: number): number {
  const ref = scanner.critical.get(STRM);
  const at = ref ? payloadOffset(ref) : String.fromCharCode(...bytes.subarray(scanner.next, scanner.next + CHUNK_TYPE_SIZE))
    === STRM ? scanner.next + CHUNK_HEAD_SIZE : -1;
  const entry = at + strmEntryOffset(0) + STRM_ENTRY_FIELD.blockOffset;
  if (at < 0 || entry + STRM_ENTRY_FIELD.firstFrame > bytes.length) return 0;
  const end = Number(view(bytes).getBigUint64(entry, true)) + CHUNK_HEAD_SIZE;
  return end > scanner.wanted && end - scanner.wanted <= most ? end : 0;
}

/** The part of the file before block 0, scanned (steps 1-6): `first` bytes, then what the
 * chunks need, all the way to block 0 once STRM's index is in. When `first` bytes hold the whole
 * file, it is scanned in full, as openArchive scans it (`whole`). */
async function readHead(src: RangeSource, limits: Limits, first: number) {
  let bytes = await src.get(0, first);
  if (bytes.length === src.size) {
    const scanner = new ChunkScanner(limits);
    scanner.advance(bytes, true);
    return { bytes, scanner, whole: true };
  }
  const scanner = new ChunkScanner(limits, true);
  for (;;) {
    // with the whole file in, a structure that the end cuts off is TRUNCATED, as for openArchive
    scanner.advance(bytes, bytes.length === src.size);
    if (scanner.atBlock) return { bytes, scanner, whole: false };
    const hint = blockZeroHint(scanner, bytes, first);
    const want = Math.min(src.size, Math.max(scanner.wanted, hint, bytes.length + 1));
    bytes = concat(bytes, await src.get(bytes.length, want));
  }
}

/** The SEND chunk: type, Length 0, the CRC of its type ("SEND ... Length MUST be 0"). */
const SEND_CHUNK = (() => {
  const c = new Uint8Array(CHUNK_OVERHEAD), type = new TextEncoder().encode(SEND);
  c.set(type);
  view(c).setUint32(CHUNK_HEAD_SIZE, crc32(type), true);
  return c;
})();

/** Whether the index locates the blocks plausibly: Block_Offset of block 0 where the scan of the
 * head stopped (at an FBLK's chunk header), offsets increasing, room for a chunk between the
 * last one and SEND at `sendAt`. (The index's other constraints are parseStrm's.) */
function plausibleIndex(scanner: ChunkScanner, sendAt: number): boolean {
  const offsets = listedBlockOffsets(scanner.payloads.get(STRM)!);
  if (!offsets || offsets[0] !== scanner.next || offsets[offsets.length - 1] + CHUNK_OVERHEAD > sendAt) return false;
  return offsets.every((o, b) => b === 0 || o > offsets[b - 1]);
}

/** Steps 1-6 over the whole file, as openArchive runs them, fetched a window at a time. */
async function scanInFull(src: RangeSource, limits: Limits): Promise<ChunkScanner> {
  const s = new ChunkScanner(limits);
  let base = 0, bytes = await src.get(0, Math.min(src.size, FULL_SCAN_WINDOW));
  while (!s.advance(bytes, base + bytes.length === src.size, base)) {
    base = s.next;
    bytes = await src.get(base, Math.min(src.size, Math.max(s.wanted, base + FULL_SCAN_WINDOW)));
  }
  return s;
}

/**
 * The chunks of the file disagree with its block index, or it does not end with SEND: it is
 * scanned in full and its payloads and index checked, as openArchive does, so that its fault is
 * reported with openArchive's code (the whole file is fetched).
 */
async function disagreement(src: RangeSource, limits: Limits, draco: DracoDecoderModule): Promise<never> {
  const scanner = await scanInFull(src, limits);
  new Archive(draco, scanner, () => new Uint8Array(0), limits);
  throw new CorruptError("the block index and the chunks of the file disagree (the file changed while it was read?)");
}

/** An archive read through range requests; see {@link openArchiveUrl}. Its `chunks` are those
 * before block 0 (all of them for a file that the first request brought whole). */
export class RemoteArchive extends Archive {
  /** File size. */
  readonly size: number;
  private readonly cached = new Map<number, BlockChunks>();
  private cachedBytes = 0;
  private readonly inFlight = new Map<number, Promise<void>>();

  /** @internal Built by {@link openArchiveUrl}; with `whole`, `head` is the whole file, scanned in full. */
  constructor(private readonly draco: DracoDecoderModule, scanner: ChunkScanner, private readonly head: Uint8Array,
              limits: Limits, private readonly source: RangeSource, private readonly whole: boolean,
              private readonly cacheBlocks: number, private readonly cacheBytes: number, policy?: Partial<WindowPolicy>) {
    super(draco, scanner, () => head, limits, policy);
    this.size = source.size;
  }

  /** The URL read. */
  get url(): string {
    return this.source.url;
  }

  /** Body bytes received so far (the head, SEND and every block fetched). */
  get bytesReceived(): number {
    return this.source.bytesReceived;
  }

  /** Range requests made so far. */
  get requests(): number {
    return this.source.requests;
  }

  /** Every frame: {@link load} fetches the block of any of them. */
  override get framesAvailable(): number {
    return this.frameCount;
  }

  /** File offsets `start..end-1` of block `b`'s bytes: from its Block_Offset to the next one or SEND. */
  blockRange(b: number): [number, number] {
    const o = this.stream.blockOffsets;
    return [o[b], b + 1 < o.length ? o[b + 1] : this.size - CHUNK_OVERHEAD];
  }

  /** True when the frames of `f`'s block decode now, without a request (the block is loaded). */
  isLoaded(f: number): boolean {
    return this.whole || this.cached.has(this.blockOf(f));
  }

  /** Fetch (unless cached) and check the block that holds frame `f`; then its frames decode. */
  load(f: number): Promise<void> {
    return this.loadBlock(this.blockOf(f));
  }

  /** Fetch (unless cached) and check block `b`: its chunks, CRCs and payloads. */
  loadBlock(b: number): Promise<void> {
    if (!(Number.isInteger(b) && b >= 0 && b < this.stream.blockCount)) {
      throw new RangeError(`block ${b} is outside 0..${this.stream.blockCount - 1}`);
    }
    let p = this.inFlight.get(b);
    if (!p) {
      p = this.fetchBlock(b).finally(() => this.inFlight.delete(b));
      this.inFlight.set(b, p);
    }
    return p;
  }

  /** Frames `start..stop-1` of {@link positions}, fetching their blocks one after another. */
  loadFrames(start = 0, stop = this.frameCount): Promise<Float32Array> {
    return this.loadGroupFrames(0, start, stop);
  }

  /** Frames `start..stop-1` of {@link groupPositions} of group `group` (an index into
   * {@link groups} or a name; 0 is the surface), fetching their blocks one after another. */
  async loadGroupFrames(group: number | string, start = 0, stop = this.frameCount): Promise<Float32Array> {
    const g = this.groupIndex(group);
    this.checkRange(start, stop);
    const per = this.groups[g].count * 3, out = new Float32Array((stop - start) * per);
    for (let f = start; f < stop;) {
      const b = this.blockOf(f), end = Math.min(stop, this.stream.firstFrames[b] + this.stream.blockFrames[b]);
      await this.loadBlock(b);
      for (; f < end; f++) this.groupPositions(g, f, out.subarray((f - start) * per, (f - start + 1) * per));
    }
    return out;
  }

  private async fetchBlock(b: number): Promise<void> {
    if (!this.blockChunks(b)) {
      const [start, end] = this.blockRange(b);
      // the first request may have brought the block already
      const bytes = end <= this.head.length ? this.head.subarray(start, end) : await this.source.get(start, end);
      let c: BlockChunks | null;
      try {
        c = this.scanBlock(b, bytes, start, end);
      } catch (e) {
        if (!(e instanceof StretchSkinError)) throw e;
        c = null;
      }
      this.keep(b, c ?? await disagreement(this.source, this.limits, this.draco));
    }
    try {
      // "MUST make it [the CRC check] before it uses any byte of that payload", then the payloads
      this.checkBlock(b);
    } catch (e) {
      this.drop(b);
      throw e;
    }
  }

  protected override blockChunks(block: number): BlockChunks | undefined {
    if (this.whole) return super.blockChunks(block);
    const c = this.cached.get(block);
    if (c) {
      this.cached.delete(block);          // most recently used last
      this.cached.set(block, c);
    }
    return c;
  }

  protected override notAtHand(block: number): Error {
    return new RangeError(`block ${block} is not loaded: await archive.load(frame) first`);
  }

  private keep(block: number, c: BlockChunks): void {
    this.cached.set(block, c);
    this.cachedBytes += c.bytes.length;
    for (const old of this.cached.keys()) {
      if (old === block || (this.cached.size <= this.cacheBlocks && this.cachedBytes <= this.cacheBytes)) break;
      this.drop(old);
    }
  }

  private drop(block: number): void {
    const c = this.cached.get(block);
    if (!c) return;
    this.cached.delete(block);
    this.cachedBytes -= c.bytes.length;
  }

  /** Steps 1-6 over block `b`'s bytes `start..end-1` alone; its chunks, or null unless they are
   * an FBLK at `start`, its RBLK with a residual layer, its PBLK chunks with moving groups, then
   * only ancillary chunks up to `end`. */
  private scanBlock(b: number, bytes: Uint8Array, start: number, end: number): BlockChunks | null {
    const s = this.scanner.forBlock(b, start);
    if (s.advance(bytes, false, start) || s.next !== end) return null;     // SEND, or a chunk past the end
    const fblk = s.blocks[0];
    if (!fblk || fblk.offset !== start || s.blocks.length > 1) return null;
    if (s.completeBlocks !== 1) return null;                               // its RBLK or a PBLK missing
    return { fblk, rblk: s.residuals[0], pblks: s.groupBlocks[0], bytes, base: start };
  }
}

/**
 * Open an archive at `url` through HTTP range requests: everything before block 0 and the last
 * 12 bytes now, a block when one of its frames is loaded.
 *
 * @throws StretchSkinError with the stable code of spec section 13 for a fault of the file;
 *   RemoteSourceError when the server's answers are not the bytes asked for.
 */
export async function openArchiveUrl(url: string, opts: RemoteOptions = {}): Promise<RemoteArchive> {
  const limits = resolveLimits(opts.limits);
  const count = (name: keyof RemoteOptions, value: number) => {
    const v = (opts[name] as number | undefined) ?? value;
    if (!(Number.isInteger(v) && v >= 1)) throw new RangeError(`${name} must be an integer >= 1, got ${v}`);
    return v;
  };
  const first = count("firstRequestBytes", DEFAULT_FIRST_REQUEST), cacheBlocks = count("cacheBlocks", DEFAULT_CACHE_BLOCKS);
  const cacheBytes = count("cacheBytes", DEFAULT_CACHE_BYTES);
  const src = new RangeSource(url, opts.fetch ?? globalThis.fetch.bind(globalThis), opts.headers, opts.signal);
  const [draco] = await Promise.all([loadDraco(opts), loadZstd()]);
  const { bytes, scanner, whole } = await readHead(src, limits, first);
  if (!whole) {
    const sendAt = src.size - CHUNK_OVERHEAD;
    const plausible = plausibleIndex(scanner, sendAt);
    const tail = plausible && (src.size <= bytes.length ? bytes.subarray(sendAt) : await src.get(sendAt, src.size));
    if (!tail || !tail.every((c, i) => c === SEND_CHUNK[i])) await disagreement(src, limits, draco);
  }
  let a: RemoteArchive;
  try {
    a = new RemoteArchive(draco, scanner, bytes, limits, src, whole, cacheBlocks, cacheBytes, opts.window);
  } catch (e) {
    // "when a check of 1 or 2 fails, MUST report the error that steps 1-6 over the whole file ...
    // report" (spec section 3; a PGRP whose Kind the chunks of the blocks contradict, for one):
    // the file scanned in full gives openArchive's code
    if (whole || !(e instanceof StretchSkinError)) throw e;
    await disagreement(src, limits, draco);
    throw e;
  }
  if (opts.verify) for (let b = 0; b < a.stream.blockCount; b++) await a.loadBlock(b);
  return a;
}
