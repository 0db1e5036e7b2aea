/**
 * Container layout: every constant of the format in one place (spec sections 2-15), the CRC-32
 * of section 1 and the caller's limits. The counterpart of the Python package's
 * `container/layout.py`; a parser names a byte of the format only through this module.
 */
import { LimitError } from "./errors.js";

// --- signature and header (spec section 2) ---------------------------------------------------
/** `89 53 53 4B 0D 0A 1A 0A`. */
export const SIGNATURE = new Uint8Array([0x89, 0x53, 0x53, 0x4b, 0x0d, 0x0a, 0x1a, 0x0a]);
export const VERSION_MAJOR = 1;
/** What a writer writes, with or without a residual layer (spec section 2). A decoder accepts any
 * Version_Minor. */
export const VERSION_MINOR = 2;
/** What a writer writes for a file with particle groups (PGRP, PBLK: spec section 16). */
export const VERSION_MINOR_GROUPS = 3;
/** What a writer writes for a file with a packed residual plane (RBLK Packing: spec section 15.2). */
export const VERSION_MINOR_PACKED = 4;
/** From this Version_Minor on, every zstd frame MUST have its content checksum (spec section 1). */
export const VERSION_MINOR_CHECKSUM = 2;
/** Offsets in the file of the header's fields (u8 Version_Major, u8 Version_Minor, u16 Flags). */
export const HEADER_FIELD = { versionMajor: 8, versionMinor: 9, flags: 10 } as const;
export const HEADER_SIZE = 12;

// --- chunks (spec section 3) -----------------------------------------------------------------
/** Chunk_Type (4 ASCII letters) and u32 Length. */
export const CHUNK_TYPE_SIZE = 4;
export const CHUNK_HEAD_SIZE = 8;
export const CHUNK_LENGTH_AT = 4;
/** The u32 CRC after the payload. */
export const CHUNK_CRC_SIZE = 4;
/** Head and CRC. */
export const CHUNK_OVERHEAD = 12;
/** Bit 5 of the first type byte: 0 for a critical chunk. */
export const ANCILLARY_BIT = 0x20;

export const META = "META";
export const BIND = "BIND";
export const BONE = "BONE";
export const SKIN = "SKIN";
export const STRM = "STRM";
export const FBLK = "FBLK";
export const SEND = "SEND";
/** Residual-layer parameters (version 1.1, spec section 15.1). */
export const RSDL = "RSDL";
/** The residual of one block (version 1.1, spec section 15.2). */
export const RBLK = "RBLK";
/** One particle group (version 1.3, spec section 16.1). */
export const PGRP = "PGRP";
/** A moving group's residual for one block (version 1.3, spec section 16.2). */
export const PBLK = "PBLK";
/** Critical chunks that come once each, in this order, before the frame blocks (spec section 3). */
export const FIXED_ORDER: readonly string[] = [META, BIND, BONE, SKIN, STRM];
/** Every critical chunk type of the format: FIXED_ORDER, an optional RSDL, with it PGRP chunks,
 * then FBLK (each immediately followed by its RBLK when RSDL is present, and the RBLK by a PBLK
 * per moving group) Block_Count times, then SEND. */
export const CRITICAL_TYPES: readonly string[] = [...FIXED_ORDER, RSDL, PGRP, FBLK, RBLK, PBLK, SEND];
/** Chunks whose CRC may be checked when their block is decoded rather than when scanned (step 5). */
export const LAZY_TYPES: readonly string[] = [FBLK, RBLK, PBLK];

// --- META (spec section 4) -------------------------------------------------------------------
/** "dt >= 2^-40 max(|t0|, |t0 + dt (F - 1)|)", so that the frame times are distinct. */
export const DT_MIN_RATIO = 2 ** -40;

// --- BIND (spec section 5) -------------------------------------------------------------------
/** u32 Draco_Size at 0, the Draco bytes from 4; u32 Loose_Count follows them. */
export const BIND_FIELD = { dracoSize: 0, draco: 4 } as const;
/** Draco_Size and Loose_Count: the payload is `8 + D + 16 L` bytes. */
export const BIND_FIXED_SIZE = 8;
/** Loose record: u32 Index, f32 X, Y, Z. */
export const LOOSE_RECORD_SIZE = 16;
export const LOOSE_FIELD = { index: 0, position: 4 } as const;
/** Bound on every rest coordinate (section 5) and bone-matrix entry (section 10). */
export const MAX_MAGNITUDE = 2 ** 48;

