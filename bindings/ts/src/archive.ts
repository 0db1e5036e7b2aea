/**
 * Opening an archive: the decoder's public object (spec sections 2-10, 15 and 16).
 *
 * `openArchive(bytes)` scans the whole chunk table first (spec section 3, steps 1-6; so a
 * cut-off file is TRUNCATED before anything else), decodes and checks everything before the
 * first block (META, BIND, BONE, SKIN, STRM, and RSDL and the PGRP chunks when the file has a
 * residual layer and particle groups), and decodes a frame block (FBLK, then its RBLK and PBLK
 * chunks), after checking its CRC, only when a frame in it is asked for; the block index in
 * STRM gives random access.
 *
 * Without a residual layer a frame is the skinned motion (spec section 10), computed in
 * float64 and rounded to float32. With one, the skinned motion is the prediction P, kept in
 * float64, and frame `f` of vertex `sigma[e]` is `P_c + Step q[c][e][f]` rounded once to
 * float32 (spec section 15.2): every coordinate is then within `maxError` of the original.
 *
 * Particle groups (spec section 16): `groups` lists the surface first, then one group per PGRP;
 * `groupPositions(g, f)` gives group `g`'s frame `f`: for Kinds 1 and 2 the float64 skinning of
 * its rest positions with its weights and the frame's bone matrices plus `Step q` of its PBLK,
 * rounded once to float32; for Kind 3 its stored positions.
 */
import { CorruptError, StretchSkinError } from "./errors.js";
import {
  BIND, BONE, CHUNK_OVERHEAD, Limits, META, RSDL, SKIN, STRM, STRM_ENTRY_FIELD, STRM_FIELD, VERSION_MAJOR,
  resolveLimits, strmEntryOffset,
} from "./layout.js";
import { ChunkRef, ChunkScanner, payloadOffset, readPayload } from "./reader.js";
import { Metadata, parseMeta } from "./meta.js";
import { DracoDecoderModule, DracoOptions, decodeBindPose, loadDraco } from "./bindpose.js";
import { parseBones } from "./bones.js";
import { parseSkin } from "./skin.js";
import { StreamHeader, blockOf, parseBlock, parseStrm } from "./stream.js";
import { BlockMotion, orientationMatrices, reconstruct } from "./motion.js";
import { Skinner } from "./skinning.js";
import { BlockResidual, parseRblk, parseRsdl } from "./residual.js";
import { GroupData, ParticleGroup, isStatic, parseGroups, parsePblk } from "./groups.js";
import { sourceIds } from "./meta.js";
import { DEFAULT_WINDOW_POLICY, WindowPolicy } from "./window.js";
import { loadZstd } from "./zstd.js";

export interface OpenOptions extends DracoOptions {
  /** Lower limits than the format's hard ones (spec section 12). */
  limits?: Partial<Limits>;
  /** How much of a frame block is decoded at once (window.ts): blocks whose decoding holds more
   * than `streamAbove` bytes (16 MiB) are streamed, keeping `windowBytes` (4 MiB) of frames. */
  window?: Partial<WindowPolicy>;
  /** Also read and check every frame block now (otherwise blocks are checked when used). */
  verify?: boolean;
}

/** The rest state, stored once: bind pose, faces, bones, skinning weights. */
export interface Rig {
  vertexCount: number;
  faceCount: number;
  boneCount: number;
  /** Rest positions float32 [N * 3], the input's vertex order. */
  vertices: Float32Array;
  /** Triangles [M * 3]. */
  faces: Uint32Array;
  /** Parent of each bone, -1 for a root; parents come first. */
  parents: Int32Array;
  /** Rest pivots p_j, [B * 3]. */
  pivots: Float64Array;
  /** Rest orientations o_j normalised, [B * 4] (w, x, y, z). */
  orientations: Float64Array;
  /** K, influences per vertex (1..8). */
  influences: number;
  /** Bone of influence k of vertex i at [i * K + k]. */
  weightIndices: Uint16Array;
  /** Quantized weight of influence k of vertex i at [i * K + k] (sum: weightMax). */
  quantizedWeights: Uint16Array;
  /** 255 or 65535. */
  weightMax: number;
  /** Storage order sigma of spec section 5. */
  storageOrder: Uint32Array;
  /** Bone names from META, when present. */
  boneNames?: string[];
}

