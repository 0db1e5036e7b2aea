/**
 * STRM and FBLK chunks: stream parameters, block index, quantized values (spec sections 8, 9).
 *
 * `parseStrm` takes the STRM payload and F; gives the steps and the block index.
 * `parseBlock` takes one FBLK payload; gives its quantized integers q, after the zigzag and the
 * prediction are undone, as an Int32Array laid out [frame][bone][plane], for the whole block or,
 * for a large one, a window of its frames (window.ts).
 */
import { CorruptError, LimitError, ReservedValueError } from "./errors.js";
import {
  FBLK_FIELD, FBLK_HEAD_SIZE, HARD_LIMITS, Limits, MAX_LOG_SCALE, PLANES, PLANE_WIDTHS, PREDICTORS, QMAX,
  SCALE_AXIS, SCALE_NONE, SCALE_PLANE, STRM_ENTRY_FIELD, STRM_ENTRY_SIZE, STRM_FIELD, STRM_HEAD_SIZE,
  STRM_RESERVED_SIZE, strmEntryOffset, view,
} from "./layout.js";
import { MOTION_BYTES_PER_BONE } from "./motion.js";
import { unpredict, unzigzag } from "./predict.js";
import { WindowPolicy, frameWindow } from "./window.js";
import { ArrayCursor, FrameStream, decompressExact } from "./zstd.js";

export interface StreamHeader {
  frameCount: number;
  blockCount: number;
  scaleMode: number;
  rotationStep: number;
  translationStep: number;
  scaleStep: number;
  blockOffsets: number[];
  firstFrames: Uint32Array;
  blockFrames: Uint32Array;
  /** 6 without scale, 9 with. */
  planeCount: number;
}

type Head = Pick<StreamHeader, "frameCount" | "blockCount" | "scaleMode" | "rotationStep" | "translationStep" |
  "scaleStep">;

/** The fixed fields of STRM and their constraints. */
function readStrmHead(payload: Uint8Array, offset: number, frameCount: number): Head {
  const n = payload.length;
  if (n < STRM_HEAD_SIZE) throw new CorruptError(`STRM: expected at least ${STRM_HEAD_SIZE} bytes, found ${n}`, { offset });
  const dv = view(payload), F = STRM_FIELD;
  const h: Head = {
    frameCount: dv.getUint32(F.frameCount, true), blockCount: dv.getUint32(F.blockCount, true),
    scaleMode: payload[F.scaleMode], rotationStep: dv.getFloat64(F.rotationStep, true),
    translationStep: dv.getFloat64(F.translationStep, true), scaleStep: dv.getFloat64(F.scaleStep, true),
  };
  const at = (field: number) => ({ offset: offset + field });
  if (h.frameCount !== frameCount) {
    throw new CorruptError(`STRM: Frame_Count ${h.frameCount} differs from META frame_count ${frameCount}`, { offset });
  }
  if (!(h.blockCount >= 1 && h.blockCount <= h.frameCount)) {
    throw new CorruptError(`STRM: Block_Count must be 1..${h.frameCount}, found ${h.blockCount}`, at(F.blockCount));
  }
  // "The payload length MUST be exactly 36 + 16 Block_Count."
  if (n !== strmEntryOffset(h.blockCount)) {
    throw new CorruptError(`STRM: expected ${strmEntryOffset(h.blockCount)} bytes for ${h.blockCount} blocks, found ${n}`,
      { offset });
  }
  if (!(h.scaleMode in PLANES)) {
    throw new ReservedValueError(`STRM: Scale_Mode ${h.scaleMode} is not assigned`, at(F.scaleMode));
  }
  if (payload.subarray(F.reserved, F.reserved + STRM_RESERVED_SIZE).some((b) => b !== 0)) {
    throw new ReservedValueError("STRM: Reserved bytes must be 0", at(F.reserved));
  }
  for (const [name, v, field] of [["Rotation_Step", h.rotationStep, F.rotationStep],
    ["Translation_Step", h.translationStep, F.translationStep]] as const) {
    if (!(Number.isFinite(v) && v > 0)) throw new CorruptError(`STRM: ${name} must be finite and > 0, found ${v}`, at(field));
  }
  // "finite; > 0 when Scale_Mode is 1, exactly 0 when it is 0"
  if (h.scaleMode === SCALE_AXIS && !(Number.isFinite(h.scaleStep) && h.scaleStep > 0)) {
    throw new CorruptError(`STRM: Scale_Step must be finite and > 0 with Scale_Mode 1, found ${h.scaleStep}`,
      at(F.scaleStep));
  }
  if (h.scaleMode === SCALE_NONE && h.scaleStep !== 0) {
    throw new CorruptError(`STRM: Scale_Step must be 0 with Scale_Mode 0, found ${h.scaleStep}`, at(F.scaleStep));
  }
  return h;
}

