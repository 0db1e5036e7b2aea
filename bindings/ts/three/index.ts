/**
 * three.js loader: a `THREE.SkinnedMesh` driven by a stretchskin archive, skinned on the GPU.
 *
 * The archive's per-bone transform is the affine map `v' = A_j (v - p_j) + t_j` with
 * `A_j = R_j O_j diag(s_j) O_j^T` (spec section 10): a rotation times a symmetric stretch,
 * which the position / quaternion / scale of a three.js Object3D cannot express. So the bones
 * are not posed through their local transforms: each frame, each bone's `matrixWorld` is set
 * to the full 3x4 bone matrix `[A_j | t_j - A_j p_j]` (auto-updates off), the bone inverses
 * and the bind matrix are the identity, and the mesh uses `DetachedBindMode`. three.js then
 * computes `boneMatrix_j = bone.matrixWorld * boneInverse_j = M_j` (Skeleton.update) and the
 * vertex shader `transformed = bindMatrixInverse * sum_k w_k boneMatrix_{J_k} * bindMatrix * v
 * = sum_k w_k M_{J_k} v`, which is step 6 of spec section 10, in the mesh's local space
 * (archive coordinates); the mesh's own transform places it in the scene.
 *
 * three.js skins with 4 influences per vertex. Archives have K <= 8: with K > 4 the 4 largest
 * weights of each vertex are kept and renormalised to sum 1 (an approximation, reported in
 * `influencesDropped`); the CPU path (`archive.positions`) uses all K.
 *
 * **Residual layer** (format 1.1, spec section 15). For an archive with one, the mesh has a
 * float32 vertex attribute `residual` that `setFrame` fills with the frame's `Step q`
 * (`archive.residual(f)`), and the material's vertex shader adds it right after three.js's
 * skinning (`transformed += residual` after `#include <skinning_vertex>`, by onBeforeCompile),
 * so that the browser shows the archive's decoded positions, not the skin alone. This path is
 * float32 (skinning with float32 matrices and weights, then one float32 add): spec section 10
 * bounds it by tau_f = 1e-5 D + 1e-6 (X_f + T_f) of a conforming decoder's output, against
 * the decoder's float64 prediction plus `Step q` rounded once (`archive.positions`, within
 * Max_Error of the original); with K > 4 the dropped influences come on top.
 */
import * as THREE from "three";
import type { Archive } from "../src/archive.js";
import { RESIDUAL_ATTRIBUTE, addResidualAfterSkinning } from "./residual.js";

export { RESIDUAL_ATTRIBUTE, addResidualAfterSkinning };

export interface SkinnedArchiveOptions {
  /** Material of the mesh (default: a double-sided MeshStandardMaterial). With a residual layer
   * its vertex shader must include three.js's `skinning_vertex` chunk (the mesh materials do). */
  material?: THREE.Material;
  /** Add the residual after GPU skinning (default true; archives with a residual layer only). */
  residual?: boolean;
}

/** GPU skin attributes: 4 bone indices and 4 weights per vertex from K influences. */
export function skinAttributes(archive: Pick<Archive, "rig">): { skinIndex: Uint16Array; skinWeight: Float32Array; dropped: number } {
  const { vertexCount: n, influences: k, weightIndices: idx, quantizedWeights: wq } = archive.rig;
  const skinIndex = new Uint16Array(4 * n);
  const skinWeight = new Float32Array(4 * n);
  let dropped = 0;
  const order = new Array<number>(k);
  for (let i = 0; i < n; i++) {
    for (let c = 0; c < k; c++) order[c] = c;
    if (k > 4) order.sort((a, b) => wq[i * k + b] - wq[i * k + a]);
    const use = Math.min(k, 4);
    let sum = 0;
    for (let c = 0; c < use; c++) sum += wq[i * k + order[c]];
    if (k > 4 && wq[i * k + order[4]] > 0) dropped++;
    for (let c = 0; c < use; c++) {
      skinIndex[4 * i + c] = idx[i * k + order[c]];
      skinWeight[4 * i + c] = sum > 0 ? wq[i * k + order[c]] / sum : c === 0 ? 1 : 0;
    }
    for (let c = use; c < 4; c++) skinIndex[4 * i + c] = skinIndex[4 * i];
  }
  return { skinIndex, skinWeight, dropped };
}

/** A SkinnedMesh of an archive's bind pose and bones; `setFrame(f)` poses it. */
export class SkinnedArchive {
  readonly mesh: THREE.SkinnedMesh;
  readonly bones: THREE.Bone[];
  readonly skeleton: THREE.Skeleton;
  /** Vertices with a nonzero weight beyond the 4 largest (0 when K <= 4). */
  readonly influencesDropped: number;
  /** The frame the bones show, -1 before the first setFrame. */
  frame = -1;
  /** The `residual` attribute (Step q of the frame shown, float32 [N * 3]), or null for an
   * archive without a residual layer. */
  readonly residual: THREE.BufferAttribute | null;
  private readonly matrices: Float64Array;
  private residualOn: boolean;