// --- BONE (spec section 6) -------------------------------------------------------------------
/** u32 Bone_Count, then B records: the payload is `4 + 32 B` bytes. */
export const BONE_HEAD_SIZE = 4;
/** Bone record: i32 Parent, f32[3] Pivot, f32[4] Orientation. */
export const BONE_RECORD_SIZE = 32;
export const BONE_FIELD = { parent: 0, pivot: 4, orientation: 16 } as const;
/** `abs(norm - 1) <= 1e-3` for a rest orientation. */
export const ORIENTATION_TOLERANCE = 1e-3;

// --- SKIN (spec section 7) -------------------------------------------------------------------
/** u8 Influences, u8 Index_Size, u8 Weight_Size, u8 Reserved, then the zstd frame. */
export const SKIN_FIELD = { influences: 0, indexSize: 1, weightSize: 2, reserved: 3, data: 4 } as const;
export const SKIN_HEAD_SIZE = 4;
/** K, influences per vertex: 1 <= K <= 8. */
export const MAX_INFLUENCES = 8;
export const INDEX_SIZES: readonly number[] = [1, 2];
/** Index_Size 1 (u8) "allowed only when B <= 256". */
export const MAX_U8_BONES = 256;
/** W_max by Weight_Size: the weights of a vertex sum to it exactly. */
export const WEIGHT_MAX: Readonly<Record<number, number>> = Object.freeze({ 1: 255, 2: 65535 });

// --- STRM (spec section 8) -------------------------------------------------------------------
/** u32 Frame_Count, u32 Block_Count, u8 Scale_Mode, u8[3] Reserved, f64 Rotation_Step,
 * f64 Translation_Step, f64 Scale_Step. */
export const STRM_FIELD = {
  frameCount: 0, blockCount: 4, scaleMode: 8, reserved: 9, rotationStep: 12, translationStep: 20, scaleStep: 28,
} as const;
export const STRM_RESERVED_SIZE = 3;
export const STRM_HEAD_SIZE = 36;
/** Index entry: u64 Block_Offset, u32 First_Frame, u32 Block_Frames. */
export const STRM_ENTRY_SIZE = 16;
export const STRM_ENTRY_FIELD = { blockOffset: 0, firstFrame: 8, blockFrames: 12 } as const;
/** Offset in the STRM payload of block `b`'s index entry: `36 + 16 b`. */
export const strmEntryOffset = (b: number) => STRM_HEAD_SIZE + STRM_ENTRY_SIZE * b;
/** Scale_Mode 0: no scale; 1: three log-quantized factors per bone. */
export const SCALE_NONE = 0;
export const SCALE_AXIS = 1;

// --- FBLK (spec section 9) -------------------------------------------------------------------
/** u32 First_Frame, u32 Block_Frames, u8 Predictor, u8 Plane_Count, u8[C] Width, zstd frame. */
export const FBLK_FIELD = { firstFrame: 0, blockFrames: 4, predictor: 8, planeCount: 9, widths: 10 } as const;
export const FBLK_HEAD_SIZE = 10;
/** Plane_Count by Scale_Mode. */
export const PLANES: Readonly<Record<number, number>> = Object.freeze({ [SCALE_NONE]: 6, [SCALE_AXIS]: 9 });
/** Planes 0-2 rotation, 3-5 translation, 6-8 scale (Scale_Mode 1 only). */
export const ROTATION_PLANE = 0;
export const TRANSLATION_PLANE = 3;
export const SCALE_PLANE = 6;
/** Bytes per value of a plane. */
export const PLANE_WIDTHS: readonly number[] = [0, 1, 2, 4];
/** The assigned Predictor values (the prediction itself is in predict.ts). */
export const PREDICTOR_NONE = 0;
export const PREDICTOR_PREVIOUS = 1;
export const PREDICTOR_LINEAR = 2;
export const PREDICTORS: readonly number[] = [PREDICTOR_NONE, PREDICTOR_PREVIOUS, PREDICTOR_LINEAR];
/** `|q| <= 2^28` for every quantized value. */
export const QMAX = 2 ** 28;
/** `|Scale_Step q| <= 64` for every value of planes 6-8. */
export const MAX_LOG_SCALE = 64;

