/**
 * Bounds-checked chunk scanner (spec sections 2 and 3).
 *
 * Takes the bytes of an archive, or the bytes of one received so far; runs the signature and
 * header checks and steps 1-6 of "Reading a chunk" for every chunk, in file order, checking the
 * CRC of every chunk but FBLK, RBLK and PBLK before it reads the next header (their payloads are
 * CRC-checked when their block is decoded: spec section 3, step 5 allows it). It gives a table
 * of chunk references; it copies and allocates nothing sized by the file.
 *
 * Order (spec section 3): META, BIND, BONE, SKIN, STRM once each, an optional RSDL, with RSDL up
 * to 255 PGRP chunks, then the FBLK chunks, each immediately followed by its RBLK when RSDL is
 * present and the RBLK by one PBLK per PGRP of Kind 1 or 2 (moving groups), then SEND.
 *
 * The scanner is incremental: `advance(bytes, final)` goes as far as the bytes allow and says
 * whether it reached SEND. With `final` false a structure cut off by the end of the bytes
 * means "wait for more"; with `final` true it is TRUNCATED.
 *
 * Random access (remote.ts) scans the part before the first block with `stopAtBlock` (the scan
 * halts at the first FBLK's chunk header, having read its type and Length: steps 1-3), then
 * scans each block's bytes alone with a scanner from `forBlock`, which goes on in the state the
 * file has between blocks; `advance(bytes, final, base)` takes bytes that start at file offset
 * `base` (a block's bytes, or a window of a scan in full).
 */
import {
  ChecksumError, ChunkOrderError, CorruptError, LimitError, NotAnArchiveError, ReservedValueError,
  TruncatedError, UnknownCriticalChunkError, UnsupportedVersionError,
} from "./errors.js";
import {
  CHUNK_CRC_SIZE, CHUNK_HEAD_SIZE, CHUNK_LENGTH_AT, CHUNK_OVERHEAD, CHUNK_TYPE_SIZE, CRITICAL_TYPES, FBLK, FIXED_ORDER,
  HEADER_FIELD, HEADER_SIZE, KIND_SURFACE, LAZY_TYPES, Limits, MAX_GROUPS, MOVING_KINDS, PBLK, PGRP, PGRP_FIELD, RBLK, RSDL,
  SEND, SIGNATURE, VERSION_MAJOR, crc32, isCritical, view,
} from "./layout.js";

/** Where one chunk lies in the file. */
export interface ChunkRef {
  type: string;
  /** File offset of Chunk_Type. */
  offset: number;
  /** Payload length. */
  length: number;
}

export const payloadOffset = (r: ChunkRef) => r.offset + CHUNK_HEAD_SIZE;
export const chunkEnd = (r: ChunkRef) => r.offset + CHUNK_OVERHEAD + r.length;

function isLetter(c: number): boolean {
  return (c >= 65 && c <= 90) || (c >= 97 && c <= 122);
}

/** The payload of `ref` after checking its CRC (step 5); `bytes[0]` is file offset `base`. */
export function readPayload(bytes: Uint8Array, ref: ChunkRef, base = 0): Uint8Array {
  const at = payloadOffset(ref);
  const payload = bytes.subarray(at - base, at - base + ref.length);
  const stored = view(bytes).getUint32(at - base + ref.length, true);
  const typeBytes = bytes.subarray(ref.offset - base, ref.offset - base + CHUNK_TYPE_SIZE);
  const actual = crc32(payload, crc32(typeBytes));
  if (stored !== actual) {
    throw new ChecksumError(
      `chunk ${ref.type}: CRC-32 stored 0x${hex8(stored)}, computed 0x${hex8(actual)}`,
      { offset: at + ref.length });
  }
  return payload;
}

const hex8 = (x: number) => x.toString(16).padStart(8, "0");
const hexBytes = (b: Uint8Array) => Array.from(b, (c) => c.toString(16).padStart(2, "0")).join(" ");

