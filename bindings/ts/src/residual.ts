/**
 * RSDL and RBLK chunks: the residual layer (spec section 15).
 *
 * `parseRsdl` takes the RSDL payload; gives Max_Error, the bound that every decoded coordinate
 * of the file meets (spec section 11). `parseRblk` takes one RBLK payload with what its FBLK,
 * META and BIND say (first frame, frame count, N, the storage order sigma) and Max_Error; gives
 * the block's Step and its integers q, after the zigzag, the spatial running sum and the
 * prediction along frames are undone, as an Int32Array laid out [frame][vertex][coordinate]
 * in the input's vertex order, for the whole block or, for a large one, a window of its frames
 * (window.ts). Frame `First_Frame + f` of vertex sigma[e] is then
 * `P_c + Step q` (archive.ts). A plane is read from its byte planes or (version 1.4) from its
 * packed fields and escape list, either way a vertex's row of values at a time. The counterpart
 * of the Python package's `decode/residual.py`.
 */
import { CorruptError, ReservedValueError } from "./errors.js";
import {
  BYTE_BITS, BYTE_VALUES, MAX_MAGNITUDE,
  Limits, PACKINGS, PACKING_BYTES, PLANE_WIDTHS, PREDICTORS, QMAX, RBLK_ESCAPE_SIZE, RBLK_FIELD, RBLK_HEAD_SIZE,
  RBLK_PACKED_HEAD_SIZE, RBLK_PLANES, RESIDUAL_SUM_MAX, RSDL_FIELD, RSDL_RESERVED_SIZE, RSDL_SIZE, SPATIALS,
  SPATIAL_PREVIOUS, U32_END, view,
} from "./layout.js";
import { unpredict, unzigzag } from "./predict.js";
import { WindowPolicy, frameWindow } from "./window.js";
import { ArrayCursor, ByteCursor, FrameSpec, FrameStream, decompressExact } from "./zstd.js";

/** The decoded residual of one block. */
export interface BlockResidual {
  /** Step, the grid step in scene units. */
  step: number;
  /** The first frame held (its index in the block) and how many are held: all n of the block,
   * or a window of them (window.ts). */
  lo: number;
  frames: number;
  /** q [frames][N][3], input vertex order: the residual of coordinate c of vertex i in frame
   * lo + f of the block is `step * q[(f N + i) 3 + c]`. */
  q: Int32Array;
}

/** Max_Error of the RSDL payload (spec 15.1), checked. */
export function parseRsdl(payload: Uint8Array, offset: number): number {
  // "The payload length MUST be exactly 16 (CORRUPT)."
  if (payload.length !== RSDL_SIZE) {
    throw new CorruptError(`RSDL: expected ${RSDL_SIZE} bytes, found ${payload.length}`, { offset });
  }
  const maxError = view(payload).getFloat64(RSDL_FIELD.maxError, true);
  // "Max_Error: the bound of section 11 in scene units, finite, > 0 and at most 2^48"
  if (!(Number.isFinite(maxError) && maxError > 0 && maxError <= MAX_MAGNITUDE)) {
    throw new CorruptError(`RSDL: Max_Error must be finite, > 0 and at most 2^48, found ${maxError}`, { offset: offset + RSDL_FIELD.maxError });
  }
  // "Reserved: MUST be 0 (RESERVED)"
  const reserved = payload.subarray(RSDL_FIELD.reserved, RSDL_FIELD.reserved + RSDL_RESERVED_SIZE);
  if (reserved.some((b) => b !== 0)) {
    throw new ReservedValueError(`RSDL: Reserved bytes must be 0, found ${hexBytes(reserved)}`,
      { offset: offset + RSDL_FIELD.reserved });
  }
  return maxError;
}

const hexBytes = (b: Uint8Array) => Array.from(b, (c) => c.toString(16).padStart(2, "0")).join(" ");

interface RblkHead {
  step: number;
  predictor: number;
  spatial: number;
  widths: number[];
  /** Packing[c]: PACKING_BYTES, or the bits b of a packed plane's fields. */
  packings: number[];
  /** M[c], the escape fields of plane c (0 without Escapes). */
  escapes: number[];
  /** Where the zstd frame starts in the payload: 24, or 36 with Escapes. */
  dataAt: number;
}