/** The motion of all bones in one frame (spec section 10). */
export interface FrameMotion {
  frame: number;
  time: number;
  /** g_j, rotation relative to rest, [B * 4] (w, x, y, z). */
  rotations: Float64Array;
  /** t_j, world position of each pivot, [B * 3]. */
  translations: Float64Array;
  /** s_j, scale factors along the rest axes, [B * 3], or null without scale. */
  scales: Float64Array | null;
  /** Bone matrices [B * 12], row-major 3x4 `[A_j | t_j - A_j p_j]`: v' = sum_k w_k M_j [v; 1]. */
  matrices: Float64Array;
}

/** The chunks of one frame block and bytes that hold them. */
export interface BlockChunks {
  fblk: ChunkRef;
  /** Its RBLK, with a residual layer. */
  rblk?: ChunkRef;
  /** Its PBLK chunks, one per group of Kind 1 or 2 in file order (with particle groups). */
  pblks?: ChunkRef[];
  /** Bytes holding both chunks: `bytes[0]` is the byte at file offset `base`. */
  bytes: Uint8Array;
  base: number;
}

/** A decoded stretchskin archive; see {@link openArchive}. */
export class Archive {
  readonly metadata: Metadata;
  readonly rig: Rig;
  readonly stream: StreamHeader;
  readonly frameCount: number;
  readonly version: [number, number];
  readonly limits: Limits;
  /**
   * Max_Error of RSDL (spec section 15.1): with a residual layer, every coordinate of every
   * decoded frame is within it of the original, in scene units (spec section 11). `null` for
   * an archive without a residual layer, whose error is what the skin leaves (no bound).
   */
  readonly maxError: number | null;
  /**
   * The particle groups (spec section 16): the surface group first (the mesh: named by a Kind 0
   * PGRP, else "surface"), then one per PGRP chunk in file order. Only the surface for an archive
   * without PGRP chunks.
   */
  readonly groups: readonly ParticleGroup[];
  private readonly groupData: GroupData[];
  /** Per group (list index): its skinning (Kinds 1, 2), float64 prediction, the last residual
   * decoded from its PBLK. */
  private readonly groupState = new Map<number, { skinner: Skinner; prediction: Float64Array; moving: number;
    cache?: { block: number; residual: BlockResidual } }>();
  private readonly orient: Float64Array;
  private readonly skinner: Skinner;
  private readonly policy: WindowPolicy;
  /** The frames decoded last: frames lo..lo + frames - 1 of the block. */
  private cache: { block: number; lo: number; motion: BlockMotion } | undefined;
  private residualCache: { block: number; residual: BlockResidual } | undefined;
  /** The error of each FBLK ("F" + block) and RBLK ("R" + block) that failed to decode, given
   * again without decoding again (a failed streamed block leaves its zstd context behind: zstd.ts). */
  private readonly failures = new Map<string, StretchSkinError>();
  /** The float64 prediction of one frame (residual layer only). */
  private readonly prediction: Float64Array;
  /** Blocks whose Block_Offset has been checked, and blocks that have fully arrived. */
  private offsetsChecked = 0;
  private checkedBlocks = 0;

  /** Built from a scanner that has passed STRM; `bytes()` gives the bytes received so far. */
  constructor(draco: DracoDecoderModule, protected readonly scanner: ChunkScanner,
              protected readonly bytes: () => Uint8Array, limits: Limits, policy: Partial<WindowPolicy> = {}) {
    this.limits = limits;
    this.policy = { ...DEFAULT_WINDOW_POLICY, ...policy };
    const c = scanner.critical, p = scanner.payloads;
    const at = (t: string) => payloadOffset(c.get(t)!);
    this.version = [VERSION_MAJOR, scanner.minor];
    const meta = parseMeta(p.get(META)!, at(META), limits);
    this.metadata = meta;
    const n = meta.vertex_count, m = meta.face_count, b = meta.bone_count, f = meta.frame_count;
    const bp = decodeBindPose(draco, p.get(BIND)!, at(BIND), n, m);
    const bones = parseBones(p.get(BONE)!, at(BONE), b);
    const skin = parseSkin(p.get(SKIN)!, at(SKIN), n, b, bp.storageOrder, limits, scanner.minor);
    this.stream = parseStrm(p.get(STRM)!, at(STRM), f, limits);
    this.checkBlocks(scanner.done);            // STRM's Block_Offset constraints, before RSDL's (file order)
    this.maxError = scanner.hasResidual ? parseRsdl(p.get(RSDL)!, at(RSDL)) : null;
    this.groupData = parseGroups(scanner.groupPayloads, scanner.groups.map(payloadOffset), {
      vertexCount: n, boneCount: b, maxError: this.maxError, surfaceIds: sourceIds(meta), limits, minor: scanner.minor,
    });
    this.groups = this.groupData.map((d) => d.group);
    this.frameCount = f;
    this.rig = {
      vertexCount: n, faceCount: m, boneCount: b, vertices: bp.vertices, faces: bp.faces,
      parents: bones.parents, pivots: bones.pivots, orientations: bones.orientations,
      influences: skin.influences, weightIndices: skin.indices, quantizedWeights: skin.quantizedWeights,
      weightMax: skin.weightMax, storageOrder: bp.storageOrder, boneNames: meta.bone_names,
    };
    this.orient = orientationMatrices(bones.orientations);
    this.skinner = new Skinner(bp.vertices, skin.indices, skin.quantizedWeights, skin.weightMax, skin.influences);
    this.prediction = new Float64Array(this.maxError === null ? 0 : 3 * n);
  }

