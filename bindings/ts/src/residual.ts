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
 * `P_c + Step q` (archive.ts). The counterpart of the Python package's `decode/residual.py`.
 */
import { CorruptError, ReservedValueError } from "./errors.js";
import {
  MAX_MAGNITUDE,
  Limits, PLANE_WIDTHS, PREDICTORS, QMAX, RBLK_FIELD, RBLK_HEAD_SIZE, RBLK_PLANES, RBLK_RESERVED_SIZE,
  RESIDUAL_SUM_MAX, RSDL_FIELD, RSDL_RESERVED_SIZE, RSDL_SIZE, SPATIALS, SPATIAL_PREVIOUS, view,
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

interface RblkHead { step: number; predictor: number; spatial: number; widths: number[] }

/** The fixed fields of an RBLK payload, checked in the order of the table of spec 15.2. */
function readRblkHead(payload: Uint8Array, offset: number, firstFrame: number, frames: number,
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
  const reserved = payload.subarray(F.reserved, F.reserved + RBLK_RESERVED_SIZE);
  if (reserved.some((b) => b !== 0)) {
    throw new ReservedValueError(`RBLK: Reserved bytes must be 0, found ${hexBytes(reserved)}`, at(F.reserved));
  }
  return { step, predictor, spatial, widths };
}

/** How to undo one plane and which of its frames to keep. */
interface Plane {
  /** Its index c and Width (1, 2 or 4). */
  c: number;
  width: number;
  predictor: number;
  spatial: number;
  /** Frames kept: lo..hi-1 of the block. */
  lo: number;
  hi: number;
}

/**
 * Steps 1-3 of spec 15.2 for one plane of non-zero width, read from `bytes[k]`, the cursor at
 * its byte plane k, into q [hi - lo][N][3] (input order).
 */
function decodePlane(p: Plane, bytes: ByteCursor[], vertexCount: number, n: number, sigma: Uint32Array, q: Int32Array,
                     offset: number, firstFrame: number): void {
  const { width, c, lo, hi } = p;
  const spatial = p.spatial === SPATIAL_PREVIOUS;
  const prev = new Float64Array(n);   // y[e-1][0..n-1] after the running sum
  const x = new Float64Array(n);
  const row: Uint8Array[] = new Array(width);
  for (let e = 0; e < vertexCount; e++) {
    // element e n + f (vertex-major in the storage order, frame-fastest); "byte plane k holds
    // byte k (value 256^k) of every element, in element order"
    for (let k = 0; k < width; k++) row[k] = bytes[k].read(n);
    for (let f = 0; f < n; f++) {
      let u = row[0][f];
      for (let k = 1, m = 1; k < width; k++) { m *= 0x100; u += row[k][f] * m; }   // byte k: 256^k
      // 1. "y[e][f] = zigzag^-1(u[e][f])": |y| <= 2^31
      let y = unzigzag(u);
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
}

/**
 * Streams of one zstd frame, each at a byte plane: the byte planes of a plane are read in
 * lockstep, `N n` bytes apart. A stream that ends a byte plane is where the next byte plane
 * starts, so the streams go on from plane to plane (the widest plane's width of them), each
 * advanced, reading and dropping, to its next byte plane; at the end each is read to the frame's
 * end (its checksum verified). Each stream decompresses the frame once.
 */
class BytePlaneStreams {
  private readonly streams: FrameStream[] = [];

  constructor(private readonly data: Uint8Array, private readonly spec: FrameSpec) {
    this.streams.push(new FrameStream(data, spec));     // the frame's checks, before any value
  }

  /** One stream at each of the file offsets `targets` (increasing) of the decompressed bytes. */
  at(targets: number[]): FrameStream[] {
    const free = [...this.streams], out: FrameStream[] = new Array(targets.length);
    for (let k = targets.length - 1; k >= 0; k--) {
      let best = -1;
      free.forEach((s, i) => {
        if (s.position <= targets[k] && (best < 0 || s.position > free[best].position)) best = i;
      });
      let s: FrameStream;
      if (best < 0) {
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
    for (const s of this.streams) s.finish();
  }

  /** Free every stream's context (those finished are freed already). */
  close(): void {
    for (const s of this.streams) s.close();
  }
}

/**
 * The RBLK payload of a block whose FBLK declares frames `firstFrame .. firstFrame + frames - 1`
 * (spec 15.2), every constraint checked: the header in the spec's order, then the zstd frame
 * (exactly `sum_c Width[c] N n` bytes), then each plane; the integers of the frames of
 * {@link frameWindow} for frame `i` (its index in the block) kept.
 */
export function parseRblk(payload: Uint8Array, offset: number, firstFrame: number, frames: number, vertexCount: number,
                          storageOrder: Uint32Array, maxError: number, limits: Limits, minor: number, i: number,
                          policy: WindowPolicy): BlockResidual {
  const { step, predictor, spatial, widths } = readRblkHead(payload, offset, firstFrame, frames, maxError);
  const perPlane = vertexCount * frames;
  const total = widths.reduce((a, w) => a + w, 0) * perPlane;
  const perFrame = vertexCount * RBLK_PLANES * Int32Array.BYTES_PER_ELEMENT;
  const { lo, hi, streamed } = frameWindow(frames, i, perFrame, total, policy);
  const dataAt = RBLK_FIELD.data;
  const spec = { expected: total, offset: offset + dataAt, where: `RBLK at frame ${firstFrame}`, limits, minor };
  const data = payload.subarray(dataAt);
  const streams = streamed ? new BytePlaneStreams(data, spec) : undefined;
  const whole = streams ? undefined : decompressExact(data, spec);
  try {
    const q = new Int32Array((hi - lo) * vertexCount * RBLK_PLANES);
    let at = 0;
    widths.forEach((width, c) => {
      // "A plane of width 0 holds no bytes and all its values are 0" (so are its sums and q)
      if (width === 0) return;
      const starts = Array.from({ length: width }, (_, k) => at + k * perPlane);
      const bytes = streams ? streams.at(starts) : starts.map((s) => new ArrayCursor(whole!, s));
      decodePlane({ c, width, predictor, spatial, lo, hi }, bytes, vertexCount, frames, storageOrder, q, offset, firstFrame);
      at += width * perPlane;
    });
    streams?.finish();
    return { step, lo, frames: hi - lo, q };
  } finally {
    streams?.close();    // a value refused leaves the streams mid-frame
  }
}