/** Incremental scan of the chunk table. */
export class ChunkScanner {
  /** All chunks so far, in file order. */
  readonly chunks: ChunkRef[] = [];
  /** The critical chunks that occur once (all but FBLK and RBLK), by type. */
  readonly critical = new Map<string, ChunkRef>();
  /** CRC-checked payloads of the critical chunks that occur once, SEND's aside. */
  readonly payloads = new Map<string, Uint8Array>();
  /** FBLK chunks in file order. */
  readonly blocks: ChunkRef[] = [];
  /** RBLK chunks in file order, one per block, when the file has RSDL (else empty). */
  readonly residuals: ChunkRef[] = [];
  /** PGRP chunks in file order, and their CRC-checked payloads. */
  groups: ChunkRef[] = [];
  groupPayloads: Uint8Array[] = [];
  /** Group index (among the PGRP chunks) of each group of Kind 1 or 2, in file order. */
  moving: number[] = [];
  /** The PBLK chunks of each block whose RBLK has been scanned, in the order of {@link moving}. */
  readonly groupBlocks: ChunkRef[][] = [];
  /** Ancillary chunks (their CRC checked). */
  readonly ancillary: ChunkRef[] = [];
  minor = -1;
  done = false;
  private offset = HEADER_SIZE;
  private position = 0;          // how many of FIXED_ORDER have been seen
  private needRblk = false;      // the last chunk was an FBLK of a file with RSDL
  private needPblk = 0;          // PBLK chunks still to come after the last RBLK
  private complete = 0;          // blocks whose chunks have all been scanned
  private pending = "";          // type of a chunk whose header is in but not yet the rest of it
  private pendingLength = -1;    // and its Length
  private blocksBefore = 0;      // blocks of the file before the first one this scanner sees

  /** With `stopAtBlock`, the scan halts at the first FBLK's chunk header (see {@link atBlock}). */
  constructor(private readonly limits: Limits, private readonly stopAtBlock = false) {}

  /**
   * A scanner of the chunks from file offset `at`, the start of block `block` (Block_Offset of
   * STRM), in the state that the file has there: this scanner's, stopped at the first FBLK.
   */
  forBlock(block: number, at: number): ChunkScanner {
    const s = new ChunkScanner(this.limits);
    s.minor = this.minor;
    s.position = this.position;
    s.offset = at;
    s.blocksBefore = block;
    for (const [k, v] of this.critical) s.critical.set(k, v);
    s.groups = this.groups;
    s.groupPayloads = this.groupPayloads;
    s.moving = this.moving;
    return s;
  }

  /** File offset of the next chunk to scan (of the chunk whose header is in, when one is). */
  get next(): number {
    return this.offset;
  }

  /** The bytes the scan needs to go on: the file's first `wanted` bytes (for a chunk whose
   * header is in, the whole chunk and the next chunk's header). */
  get wanted(): number {
    if (this.minor < 0) return HEADER_SIZE + CHUNK_HEAD_SIZE;
    if (this.pending) return this.offset + CHUNK_OVERHEAD + this.pendingLength + CHUNK_HEAD_SIZE;
    return this.offset + CHUNK_HEAD_SIZE;
  }

  /** True once a `stopAtBlock` scan has halted at the first FBLK's chunk header, at {@link next}. */
  get atBlock(): boolean {
    return this.stopAtBlock && this.pending === FBLK && this.position === FIXED_ORDER.length && this.blocks.length === 0;
  }

  /** Scan as far as `bytes` (the file's first bytes, or all of it when `final`) allows; with
   * `base`, `bytes` are the file's bytes from offset `base` on (a block's, for random access). */
  advance(bytes: Uint8Array, final: boolean, base = 0): boolean {
    const end = base + bytes.length;
    if (this.done) {
      if (end > this.offset) this.trailing(end);
      return true;
    }
    if (this.minor < 0 && !this.header(bytes, final)) return false;
    const dv = view(bytes);
    for (;;) {
      const offset = this.offset;
      const left = end - offset;
      // Step 1: fewer than 8 bytes left.
      if (left < CHUNK_HEAD_SIZE) {
        if (!final) return false;
        throw new TruncatedError(
          `expected a chunk header of 8 bytes, ${left} bytes left (the archive ends before SEND)`, { offset });
      }
      // Step 2: "a type byte that is not an ASCII letter: CORRUPT".
      const t = bytes.subarray(offset - base, offset - base + CHUNK_TYPE_SIZE);
      if (!t.every(isLetter)) {
        throw new CorruptError(
          `expected a chunk type of four ASCII letters, found bytes ${hexBytes(t)}`,
          { offset });
      }
      const type = String.fromCharCode(t[0], t[1], t[2], t[3]);
      const length = dv.getUint32(offset - base + CHUNK_LENGTH_AT, true);
      // Step 3: "Length greater than 2^30 or than the caller's limit: LIMIT".
      if (length > this.limits.maxChunkLength) {
        throw new LimitError(
          `chunk ${type} declares ${length} payload bytes, the limit is ${this.limits.maxChunkLength}`,
          { offset: offset + CHUNK_LENGTH_AT });
      }
      this.pending = type;
      this.pendingLength = length;
      if (this.atBlock) return false;            // a stopAtBlock scan ends here
      // Step 4: "fewer than Length + 4 bytes left: TRUNCATED".
      if (length + CHUNK_CRC_SIZE > left - CHUNK_HEAD_SIZE) {
        if (!final) return false;
        this.cutOff(left - CHUNK_HEAD_SIZE);
      }
      const ref: ChunkRef = { type, offset, length };
      this.pending = "";
      // Step 5: the CRC "MUST be made before the next chunk header is read, except for FBLK,
      // RBLK and PBLK chunks".
      const payload = LAZY_TYPES.includes(type) ? undefined : readPayload(bytes, ref, base);
      // Step 6: order.
      this.order(ref, payload);
      this.chunks.push(ref);
      this.offset = chunkEnd(ref);
      if (type === SEND) {
        // "SEND ... Length MUST be 0"; "any byte after SEND is CORRUPT".
        if (length !== 0) {
          throw new CorruptError(`chunk SEND must be empty, it declares ${length} bytes`, { offset: offset + CHUNK_LENGTH_AT });
        }
        this.done = true;
        if (end > this.offset) this.trailing(end);
        return true;
      }
    }
  }