  /** True when the archive has a residual layer (RSDL, RBLK: spec section 15). */
  get hasResidual(): boolean {
    return this.maxError !== null;
  }

  /** "the b-th FBLK chunk of the file starts at Block_Offset of block b"; all blocks present when
   * `complete`. A block has arrived with its FBLK and, with a residual layer, its RBLK. */
  protected checkBlocks(complete: boolean): void {
    const h = this.stream, blocks = this.scanner.blocks;
    const strmAt = payloadOffset(this.scanner.critical.get(STRM)!);
    if (blocks.length > h.blockCount || (complete && blocks.length !== h.blockCount)) {
      throw new CorruptError(`STRM lists ${h.blockCount} blocks, the file has ${complete ? "" : "at least "}${blocks.length} FBLK chunks`,
        { offset: strmAt + STRM_FIELD.blockCount });
    }
    for (let i = this.offsetsChecked; i < blocks.length; i++) {
      if (blocks[i].offset !== h.blockOffsets[i]) {
        throw new CorruptError(`STRM: Block_Offset of block ${i} is ${h.blockOffsets[i]}, the FBLK chunk is at ${blocks[i].offset}`,
          { offset: strmAt + strmEntryOffset(i) + STRM_ENTRY_FIELD.blockOffset });
      }
    }
    this.offsetsChecked = blocks.length;
    this.checkedBlocks = this.scanner.completeBlocks;
  }

  /** Frames whose block has arrived (all of them once the archive is complete). */
  get framesAvailable(): number {
    const k = Math.min(this.checkedBlocks, this.stream.blockCount);
    return k === 0 ? 0 : this.stream.firstFrames[k - 1] + this.stream.blockFrames[k - 1];
  }

  /** Time of frame `f` in seconds (`t0 + f dt` or `times[f]`). */
  time(f: number): number {
    const m = this.metadata;
    return m.times ? m.times[f] : m.t0! + f * m.dt!;
  }

  /** The block that holds frame `f`. */
  blockOf(f: number): number {
    return blockOf(this.stream, this.frameIndex(f));
  }

  /** Stored bytes of the block holding frame `f` (its whole FBLK chunk, and RBLK and PBLK chunks
   * with a residual layer and moving groups) over its frame count; NaN before the block has arrived. */
  bytesPerFrame(f: number): number {
    const b = this.blockOf(f);
    const c = this.blockChunks(b);
    if (!c) return NaN;
    const size = [c.fblk, c.rblk, ...(c.pblks ?? [])].reduce((a, r) => a + (r ? r.length + CHUNK_OVERHEAD : 0), 0);
    return size / this.stream.blockFrames[b];
  }

  /** File offsets and sizes of all chunks scanned so far. */
  get chunks(): readonly ChunkRef[] {
    return this.scanner.chunks;
  }

  private frameIndex(f: number): number {
    if (!Number.isInteger(f)) throw new TypeError(`frame index must be an integer, got ${f}`);
    if (f < 0 || f >= this.frameCount) throw new RangeError(`frame ${f} is outside 0..${this.frameCount - 1}`);
    return f;
  }

  /** Block `block`'s chunks, or undefined while its bytes are not at hand (not arrived yet). */
  protected blockChunks(block: number): BlockChunks | undefined {
    if (block >= this.checkedBlocks) return undefined;
    const s = this.scanner;
    return { fblk: s.blocks[block], rblk: s.residuals[block], pblks: s.groupBlocks[block], bytes: this.bytes(), base: 0 };
  }

