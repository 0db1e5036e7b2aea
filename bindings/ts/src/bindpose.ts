/**
 * BIND chunk: the Draco bind pose and the storage order (spec section 5).
 *
 * Takes the CRC-checked payload, N and M from META; gives the rest positions (float32 [N, 3],
 * in the input's vertex order), the faces (uint32 [M, 3]) and the storage order sigma. The
 * Draco bitstream is decoded with the official wasm decoder (the `draco3d` package).
 */
import { BindPoseError, CorruptError } from "./errors.js";
import { BIND_FIELD, BIND_FIXED_SIZE, LOOSE_FIELD, LOOSE_RECORD_SIZE, MAX_MAGNITUDE, view } from "./layout.js";

/* Minimal typing of the parts of the draco3d decoder module used here. */
/* eslint-disable @typescript-eslint/no-explicit-any */
export type DracoDecoderModule = any;

export interface DracoOptions {
  /** An already created draco3d decoder module: of draco3d 1.5.7, whose acceptance spec section 5 makes normative. */
  dracoModule?: DracoDecoderModule;
  /** The bytes of `draco_decoder.wasm` (browsers: fetch it and pass it here). */
  dracoWasm?: ArrayBuffer | Uint8Array;
}

let defaultModule: Promise<DracoDecoderModule> | undefined;

/** The draco3d decoder module: the caller's, or one created once per process / page. */
export async function loadDraco(opts: DracoOptions = {}): Promise<DracoDecoderModule> {
  if (opts.dracoModule) return opts.dracoModule;
  if (opts.dracoWasm) {
    const mod: any = await import("draco3d");
    const create = mod.createDecoderModule ?? mod.default.createDecoderModule;
    return create({ wasmBinary: opts.dracoWasm });
  }
  if (!defaultModule) {
    defaultModule = (async () => {
      const mod: any = await import("draco3d");
      const create = mod.createDecoderModule ?? mod.default.createDecoderModule;
      return create({});
    })();
  }
  return defaultModule;
}

export interface BindPose {
  /** Rest positions, float32 [N * 3], input order. */
  vertices: Float32Array;
  /** Faces, [M * 3] vertex indices, Draco's order. */
  faces: Uint32Array;
  /** sigma: vertex index of each storage position. */
  storageOrder: Uint32Array;
  /** Loose vertex indices, record order. */
  loose: Uint32Array;
  /** Draco points P (before splitting vertices are merged). */
  pointCount: number;
}

/** (Draco bytes, loose records) after checking the sizes ("exactly 8 + D + 16 L"). */
function splitPayload(payload: Uint8Array, offset: number) {
  const n = payload.length;
  const fixed = BIND_FIXED_SIZE, at = BIND_FIELD.draco;
  if (n < fixed) throw new CorruptError(`BIND: expected at least ${fixed} bytes, the payload has ${n}`, { offset });
  const dv = view(payload);
  const d = dv.getUint32(BIND_FIELD.dracoSize, true);
  if (d > n - fixed) throw new CorruptError(`BIND: Draco_Size ${d} exceeds the ${n - fixed} bytes available`, { offset });
  // Loose_Count follows the Draco bytes
  const loose = dv.getUint32(at + d, true);
  if (loose > Math.floor((n - fixed - d) / LOOSE_RECORD_SIZE) || n !== fixed + d + LOOSE_RECORD_SIZE * loose) {
    throw new CorruptError(`BIND: expected a payload of ${fixed} + ${d} + ${LOOSE_RECORD_SIZE} x ${loose} bytes, ` +
      `found ${n}`, { offset: offset + at + d });
  }
  return { draco: payload.subarray(at, at + d), looseCount: loose, looseAt: fixed + d, dv };
}

interface DracoMesh { points: Float32Array; src: Uint32Array; tri: Uint32Array; }

