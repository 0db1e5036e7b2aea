/**
 * PGRP and PBLK: particle groups (spec section 16, version 1.3).
 *
 * `parseGroups` takes the CRC-checked PGRP payloads (in file order) with what META, BIND, BONE
 * and RSDL say (N, B, the surface's ids, RSDL's Max_Error); checks each PGRP's fields in the
 * order of the table of 16.1, then the rules that concern that chunk, then, after the last one,
 * that the ids of all groups are distinct; gives the decoder's list of groups, the surface group
 * first, with what reconstruction needs of each: the rest positions (Kinds 1, 2) or positions
 * (Kind 3), decoded as an RBLK payload of one frame with a prediction of 0 (residual.ts), and the
 * weights (Kinds 1, 2), a SKIN payload for G points (skin.ts); both with the identity as the
 * storage order ("the group's storage order is its group order"). `parsePblk` reads one PBLK:
 * its Group field, then the RBLK payload for the group's G points (residual.ts). The counterpart
 * of the Python package's `decode/groups.py`.
 */
import { CorruptError, LimitError, ReservedValueError } from "./errors.js";
import {
  KINDS, KIND_STATIC, KIND_SURFACE, Limits, MAX_GROUP_COUNT, MAX_GROUP_NAME, MAX_MAGNITUDE, MIN_NAME_BYTE, MOVING_KINDS,
  PBLK_FIELD, PGRP_FIELD, PGRP_RESERVED_SIZE, PGRP_SIZE_SIZE, SURFACE_NAME, view,
} from "./layout.js";
import { BlockResidual, parseRblk } from "./residual.js";
import { Skin, parseSkin } from "./skin.js";
import { DEFAULT_WINDOW_POLICY, WindowPolicy } from "./window.js";
import { decompressExact } from "./zstd.js";

/** One particle group of an archive (spec section 16): the surface group is the mesh. */
export interface ParticleGroup {
  name: string;
  /** 0 surface, 1 interior, 2 carried, 3 static. */
  kind: number;
  /** G, the group's particles (N for the surface). */
  count: number;
  /** Every coordinate of every particle of the group is within it of the original (scene units);
   * null for the surface of an archive without a residual layer (no bound). */
  maxError: number | null;
  /** The particle ids in group order: for the surface META's `source_ids` or `source_id_runs`, or
   * 0..N-1 (a Float64Array only where META has a source id beyond the u32 range). */
  ids: Uint32Array | Float64Array;
  /** One value per particle in group order (input vertex order for the surface), or null. */
  attribute: Float32Array | null;
}

/** A group with what its frames need: the group index of its PGRP (-1 for a surface without
 * one), its rest positions (Kinds 1, 2) or positions (Kind 3), its weights (Kinds 1, 2). */
export interface GroupData {
  group: ParticleGroup;
  pgrp: number;
  positions: Float32Array | null;
  skin: Skin | null;
}

/** What the PGRP chunks are read with. */
export interface GroupContext {
  vertexCount: number;
  boneCount: number;
  /** Max_Error of RSDL, null without one (then the file has no PGRP chunks: reader.ts). */
  maxError: number | null;
  /** The surface's ids (META), or undefined for 0..N-1. */
  surfaceIds: Float64Array | undefined;
  limits: Limits;
  minor: number;
}

const KIND_NAMES = ["surface", "interior", "carried", "static"];
const utf8 = new TextDecoder("utf-8", { fatal: true });
/** The identity storage order of n points. */
const identity = (n: number) => Uint32Array.from({ length: n }, (_, i) => i);

/**
 * The groups of the file: the surface first, then one per PGRP payload (file order). Each PGRP
 * is checked by {@link parsePgrp}, then "the rules below that concern that chunk": "at most one
 * PGRP has Kind 0, and it is the first PGRP chunk"; "names of the file's groups are distinct";
 * without a Kind 0 PGRP "no other group may have that name" (surface); then, "after the last PGRP
 * chunk", the ids of all groups.
 */