  /** The error for a block whose bytes are not at hand. */
  protected notAtHand(block: number): Error {
    return new RangeError(`block ${block} has not arrived yet (${this.checkedBlocks} of ${this.stream.blockCount})`);
  }

  private chunksAtHand(block: number): BlockChunks {
    const c = this.blockChunks(block);
    if (!c) throw this.notAtHand(block);
    return c;
  }

  /** Decoded motion of frames of `f`'s block, `f` among them (the last ones are cached), and
   * `f`'s index in it. */
  private motionAt(f: number): { motion: BlockMotion; i: number } {
    const b = this.blockOf(f), i = f - this.stream.firstFrames[b];
    const c = this.cache;
    if (c?.block === b && i >= c.lo && i < c.lo + c.motion.frames) return { motion: c.motion, i: i - c.lo };
    const chunks = this.chunksAtHand(b), ref = chunks.fblk;
    const { v, motion } = this.once(`F${b}`, () => {
      // "MUST make it [the CRC check] before it uses any byte of that payload"
      const payload = readPayload(chunks.bytes, ref, chunks.base);
      const v = parseBlock(payload, payloadOffset(ref), this.stream, b, this.rig.boneCount, this.limits,
        this.scanner.minor, i, this.policy);
      return { v, motion: reconstruct(v.q, v.hi - v.lo, this.rig.parents, this.rig.pivots, this.orient, this.stream,
        this.stream.firstFrames[b] + v.lo) };
    });
    this.cache = { block: b, lo: v.lo, motion };
    return { motion, i: i - v.lo };
  }

  /** Decoded residual of frames of `f`'s block, `f` among them, from its RBLK (the last ones are
   * cached), and `f`'s index in it; a RangeError for an archive without a residual layer. */
  private residualAt(f: number): { residual: BlockResidual; i: number } {
    if (this.maxError === null) throw new RangeError("this archive has no residual layer (RSDL)");
    const b = this.blockOf(f), i = f - this.stream.firstFrames[b];
    const c = this.residualCache;
    if (c?.block === b && i >= c.residual.lo && i < c.residual.lo + c.residual.frames) {
      return { residual: c.residual, i: i - c.residual.lo };
    }
    const chunks = this.chunksAtHand(b), ref = chunks.rblk!, h = this.stream, maxError = this.maxError;
    const residual = this.once(`R${b}`, () => {
      // "MUST make it [the CRC check] before it uses any byte of that payload"
      const payload = readPayload(chunks.bytes, ref, chunks.base);
      return parseRblk(payload, payloadOffset(ref), h.firstFrames[b], h.blockFrames[b], this.rig.vertexCount,
        this.rig.storageOrder, maxError, this.limits, this.scanner.minor, i, this.policy);
    });
    this.residualCache = { block: b, residual };
    return { residual, i: i - residual.lo };
  }

  /** `decode()`, unless the chunk `key` failed before: then its error again. */
  private once<T>(key: string, decode: () => T): T {
    const failed = this.failures.get(key);
    if (failed) throw failed;
    try {
      return decode();
    } catch (e) {
      if (e instanceof StretchSkinError) this.failures.set(key, e);
      throw e;
    }
  }

  /** Check block `b` now: CRCs, headers, zstd frames and every value of its FBLK (and RBLK, and
   * PBLK chunks), in file order. */
  protected checkBlock(b: number): void {
    const f = this.stream.firstFrames[b];
    this.motionAt(f);
    if (this.hasResidual) this.residualAt(f);
    this.groupData.forEach((d, g) => { if (d.skin) this.groupResidualAt(g, f); });
  }

  /** The list index of group `group` (an index into {@link groups}, or a name). */
  groupIndex(group: number | string): number {
    const g = typeof group === "string" ? this.groups.findIndex((x) => x.name === group) : group;
    if (typeof group === "string" && g < 0) throw new RangeError(`no group named '${group}'`);
    if (!(Number.isInteger(g) && g >= 0 && g < this.groups.length)) {
      throw new RangeError(`group ${group} is outside 0..${this.groups.length - 1}`);
    }
    return g;
  }

  /** Skinning, prediction buffer and PBLK position of moving group `g` (list index). */
  private groupStateOf(g: number) {
    let st = this.groupState.get(g);
    if (!st) {
      const d = this.groupData[g], k = d.skin!;
      st = { skinner: new Skinner(d.positions!, k.indices, k.quantizedWeights, k.weightMax, k.influences),
        prediction: new Float64Array(d.positions!.length), moving: this.scanner.moving.indexOf(d.pgrp) };
      this.groupState.set(g, st);
    }
    return st;
  }