function dracoDecode(M: DracoDecoderModule, bytes: Uint8Array, offset: number): DracoMesh {
  const fail = (m: string): never => { throw new BindPoseError(`BIND: ${m}`, { offset }); };
  const decoder = new M.Decoder();
  const mesh = new M.Mesh();
  const ptrs: number[] = [];
  try {
    const i8 = new Int8Array(bytes.buffer, bytes.byteOffset, bytes.byteLength);
    const buffer = new M.DecoderBuffer();
    let type: number;
    try {
      buffer.Init(i8, i8.length);
      type = decoder.GetEncodedGeometryType(buffer);
    } finally {
      M.destroy(buffer);
    }
    if (type !== M.TRIANGULAR_MESH) fail("the Draco bitstream does not hold a triangle mesh");
    const status = decoder.DecodeArrayToMesh(i8, i8.length, mesh);
    if (!status.ok() || mesh.ptr === 0) fail(`the Draco bitstream does not decode (${status.error_msg()})`);
    // "exactly one attribute of type POSITION (3 components) and exactly one attribute of type
    // GENERIC with 1 component of data type UINT32".
    const pos: any[] = [], gen: any[] = [];
    for (let i = 0; i < mesh.num_attributes(); i++) {
      const a = decoder.GetAttribute(mesh, i);
      if (a.attribute_type() === M.POSITION) pos.push(a);
      else if (a.attribute_type() === M.GENERIC) gen.push(a);
    }
    if (pos.length !== 1 || gen.length !== 1) {
      fail(`expected one POSITION and one GENERIC attribute, found ${pos.length} and ${gen.length}`);
    }
    if (gen[0].num_components() !== 1 || gen[0].data_type() !== M.DT_UINT32) {
      fail("the GENERIC attribute must be 1 component of UINT32");
    }
    if (pos[0].num_components() !== 3) fail("the POSITION attribute must have 3 components");
    const p = mesh.num_points(), f = mesh.num_faces();
    const take = (bytesLen: number) => { const ptr = M._malloc(Math.max(bytesLen, 4)); ptrs.push(ptr); return ptr; };
    const pp = take(p * 12);
    if (!decoder.GetAttributeDataArrayForAllPoints(mesh, pos[0], M.DT_FLOAT32, p * 12, pp)) fail("POSITION data");
    const sp = take(p * 4);
    if (!decoder.GetAttributeDataArrayForAllPoints(mesh, gen[0], M.DT_UINT32, p * 4, sp)) fail("GENERIC data");
    const tp = take(f * 12);
    if (!decoder.GetTrianglesUInt32Array(mesh, f * 12, tp)) fail("triangle data");
    const heap: ArrayBuffer = M.HEAPU8.buffer;
    return {
      points: new Float32Array(heap, pp, p * 3).slice(),
      src: new Uint32Array(heap, sp, p).slice(),
      tri: new Uint32Array(heap, tp, f * 3).slice(),
    };
  } finally {
    for (const ptr of ptrs) M._free(ptr);
    M.destroy(mesh);
    M.destroy(decoder);
  }
}

/** Rest positions being assigned: each vertex once, in storage order. */
interface Assign { vertices: Float32Array; seen: Uint8Array; sigma: Uint32Array; count: number }

/** Rules 1-2 over the Draco points. */
function assignPoints(as: Assign, points: Float32Array, src: Uint32Array, at: number): void {
  const n = as.seen.length;
  for (let d = 0; d < src.length; d++) {
    const s = src[d];
    // 1. "every src[d] MUST be < N"
    if (s >= n) throw new BindPoseError(`BIND: Draco point ${d} has source index ${s}, expected < ${n}`, { offset: at });
    // 2. "the rest position of vertex src[d] is P[d] for the smallest d with that source index"
    if (!as.seen[s]) {
      as.seen[s] = 1;
      as.sigma[as.count++] = s;
      for (let c = 0; c < 3; c++) as.vertices[3 * s + c] = points[3 * d + c];
    }
  }
}