export function parseGroups(payloads: Uint8Array[], offsets: number[], ctx: GroupContext): GroupData[] {
  const parsed: GroupData[] = [];
  payloads.forEach((p, g) => {
    const d = parsePgrp(p, offsets[g], g, ctx), { kind, name } = d.group;
    if (kind === KIND_SURFACE && g > 0) {
      throw new CorruptError(`PGRP ${g}: a Kind 0 (surface) PGRP must be the first PGRP chunk`, { offset: offsets[g] });
    }
    const named = parsed[0]?.group.kind === KIND_SURFACE || kind === KIND_SURFACE;
    if (parsed.some((x) => x.group.name === name) || (!named && name === SURFACE_NAME)) {
      throw new CorruptError(`PGRP ${g}: a second group named '${name}'` +
        (named ? "" : ` (the surface's name in a file without a Kind 0 PGRP)`), { offset: offsets[g] + PGRP_FIELD.name });
    }
    parsed.push(d);
  });
  const surfaceIds = ctx.surfaceIds ?? identity(ctx.vertexCount);
  const fitsU32 = surfaceIds.every((v) => v >= 0 && v <= 0xffffffff);
  const ids = ctx.surfaceIds && fitsU32 ? Uint32Array.from(surfaceIds) : surfaceIds;
  let groups: GroupData[];
  if (parsed[0]?.group.kind === KIND_SURFACE) {
    groups = [{ ...parsed[0], group: { ...parsed[0].group, ids } }, ...parsed.slice(1)];
  } else {
    const surface: ParticleGroup = {
      name: SURFACE_NAME, kind: KIND_SURFACE, count: ctx.vertexCount, maxError: ctx.maxError, ids, attribute: null,
    };
    groups = [{ group: surface, pgrp: -1, positions: null, skin: null }, ...parsed];
  }
  if (payloads.length) {
    // after the last PGRP: "every surface id ... MUST be in 0 .. 2^32 - 1", then "the ids of all
    // groups, the surface's included ..., MUST be distinct (CORRUPT)"
    const last = offsets[offsets.length - 1];
    if (!fitsU32) {
      const bad = surfaceIds.find((v) => !(v >= 0 && v <= 0xffffffff));
      throw new CorruptError(`META: the surface's source id ${bad} is not in 0 .. 2^32 - 1, as a file with particle ` +
        "groups needs", { offset: last });
    }
    checkDistinctIds(groups.map((d) => d.group), last);
  }
  return groups;
}

/** A field of a PGRP payload: its bytes and their file offset. */
interface Field { bytes: Uint8Array; offset: number }

const FIELD_NAMES = ["Ids", "Attribute", "Positions", "Weights"];

/** The four fields from `at`: "each a u32 Size then Size bytes ... The payload MUST end exactly at
 * the end of the fourth field, and each Size MUST be at most the bytes left in the payload (CORRUPT)". */
function readFields(payload: Uint8Array, at: number, offset: number, what: string): Field[] {
  return FIELD_NAMES.map((name, k) => {
    if (payload.length - at < PGRP_SIZE_SIZE) {
      throw new CorruptError(`${what}: the payload ends before the Size of ${name}`, { offset: offset + at });
    }
    const size = view(payload).getUint32(at, true);
    at += PGRP_SIZE_SIZE;
    if (size > payload.length - at) {
      throw new CorruptError(`${what}: ${name} declares ${size} bytes, ${payload.length - at} are left`,
        { offset: offset + at - PGRP_SIZE_SIZE });
    }
    const f = { bytes: payload.subarray(at, at + size), offset: offset + at };
    at += size;
    if (k === FIELD_NAMES.length - 1 && at !== payload.length) {
      throw new CorruptError(`${what}: ${payload.length - at} bytes after the Weights field`, { offset: offset + at });
    }
    return f;
  });
}

/**
 * One PGRP payload (spec 16.1), group index `g`, checked in the order of the table: the fixed
 * fields, the Name, the four fields' Sizes and the payload's end, which fields a Kind leaves
 * empty, then Ids, Attribute, Positions and Weights.
 */
