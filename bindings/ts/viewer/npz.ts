/**
 * Ground truth for the viewer's overlay from a numpy `.npz` (a zip of `.npy` arrays).
 *
 * Takes the bytes of an `.npz` and the archive's vertex count N; gives the positions array as
 * float32 [F * N * 3] with F. The array is picked by name: `positions` (the name the project's
 * own `.npz` files and `stretchskin encode` use), else `frames`, `vertices` or `x`, else the
 * first float array shaped [F, N, 3] or [N, 3]. Only that array's data is read; the others
 * (int32 `faces`, `times`, scalars, ...) are looked at only by their headers, whatever their dtype.
 */
import { unzipSync } from "fflate";

/** The header of one `.npy` array (format versions 1, 2 and 3). */
export interface NpyHeader {
  /** numpy dtype string, e.g. `<f4`, `<i4`. */
  descr: string;
  shape: number[];
  fortranOrder: boolean;
  /** Offset of the first data byte. */
  dataOffset: number;
}

const MAGIC = [0x93, 0x4e, 0x55, 0x4d, 0x50, 0x59];      // "\x93NUMPY"

export function npyHeader(b: Uint8Array, name = "array"): NpyHeader {
  if (b.length < 10 || MAGIC.some((c, i) => b[i] !== c)) throw new Error(`${name}: not a .npy array`);
  const major = b[6];
  const dv = new DataView(b.buffer, b.byteOffset, b.byteLength);
  const start = major === 1 ? 10 : 12;
  if (b.length < start) throw new Error(`${name}: .npy header cut off`);
  const hlen = major === 1 ? dv.getUint16(8, true) : dv.getUint32(8, true);
  if (start + hlen > b.length) throw new Error(`${name}: .npy header cut off`);
  const header = new TextDecoder(major === 3 ? "utf-8" : "latin1").decode(b.subarray(start, start + hlen));
  const descr = /'descr':\s*'([^']+)'/.exec(header)?.[1];
  const shapeText = /'shape':\s*\(([^)]*)\)/.exec(header)?.[1];
  if (descr === undefined || shapeText === undefined) throw new Error(`${name}: .npy header without descr or shape`);
  const shape = shapeText.split(",").filter((s) => s.trim()).map(Number);
  if (!shape.every((d) => Number.isInteger(d) && d >= 0)) throw new Error(`${name}: .npy shape (${shapeText})`);
  return { descr, shape, fortranOrder: /'fortran_order':\s*True/.test(header), dataOffset: start + hlen };
}

const FLOATS: Record<string, [number, boolean]> = {   // dtype: [bytes, little-endian]
  "<f4": [4, true], "<f8": [8, true], ">f4": [4, false], ">f8": [8, false],
};

/** The data of a float32 / float64 C-order array, as float32. */
export function readFloatArray(b: Uint8Array, h: NpyHeader, name = "array"): Float32Array {
  const kind = FLOATS[h.descr];
  if (!kind) throw new Error(`${name}: dtype ${h.descr}, expected float32 or float64 (<f4, <f8)`);
  if (h.fortranOrder) throw new Error(`${name}: Fortran-order arrays are not supported`);
  const [size, little] = kind;
  const count = h.shape.reduce((a, x) => a * x, 1);
  if (h.dataOffset + size * count > b.length) {
    throw new Error(`${name}: ${count} values of ${size} bytes need ${size * count} bytes, the file has ${b.length - h.dataOffset}`);
  }
  const dv = new DataView(b.buffer, b.byteOffset, b.byteLength);
  const data = new Float32Array(count);
  const at = h.dataOffset;
  if (size === 4) for (let i = 0; i < count; i++) data[i] = dv.getFloat32(at + 4 * i, little);
  else for (let i = 0; i < count; i++) data[i] = dv.getFloat64(at + 8 * i, little);
  return data;
}

export interface GroundTruth {
  /** The array's name in the archive, without `.npy`. */
  name: string;
  frames: number;
  /** float32 [frames * N * 3] */
  data: Float32Array;
}

const PREFERRED = ["positions", "frames", "vertices", "x"];

const isPositions = (h: NpyHeader, n: number) =>
  (h.shape.length === 3 || h.shape.length === 2) && h.shape[h.shape.length - 1] === 3 &&
  h.shape[h.shape.length - 2] === n;

/** The positions array of an `.npz` for an archive of `vertexCount` vertices. */
export function groundTruthFromNpz(bytes: Uint8Array, vertexCount: number, file = "the .npz"): GroundTruth {
  const files = unzipSync(bytes);
  const headers = new Map<string, NpyHeader>();
  for (const [k, v] of Object.entries(files)) {
    if (k.endsWith(".npy")) headers.set(k.slice(0, -4), npyHeader(v, k));
  }
  const named = PREFERRED.find((k) => headers.has(k));
  let pick: string | undefined;
  if (named === "positions") {
    pick = named;               // by name: its shape and dtype must then be right
  } else {
    const candidates = [...(named ? [named] : []), ...headers.keys()];
    pick = candidates.find((k) => FLOATS[headers.get(k)!.descr] && isPositions(headers.get(k)!, vertexCount));
  }
  if (!pick) {
    const list = [...headers].map(([k, h]) => `${k} ${h.descr} (${h.shape.join(", ")})`).join(", ");
    throw new Error(`${file}: no float [F, ${vertexCount}, 3] array (arrays: ${list || "none"})`);
  }
  const h = headers.get(pick)!;
  if (!isPositions(h, vertexCount)) {
    throw new Error(`${file}: '${pick}' has shape (${h.shape.join(", ")}), expected [F, ${vertexCount}, 3]`);
  }
  const data = readFloatArray(files[pick + ".npy"], h, pick);
  return { name: pick, frames: h.shape.length === 3 ? h.shape[0] : 1, data };
}