/** The fixed fields of an RBLK payload, checked in the order of the table of spec 15.2
 * (`perPlane`: N n, the elements of a plane). */
function readRblkHead(payload: Uint8Array, offset: number, firstFrame: number, frames: number, perPlane: number,
                      maxError: number): RblkHead {
  const F = RBLK_FIELD;
  if (payload.length < RBLK_HEAD_SIZE) {
    throw new CorruptError(`RBLK: expected at least ${RBLK_HEAD_SIZE} bytes, found ${payload.length}`, { offset });
  }
  const dv = view(payload);
  const first = dv.getUint32(F.firstFrame, true), n = dv.getUint32(F.blockFrames, true);
  const at = (field: number) => ({ offset: offset + field, frame: firstFrame });
  // "First_Frame: MUST equal that of the FBLK it follows"; "Block_Frames: n, MUST equal that of
  // the FBLK it follows"
  if (first !== firstFrame || n !== frames) {
    throw new CorruptError(`RBLK: declares frames ${first}+${n}, its FBLK ${firstFrame}+${frames}`, at(F.firstFrame));
  }
  // "Step: grid step in scene units: finite, > 0, and Step / 2 <= Max_Error"
  const step = dv.getFloat64(F.step, true);
  if (!(Number.isFinite(step) && step > 0 && step / 2 <= maxError)) {
    throw new CorruptError(`RBLK: Step must be finite, > 0 and at most 2 Max_Error = ${2 * maxError}, found ${step}`,
      at(F.step));
  }
  // "Predictor: 0, 1 or 2 ... other values RESERVED"; "Spatial: 0 (none) or 1 ... other values RESERVED"
  const predictor = payload[F.predictor], spatial = payload[F.spatial];
  if (!PREDICTORS.includes(predictor)) throw new ReservedValueError(`RBLK: Predictor ${predictor} is not assigned`, at(F.predictor));
  if (!SPATIALS.includes(spatial)) throw new ReservedValueError(`RBLK: Spatial ${spatial} is not assigned`, at(F.spatial));
  // "Width: bytes per value of each coordinate plane: 0, 1, 2 or 4"
  const widths = Array.from(payload.subarray(F.widths, F.widths + RBLK_PLANES));
  widths.forEach((w, c) => {
    if (!PLANE_WIDTHS.includes(w)) {
      throw new CorruptError(`RBLK: plane ${c} has Width ${w}, expected ${PLANE_WIDTHS.join(", ")}`, at(F.widths + c));
    }
  });
  // "Packing: per coordinate plane: 0 (byte planes) or 1, 2 or 4 (bits per field, version 1.4);
  // other values RESERVED"
  const packings = Array.from(payload.subarray(F.packing, F.packing + RBLK_PLANES));
  packings.forEach((b, c) => {
    if (!PACKINGS.includes(b)) {
      throw new ReservedValueError(`RBLK: plane ${c} has Packing ${b}, expected ${PACKINGS.join(", ")}`, at(F.packing + c));
    }
  });
  const escapes = [0, 0, 0];
  // "Escapes: present only when some Packing[c] is not 0"
  if (packings.every((b) => b === PACKING_BYTES)) return { step, predictor, spatial, widths, packings, escapes, dataAt: F.data };
  if (payload.length < RBLK_PACKED_HEAD_SIZE) {
    throw new CorruptError(`RBLK: a packed plane needs the Escapes field, expected at least ${RBLK_PACKED_HEAD_SIZE} bytes, ` +
      `found ${payload.length}`, at(0));
  }
  escapes.forEach((_, c) => {
    const field = F.escapes + RBLK_ESCAPE_SIZE * c, m = dv.getUint32(field, true);
    // "M[c], the escape fields of plane c; MUST be 0 when Packing[c] is 0, and at most N n"
    if (packings[c] === PACKING_BYTES && m !== 0) {
      throw new CorruptError(`RBLK: plane ${c} has Packing 0 and Escapes ${m}, expected 0`, at(field));
    }
    if (m > perPlane) {
      throw new CorruptError(`RBLK: plane ${c} declares ${m} escapes, more than its N n = ${perPlane} fields`, at(field));
    }
    escapes[c] = m;
  });
  return { step, predictor, spatial, widths, packings, escapes, dataAt: F.packedData };
}

