/**
 * GPU read-back of skinned vertex positions, for tests: the vertices of a SkinnedArchive are
 * drawn as points, one pixel each, into a float render target by a shader made of three.js's
 * own skinning chunks (`skinning_pars_vertex`, `skinbase_vertex`, `skinning_vertex`, the same
 * bone texture and bind matrices the mesh is drawn with), which writes the skinned position as
 * the colour; the pixels are then read back. With a residual layer the mesh's `residual`
 * attribute is added after skinning, as the mesh's shader adds it (three/index.ts). Needs
 * WebGL 2 with float colour buffers.
 */
import * as THREE from "three";
import type { SkinnedArchive } from "./index.js";
import { RESIDUAL_ATTRIBUTE } from "./residual.js";

const vertexShader = /* glsl */ `
#include <common>
#include <skinning_pars_vertex>
uniform vec2 size;
out vec3 vSkinned;
#ifdef SSK_RESIDUAL
attribute vec3 ${RESIDUAL_ATTRIBUTE};
#endif
void main() {
  vec3 transformed = vec3(position);
  #include <skinbase_vertex>
  #include <skinning_vertex>
  #ifdef SSK_RESIDUAL
  transformed += ${RESIDUAL_ATTRIBUTE};
  #endif
  vSkinned = transformed;
  float id = float(gl_VertexID);
  vec2 px = vec2(mod(id, size.x), floor(id / size.x)) + 0.5;
  gl_Position = vec4(px / size * 2.0 - 1.0, 0.0, 1.0);
  gl_PointSize = 1.0;
}`;

const fragmentShader = /* glsl */ `
in vec3 vSkinned;
void main() { gl_FragColor = vec4(vSkinned, 1.0); }`;

/** Positions [N * 3] as the GPU skins them for the frame the bones show now. */
export function readBackSkinnedPositions(renderer: THREE.WebGLRenderer, s: SkinnedArchive): Float32Array {
  const n = s.archive.rig.vertexCount;
  const w = Math.min(n, 1024), h = Math.ceil(n / w);
  const target = new THREE.WebGLRenderTarget(w, h, {
    type: THREE.FloatType, format: THREE.RGBAFormat, depthBuffer: false,
    minFilter: THREE.NearestFilter, magFilter: THREE.NearestFilter,
  });
  const src = s.mesh.geometry;
  const names = ["position", "skinIndex", "skinWeight"];
  if (src.getAttribute(RESIDUAL_ATTRIBUTE)) names.push(RESIDUAL_ATTRIBUTE);
  const material = new THREE.ShaderMaterial({
    defines: names.includes(RESIDUAL_ATTRIBUTE) ? { SSK_RESIDUAL: "" } : {},
    uniforms: { size: { value: new THREE.Vector2(w, h) } },
    vertexShader, fragmentShader, depthTest: false, depthWrite: false, blending: THREE.NoBlending,
  });
  const geometry = new THREE.BufferGeometry();
  for (const name of names) geometry.setAttribute(name, src.getAttribute(name).clone());
  // three.js compiles and feeds skinning for objects marked isSkinnedMesh: a Points object so
  // marked, with the mesh's skeleton and bind matrices, is skinned like the mesh
  const points = new THREE.Points(geometry, material);
  Object.assign(points, {
    isSkinnedMesh: true, skeleton: s.skeleton, bindMatrix: s.mesh.bindMatrix,
    bindMatrixInverse: s.mesh.bindMatrixInverse, frustumCulled: false,
  });
  const scene = new THREE.Scene();
  scene.add(points);
  const previous = renderer.getRenderTarget();
  const pixels = new Float32Array(4 * w * h);
  try {
    renderer.setRenderTarget(target);
    renderer.setClearColor(0x000000, 0);
    renderer.clear();
    renderer.render(scene, new THREE.Camera());
    renderer.readRenderTargetPixels(target, 0, 0, w, h, pixels);
  } finally {
    renderer.setRenderTarget(previous);
    target.dispose();
    material.dispose();
    geometry.dispose();
  }
  const out = new Float32Array(3 * n);
  for (let i = 0; i < n; i++) {
    out[3 * i] = pixels[4 * i]; out[3 * i + 1] = pixels[4 * i + 1]; out[3 * i + 2] = pixels[4 * i + 2];
  }
  return out;
}