  /** Decoded residual of moving group `g` (list index) for frames of `f`'s block, `f` among them,
   * from its PBLK (the last ones are cached), and `f`'s index in it. */
  private groupResidualAt(g: number, f: number): { residual: BlockResidual; i: number } {
    const st = this.groupStateOf(g), d = this.groupData[g];
    const b = this.blockOf(f), i = f - this.stream.firstFrames[b];
    const c = st.cache;
    if (c?.block === b && i >= c.residual.lo && i < c.residual.lo + c.residual.frames) {
      return { residual: c.residual, i: i - c.residual.lo };
    }
    const chunks = this.chunksAtHand(b), ref = chunks.pblks![st.moving], h = this.stream;
    const residual = this.once(`P${d.pgrp}:${b}`, () => {
      // "MUST make it [the CRC check] before it uses any byte of that payload"
      const payload = readPayload(chunks.bytes, ref, chunks.base);
      return parsePblk(payload, payloadOffset(ref), d.pgrp, d, h.firstFrames[b], h.blockFrames[b], this.limits,
        this.scanner.minor, i, this.policy);
    });
    st.cache = { block: b, residual };
    return { residual, i: i - residual.lo };
  }

  /**
   * Positions of group `group` (an index into {@link groups}, or its name) in frame `f`, float32
   * [G * 3] in group order, into `out` when given. The surface group's are {@link positions}. A
   * group of Kind 1 or 2: "the prediction P of section 10 step 6 for the rest positions u_e (as
   * float32) and the weights of the group, with the bone matrices of frame f, computed in float64
   * ..., plus Step q of the group's PBLK, as in section 15.2, rounded to float32"; Kind 3: "its
   * Positions, for every f".
   */
  groupPositions(group: number | string, f: number, out?: Float32Array): Float32Array {
    const g = this.groupIndex(group), d = this.groupData[g];
    if (g === 0) return this.positions(f, out);
    const res = out ?? new Float32Array(3 * d.group.count);
    if (isStatic(d)) {
      this.blockOf(f);
      res.set(d.positions!);
      return res;
    }
    const m = this.matricesOf(f), st = this.groupStateOf(g);
    const { residual: r, i } = this.groupResidualAt(g, f);
    const p = st.skinner.prediction(m, st.prediction);
    // "plus Step q of the group's PBLK ... rounded to float32"
    const per = p.length, q = r.q, step = r.step;
    for (let k = 0, o = i * per; k < per; k++, o++) res[k] = p[k] + step * q[o];
    return res;
  }

  /** Frames `start..stop-1` of {@link groupPositions} of group `group`, float32 [(stop - start) * G * 3]. */
  groupFrames(group: number | string, start = 0, stop = this.frameCount): Float32Array {
    const g = this.groupIndex(group);
    return this.range(start, stop, (f, out) => this.groupPositions(g, f, out), 3 * this.groups[g].count);
  }

  /** Bone motion of frame `f`: rotations, pivot positions, scales and 3x4 bone matrices. */
  motion(f: number): FrameMotion {
    const { motion: bm, i } = this.motionAt(f);
    const nb = this.rig.boneCount;
    return {
      frame: f,
      time: this.time(f),
      rotations: bm.rotations.slice(4 * nb * i, 4 * nb * (i + 1)),
      translations: bm.translations.slice(3 * nb * i, 3 * nb * (i + 1)),
      scales: bm.scales ? bm.scales.slice(3 * nb * i, 3 * nb * (i + 1)) : null,
      matrices: bm.matrices.slice(12 * nb * i, 12 * nb * (i + 1)),
    };
  }

  /** The bone matrices of frame `f`, [B * 12], a view of the cache. */
  private matricesOf(f: number): Float64Array {
    const { motion, i } = this.motionAt(f), nb = this.rig.boneCount;
    return motion.matrices.subarray(12 * nb * i, 12 * nb * (i + 1));
  }

  /** Bone matrices of frame `f`, [B * 12] row-major 3x4, into `out` when given. */
  boneMatrices(f: number, out?: Float64Array): Float64Array {
    const m = this.matricesOf(f);
    if (!out) return m.slice();
    out.set(m);
    return out;
  }