/** Rule 3 over the loose records; gives their indices. */
function assignLoose(as: Assign, dv: DataView, looseAt: number, looseCount: number, offset: number): Uint32Array {
  // 3. "each loose record gives the rest position of vertex Index; Index MUST be < N and MUST NOT
  // be the source index of a Draco point or of an earlier loose record"
  const n = as.seen.length;
  const loose = new Uint32Array(looseCount);
  for (let r = 0; r < looseCount; r++) {
    const at = looseAt + LOOSE_RECORD_SIZE * r;
    const i = dv.getUint32(at + LOOSE_FIELD.index, true);
    if (i >= n) throw new BindPoseError(`BIND: loose record ${r} has index ${i}, expected < ${n}`, { offset: offset + at });
    if (as.seen[i]) {
      throw new BindPoseError(`BIND: loose record ${r} names vertex ${i}, which already has a position`,
        { offset: offset + at });
    }
    as.seen[i] = 1;
    loose[r] = i;
    as.sigma[as.count++] = i;
    for (let c = 0; c < 3; c++) as.vertices[3 * i + c] = dv.getFloat32(at + LOOSE_FIELD.position + 4 * c, true);
  }
  return loose;
}

/** Rule 4. */
function checkPositions(as: Assign, offset: number): void {
  const n = as.seen.length, v = as.vertices;
  // 4. "every vertex 0 <= i < N MUST have received a position"
  if (as.count !== n) {
    throw new BindPoseError(`BIND: vertex ${as.seen.indexOf(0)} (of ${n}) receives no position; ${n - as.count} are ` +
      "missing", { offset });
  }
  for (let i = 0; i < v.length; i++) {
    // "every coordinate MUST be finite and at most 2^48 in magnitude"
    if (!(Math.abs(v[i]) <= MAX_MAGNITUDE)) {
      throw new BindPoseError(`BIND: vertex ${Math.floor(i / 3)} has a coordinate ${v[i]}, expected finite and ` +
        `at most 2^${Math.log2(MAX_MAGNITUDE)} in magnitude`, { offset });
    }
  }
}

/** Apply the six rules of spec section 5. */
export function decodeBindPose(M: DracoDecoderModule, payload: Uint8Array, offset: number,
                               vertexCount: number, faceCount: number): BindPose {
  const { draco, looseCount, looseAt, dv } = splitPayload(payload, offset);
  const dracoAt = offset + BIND_FIELD.draco;
  const { points, src, tri } = dracoDecode(M, draco, dracoAt);
  const n = vertexCount, np = src.length;
  // 6. "every Draco point MUST be a corner of at least one triangle"
  const used = new Uint8Array(np);
  for (let t = 0; t < tri.length; t++) {
    if (tri[t] >= np) throw new BindPoseError("BIND: a Draco triangle names a point that does not exist", { offset: dracoAt });
    used[tri[t]] = 1;
  }
  const unused = used.indexOf(0);
  if (unused >= 0) throw new BindPoseError(`BIND: Draco point ${unused} is a corner of no triangle`, { offset: dracoAt });
  const as: Assign = { vertices: new Float32Array(n * 3), seen: new Uint8Array(n), sigma: new Uint32Array(n), count: 0 };
  assignPoints(as, points, src, dracoAt);
  const loose = assignLoose(as, dv, looseAt, looseCount, offset);
  checkPositions(as, offset);
  // 5. "the faces are (src[a], src[b], src[c]) for every Draco triangle ...; their number MUST equal M"
  if (tri.length / 3 !== faceCount) {
    throw new BindPoseError(`BIND: expected ${faceCount} faces (META), the Draco mesh has ${tri.length / 3}`,
      { offset: dracoAt });
  }
  const faces = new Uint32Array(tri.length);
  for (let t = 0; t < tri.length; t++) faces[t] = src[tri[t]];
  return { vertices: as.vertices, faces, storageOrder: as.sigma, loose, pointCount: np };
}
