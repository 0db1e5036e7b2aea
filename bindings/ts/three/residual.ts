/**
 * The residual layer on the GPU (spec section 15): the vertex attribute that carries a frame's
 * `Step q`, and the shader hook that adds it to the skinned position right after three.js's
 * `skinning_vertex` chunk (see three/index.ts for the precision of this float32 path).
 */
import type * as THREE from "three";

/** The name of the vertex attribute that carries the residual of the frame shown. */
export const RESIDUAL_ATTRIBUTE = "residual";
const RESIDUAL_DECLARATION = `attribute vec3 ${RESIDUAL_ATTRIBUTE};`;
const SKINNING_CHUNK = "#include <skinning_vertex>";

/**
 * Make `material` add the `residual` attribute to the skinned position (after
 * `#include <skinning_vertex>`); the material's own onBeforeCompile still runs first.
 */
export function addResidualAfterSkinning(material: THREE.Material): void {
  const before = material.onBeforeCompile.bind(material);
  const key = material.customProgramCacheKey.bind(material);
  material.onBeforeCompile = (shader, renderer) => {
    before(shader, renderer);
    if (!shader.vertexShader.includes(SKINNING_CHUNK)) {
      throw new Error(`stretchskin: the material's vertex shader has no ${SKINNING_CHUNK} to add the residual after`);
    }
    shader.vertexShader = shader.vertexShader
      .replace("void main() {", `${RESIDUAL_DECLARATION}\nvoid main() {`)
      .replace(SKINNING_CHUNK, `${SKINNING_CHUNK}\n\ttransformed += ${RESIDUAL_ATTRIBUTE};`);
  };
  material.customProgramCacheKey = () => `${key()}|stretchskin-residual`;
  material.needsUpdate = true;
}