  /**
   * Decoded vertex positions of frame `f`, float32 [N * 3], input vertex order, into `out` when
   * given. Without a residual layer: the skinned motion (CPU skinning in float64, rounded to
   * float32). With one: the float64 prediction plus `Step q`, rounded once to float32, every
   * coordinate within {@link maxError} of the original.
   */
  positions(f: number, out?: Float32Array): Float32Array {
    const m = this.matricesOf(f);
    if (this.maxError === null) return this.skinner.positions(m, out);
    const { residual: r, i } = this.residualAt(f);
    const p = this.skinner.prediction(m, this.prediction);
    const per = p.length, res = out ?? new Float32Array(per), q = r.q, step = r.step;
    // "P_c + Step q[c][e][f], computed in float64 ... and rounded to float32": the store into a
    // Float32Array rounds to nearest, ties to even
    for (let k = 0, o = i * per; k < per; k++, o++) res[k] = p[k] + step * q[o];
    return res;
  }

  /**
   * The skinned motion of frame `f` alone, float32 [N * 3], input vertex order: what GPU
   * skinning shows (the prediction of spec section 10 rounded to float32). The same as
   * {@link positions} for an archive without a residual layer.
   */
  skinPositions(f: number, out?: Float32Array): Float32Array {
    return this.skinner.positions(this.matricesOf(f), out);
  }

  /**
   * The decoded residual `Step q` of frame `f` (spec section 15.2), float32 [N * 3], input
   * vertex order (zeros for an archive without a residual layer): what is added to the skinned
   * motion, e.g. after GPU skinning or for a colour map. Reads the block's RBLK only.
   */
  residual(f: number, out?: Float32Array): Float32Array {
    const per = this.rig.vertexCount * 3;
    const res = out ?? new Float32Array(per);
    this.blockOf(f);
    if (this.maxError === null) return res.fill(0);
    const { residual: r, i } = this.residualAt(f), q = r.q, step = r.step;
    for (let k = 0, o = i * per; k < per; k++, o++) res[k] = step * q[o];
    return res;
  }

  /** Frames `start..stop-1` of {@link positions}, float32 [(stop - start) * N * 3], frame-major. */
  frames(start = 0, stop = this.frameCount): Float32Array {
    return this.range(start, stop, (f, out) => this.positions(f, out));
  }

  /** Frames `start..stop-1` of {@link skinPositions} (the skinned motion alone), frame-major. */
  skinFrames(start = 0, stop = this.frameCount): Float32Array {
    return this.range(start, stop, (f, out) => this.skinPositions(f, out));
  }

  /** Frames `start..stop-1` of {@link residual} (`Step q`, zeros without a residual layer), frame-major. */
  residuals(start = 0, stop = this.frameCount): Float32Array {
    return this.range(start, stop, (f, out) => this.residual(f, out));
  }

  /** A RangeError unless `start..stop-1` are frames of the archive. */
  protected checkRange(start: number, stop: number): void {
    if (!(Number.isInteger(start) && Number.isInteger(stop) && 0 <= start && start <= stop && stop <= this.frameCount)) {
      throw new RangeError(`frame range ${start}:${stop} is outside 0:${this.frameCount}`);
    }
  }

  private range(start: number, stop: number, one: (f: number, out: Float32Array) => Float32Array,
                per = this.rig.vertexCount * 3): Float32Array {
    this.checkRange(start, stop);
    const out = new Float32Array((stop - start) * per);
    for (let f = start; f < stop; f++) one(f, out.subarray((f - start) * per, (f - start + 1) * per));
    return out;
  }

  /** Decode every block now (checks every FBLK, RBLK and PBLK: CRC, header, zstd, |q|, in file order). */
  verifyBlocks(): void {
    for (let b = 0; b < this.stream.blockCount; b++) this.checkBlock(b);
  }
}

/**
 * Open an archive held in memory.
 *
 * @throws StretchSkinError with the stable code of spec section 13.
 */
export async function openArchive(bytes: Uint8Array | ArrayBuffer, opts: OpenOptions = {}): Promise<Archive> {
  const buf = bytes instanceof Uint8Array ? bytes : new Uint8Array(bytes);
  const limits = resolveLimits(opts.limits);
  const scanner = new ChunkScanner(limits);
  scanner.advance(buf, true);                 // steps 1-6 over the whole file first
  const [draco] = await Promise.all([loadDraco(opts), loadZstd()]);
  const a = new Archive(draco, scanner, () => buf, limits, opts.window);
  if (opts.verify) a.verifyBlocks();
  return a;
}
