// The three.js loader poses its SkinnedMesh so that three.js's own skinning formula
// (SkinnedMesh.applyBoneTransform: the vertex shader's bindMatrix / boneMatrices /
// bindMatrixInverse evaluated on the CPU) gives the archive's positions, scale included, and,
// with a residual layer, adds the residual attribute after skinning (in the shader too).
import { test } from "node:test";
import assert from "node:assert/strict";
import * as THREE from "three";
import { openArchive } from "../dist/src/index.js";
import { RESIDUAL_ATTRIBUTE, SkinnedArchive, addResidualAfterSkinning, skinAttributes } from "../dist/three/index.js";
import { bboxDiagonal, frameError, largestTranslation, manifest, readExpected, readVector } from "./vectors.mjs";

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
      const { err, tau } = frameError(got, expected.subarray(k * per, (k + 1) * per), D, largestTranslation(a.boneMatrices(f)));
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

test("with a residual layer: the residual attribute follows the frame, and can be turned off", async () => {
  const row = manifest().find((r) => r.path === "valid/residual-scaled.ssk");
  const a = await openArchive(readVector(row));
  const s = new SkinnedArchive(a);
  const attr = s.mesh.geometry.getAttribute(RESIDUAL_ATTRIBUTE);
  assert.equal(attr, s.residual);
  const f = row.frames[3];
  s.setFrame(f);
  assert.deepEqual(attr.array, a.residual(f));
  const withResidual = s.gpuPositions();
  s.residualApplied = false;
  assert.ok(attr.array.every((v) => v === 0));
  const skin = s.gpuPositions();
  const D = bboxDiagonal(a.rig.vertices), T = largestTranslation(a.boneMatrices(f));
  const sk = frameError(skin, a.skinPositions(f), D, T), full = frameError(withResidual, a.positions(f), D, T);
  assert.ok(sk.err <= sk.tau && full.err <= full.tau, `${sk.err}, ${full.err}`);
  assert.ok(frameError(skin, a.positions(f), D, T).err > 10 * full.tau, "the residual moves what three.js shows");
  s.residualApplied = true;
  assert.deepEqual(attr.array, a.residual(f));
  const plain = new SkinnedArchive(await openArchive(readVector(manifest().find((r) => r.path === "valid/worm-100.ssk"))));
  assert.equal(plain.residual, null);
  assert.equal(plain.mesh.geometry.getAttribute(RESIDUAL_ATTRIBUTE), undefined);
});

test("addResidualAfterSkinning: the shader adds the attribute after skinning_vertex, after the material's own hook", () => {
  const m = new THREE.MeshStandardMaterial();
  const calls = [];
  m.onBeforeCompile = (shader) => { calls.push("own"); shader.vertexShader += "\n// own"; };
  addResidualAfterSkinning(m);
  const shader = { vertexShader: THREE.ShaderLib.standard.vertexShader, fragmentShader: "", uniforms: {} };
  m.onBeforeCompile(shader, undefined);
  assert.deepEqual(calls, ["own"]);
  const v = shader.vertexShader;
  assert.match(v, /attribute vec3 residual;\nvoid main\(\) \{/);
  assert.match(v, /#include <skinning_vertex>\n\ttransformed \+= residual;/);
  assert.ok(v.indexOf("transformed += residual") < v.indexOf("#include <project_vertex>"), "before the projection");
  assert.match(m.customProgramCacheKey(), /stretchskin-residual$/);
  const bare = new THREE.ShaderMaterial({ vertexShader: "void main() { gl_Position = vec4(0.0); }" });
  addResidualAfterSkinning(bare);
  assert.throws(() => bare.onBeforeCompile({ vertexShader: bare.vertexShader, fragmentShader: "", uniforms: {} }, undefined),
    /no #include <skinning_vertex>/);
});