  /** Step 4's failure for the chunk whose header is in: `left` bytes follow its header. */
  cutOff(left: number): never {
    throw new TruncatedError(
      `chunk ${this.pending} declares ${this.pendingLength} payload bytes + ${CHUNK_CRC_SIZE} CRC bytes, ${left} bytes left`,
      { offset: this.offset + CHUNK_LENGTH_AT });
  }

  /** The ancillary chunk whose header is in and whose payload is not (a streaming reader may read
   * its payload itself, without holding it, then call {@link skipped}); undefined otherwise. */
  get pendingAncillary(): ChunkRef | undefined {
    if (!this.pending || isCritical(this.pending)) return undefined;
    return { type: this.pending, offset: this.offset, length: this.pendingLength };
  }

  /**
   * Steps 5 and 6 for the {@link pendingAncillary} chunk, whose payload and CRC the caller has
   * read: `computed` the CRC-32 of its type and payload, `stored` its CRC field. The scan goes on
   * after it.
   */
  skipped(stored: number, computed: number): void {
    const ref = this.pendingAncillary!;
    if (stored !== computed) {
      throw new ChecksumError(`chunk ${ref.type}: CRC-32 stored 0x${hex8(stored)}, computed 0x${hex8(computed)}`,
        { offset: payloadOffset(ref) + ref.length });
    }
    this.pending = "";
    this.order(ref, undefined);
    this.chunks.push(ref);
    this.offset = chunkEnd(ref);
  }

  private trailing(size: number): never {
    throw new CorruptError(`expected the end of the file after SEND, found ${size - this.offset} more bytes`,
      { offset: this.offset });
  }

  /** Signature and header (spec section 2); false when more bytes are needed. */
  private header(bytes: Uint8Array, final: boolean): boolean {
    const n = Math.min(bytes.length, SIGNATURE.length);
    for (let i = 0; i < n; i++) {
      if (bytes[i] !== SIGNATURE[i]) {
        throw new NotAnArchiveError(`expected the signature ${hexBytes(SIGNATURE)}, found ${hexBytes(bytes.subarray(0, n))}`,
          { offset: 0 });
      }
    }
    if (bytes.length < HEADER_SIZE) {
      if (!final) return false;
      throw new TruncatedError(
        `expected a ${HEADER_SIZE}-byte signature and header, the input has ${bytes.length} bytes`,
        { offset: bytes.length });
    }
    const H = HEADER_FIELD;
    const major = bytes[H.versionMajor], minor = bytes[H.versionMinor];
    const flags = view(bytes).getUint16(H.flags, true);
    if (major !== VERSION_MAJOR) {
      throw new UnsupportedVersionError(`expected format version ${VERSION_MAJOR}.x, found ${major}.${minor}`,
        { offset: H.versionMajor });
    }
    if (flags !== 0) {
      throw new ReservedValueError(`expected Flags = 0, found 0x${flags.toString(16).padStart(4, "0")}`, { offset: H.flags });
    }
    this.minor = minor;
    return true;
  }

