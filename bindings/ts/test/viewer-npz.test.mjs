// The viewer's ground-truth reader (viewer/npz.ts): the positions array of a numpy .npz, picked
// by name, whatever the dtypes of the other arrays (the project's npz hold int32 faces).
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { zipSync } from "fflate";
import { groundTruthFromNpz, npyHeader } from "../dist/viewer/npz.js";

const EXAMPLE = join(dirname(fileURLToPath(import.meta.url)), "..", "..", "..", "examples", "worm-slice.npz");

/** A .npy file as numpy writes it (format 1.0, header padded to 64 bytes). */
function npy(descr, shape, bytes) {
  const dims = shape.length === 1 ? `${shape[0]},` : shape.join(", ");
  let header = `{'descr': '${descr}', 'fortran_order': False, 'shape': (${dims}), }`;
  header += " ".repeat(63 - ((10 + header.length) % 64)) + "\n";
  const out = new Uint8Array(10 + header.length + bytes.byteLength);
  out.set([0x93, ...Buffer.from("NUMPY"), 1, 0, header.length & 0xff, header.length >> 8]);
  out.set(Buffer.from(header, "latin1"), 10);
  out.set(new Uint8Array(bytes.buffer, bytes.byteOffset, bytes.byteLength), 10 + header.length);
  return out;
}
const f64 = (...v) => new Float64Array(v);

test("the project's own worm-slice.npz: positions by name, int32 faces and the rest ignored", () => {
  const bytes = new Uint8Array(readFileSync(EXAMPLE));
  const gt = groundTruthFromNpz(bytes, 1421);
  assert.equal(gt.name, "positions");
  assert.equal(gt.frames, 48);
  assert.equal(gt.data.length, 48 * 1421 * 3);
  // values read with numpy: positions[0, 0] and positions[47, 1420]
  assert.deepEqual([...gt.data.subarray(0, 3)], [51.116600036621094, 5.210269927978516, 13.300200462341309]);
  assert.deepEqual([...gt.data.subarray(gt.data.length - 3)], [17.555383682250977, 4.902600288391113, 123.09214782714844]);
  let sum = 0;
  for (const v of gt.data) sum += v;
  assert.ok(Math.abs(sum - 9944670.480787754) < 1e-3, `sum ${sum}`);
});

test("positions first or last in the zip, float64, beside int32 faces, times and a scalar", () => {
  const positions = f64(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17);   // [2, 3, 3]
  const arrays = {
    "faces.npy": npy("<i4", [1, 3], new Int32Array([0, 1, 2])),
    "times.npy": npy("<f8", [2], f64(0, 0.5)),
    "particle_ids.npy": npy("<i8", [3], new BigInt64Array([7n, 8n, 9n])),
    "simulation_scale_m.npy": npy("<f8", [], f64(7.4e-6)),
  };
  for (const order of ["first", "last"]) {
    const files = order === "first" ? { "positions.npy": npy("<f8", [2, 3, 3], positions), ...arrays }
      : { ...arrays, "positions.npy": npy("<f8", [2, 3, 3], positions) };
    const gt = groundTruthFromNpz(zipSync(files), 3);
    assert.equal(gt.frames, 2);
    assert.deepEqual(gt.data, new Float32Array(positions), order);
  }
  // one frame [N, 3], float32
  const one = groundTruthFromNpz(zipSync({ "positions.npy": npy("<f4", [3, 3], new Float32Array(9).fill(2)) }), 3);
  assert.equal(one.frames, 1);
  assert.deepEqual(one.data, new Float32Array(9).fill(2));
});

test("without a 'positions' array: the first float [F, N, 3] array, skipping int arrays of that shape", () => {
  const npz = zipSync({
    "faces.npy": npy("<i4", [1, 3, 3], new Int32Array(9)),
    "truth.npy": npy("<f4", [1, 3, 3], new Float32Array(9).fill(1)),
  });
  const gt = groundTruthFromNpz(npz, 3);
  assert.equal(gt.name, "truth");
  assert.deepEqual(gt.data, new Float32Array(9).fill(1));
});

test("errors name what was expected and what the npz holds", () => {
  const wrongN = zipSync({ "positions.npy": npy("<f4", [1, 4, 3], new Float32Array(12)) });
  assert.throws(() => groundTruthFromNpz(wrongN, 3, "gt.npz"), /gt\.npz: 'positions' has shape \(1, 4, 3\), expected \[F, 3, 3\]/);
  const intPositions = zipSync({ "positions.npy": npy("<i4", [1, 3, 3], new Int32Array(9)) });
  assert.throws(() => groundTruthFromNpz(intPositions, 3), /positions: dtype <i4, expected float32 or float64/);
  const none = zipSync({ "faces.npy": npy("<i4", [1, 3], new Int32Array(3)) });
  assert.throws(() => groundTruthFromNpz(none, 3, "gt.npz"), /gt\.npz: no float \[F, 3, 3\] array \(arrays: faces <i4 \(1, 3\)\)/);
  const cut = npy("<f4", [1, 3, 3], new Float32Array(9)).subarray(0, 130);
  assert.throws(() => groundTruthFromNpz(zipSync({ "positions.npy": cut }), 3), /need 36 bytes, the file has/);
  assert.throws(() => npyHeader(new Uint8Array(20)), /not a \.npy array/);
});