function parsePgrp(payload: Uint8Array, offset: number, g: number, ctx: GroupContext): GroupData {
  const F = PGRP_FIELD, dv = view(payload);
  const at = (field: number) => ({ offset: offset + field });
  if (payload.length < F.name) {
    throw new CorruptError(`PGRP ${g}: expected at least ${F.name} bytes, found ${payload.length}`, { offset });
  }
  const kind = payload[F.kind];
  // "Kind: 0 surface, 1 interior, 2 carried, 3 static; other values RESERVED"
  if (!KINDS.includes(kind)) throw new ReservedValueError(`PGRP ${g}: Kind ${kind} is not assigned`, at(F.kind));
  const surface = kind === KIND_SURFACE, what = `PGRP ${g} (${KIND_NAMES[kind]})`;
  // "Name_Size: S, 1 <= S <= 64"
  const nameSize = payload[F.nameSize];
  if (nameSize < 1 || nameSize > MAX_GROUP_NAME) {
    throw new CorruptError(`${what}: Name_Size must be 1..${MAX_GROUP_NAME}, found ${nameSize}`, at(F.nameSize));
  }
  if (payload.subarray(F.reserved, F.reserved + PGRP_RESERVED_SIZE).some((b) => b !== 0)) {
    throw new ReservedValueError(`${what}: Reserved bytes must be 0`, at(F.reserved));
  }
  // "Count: G, the group's particles: at least 1 (CORRUPT), at most 2^24 and the caller's limit
  // on N (LIMIT); Kind 0: MUST equal N"
  const count = dv.getUint32(F.count, true), most = Math.min(MAX_GROUP_COUNT, ctx.limits.maxVertices);
  if (count === 0) throw new CorruptError(`${what}: Count must be at least 1, found 0`, at(F.count));
  if (count > most) throw new LimitError(`${what}: Count ${count} exceeds the limit ${most}`, at(F.count));
  if (surface && count !== ctx.vertexCount) {
    throw new CorruptError(`${what}: Count must equal N = ${ctx.vertexCount}, found ${count}`, at(F.count));
  }
  // "Max_Error: finite, > 0 and at most 2^48; Kind 0: MUST equal RSDL's Max_Error"
  const maxError = dv.getFloat64(F.maxError, true);
  if (!(Number.isFinite(maxError) && maxError > 0 && maxError <= MAX_MAGNITUDE)) {
    throw new CorruptError(`${what}: Max_Error must be finite, > 0 and at most 2^48, found ${maxError}`, at(F.maxError));
  }
  if (surface && maxError !== ctx.maxError) {
    throw new CorruptError(`${what}: Max_Error must equal RSDL's ${ctx.maxError}, found ${maxError}`, at(F.maxError));
  }
  const name = readName(payload.subarray(F.name, F.name + nameSize), nameSize, what, offset + F.name);
  const [ids, attribute, positions, weights] = readFields(payload, F.name + nameSize, offset, what);
  // "Kind 0: Size MUST be 0" (Ids, Positions); "Kinds 0 and 3: Size MUST be 0" (Weights)
  const empty: [string, Field, boolean][] = [["Ids", ids, surface], ["Positions", positions, surface],
    ["Weights", weights, !MOVING_KINDS.includes(kind)]];
  for (const [field, f, must] of empty) {
    if (must && f.bytes.length) {
      throw new CorruptError(`${what}: the ${field} field must be empty, it has ${f.bytes.length} bytes`,
        { offset: f.offset - PGRP_SIZE_SIZE });
    }
  }
  const group: ParticleGroup = {
    name, kind, count, maxError, ids: surface ? new Uint32Array(0) : readIds(ids, count, what, ctx),
    attribute: readAttribute(attribute, count, what, ctx),
  };
  return {
    group, pgrp: g, positions: surface ? null : readPositions(positions, count, maxError, what, ctx),
    skin: MOVING_KINDS.includes(kind) ? parseSkin(weights.bytes, weights.offset, count, ctx.boneCount, identity(count), ctx.limits, ctx.minor) : null,
  };
}

/** "Name: UTF-8, no byte below 0x20". */
function readName(bytes: Uint8Array, size: number, what: string, offset: number): string {
  if (bytes.length < size) throw new CorruptError(`${what}: the payload ends inside the Name`, { offset });
  let name: string;
  try {
    name = utf8.decode(bytes);
  } catch {
    throw new CorruptError(`${what}: Name is not UTF-8`, { offset });
  }
  const low = bytes.findIndex((b) => b < MIN_NAME_BYTE);
  if (low >= 0) throw new CorruptError(`${what}: Name has byte 0x${bytes[low].toString(16).padStart(2, "0")} below 0x20`, { offset: offset + low });
  return name;
}

/** "Other kinds: a zstd frame that decompresses to exactly 4 G bytes: G u32 differences d[e], from
 * which the particle ids in group order are id[0] = d[0] and id[e] = (id[e-1] + d[e]) mod 2^32".
 * (The surface's come from META: parseGroups.) */
function readIds(f: Field, count: number, what: string, ctx: GroupContext): Uint32Array {
  const size = Uint32Array.BYTES_PER_ELEMENT;
  const data = decompressExact(f.bytes, { expected: size * count, offset: f.offset, where: `${what} Ids`, limits: ctx.limits, minor: ctx.minor });
  const dv = view(data), ids = new Uint32Array(count);     // a Uint32Array stores sums modulo 2^32
  for (let e = 0; e < count; e++) ids[e] = (e ? ids[e - 1] : 0) + dv.getUint32(size * e, true);
  return ids;
}

