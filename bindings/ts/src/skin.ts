/**
 * SKIN chunk: quantized skinning weights (spec section 7).
 *
 * Takes the CRC-checked payload, N, B and the storage order sigma of BIND; gives per vertex (in
 * the input's order) K bone indices and K quantized weights, and W_max.
 */
import { CorruptError, ReservedValueError } from "./errors.js";
import { INDEX_SIZES, Limits, MAX_INFLUENCES, MAX_U8_BONES, SKIN_FIELD, SKIN_HEAD_SIZE, WEIGHT_MAX } from "./layout.js";
import { decompressExact } from "./zstd.js";

export interface Skin {
  /** K, influences per vertex. */
  influences: number;
  /** Bone index of influence k of vertex i at [i * K + k]. */
  indices: Uint16Array;
  /** Quantized weight of influence k of vertex i at [i * K + k]; sums to weightMax. */
  quantizedWeights: Uint16Array;
  /** 255 or 65535. */
  weightMax: number;
}

export function parseSkin(payload: Uint8Array, offset: number, vertexCount: number, boneCount: number,
                          storageOrder: Uint32Array, limits: Limits, minor: number): Skin {
  if (payload.length < SKIN_HEAD_SIZE) {
    throw new CorruptError(`SKIN: expected at least ${SKIN_HEAD_SIZE} bytes, found ${payload.length}`, { offset });
  }
  const F = SKIN_FIELD;
  const k = payload[F.influences], isz = payload[F.indexSize], wsz = payload[F.weightSize];
  const reserved = payload[F.reserved];
  if (!(k >= 1 && k <= MAX_INFLUENCES)) {
    throw new CorruptError(`SKIN: Influences must be 1..${MAX_INFLUENCES}, found ${k}`, { offset: offset + F.influences });
  }
  // "1 (u8, allowed only when B <= 256) or 2 (u16)"
  if (!INDEX_SIZES.includes(isz) || (isz === 1 && boneCount > MAX_U8_BONES)) {
    throw new CorruptError(`SKIN: Index_Size ${isz} is not valid for ${boneCount} bones`, { offset: offset + F.indexSize });
  }
  const wmax = WEIGHT_MAX[wsz];
  if (wmax === undefined) {
    throw new CorruptError(`SKIN: Weight_Size must be 1 or 2, found ${wsz}`, { offset: offset + F.weightSize });
  }
  if (reserved !== 0) throw new ReservedValueError(`SKIN: Reserved byte must be 0, found ${reserved}`, { offset: offset + F.reserved });
  const n = vertexCount;
  // "decompresses to exactly N K (Index_Size + Weight_Size) bytes"
  const data = decompressExact(payload.subarray(F.data),
    { expected: n * k * (isz + wsz), offset: offset + F.data, where: "SKIN", limits, minor });
  const dv = new DataView(data.buffer, data.byteOffset, data.byteLength);
  const indices = new Uint16Array(n * k);
  const weights = new Uint16Array(n * k);
  const wAt = n * k * isz;
  for (let e = 0; e < n; e++) {
    const v = storageOrder[e];       // "element e of plane k belongs to vertex sigma[e]"
    let sum = 0;
    for (let c = 0; c < k; c++) {
      const el = c * n + e;
      const j = isz === 1 ? data[el] : dv.getUint16(2 * el, true);
      const w = wsz === 1 ? data[wAt + el] : dv.getUint16(wAt + 2 * el, true);
      // "every J[k][e] < B (also where the weight is 0)"
      if (j >= boneCount) {
        throw new CorruptError(`SKIN: vertex ${v} names bone ${j}, expected < ${boneCount}`, { offset: offset + F.data });
      }
      indices[v * k + c] = j;
      weights[v * k + c] = w;
      sum += w;
    }
    // "sum_k W[k][e] = W_max exactly for every e"
    if (sum !== wmax) {
      throw new CorruptError(`SKIN: weights of vertex ${v} sum to ${sum}, expected ${wmax}`, { offset: offset + F.data });
    }
  }
  return { influences: k, indices, quantizedWeights: weights, weightMax: wmax };
}