/** The block index: Block_Offset, First_Frame, Block_Frames of each block, unchecked. */
function readIndex(payload: Uint8Array, offset: number, blockCount: number) {
  const dv = view(payload), E = STRM_ENTRY_FIELD;
  const offsets: number[] = new Array(blockCount);
  const first = new Uint32Array(blockCount), count = new Uint32Array(blockCount);
  for (let b = 0; b < blockCount; b++) {
    const at = strmEntryOffset(b);
    const blockOffset = dv.getBigUint64(at + E.blockOffset, true);
    if (blockOffset > BigInt(Number.MAX_SAFE_INTEGER)) {
      throw new CorruptError(`STRM: Block_Offset of block ${b} is beyond any file`, { offset: offset + at });
    }
    offsets[b] = Number(blockOffset);
    first[b] = dv.getUint32(at + E.firstFrame, true);
    count[b] = dv.getUint32(at + E.blockFrames, true);
  }
  return { offsets, first, count };
}

/** Block_Offset of each block as the STRM payload lists them, unchecked (parseStrm checks them);
 * null when the payload does not hold exactly Block_Count >= 1 entries, or an offset is beyond
 * any file. For a random-access reader, which locates blocks before the payloads are parsed. */
export function listedBlockOffsets(payload: Uint8Array): number[] | null {
  if (payload.length < STRM_HEAD_SIZE) return null;
  const count = view(payload).getUint32(STRM_FIELD.blockCount, true);
  if (count < 1 || payload.length !== strmEntryOffset(count)) return null;
  try {
    return readIndex(payload, 0, count).offsets;
  } catch (e) {
    if (e instanceof CorruptError) return null;
    throw e;
  }
}

/** The index's constraints: frames per block, the tiling of 0..F-1, increasing offsets. */
function checkIndex(offsets: number[], first: Uint32Array, count: Uint32Array, frameCount: number, offset: number,
                    limits: Limits): void {
  const entry = (b: number, field: number) => ({ offset: offset + strmEntryOffset(b) + field });
  const E = STRM_ENTRY_FIELD, hard = HARD_LIMITS.maxBlockFrames;
  // "1 <= Block_Frames <= 65536"
  count.forEach((c, b) => {
    if (c < 1 || c > hard) {
      throw new CorruptError(`STRM: block ${b} has ${c} frames, expected 1..${hard}`, entry(b, E.blockFrames));
    }
  });
  count.forEach((c, b) => {
    if (c > limits.maxBlockFrames) {
      throw new LimitError(`STRM: block ${b} has ${c} frames, the limit is ${limits.maxBlockFrames}`,
        entry(b, E.blockFrames));
    }
  });
  // "First_Frame of block 0 is 0; First_Frame of block b+1 is First_Frame + Block_Frames of
  // block b; the last block ends at F"
  let expect = 0;
  first.forEach((f, b) => {
    if (f !== expect) {
      throw new CorruptError(`STRM: blocks must tile frames 0..${frameCount - 1} in order; block ${b} starts at ${f}`,
        entry(b, E.firstFrame));
    }
    expect += count[b];
  });
  if (expect !== frameCount) {
    throw new CorruptError(`STRM: the blocks end at frame ${expect}, expected ${frameCount}`,
      entry(first.length - 1, E.firstFrame));
  }
  // "Block_Offset values strictly increase"
  for (let b = 1; b < offsets.length; b++) {
    if (!(offsets[b] > offsets[b - 1])) {
      throw new CorruptError("STRM: Block_Offset values must strictly increase", entry(b, E.blockOffset));
    }
  }
}

/** The STRM payload: stream parameters and the block index, checked (spec section 8). */
export function parseStrm(payload: Uint8Array, offset: number, frameCount: number, limits: Limits): StreamHeader {
  const h = readStrmHead(payload, offset, frameCount);
  const { offsets, first, count } = readIndex(payload, offset, h.blockCount);
  checkIndex(offsets, first, count, h.frameCount, offset, limits);
  return { ...h, blockOffsets: offsets, firstFrames: first, blockFrames: count, planeCount: PLANES[h.scaleMode] };
}

/** Index of the block that holds `frame` (binary search of First_Frame). */
export function blockOf(h: StreamHeader, frame: number): number {
  let lo = 0, hi = h.blockCount - 1;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (h.firstFrames[mid] <= frame) lo = mid; else hi = mid - 1;
  }
  return lo;
}