/** "ceil(b N n / 8)": the bytes of the fields of a plane packed in `bits`-bit fields. */
const fieldBytes = (bits: number, perPlane: number) => Math.ceil((bits * perPlane) / BYTE_BITS);

/** Where the parts of the planes lie in Data (offsets in the decompressed bytes) and its size. */
interface DataParts {
  /** The main part of plane c: all its bytes with Packing 0, its fields when packed. */
  main: number[];
  /** The escape list of a packed plane c (Width[c] M[c] bytes). */
  list: number[];
  /** "sum_c S[c]": S[c] = Width[c] N n when Packing[c] is 0, else ceil(Packing[c] N n / 8) + Width[c] M[c]. */
  total: number;
}

/** "Data holds first the planes' main parts in order c = 0, 1, 2 (a plane of Packing 0: all its
 * bytes; a packed plane: its fields), then the escape lists of the packed planes in order c = 0,
 * 1, 2". */
function dataParts(h: RblkHead, perPlane: number): DataParts {
  const mainSize = h.widths.map((w, c) => (h.packings[c] === PACKING_BYTES ? w * perPlane : fieldBytes(h.packings[c], perPlane)));
  const listSize = h.widths.map((w, c) => (h.packings[c] === PACKING_BYTES ? 0 : w * h.escapes[c]));
  const main: number[] = [], list: number[] = [];
  let at = 0;
  mainSize.forEach((size) => { main.push(at); at += size; });
  listSize.forEach((size) => { list.push(at); at += size; });
  return { main, list, total: at };
}

/** How to undo one plane and which of its frames to keep. */
interface Plane {
  /** Its index c. */
  c: number;
  predictor: number;
  spatial: number;
  /** Frames kept: lo..hi-1 of the block. */
  lo: number;
  hi: number;
}

/** Decompressed bytes read at a time from a packed plane's fields or escape list (a stream's reads
 * are copied out of the wasm heap: one per vertex row would cost a call per few bytes). */
const PACKED_SLICE = 1 << 14;

/** The values u of one plane in element order, a vertex's row of n at a time; {@link end} checks
 * what only the plane's end tells. */
interface PlaneValues {
  /** u of elements `e n .. e n + n - 1` into `u[0..n-1]`. */
  row(u: Float64Array, e: number): void;
  end(): void;
}

/** "Byte planes (Packing[c] 0): Width[c] byte planes of N n bytes each: byte plane k holds byte
 * k (value 256^k) of every element, in element order, so u = sum_k B[k][e n + f] 256^k";
 * `bytes[k]` is the cursor at byte plane k. */
function bytePlaneValues(bytes: ByteCursor[], n: number): PlaneValues {
  const width = bytes.length, row: Uint8Array[] = new Array(width);
  return {
    row(u) {
      for (let k = 0; k < width; k++) row[k] = bytes[k].read(n);
      for (let f = 0; f < n; f++) {
        let v = row[0][f];
        for (let k = 1, m = 1; k < width; k++) { m *= BYTE_VALUES; v += row[k][f] * m; }   // byte k: 256^k
        u[f] = v;
      }
    },
    end() {},
  };
}

/**
 * "Packed fields with escapes (Packing[c] = b of 1, 2 or 4)": the ceil(b N n / 8) field bytes of
 * the plane's main part read from `fields`, its escape list's Width[c] byte planes of M[c] bytes
 * each from `escapes[k]` (none when M[c] or Width[c] is 0), both PACKED_SLICE bytes at a time,
 * never past their end.
 */
