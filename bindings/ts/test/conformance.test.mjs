// Conformance: every vector of tests/vectors/manifest.tsv (spec sections 10 and 13).
// Valid vectors decode (all frames) to the expected positions within tau_f; invalid ones give
// exactly their code (open, then decode every frame); every proper prefix of every valid
// vector gives TRUNCATED.
import { test } from "node:test";
import assert from "node:assert/strict";
import { openArchive, StretchSkinError, loadDraco } from "../dist/src/index.js";
import { bboxDiagonal, frameError, manifest, readExpected, readVector } from "./vectors.mjs";

const rows = manifest();
const draco = await loadDraco();

async function decodeAll(bytes) {
  const a = await openArchive(bytes, { dracoModule: draco });
  const frames = [];
  for (let f = 0; f < a.frameCount; f++) frames.push(a.positions(f));
  return { a, frames };
}

test("the manifest lists valid and invalid vectors", () => {
  assert.ok(rows.filter((r) => r.expect === "ok").length >= 1);
  assert.ok(rows.filter((r) => r.expect === "error").length >= 1);
});

for (const row of rows.filter((r) => r.expect === "ok")) {
  test(`valid ${row.path}: ${row.description}`, async () => {
    const bytes = readVector(row);
    const { a, frames } = await decodeAll(bytes);
    const expected = readExpected(row);
    const per = a.rig.vertexCount * 3;
    assert.equal(expected.length, row.frames.length * per, "expected.f32 size");
    const D = bboxDiagonal(a.rig.vertices);
    row.frames.forEach((f, k) => {
      const { err, tau } = frameError(frames[f], expected.subarray(k * per, (k + 1) * per), D);
      assert.ok(err <= tau, `frame ${f}: max error ${err} > tau ${tau}`);
    });
  });
}

for (const row of rows.filter((r) => r.expect === "error")) {
  test(`invalid ${row.path} -> ${row.error} (${row.code}): ${row.description}`, async () => {
    const bytes = readVector(row);
    await assert.rejects(decodeAll(bytes), (e) => {
      assert.ok(e instanceof StretchSkinError, `expected a StretchSkinError, got ${e && e.stack}`);
      assert.equal(e.code, row.code, `expected ${row.error}, got ${e.message}`);
      assert.equal(e.codeName, row.error);
      assert.ok(e.offset === undefined || (e.offset >= 0 && e.offset <= bytes.length), `offset ${e.offset}`);
      return true;
    });
  });
}

for (const row of rows.filter((r) => r.expect === "ok")) {
  test(`every proper prefix of ${row.path} is TRUNCATED`, async () => {
    const bytes = readVector(row);
    for (let n = 0; n < bytes.length; n++) {
      let err;
      try {
        await decodeAll(bytes.subarray(0, n));
      } catch (e) {
        err = e;
      }
      assert.ok(err instanceof StretchSkinError && err.code === 4,
        `prefix of ${n} bytes: expected TRUNCATED, got ${err ? err.message : "no error"}`);
    }
  });
}