/** "Attribute: Size 0 (no attribute), or a zstd frame that decompresses to exactly 4 G bytes: one
 * f32 per particle in group order (vertex order for Kind 0), each finite." */
function readAttribute(f: Field, count: number, what: string, ctx: GroupContext): Float32Array | null {
  if (!f.bytes.length) return null;
  const size = Float32Array.BYTES_PER_ELEMENT;
  const data = decompressExact(f.bytes, { expected: size * count, offset: f.offset, where: `${what} Attribute`, limits: ctx.limits, minor: ctx.minor });
  const dv = view(data), out = new Float32Array(count);
  for (let e = 0; e < count; e++) {
    out[e] = dv.getFloat32(size * e, true);
    if (!Number.isFinite(out[e])) throw new CorruptError(`${what}: the attribute of particle ${e} is ${out[e]}`, f);
  }
  return out;
}

/** "Positions: ... an RBLK payload (section 15.2) with First_Frame 0, Block_Frames 1 and G points
 * in group order, read with this group's Max_Error and with a prediction of 0: point e has
 * coordinate c equal to Step q[c][e][0] computed in float64, which MUST be at most 2^48 in
 * magnitude (CORRUPT), then rounded to float32." */
function readPositions(f: Field, count: number, maxError: number, what: string, ctx: GroupContext): Float32Array {
  const r = parseRblk(f.bytes, f.offset, 0, 1, count, identity(count), maxError, ctx.limits, ctx.minor, 0, DEFAULT_WINDOW_POLICY);
  const out = new Float32Array(r.q.length);
  for (let k = 0; k < r.q.length; k++) {
    const x = r.step * r.q[k];
    if (Math.abs(x) > MAX_MAGNITUDE) {
      throw new CorruptError(`${what}: coordinate ${k % 3} of particle ${Math.floor(k / 3)} is ${x}, beyond 2^48`, f);
    }
    out[k] = x;
  }
  return out;
}

/** "the ids of all groups, the surface's included ..., MUST be distinct (CORRUPT)". */
function checkDistinctIds(groups: ParticleGroup[], offset: number): void {
  const all = new Float64Array(groups.reduce((a, g) => a + g.ids.length, 0));
  let at = 0;
  for (const g of groups) { all.set(g.ids, at); at += g.ids.length; }
  all.sort();
  for (let i = 1; i < all.length; i++) {
    if (all[i] !== all[i - 1]) continue;
    const id = all[i], holders = groups.filter((g) => g.ids.includes(id)).map((g) => `'${g.name}'`);
    throw new CorruptError(`PGRP: particle id ${id} occurs more than once (groups ${holders.join(", ")})`, { offset });
  }
}

/**
 * One PBLK payload (spec 16.2) of group index `g`, for frames `firstFrame .. firstFrame + frames
 * - 1`: "Group: the group index of that PGRP chunk (CORRUPT otherwise)", then "an RBLK payload
 * (section 15.2) for the group's G points ... read with the group's Max_Error"; the frames of
 * frame `i`'s window kept (window.ts).
 */
export function parsePblk(payload: Uint8Array, offset: number, g: number, d: GroupData, firstFrame: number, frames: number,
                          limits: Limits, minor: number, i: number, policy: WindowPolicy): BlockResidual {
  if (payload.length < PBLK_FIELD.residual) {
    throw new CorruptError(`PBLK: expected at least ${PBLK_FIELD.residual} bytes, found ${payload.length}`, { offset });
  }
  const group = view(payload).getUint32(PBLK_FIELD.group, true);
  if (group !== g) {
    throw new CorruptError(`PBLK at frame ${firstFrame}: Group ${group}, expected ${g} ('${d.group.name}')`,
      { offset: offset + PBLK_FIELD.group, frame: firstFrame });
  }
  return parseRblk(payload.subarray(PBLK_FIELD.residual), offset + PBLK_FIELD.residual, firstFrame, frames, d.group.count,
    identity(d.group.count), d.group.maxError!, limits, minor, i, policy);
}

/** Whether a group is stored once (Kind 3: its Positions in every frame). */
export const isStatic = (d: GroupData) => d.group.kind === KIND_STATIC;