class PackedValues implements PlaneValues {
  private readonly cap: number;
  /** Field bytes not yet read from `fields`; the slice held and the next byte in it. */
  private fieldsLeft: number;
  private slice: Uint8Array = new Uint8Array(0);
  private next = 0;
  /** The byte of the fields being read and the bit of its next field (0: a new byte is due). */
  private byte = 0;
  private shift = 0;
  /** Escape values read so far (the list's first `read` values), those held and the next of them. */
  private read = 0;
  private held = new Float64Array(0);
  private heldAt = 0;
  private readonly rows: Uint8Array[];

  constructor(private readonly bits: number, private readonly fields: ByteCursor, perPlane: number,
              private readonly escapes: ByteCursor[], private readonly m: number, private readonly c: number,
              private readonly n: number, private readonly where: { offset: number; firstFrame: number }) {
    // "With cap = 2^b - 1"
    this.cap = (1 << bits) - 1;
    this.fieldsLeft = fieldBytes(bits, perPlane);
    this.rows = new Array(escapes.length);
  }

  private corrupt(m: string, e?: number, f?: number): CorruptError {
    const { offset, firstFrame } = this.where;
    return new CorruptError(`RBLK: plane ${this.c} (Packing ${this.bits}): ${m}`,
      e === undefined ? { offset } : { offset, frame: firstFrame + f!, vertex: e });
  }

  /** "x is the next value of the escape list (the j-th escape in element order takes value j)". */
  private escape(e: number, f: number): number {
    // "The number of escape fields MUST equal M[c]"
    if (this.read === this.m) {
      throw this.corrupt(`more escape fields than its Escapes value ${this.m}`, e, f);
    }
    this.read++;
    // "with Width[c] 0 it holds no bytes and every x is 0"
    if (this.escapes.length === 0) return 0;
    if (this.heldAt === this.held.length) {
      // "the escape list is M[c] values stored as the byte planes above: Width[c] byte planes of
      // M[c] bytes each"
      const take = Math.min(PACKED_SLICE, this.m - this.read + 1), width = this.escapes.length;
      for (let k = 0; k < width; k++) this.rows[k] = this.escapes[k].read(take);
      if (this.held.length !== take) this.held = new Float64Array(take);
      for (let j = 0; j < take; j++) {
        let v = this.rows[0][j];
        for (let k = 1, m = 1; k < width; k++) { m *= BYTE_VALUES; v += this.rows[k][j] * m; }
        this.held[j] = v;
      }
      this.heldAt = 0;
    }
    return this.held[this.heldAt++];
  }

  row(u: Float64Array, e: number): void {
    const { bits, cap, n } = this;
    for (let f = 0; f < n; f++) {
      // "Field k (of element k) is the b-bit value s[k] held in bits b k to b k + b - 1 of the
      // field bytes, bit i being bit i mod 8 (value 2^(i mod 8)) of byte floor(i / 8)": b divides
      // 8, so a field never spans two bytes, and the lower bits come first
      if (this.shift === 0) {
        if (this.next === this.slice.length) {
          const take = Math.min(PACKED_SLICE, this.fieldsLeft);
          this.slice = this.fields.read(take);
          this.fieldsLeft -= take;
          this.next = 0;
        }
        this.byte = this.slice[this.next++];
      }
      const s = (this.byte >> this.shift) & cap;
      this.shift = (this.shift + bits) % BYTE_BITS;
      // "a field s[k] < cap gives u = s[k]; a field s[k] = cap is an escape and gives u = cap + x"
      if (s < cap) {
        u[f] = s;
        continue;
      }
      const x = this.escape(e, f);
      // "every cap + x MUST be below 2^32" (checked before adding)
      if (x >= U32_END - cap) {
        throw this.corrupt(`escape ${this.read - 1} is ${x}: cap + x = ${cap} + ${x} is not below 2^32`, e, f);
      }
      u[f] = cap + x;
    }
  }

  end(): void {
    // "the bits after the last field, up to the end of its byte, MUST be 0"
    if (this.shift !== 0 && this.byte >> this.shift !== 0) {
      throw this.corrupt(`the padding bits after the last field are ${(this.byte >> this.shift).toString(2)}, expected 0`);
    }
    // "The number of escape fields MUST equal M[c]"
    if (this.read !== this.m) throw this.corrupt(`${this.read} escape fields, its Escapes value is ${this.m}`);
  }
}