  constructor(readonly archive: Archive, opts: SkinnedArchiveOptions = {}) {
    const rig = archive.rig;
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(rig.vertices, 3));
    geometry.setIndex(new THREE.BufferAttribute(rig.faces, 1));
    const { skinIndex, skinWeight, dropped } = skinAttributes(archive);
    geometry.setAttribute("skinIndex", new THREE.Uint16BufferAttribute(skinIndex, 4));
    geometry.setAttribute("skinWeight", new THREE.Float32BufferAttribute(skinWeight, 4));
    geometry.computeVertexNormals();
    this.influencesDropped = dropped;
    const material = opts.material ??
      new THREE.MeshStandardMaterial({ color: 0xd9c6a5, roughness: 0.6, metalness: 0.0, side: THREE.DoubleSide });
    this.residualOn = opts.residual ?? true;
    this.residual = null;
    if (archive.hasResidual) {
      this.residual = new THREE.BufferAttribute(new Float32Array(3 * rig.vertexCount), 3);
      this.residual.setUsage(THREE.DynamicDrawUsage);
      geometry.setAttribute(RESIDUAL_ATTRIBUTE, this.residual);
      addResidualAfterSkinning(material);
    }
    this.mesh = new THREE.SkinnedMesh(geometry, material);
    this.mesh.name = "stretchskin";
    this.mesh.frustumCulled = false;          // bounds change every frame
    this.bones = [];
    for (let j = 0; j < rig.boneCount; j++) {
      const bone = new THREE.Bone();
      bone.name = rig.boneNames?.[j] ?? `bone${j}`;
      bone.matrixAutoUpdate = false;           // matrixWorld is written directly (see above)
      bone.matrixWorldAutoUpdate = false;
      const p = rig.parents[j];
      if (p >= 0) this.bones[p].add(bone);
      this.bones.push(bone);
    }
    const inverses = this.bones.map(() => new THREE.Matrix4());       // identity
    this.skeleton = new THREE.Skeleton(this.bones, inverses);
    this.mesh.bindMode = THREE.DetachedBindMode;
    this.mesh.bind(this.skeleton, new THREE.Matrix4());               // bindMatrix = identity
    this.matrices = new Float64Array(12 * rig.boneCount);
  }

  /** Pose the bones for frame `f` (decodes its block when needed). */
  setFrame(f: number): void {
    const m = this.archive.boneMatrices(f, this.matrices);
    for (let j = 0; j < this.bones.length; j++) {
      const o = 12 * j;
      this.bones[j].matrixWorld.set(
        m[o], m[o + 1], m[o + 2], m[o + 3],
        m[o + 4], m[o + 5], m[o + 6], m[o + 7],
        m[o + 8], m[o + 9], m[o + 10], m[o + 11],
        0, 0, 0, 1);
    }
    this.skeleton.update();
    this.frame = f;
    this.updateResidual();
  }

  /** Whether the residual is added after skinning (an archive with a residual layer only):
   * false shows the skinned motion alone. */
  get residualApplied(): boolean {
    return this.residual !== null && this.residualOn;
  }

  set residualApplied(on: boolean) {
    this.residualOn = on;
    this.updateResidual();
  }

  private updateResidual(): void {
    const r = this.residual;
    if (!r || this.frame < 0) return;
    const values = r.array as Float32Array;
    if (this.residualOn) this.archive.residual(this.frame, values);
    else values.fill(0);
    r.needsUpdate = true;
  }

  /**
   * Vertex positions as three.js skins them (the shader's formula evaluated on the CPU with
   * the skeleton's boneMatrices: SkinnedMesh.applyBoneTransform), in the mesh's local space,
   * with the residual attribute added in float32 as the shader adds it.
   */
  gpuPositions(out = new Float32Array(this.archive.rig.vertexCount * 3)): Float32Array {
    const v = new THREE.Vector3();
    const pos = this.mesh.geometry.getAttribute("position");
    const r = this.residual?.array as Float32Array | undefined;
    for (let i = 0; i < pos.count; i++) {
      v.fromBufferAttribute(pos, i);
      this.mesh.applyBoneTransform(i, v);
      out[3 * i] = v.x; out[3 * i + 1] = v.y; out[3 * i + 2] = v.z;
      if (r) for (let c = 3 * i; c < 3 * i + 3; c++) out[c] += r[c];     // a float32 add, as in the shader
    }
    return out;
  }

  dispose(): void {
    this.mesh.geometry.dispose();
    const mat = this.mesh.material;
    (Array.isArray(mat) ? mat : [mat]).forEach((x) => x.dispose());
    this.skeleton.dispose();
  }
}

export { readBackSkinnedPositions } from "./readback.js";
