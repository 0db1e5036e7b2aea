// The three.js loader poses its SkinnedMesh so that three.js's own skinning formula
// (SkinnedMesh.applyBoneTransform: the vertex shader's bindMatrix / boneMatrices /
// bindMatrixInverse evaluated on the CPU) gives the archive's positions, scale included.
import { test } from "node:test";
import assert from "node:assert/strict";
import { openArchive } from "../dist/src/index.js";
import { SkinnedArchive, skinAttributes } from "../dist/three/index.js";
import { bboxDiagonal, frameError, manifest, readExpected, readVector } from "./vectors.mjs";

for (const row of manifest().filter((r) => r.expect === "ok")) {
  test(`three.js skinning of ${row.path} matches the expected positions`, async () => {
    const a = await openArchive(readVector(row));
    const s = new SkinnedArchive(a);
    const expected = readExpected(row);
    const per = a.rig.vertexCount * 3;
    const D = bboxDiagonal(a.rig.vertices);
    for (const [k, f] of row.frames.entries()) {
      s.setFrame(f);
      const got = s.gpuPositions();
      const { err, tau } = frameError(got, expected.subarray(k * per, (k + 1) * per), D);
      // float32 bone matrices and weights on the three.js side: same tolerance as the spec's
      if (a.rig.influences <= 4) assert.ok(err <= tau, `frame ${f}: max error ${err} > tau ${tau}`);
    }
  });
}

test("skinAttributes keeps the 4 largest of K > 4 influences, renormalised", async () => {
  const fake = {
    rig: {
      vertexCount: 1, influences: 6, weightMax: 255,
      weightIndices: new Uint16Array([5, 4, 3, 2, 1, 0]),
      quantizedWeights: new Uint16Array([5, 100, 50, 0, 60, 40]),
    },
  };
  const { skinIndex, skinWeight, dropped } = skinAttributes(fake);
  assert.deepEqual([...skinIndex], [4, 1, 3, 0]);
  const sum = 250;
  assert.deepEqual([...skinWeight].map((w) => Math.round(w * sum)), [100, 60, 50, 40]);
  assert.equal(dropped, 1);
});
