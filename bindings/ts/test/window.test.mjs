// Streamed blocks (window.ts): with the threshold lowered so that every block is streamed, a
// window of frames kept at a time, every valid vector decodes bit for bit as the whole-block path
// does (frames in order, backwards and in strides, motion and particle groups too), and every invalid vector gives the
// same code. The residual archives of residual-writer.mjs add 1-, 2- and 4-byte planes, packed
// planes (1.4), Spatial 1 and all three predictors.
import { test } from "node:test";
import assert from "node:assert/strict";
import { openArchive, loadDraco, StretchSkinError } from "../dist/src/index.js";
import { withResidual } from "./residual-writer.mjs";
import { manifest, readVector } from "./vectors.mjs";

const draco = await loadDraco();
const rows = manifest();
/** Every block streamed, keeping one frame, or a few, at a time. */
const STREAMED = [{ streamAbove: 0, windowBytes: 1 }, { streamAbove: 0, windowBytes: 400000 }];

async function framesOf(bytes, window, order) {
  const a = await openArchive(bytes, { dracoModule: draco, window });
  const out = new Map();
  for (const f of order(a.frameCount)) {
    out.set(f, { p: a.positions(f), m: a.motion(f), r: a.residual(f), s: a.skinPositions(f),
      g: a.groups.slice(1).map((_, g) => a.groupPositions(g + 1, f)) });
  }
  return out;
}

const forwards = (n) => [...Array(n).keys()];
const backwards = (n) => forwards(n).reverse();
const strided = (n) => forwards(n).filter((f) => f % 3 === 0).concat(forwards(n).filter((f) => f % 3 !== 0));

const worm = readVector(rows.find((r) => r.path === "valid/worm-100.ssk"));
const wormN = (await openArchive(worm, { dracoModule: draco })).rig.vertexCount;
const field = (scale) => (c, e, f) => Math.round(scale * Math.sin(0.013 * e + c) * Math.cos(0.07 * f)) + ((e * 7 + c) % 5) - 2;
const SCALES = [40, 300, 70000, 0];
const PACKS = [[1, 2, 4], [4, 0, 1], [2, 4, 4], [0, 0, 0]];
const built = [["worm-100 with 1-, 2- and 4-byte residual planes", withResidual(worm, {
  maxError: 1e-3, vertexCount: wormN, block: (b) => ({ step: 1e-4 * (b + 1), predictor: b % 3, spatial: (b + 1) % 2, q: field(SCALES[b]) }),
})], ["worm-100 with packed residual planes (1-, 2- and 4-bit fields, escape lists of 1, 2 and 4 bytes)", withResidual(worm, {
  maxError: 1e-3, vertexCount: wormN, checksum: true, minor: 4,
  block: (b) => ({ step: 1e-4 * (b + 1), predictor: b % 3, spatial: b % 2, q: field(SCALES[b]), packing: PACKS[b] }),
})]];

const valid = [...rows.filter((r) => r.expect === "ok").map((r) => [r.path, readVector(r)]), ...built];
for (const [name, bytes] of valid) {
  test(`streamed ${name}: the whole-block path's frames, bit for bit`, async () => {
    const whole = await framesOf(bytes, undefined, forwards);
    for (const window of STREAMED) {
      for (const order of [forwards, backwards, strided]) {
        const got = await framesOf(bytes, window, order);
        for (const [f, w] of whole) assert.deepEqual(got.get(f), w, `frame ${f}, ${JSON.stringify(window)}, ${order.name}`);
      }
    }
  });
}

test("every invalid vector gives the whole-block path's code when streamed", async () => {
  const decode = async (bytes, window) => {
    try {
      const a = await openArchive(bytes, { dracoModule: draco, window });
      for (let f = 0; f < a.frameCount; f++) for (let g = 0; g < a.groups.length; g++) a.groupPositions(g, f);
      return 0;
    } catch (e) {
      if (!(e instanceof StretchSkinError)) throw e;
      return e.code;
    }
  };
  for (const row of rows.filter((r) => r.expect === "error")) {
    const bytes = readVector(row);
    for (const window of STREAMED) assert.equal(await decode(bytes, window), row.code, `${row.path} ${JSON.stringify(window)}`);
  }
});

test("a block that failed gives its error again without decoding again", async () => {
  const row = rows.find((r) => r.path === "invalid/fblk-first-frame.ssk");
  for (const window of [undefined, ...STREAMED]) {
    const a = await openArchive(readVector(row), { dracoModule: draco, window });
    const errors = [0, 1].map(() => { try { a.positions(a.frameCount - 1); } catch (e) { return e; } });
    assert.ok(errors[0] instanceof StretchSkinError && errors[0].codeName === "CORRUPT", String(errors[0]));
    assert.equal(errors[1], errors[0], "the same error object");
    assert.equal(a.positions(0).length, 3 * a.rig.vertexCount, "the other blocks decode");
  }
});