/** The fixed fields of an FBLK payload and its Width table, checked against the index. */
function readBlockHead(payload: Uint8Array, offset: number, h: StreamHeader, block: number) {
  const nb = payload.length, F = FBLK_FIELD;
  if (nb < FBLK_HEAD_SIZE) throw new CorruptError(`FBLK: expected at least ${FBLK_HEAD_SIZE} bytes, found ${nb}`, { offset });
  const dv = view(payload);
  const first = dv.getUint32(F.firstFrame, true), n = dv.getUint32(F.blockFrames, true);
  const predictor = payload[F.predictor], planes = payload[F.planeCount];
  const at = (field: number) => ({ offset: offset + field, frame: first });
  if (first !== h.firstFrames[block] || n !== h.blockFrames[block]) {
    throw new CorruptError(`FBLK: block ${block} declares frames ${first}+${n}, the index says ` +
      `${h.firstFrames[block]}+${h.blockFrames[block]}`, { offset, frame: first });
  }
  // "0, 1 or 2; other values RESERVED"
  if (!PREDICTORS.includes(predictor)) throw new ReservedValueError(`FBLK: Predictor ${predictor} is not assigned`, at(F.predictor));
  if (planes !== h.planeCount) {
    throw new CorruptError(`FBLK: Plane_Count must be ${h.planeCount}, found ${planes}`, at(F.planeCount));
  }
  if (nb < F.widths + planes) throw new CorruptError("FBLK: payload ends inside the Width table", at(F.widths));
  const widths = Array.from(payload.subarray(F.widths, F.widths + planes));
  widths.forEach((w, c) => {
    if (!PLANE_WIDTHS.includes(w)) {
      throw new CorruptError(`FBLK: plane ${c} has Width ${w}, expected ${PLANE_WIDTHS.join(", ")}`, at(F.widths + c));
    }
  });
  return { first, n, predictor, planes, widths, dataAt: F.widths + planes };
}

/** FBLK's quantized values of frames `lo..hi-1` of a block: [hi - lo][B][C] (prediction undone). */
export interface BlockValues {
  lo: number;
  hi: number;
  q: Int32Array;
}

/**
 * Quantized values of one block (prediction undone), every value of the block checked, those of
 * the frames of {@link frameWindow} for frame `i` (its index in the block) kept: the whole block
 * when it is small, else a window of frames from `i`, its zstd frame streamed.
 */
export function parseBlock(payload: Uint8Array, offset: number, h: StreamHeader, block: number, boneCount: number,
                           limits: Limits, minor: number, i: number, policy: WindowPolicy): BlockValues {
  const { first, n, predictor, planes, widths, dataAt } = readBlockHead(payload, offset, h, block);
  const perPlane = boneCount * n;
  const total = widths.reduce((a, w) => a + w, 0) * perPlane;
  const { lo, hi, streamed } = frameWindow(n, i, boneCount * (4 * planes + MOTION_BYTES_PER_BONE), total, policy);
  const spec = { expected: total, offset: offset + dataAt, where: `FBLK ${block}`, limits, minor };
  const data = payload.subarray(dataAt);
  const cursor = streamed ? new FrameStream(data, spec) : new ArrayCursor(decompressExact(data, spec));
  try {
    const out = new Int32Array((hi - lo) * boneCount * planes);
    const x = new Float64Array(n);
    for (let c = 0; c < planes; c++) {
      const w = widths[c];
      if (w === 0) continue;        // "a plane of width 0 holds no bytes and all its values are 0"
      for (let j = 0; j < boneCount; j++) {
        // element j n + f (bone-major, frame-fastest), w bytes little-endian
        const bytes = cursor.read(w * n), dv = view(bytes);
        for (let f = 0, e = 0; f < n; f++, e += w) {
          x[f] = unzigzag(w === 1 ? bytes[e] : w === 2 ? dv.getUint16(e, true) : dv.getUint32(e, true));
        }
        const bad = unpredict(predictor, x, n);
        const end = bad < 0 ? n : bad;
        // "every value of planes 6-8 MUST satisfy |Scale_Step q| <= 64 (CORRUPT)"
        for (let f = 0; c >= SCALE_PLANE && f < end; f++) {
          if (Math.abs(x[f]) * h.scaleStep > MAX_LOG_SCALE) {
            throw new CorruptError(`FBLK: log-scale ${Math.abs(x[f]) * h.scaleStep} is beyond +-${MAX_LOG_SCALE}`,
              { offset, frame: first + f, bone: j });
          }
        }
        // "Every q MUST satisfy |q| <= 2^28 (CORRUPT)."
        if (bad >= 0) {
          throw new CorruptError(`FBLK: plane ${c} value exceeds 2^${Math.log2(QMAX)} in magnitude`,
            { offset, frame: first + bad, bone: j });
        }
        for (let f = lo; f < hi; f++) out[((f - lo) * boneCount + j) * planes + c] = x[f];
      }
    }
    if (cursor instanceof FrameStream) cursor.finish();
    return { lo, hi, q: out };
  } finally {
    // a failed check leaves the stream unfinished: free its libzstd context now, not at GC
    if (cursor instanceof FrameStream) cursor.close();
  }
}