/**
 * Steps 1-3 of spec 15.2 for one plane, its values u read from `values`, into q [hi - lo][N][3]
 * (input order).
 */
function decodePlane(p: Plane, values: PlaneValues, vertexCount: number, n: number, sigma: Uint32Array, q: Int32Array,
                     offset: number, firstFrame: number): void {
  const { c, lo, hi } = p;
  const spatial = p.spatial === SPATIAL_PREVIOUS;
  const prev = new Float64Array(n);   // y[e-1][0..n-1] after the running sum
  const x = new Float64Array(n);
  for (let e = 0; e < vertexCount; e++) {
    // element e n + f (vertex-major in the storage order, frame-fastest)
    values.row(x, e);
    for (let f = 0; f < n; f++) {
      // 1. "y[e][f] = zigzag^-1(u[e][f])": u < 2^32, |y| <= 2^31
      let y = unzigzag(x[f]);
      if (spatial) {
        // 2. "y[e][f] = y[e][f] + y[e-1][f] for e = 1 .. N-1 in this order ... every resulting
        // |y| MUST be at most 2^30": the sum of |y| <= 2^31 and a checked |prev| <= 2^30 is
        // below 2^32, exact in float64
        y += prev[f];
        if (Math.abs(y) > RESIDUAL_SUM_MAX) {
          throw new CorruptError(`RBLK: plane ${c}: the running sum over the vertices reaches ${y}, beyond 2^${Math.log2(RESIDUAL_SUM_MAX)} ` +
            `(storage position ${e}, vertex ${sigma[e]})`, { offset, frame: firstFrame + f, vertex: e });
        }
        prev[f] = y;
      }
      x[f] = y;
    }
    // 3. "q[e][0..n-1] from y[e][0..n-1] by the Predictor's rule of section 9, and every |q|
    // MUST be at most 2^28"
    const bad = unpredict(p.predictor, x, n);
    if (bad >= 0) {
      throw new CorruptError(`RBLK: plane ${c} value exceeds 2^${Math.log2(QMAX)} in magnitude ` +
        `(storage position ${e}, vertex ${sigma[e]})`, { offset, frame: firstFrame + bad, vertex: e });
    }
    for (let f = lo, o = 3 * sigma[e] + c, s = 3 * vertexCount; f < hi; f++, o += s) q[o] = x[f];
  }
  values.end();
}

/** The most streams {@link BytePlaneStreams} holds at once: a packed plane's fields and the 4
 * byte planes of its escape list (a plane of byte planes needs at most 4). */
const MAX_STREAMS = 1 + Math.max(...PLANE_WIDTHS);

/**
 * Streams of one zstd frame, each at a byte plane: the byte planes of a plane are read in
 * lockstep, `N n` bytes apart (a packed plane's fields and the byte planes of its escape list
 * likewise, each from its start). A stream that ends a byte plane is where the next byte plane
 * starts, so the streams go on from plane to plane, each advanced, reading and dropping, to its
 * next byte plane; at most MAX_STREAMS are held (a stream past every target of a plane is
 * dropped, the one furthest behind first, when another is needed). At the end the one furthest
 * along is read to the frame's end (every stream reads the frame from its start, so that one
 * verifies the whole frame and its checksum) and the others are freed.
 */
class BytePlaneStreams {
  private streams: FrameStream[] = [];

  constructor(private readonly data: Uint8Array, private readonly spec: FrameSpec) {
    this.streams.push(new FrameStream(data, spec));     // the frame's checks, before any value
  }

