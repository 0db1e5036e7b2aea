/**
 * STRM and FBLK chunks: stream parameters, block index, quantized values (spec sections 8, 9).
 *
 * `parseStrm` takes the STRM payload and F; gives the steps and the block index.
 * `parseBlock` takes one FBLK payload; gives its quantized integers q, after the zigzag and the
 * prediction are undone, as an Int32Array laid out [frame][bone][plane].
 */
import { CorruptError, LimitError, ReservedValueError } from "./errors.js";
import {
  FBLK_HEAD_SIZE, HARD_LIMITS, Limits, QMAX, SCALE_AXIS, SCALE_NONE, STRM_ENTRY_SIZE, STRM_HEAD_SIZE, view,
} from "./layout.js";
import { decompressExact } from "./zstd.js";

/** |Scale_Step q| bound of planes 6-8 (spec section 9). */
export const MAX_LOG_SCALE = 64;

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

export function parseStrm(payload: Uint8Array, offset: number, frameCount: number, limits: Limits): StreamHeader {
  const n = payload.length;
  if (n < STRM_HEAD_SIZE) throw new CorruptError(`STRM: expected at least ${STRM_HEAD_SIZE} bytes, found ${n}`, { offset });
  const dv = view(payload);
  const fcount = dv.getUint32(0, true), bcount = dv.getUint32(4, true);
  const mode = payload[8];
  const rstep = dv.getFloat64(12, true), tstep = dv.getFloat64(20, true), sstep = dv.getFloat64(28, true);
  if (fcount !== frameCount) {
    throw new CorruptError(`STRM: Frame_Count ${fcount} differs from META frame_count ${frameCount}`, { offset });
  }
  if (!(bcount >= 1 && bcount <= fcount)) {
    throw new CorruptError(`STRM: Block_Count must be 1..${fcount}, found ${bcount}`, { offset: offset + 4 });
  }
  // "The payload length MUST be exactly 36 + 16 Block_Count."
  if (n !== STRM_HEAD_SIZE + STRM_ENTRY_SIZE * bcount) {
    throw new CorruptError(`STRM: expected ${STRM_HEAD_SIZE + 16 * bcount} bytes for ${bcount} blocks, found ${n}`,
      { offset });
  }
  if (mode !== SCALE_NONE && mode !== SCALE_AXIS) {
    throw new ReservedValueError(`STRM: Scale_Mode ${mode} is not assigned`, { offset: offset + 8 });
  }
  if (payload[9] || payload[10] || payload[11]) {
    throw new ReservedValueError("STRM: Reserved bytes must be 0", { offset: offset + 9 });
  }
  for (const [name, v, at] of [["Rotation_Step", rstep, 12], ["Translation_Step", tstep, 20]] as const) {
    if (!(Number.isFinite(v) && v > 0)) {
      throw new CorruptError(`STRM: ${name} must be finite and > 0, found ${v}`, { offset: offset + at });
    }
  }
  if (mode === SCALE_AXIS && !(Number.isFinite(sstep) && sstep > 0)) {
    throw new CorruptError(`STRM: Scale_Step must be finite and > 0 with Scale_Mode 1, found ${sstep}`,
      { offset: offset + 28 });
  }
  if (mode === SCALE_NONE && sstep !== 0) {
    throw new CorruptError(`STRM: Scale_Step must be 0 with Scale_Mode 0, found ${sstep}`, { offset: offset + 28 });
  }
  const offs: number[] = new Array(bcount);
  const first = new Uint32Array(bcount), count = new Uint32Array(bcount);
  for (let b = 0; b < bcount; b++) {
    const at = STRM_HEAD_SIZE + STRM_ENTRY_SIZE * b;
    const lo = dv.getUint32(at, true), hi = dv.getUint32(at + 4, true);
    if (hi >= 2 ** 21) throw new CorruptError(`STRM: Block_Offset of block ${b} is beyond any file`, { offset: offset + at });
    offs[b] = hi * 2 ** 32 + lo;
    first[b] = dv.getUint32(at + 8, true);
    count[b] = dv.getUint32(at + 12, true);
  }
  // "1 <= Block_Frames <= 65536"
  for (let b = 0; b < bcount; b++) {
    if (count[b] < 1 || count[b] > HARD_LIMITS.maxBlockFrames) {
      throw new CorruptError(`STRM: block ${b} has ${count[b]} frames, expected 1..65536`,
        { offset: offset + STRM_HEAD_SIZE + 16 * b + 12 });
    }
  }
  for (let b = 0; b < bcount; b++) {
    if (count[b] > limits.maxBlockFrames) {
      throw new LimitError(`STRM: block ${b} has ${count[b]} frames, the limit is ${limits.maxBlockFrames}`,
        { offset: offset + STRM_HEAD_SIZE + 16 * b + 12 });
    }
  }
  // "First_Frame of block 0 is 0; First_Frame of block b+1 is First_Frame + Block_Frames of
  // block b; the last block ends at F"
  let expect = 0;
  for (let b = 0; b < bcount; b++) {
    if (first[b] !== expect) {
      throw new CorruptError(`STRM: blocks must tile frames 0..${fcount - 1} in order; block ${b} starts at ${first[b]}`,
        { offset: offset + STRM_HEAD_SIZE + 16 * b + 8 });
    }
    expect += count[b];
  }
  if (expect !== fcount) {
    throw new CorruptError(`STRM: the blocks end at frame ${expect}, expected ${fcount}`,
      { offset: offset + STRM_HEAD_SIZE + 16 * (bcount - 1) + 8 });
  }
  // "Block_Offset values strictly increase"
  for (let b = 1; b < bcount; b++) {
    if (!(offs[b] > offs[b - 1])) {
      throw new CorruptError("STRM: Block_Offset values must strictly increase", { offset: offset + STRM_HEAD_SIZE + 16 * b });
    }
  }
  return {
    frameCount: fcount, blockCount: bcount, scaleMode: mode, rotationStep: rstep, translationStep: tstep,
    scaleStep: sstep, blockOffsets: offs, firstFrames: first, blockFrames: count,
    planeCount: mode === SCALE_AXIS ? 9 : 6,
  };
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

/** Quantized values of one block, Int32Array [n][B][C] (prediction undone). */
export function parseBlock(payload: Uint8Array, offset: number, h: StreamHeader, block: number, boneCount: number,
                           limits: Limits): Int32Array {
  const nb = payload.length;
  if (nb < FBLK_HEAD_SIZE) throw new CorruptError(`FBLK: expected at least ${FBLK_HEAD_SIZE} bytes, found ${nb}`, { offset });
  const dv = view(payload);
  const first = dv.getUint32(0, true), n = dv.getUint32(4, true);
  const predictor = payload[8], planes = payload[9];
  if (first !== h.firstFrames[block] || n !== h.blockFrames[block]) {
    throw new CorruptError(`FBLK: block ${block} declares frames ${first}+${n}, the index says ` +
      `${h.firstFrames[block]}+${h.blockFrames[block]}`, { offset, frame: first });
  }
  if (predictor > 2) throw new ReservedValueError(`FBLK: Predictor ${predictor} is not assigned`, { offset: offset + 8, frame: first });
  if (planes !== h.planeCount) {
    throw new CorruptError(`FBLK: Plane_Count must be ${h.planeCount}, found ${planes}`, { offset: offset + 9, frame: first });
  }
  if (nb < 10 + planes) throw new CorruptError("FBLK: payload ends inside the Width table", { offset: offset + 10, frame: first });
  const widths = Array.from(payload.subarray(10, 10 + planes));
  widths.forEach((w, c) => {
    if (w !== 0 && w !== 1 && w !== 2 && w !== 4) {
      throw new CorruptError(`FBLK: plane ${c} has Width ${w}, expected 0, 1, 2 or 4`,
        { offset: offset + 10 + c, frame: first });
    }
  });
  const perPlane = boneCount * n;
  // Not in the spec's limits: the decoded block (n B values per plane, then n B bone motions of
  // 31 float64 each in motion.ts) is held at once; bound it like a decompressed size.
  const decoded = perPlane * (4 * planes + 8 * 31);
  if (decoded > limits.maxDecompressed) {
    throw new LimitError(`FBLK: block ${block} (${n} frames x ${boneCount} bones) decodes to ${decoded} bytes, ` +
      `the limit is ${limits.maxDecompressed}`, { offset, frame: first });
  }
  const total = widths.reduce((a, w) => a + w, 0) * perPlane;
  const data = decompressExact(payload.subarray(10 + planes), total, offset + 10 + planes, `FBLK ${block}`, limits);
  const ddv = new DataView(data.buffer, data.byteOffset, data.byteLength);
  const out = new Int32Array(n * boneCount * planes);
  let at = 0;
  for (let c = 0; c < planes; c++) {
    const w = widths[c];
    if (w === 0) continue;        // "a plane of width 0 holds no bytes and all its values are 0"
    for (let j = 0; j < boneCount; j++) {
      // element j n + f (bone-major, frame-fastest)
      let q1 = 0, d = 0;
      for (let f = 0; f < n; f++) {
        const e = at + w * (j * n + f);
        const u = w === 1 ? data[e] : w === 2 ? ddv.getUint16(e, true) : ddv.getUint32(e, true);
        const x = (u >>> 1) ^ -(u & 1);                         // zigzag
        let q: number;
        if (predictor === 0 || f === 0) q = x;
        else if (predictor === 1) q = q1 + x;                   // q[f-1] + x[f]
        else {
          // 2 q[f-1] - q[f-2] + x[f] = q[f-1] + d[f], d[f] = d[f-1] + x[f] (d[1] = x[1])
          d = f === 1 ? x : d + x;
          if (Math.abs(d) > 2 * QMAX) {
            throw new CorruptError(`FBLK: plane ${c} value exceeds 2^28 in magnitude`,
              { offset, frame: first + f, bone: j });
          }
          q = q1 + d;
        }
        // "Every q MUST satisfy |q| <= 2^28 (CORRUPT)."
        if (Math.abs(q) > QMAX) {
          throw new CorruptError(`FBLK: plane ${c} value ${q} exceeds 2^28 in magnitude`,
            { offset, frame: first + f, bone: j });
        }
        // "every value of planes 6-8 MUST satisfy |Scale_Step q| <= 64 (CORRUPT)"
        if (c >= 6 && Math.abs(q) * h.scaleStep > MAX_LOG_SCALE) {
          throw new CorruptError(`FBLK: log-scale ${Math.abs(q) * h.scaleStep} is beyond +-${MAX_LOG_SCALE}`,
            { offset, frame: first + f, bone: j });
        }
        q1 = q;
        out[(f * boneCount + j) * planes + c] = q;
      }
    }
    at += w * perPlane;
  }
  return out;
}
