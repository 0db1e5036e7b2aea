/**
 * BONE chunk: parents, rest pivots, rest orientations (spec section 6).
 *
 * Takes the CRC-checked payload and B from META; gives parents (int32 [B]), pivots (float64
 * [B, 3], the float32 values widened) and orientations normalised in float64 ([B, 4], w x y z).
 */
import { CorruptError } from "./errors.js";
import { BONE_FIELD, BONE_HEAD_SIZE, BONE_RECORD_SIZE, ORIENTATION_TOLERANCE, view } from "./layout.js";

export interface Bones {
  parents: Int32Array;
  pivots: Float64Array;
  orientations: Float64Array;
}

export function parseBones(payload: Uint8Array, offset: number, boneCount: number): Bones {
  const n = payload.length;
  // "The payload length MUST be exactly 4 + 32 B."
  const size = BONE_HEAD_SIZE + BONE_RECORD_SIZE * boneCount;
  if (n !== size) {
    throw new CorruptError(`BONE: expected ${size} bytes for ${boneCount} bones, found ${n}`, { offset });
  }
  const dv = view(payload);
  const count = dv.getUint32(0, true);            // Bone_Count
  if (count !== boneCount) {
    throw new CorruptError(`BONE: Bone_Count ${count} differs from META bone_count ${boneCount}`, { offset });
  }
  const parents = new Int32Array(boneCount);
  const pivots = new Float64Array(boneCount * 3);
  const orientations = new Float64Array(boneCount * 4);
  for (let j = 0; j < boneCount; j++) {
    const at = BONE_HEAD_SIZE + BONE_RECORD_SIZE * j;
    const p = dv.getInt32(at + BONE_FIELD.parent, true);
    // "-1 for a root, else 0 <= Parent < j"
    if (!(p === -1 || (p >= 0 && p < j))) {
      throw new CorruptError(`BONE: bone ${j} has parent ${p}, expected -1 or 0..${j - 1}`,
        { offset: offset + at, bone: j });
    }
    parents[j] = p;
  }
  for (let j = 0; j < boneCount; j++) {
    const at = BONE_HEAD_SIZE + BONE_RECORD_SIZE * j;
    for (let c = 0; c < 3; c++) pivots[3 * j + c] = dv.getFloat32(at + BONE_FIELD.pivot + 4 * c, true);
    for (let c = 0; c < 4; c++) orientations[4 * j + c] = dv.getFloat32(at + BONE_FIELD.orientation + 4 * c, true);
    const vals = [...pivots.subarray(3 * j, 3 * j + 3), ...orientations.subarray(4 * j, 4 * j + 4)];
    if (!vals.every(Number.isFinite)) {
      throw new CorruptError(`BONE: bone ${j} has a non-finite pivot or orientation`, { offset: offset + at + BONE_FIELD.pivot, bone: j });
    }
  }
  for (let j = 0; j < boneCount; j++) {
    const o = orientations.subarray(4 * j, 4 * j + 4);
    const norm = Math.sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2] + o[3] * o[3]);
    // "abs(norm - 1) <= 1e-3"; "Decoders normalise o_j (in float64)".
    if (!(Math.abs(norm - 1) <= ORIENTATION_TOLERANCE)) {
      throw new CorruptError(`BONE: bone ${j} orientation has norm ${norm.toPrecision(6)}, expected 1 within ` +
        `${ORIENTATION_TOLERANCE}`, { offset: offset + BONE_HEAD_SIZE + BONE_RECORD_SIZE * j + BONE_FIELD.orientation, bone: j });
    }
    for (let c = 0; c < 4; c++) o[c] /= norm;
  }
  return { parents, pivots, orientations };
}
