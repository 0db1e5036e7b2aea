/**
 * Container layout: the format's constants in one place (spec sections 2, 3, 9, 12), the
 * CRC-32 of section 1 and the caller's limits.
 */
import { LimitError } from "./errors.js";

/** `89 53 53 4B 0D 0A 1A 0A` (spec section 2). */
export const SIGNATURE = new Uint8Array([0x89, 0x53, 0x53, 0x4b, 0x0d, 0x0a, 0x1a, 0x0a]);
export const VERSION_MAJOR = 1;
export const HEADER_SIZE = 12;
export const CHUNK_HEAD_SIZE = 8;
export const CHUNK_OVERHEAD = 12;

export const META = "META";
export const BIND = "BIND";
export const BONE = "BONE";
export const SKIN = "SKIN";
export const STRM = "STRM";
export const FBLK = "FBLK";
export const SEND = "SEND";
/** Critical chunks in the order they must appear (FBLK repeats Block_Count times). */
export const CRITICAL_ORDER = [META, BIND, BONE, SKIN, STRM, FBLK, SEND] as const;

export const BONE_RECORD_SIZE = 32;
export const LOOSE_RECORD_SIZE = 16;
export const STRM_HEAD_SIZE = 36;
export const STRM_ENTRY_SIZE = 16;
export const FBLK_HEAD_SIZE = 10;
export const SCALE_NONE = 0;
export const SCALE_AXIS = 1;
export const QMAX = 2 ** 28;
export const MAX_INFLUENCES = 8;

/** Hard limits of spec section 12; a caller may lower any of them. */
export interface Limits {
  maxChunkLength: number;
  maxVertices: number;
  maxFaces: number;
  maxBones: number;
  maxFrames: number;
  maxBlockFrames: number;
  maxDecompressed: number;
  maxDepth: number;
}

export const HARD_LIMITS: Readonly<Limits> = Object.freeze({
  maxChunkLength: 2 ** 30,
  maxVertices: 2 ** 24,
  maxFaces: 2 ** 25,
  maxBones: 4096,
  maxFrames: 2 ** 28,
  maxBlockFrames: 65536,
  maxDecompressed: 2 ** 30,
  maxDepth: 32,
});

/** The caller's limits merged over the hard ones; a limit above the hard one is an error. */
export function resolveLimits(limits?: Partial<Limits>): Limits {
  const out = { ...HARD_LIMITS } as Limits;
  if (!limits) return out;
  for (const [k, v] of Object.entries(limits) as [keyof Limits, number][]) {
    if (v === undefined) continue;
    if (!(k in HARD_LIMITS)) throw new TypeError(`unknown limit ${k}`);
    if (!Number.isInteger(v) || v < 0 || v > HARD_LIMITS[k]) {
      throw new RangeError(`limits.${k} must be an integer in [0, ${HARD_LIMITS[k]}], got ${v}`);
    }
    out[k] = v;
  }
  return out;
}

/** A chunk is critical when bit 5 of its first type byte is 0 (spec section 3). */
export function isCritical(type: string): boolean {
  return (type.charCodeAt(0) & 0x20) === 0;
}

const CRC_TABLE = (() => {
  const t = new Uint32Array(256);
  for (let n = 0; n < 256; n++) {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    t[n] = c >>> 0;
  }
  return t;
})();

/** Continue a CRC-32 (ISO 3309, reflected 0x04C11DB7) over `data`; start with 0. */
export function crc32(data: Uint8Array, crc = 0): number {
  let c = ~crc >>> 0;
  for (let i = 0; i < data.length; i++) c = CRC_TABLE[(c ^ data[i]) & 0xff] ^ (c >>> 8);
  return ~c >>> 0;
}

/** Throw LIMIT when `value > limit`. */
export function checkLimit(what: string, value: number, limit: number, offset?: number): void {
  if (value > limit) throw new LimitError(`${what} = ${value} exceeds the limit ${limit}`, { offset });
}

/** A little-endian reader over a byte view. */
export function view(b: Uint8Array): DataView {
  return new DataView(b.buffer, b.byteOffset, b.byteLength);
}