// --- RSDL and RBLK: the residual layer (spec section 15) -----------------------------------
/** RSDL: f64 Max_Error, u8[8] Reserved; the payload is exactly 16 bytes. */
export const RSDL_FIELD = { maxError: 0, reserved: 8 } as const;
export const RSDL_RESERVED_SIZE = 8;
export const RSDL_SIZE = 16;
/** RBLK: u32 First_Frame, u32 Block_Frames, f64 Step, u8 Predictor, u8 Spatial, u8[3] Width,
 * u8[3] Packing, then (when some Packing is not 0, version 1.4) u32[3] Escapes, then the zstd
 * frame: at `data` without Escapes, at `packedData` with them. */
export const RBLK_FIELD = {
  firstFrame: 0, blockFrames: 4, step: 8, predictor: 16, spatial: 17, widths: 18, packing: 21, data: 24,
  escapes: 24, packedData: 36,
} as const;
export const RBLK_HEAD_SIZE = 24;
/** Escapes: u32 M[c] per plane, after the head when some Packing[c] is not 0. */
export const RBLK_ESCAPES_SIZE = 12;
export const RBLK_ESCAPE_SIZE = 4;
/** The head with Escapes: the zstd frame starts here. */
export const RBLK_PACKED_HEAD_SIZE = RBLK_HEAD_SIZE + RBLK_ESCAPES_SIZE;
/** Packing 0: Width[c] byte planes; 1, 2 or 4: fields of that many bits with escapes (1.4). */
export const PACKING_BYTES = 0;
export const PACKINGS: readonly number[] = [PACKING_BYTES, 1, 2, 4];
/** Bits per byte of the packed fields (bit i is bit i mod 8 of byte floor(i / 8)), and the value
 * of a byte plane's unit (byte k of a value counts 256^k). */
export const BYTE_BITS = 8;
export const BYTE_VALUES = 0x100;
/** "every cap + x MUST be below 2^32". */
export const U32_END = 2 ** 32;
/** Coordinate planes x, y, z of the scene axes. */
export const RBLK_PLANES = 3;
/** Spatial 0: none; 1: previous vertex in storage order (a running sum over the vertices). */
export const SPATIAL_NONE = 0;
export const SPATIAL_PREVIOUS = 1;
export const SPATIALS: readonly number[] = [SPATIAL_NONE, SPATIAL_PREVIOUS];
/** "every resulting |y| MUST be at most 2^30" after the spatial running sum. */
export const RESIDUAL_SUM_MAX = 2 ** 30;

// --- PGRP and PBLK: particle groups (spec section 16) ---------------------------------------
/** PGRP: u8 Kind, u8 Name_Size, u8[2] Reserved, u32 Count, f64 Max_Error, then Name (S bytes)
 * and four fields, each a u32 Size then Size bytes: Ids, Attribute, Positions, Weights. */
export const PGRP_FIELD = { kind: 0, nameSize: 1, reserved: 2, count: 4, maxError: 8, name: 16 } as const;
export const PGRP_RESERVED_SIZE = 2;
/** The u32 Size before each of the four fields. */
export const PGRP_SIZE_SIZE = 4;
/** Kind 0 surface, 1 interior, 2 carried, 3 static; other values RESERVED. */
export const KIND_SURFACE = 0;
export const KIND_INTERIOR = 1;
export const KIND_CARRIED = 2;
export const KIND_STATIC = 3;
export const KINDS: readonly number[] = [KIND_SURFACE, KIND_INTERIOR, KIND_CARRIED, KIND_STATIC];
/** Kinds that move: they are skinned and have a PBLK after every RBLK. */
export const MOVING_KINDS: readonly number[] = [KIND_INTERIOR, KIND_CARRIED];
/** Name_Size S: 1 <= S <= 64. */
export const MAX_GROUP_NAME = 64;
/** Names below this byte are not allowed ("no byte below 0x20"). */
export const MIN_NAME_BYTE = 0x20;
/** The surface group's name without a Kind 0 PGRP (no other group may have it). */
export const SURFACE_NAME = "surface";
/** At most 255 PGRP chunks; Count G of a group at most 2^24 (spec section 12: LIMIT). */
export const MAX_GROUPS = 255;
export const MAX_GROUP_COUNT = 2 ** 24;
/** PBLK: u32 Group, then an RBLK payload. */
export const PBLK_FIELD = { group: 0, residual: 4 } as const;

// --- zstd frames (spec sections 1 and 12) ----------------------------------------------------
/** The largest Window_Size of a zstd frame (a single-segment frame's is its Frame_Content_Size). */
export const MAX_ZSTD_WINDOW = 2 ** 23;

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
  return (type.charCodeAt(0) & ANCILLARY_BIT) === 0;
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