  /** One stream at each of the offsets `targets` (increasing) of the decompressed bytes. */
  at(targets: number[]): FrameStream[] {
    const free = [...this.streams], out: FrameStream[] = new Array(targets.length);
    for (let k = targets.length - 1; k >= 0; k--) {
      let best = -1;
      free.forEach((s, i) => {
        if (s.position <= targets[k] && (best < 0 || s.position > free[best].position)) best = i;
      });
      let s: FrameStream;
      if (best < 0) {
        // every free stream is past this target and the smaller ones left of this plane
        if (this.streams.length >= MAX_STREAMS && free.length > 0) {
          const behind = free.reduce((a, x, i) => (x.position < free[a].position ? i : a), 0);
          const [drop] = free.splice(behind, 1);
          drop.close();
          this.streams = this.streams.filter((x) => x !== drop);
        }
        s = new FrameStream(this.data, this.spec);
        this.streams.push(s);
      } else {
        s = free.splice(best, 1)[0];
      }
      s.skip(targets[k] - s.position);
      out[k] = s;
    }
    return out;
  }

  finish(): void {
    const last = this.streams.reduce((a, s) => (s.position > a.position ? s : a));
    for (const s of this.streams) if (s !== last) s.close();
    last.finish();
  }

  /** Free every stream's context (those finished are freed already). */
  close(): void {
    for (const s of this.streams) s.close();
  }
}

/**
 * The RBLK payload of a block whose FBLK declares frames `firstFrame .. firstFrame + frames - 1`
 * (spec 15.2), every constraint checked: the header in the spec's order, then the zstd frame
 * (exactly `sum_c S[c]` bytes), then each plane, read from its main part (and escape list); the integers of the frames of
 * {@link frameWindow} for frame `i` (its index in the block) kept.
 */
export function parseRblk(payload: Uint8Array, offset: number, firstFrame: number, frames: number, vertexCount: number,
                          storageOrder: Uint32Array, maxError: number, limits: Limits, minor: number, i: number,
                          policy: WindowPolicy): BlockResidual {
  const perPlane = vertexCount * frames;
  const head = readRblkHead(payload, offset, firstFrame, frames, perPlane, maxError);
  const { step, predictor, spatial, widths, packings, escapes, dataAt } = head;
  // "decompresses to exactly sum_c S[c] bytes"
  const parts = dataParts(head, perPlane), total = parts.total;
  const perFrame = vertexCount * RBLK_PLANES * Int32Array.BYTES_PER_ELEMENT;
  const { lo, hi, streamed } = frameWindow(frames, i, perFrame, total, policy);
  const spec = { expected: total, offset: offset + dataAt, where: `RBLK at frame ${firstFrame}`, limits, minor };
  const data = payload.subarray(dataAt);
  const streams = streamed ? new BytePlaneStreams(data, spec) : undefined;
  const whole = streams ? undefined : decompressExact(data, spec);
  // Cursors at the given offsets of the decompressed bytes.
  const cursors = (starts: number[]): ByteCursor[] => (streams ? streams.at(starts) : starts.map((s) => new ArrayCursor(whole!, s)));
  try {
    const q = new Int32Array((hi - lo) * vertexCount * RBLK_PLANES);
    widths.forEach((width, c) => {
      const bits = packings[c], plane = { c, predictor, spatial, lo, hi }, at = parts.main[c];
      let values: PlaneValues;
      if (bits === PACKING_BYTES) {
        // "A plane of width 0 holds no bytes and all its values are 0" (so are its sums and q)
        if (width === 0) return;
        values = bytePlaneValues(cursors(Array.from({ length: width }, (_, k) => at + k * perPlane)), frames);
      } else {
        // "ceil(b N n / 8) bytes of fields in the main part and an escape list after all main parts"
        const m = escapes[c], list = parts.list[c];
        const starts = [at, ...(m === 0 ? [] : Array.from({ length: width }, (_, k) => list + k * m))];
        const [fields, ...escapeList] = cursors(starts);
        values = new PackedValues(bits, fields, perPlane, escapeList, m, c, frames, { offset, firstFrame });
      }
      decodePlane(plane, values, vertexCount, frames, storageOrder, q, offset, firstFrame);
    });
    streams?.finish();
    return { step, lo, frames: hi - lo, q };
  } finally {
    streams?.close();    // a value refused leaves the streams mid-frame
  }
}