  private order(ref: ChunkRef, payload: Uint8Array | undefined): void {
    const type = ref.type;
    const at = { offset: ref.offset };
    if (!isCritical(type)) {
      // "Ancillary chunks MAY appear between any two chunks after META and before SEND, except
      // between an FBLK and its RBLK and among the PBLK chunks that follow it"
      if (this.chunks.length === 0) throw new ChunkOrderError(`expected chunk META first, found ancillary ${type}`, at);
      if (this.needRblk || this.needPblk) throw new ChunkOrderError(`expected chunk ${this.expected()}, found ancillary ${type}`, at);
      this.ancillary.push(ref);
      return;
    }
    if (!CRITICAL_TYPES.includes(type)) {
      throw new UnknownCriticalChunkError(`critical chunk ${type} is not defined by format 1.${this.minor}`, at);
    }
    const fixed = FIXED_ORDER.length;
    if (this.needRblk) {
      // "an RBLK MUST immediately follow its FBLK"; "an FBLK not followed by an RBLK in a file
      // with RSDL" is CHUNK_ORDER
      if (type !== RBLK) throw new ChunkOrderError(`expected chunk RBLK right after its FBLK, found ${type}`, at);
      this.residuals.push(ref);
      this.needRblk = false;
      this.groupBlocks.push([]);
      this.needPblk = this.moving.length;
      if (this.needPblk === 0) this.complete++;
    } else if (this.needPblk) {
      // "an RBLK followed by more or fewer PBLK chunks than the file has PGRP chunks whose Kind
      // is 1 or 2" is CHUNK_ORDER
      if (type !== PBLK) throw new ChunkOrderError(`expected chunk ${this.expected()}, found ${type}`, at);
      this.groupBlocks[this.groupBlocks.length - 1].push(ref);
      if (--this.needPblk === 0) this.complete++;
    } else if (this.position < fixed && type === FIXED_ORDER[this.position]) {
      this.critical.set(type, ref);
      this.payloads.set(type, payload!);
      this.position++;
    } else if (this.position === fixed && type === RSDL && this.blockCount === 0 && !this.hasResidual) {
      this.critical.set(type, ref);
      this.payloads.set(type, payload!);
    } else if (this.position === fixed && type === PGRP && this.blockCount === 0 && this.hasResidual) {
      this.group(ref, payload!);
    } else if (this.position === fixed && type === FBLK) {
      this.blocks.push(ref);
      this.needRblk = this.hasResidual;
      if (!this.needRblk) this.complete++;
    } else if (type === SEND && this.blockCount > 0) {
      this.critical.set(type, ref);
    } else {
      // an RBLK in a file without RSDL, a second RSDL, RSDL after an FBLK, a PGRP in a file
      // without RSDL or after the first FBLK, a PBLK beyond its block's count ... included
      throw new ChunkOrderError(`expected chunk ${this.expected()}, found ${type}`, at);
    }
  }

  /** A PGRP in its place: at most MAX_GROUPS of them (LIMIT); "For this count a decoder reads
   * Kind (the first payload byte) of each PGRP chunk after that chunk's CRC check (step 5); ...
   * a PGRP payload of 0 bytes as Kind 0". */
  private group(ref: ChunkRef, payload: Uint8Array): void {
    if (this.groups.length >= MAX_GROUPS) {
      throw new LimitError(`the file has more than ${MAX_GROUPS} PGRP chunks`, { offset: ref.offset });
    }
    const kind = payload.length > PGRP_FIELD.kind ? payload[PGRP_FIELD.kind] : KIND_SURFACE;
    if (MOVING_KINDS.includes(kind)) this.moving.push(this.groups.length);
    this.groups.push(ref);
    this.groupPayloads.push(payload);
  }

  /** What the order allows next, for messages. */
  private expected(): string {
    if (this.position < FIXED_ORDER.length) return FIXED_ORDER[this.position];
    if (this.needRblk) return "RBLK right after its FBLK";
    if (this.needPblk) {
      const g = this.moving[this.moving.length - this.needPblk];
      return `PBLK of group ${g} (${this.moving.length - this.needPblk + 1} of ${this.moving.length} after the RBLK)`;
    }
    if (this.blockCount === 0) return this.hasResidual ? "PGRP or FBLK" : "RSDL or FBLK";
    return "FBLK or SEND";
  }

  /** FBLK chunks of the file up to here (those before a {@link forBlock} scanner's start included). */
  private get blockCount(): number {
    return this.blocksBefore + this.blocks.length;
  }

  /** True when the file has an RSDL chunk (seen so far: it comes before the first FBLK). */
  get hasResidual(): boolean {
    return this.critical.has(RSDL);
  }

  /** Blocks whose chunks have all arrived: FBLK, its RBLK when the file has RSDL, and the RBLK's
   * PBLK chunks. */
  get completeBlocks(): number {
    return this.complete;
  }

  /**
   * True once everything before the first FBLK has been scanned: META..STRM, an RSDL and PGRP
   * chunks when present, which is known at the first FBLK's header (they precede it).
   */
  get headComplete(): boolean {
    if (this.position < FIXED_ORDER.length) return false;
    return this.done || this.blocks.length > 0 || this.pending === FBLK;
  }
}

/** Steps 1-6 over the whole buffer (the reference decoder's order). */
export function scan(bytes: Uint8Array, limits: Limits): ChunkScanner {
  const s = new ChunkScanner(limits);
  s.advance(bytes, true);
  return s;
}
