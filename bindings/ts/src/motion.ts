/**
 * Quantized values to bone transforms (spec section 10, steps 1-5), in float64.
 *
 * Takes a block's integers ([n][B][C], from stream.ts), the bones and the steps; gives per
 * frame and bone the rotation g_j (quaternion w x y z), the pivot position t_j, the scale
 * factors s_j (Scale_Mode 1) and the linear part A_j = R(g_j) O_j diag(s_j) O_j^T; and the
 * 3x4 bone matrices [A_j | t_j - A_j p_j] that skinning uses.
 */
import { CorruptError } from "./errors.js";
import { MAX_MAGNITUDE, ROTATION_PLANE, SCALE_AXIS, SCALE_PLANE, TRANSLATION_PLANE } from "./layout.js";
import type { StreamHeader } from "./stream.js";

export interface BlockMotion {
  frames: number;
  /** [n][B][4] */
  rotations: Float64Array;
  /** [n][B][3] */
  translations: Float64Array;
  /** [n][B][3], or null when Scale_Mode is 0. */
  scales: Float64Array | null;
  /** [n][B][9], row-major A_j. */
  linear: Float64Array;
  /** [n][B][12], row-major 3x4 bone matrices [A_j | t_j - A_j p_j]. */
  matrices: Float64Array;
}

/** float64 values held per frame and bone by a {@link BlockMotion} (4 + 3 + 3 + 9 + 12), in bytes. */
export const MOTION_BYTES_PER_BONE = 8 * 31;

/** R(w, x, y, z) of step 2, row-major into out[at..at+9]. */
export function quatToMatrix(q: ArrayLike<number>, qa: number, out: Float64Array, at: number): void {
  const w = q[qa], x = q[qa + 1], y = q[qa + 2], z = q[qa + 3];
  out[at] = 1 - 2 * (y * y + z * z); out[at + 1] = 2 * (x * y - w * z); out[at + 2] = 2 * (x * z + w * y);
  out[at + 3] = 2 * (x * y + w * z); out[at + 4] = 1 - 2 * (x * x + z * z); out[at + 5] = 2 * (y * z - w * x);
  out[at + 6] = 2 * (x * z - w * y); out[at + 7] = 2 * (y * z + w * x); out[at + 8] = 1 - 2 * (x * x + y * y);
}

/** Rest-axis matrices O_j, [B][9], from normalised orientations [B][4]. */
export function orientationMatrices(orientations: Float64Array): Float64Array {
  const b = orientations.length / 4;
  const out = new Float64Array(9 * b);
  for (let j = 0; j < b; j++) quatToMatrix(orientations, 4 * j, out, 9 * j);
  return out;
}

/** Steps 1-2 for one bone: g[gi..gi+4] from its rotation values q[qi..qi+3] and its parent's g at pi (< 0: a root). */
function rotation(step: number, q: Int32Array, qi: number, g: Float64Array, gi: number, pi: number): void {
  // 1. "r_j = Rotation_Step * qr_j, theta = |r_j|; l_j = (cos(theta/2), sin(theta/2) r_j / theta)"
  const rx = step * q[qi], ry = step * q[qi + 1], rz = step * q[qi + 2];
  const theta = Math.sqrt(rx * rx + ry * ry + rz * rz);
  const k = theta < 1e-12 ? 0.5 : Math.sin(0.5 * theta) / theta;
  const lw = Math.cos(0.5 * theta), lx = rx * k, ly = ry * k, lz = rz * k;
  // 2. "g_j = l_j for a root, g_j = g_parent * l_j (quaternion product) otherwise"
  if (pi < 0) {
    g[gi] = lw; g[gi + 1] = lx; g[gi + 2] = ly; g[gi + 3] = lz;
    return;
  }
  const aw = g[pi], ax = g[pi + 1], ay = g[pi + 2], az = g[pi + 3];
  g[gi] = aw * lw - ax * lx - ay * ly - az * lz;
  g[gi + 1] = aw * lx + ax * lw + ay * lz - az * ly;
  g[gi + 2] = aw * ly - ax * lz + ay * lw + az * lx;
  g[gi + 3] = aw * lz + ax * ly - ay * lx + az * lw;
}

/** Steps 3-4 for one bone: s[si..si+3] from q[qi..qi+3] and A = R O diag(s) O^T into a[ai..ai+9]. */
function stretch(step: number, q: Int32Array, qi: number, r: Float64Array, orient: Float64Array, o: number,
                 s: Float64Array, si: number, a: Float64Array, ai: number, sm: Float64Array): void {
  // 3. "s_j = exp(Scale_Step qs_j)", "S_j = O_j diag(s_j) O_j^T"
  for (let m = 0; m < 3; m++) s[si + m] = Math.exp(step * q[qi + m]);
  for (let i = 0; i < 3; i++) {
    for (let kk = 0; kk < 3; kk++) {
      let acc = 0;
      for (let m = 0; m < 3; m++) acc += orient[o + 3 * i + m] * s[si + m] * orient[o + 3 * kk + m];
      sm[3 * i + kk] = acc;
    }
  }
  // 4. "A_j = R_j S_j"
  for (let i = 0; i < 3; i++) {
    for (let kk = 0; kk < 3; kk++) {
      a[ai + 3 * i + kk] = r[3 * i] * sm[kk] + r[3 * i + 1] * sm[3 + kk] + r[3 * i + 2] * sm[6 + kk];
    }
  }
}

/** Step 5 for bone j: t[ti..ti+3] from its translation values q[qi..qi+3]; p < 0 for a root, else
 * its parent, whose A is at a[pa..] and t at t[pt..]. */
function pivot(step: number, q: Int32Array, qi: number, pivots: Float64Array, j: number, p: number,
               a: Float64Array, pa: number, t: Float64Array, pt: number, ti: number): void {
  // 5. "t_j = c_j + Translation_Step * qt_j", "c_j = p_j for a root and
  //     c_j = A_parent (p_j - p_parent) + t_parent otherwise"
  if (p < 0) {
    for (let m = 0; m < 3; m++) t[ti + m] = pivots[3 * j + m] + step * q[qi + m];
    return;
  }
  const dx = pivots[3 * j] - pivots[3 * p], dy = pivots[3 * j + 1] - pivots[3 * p + 1],
    dz = pivots[3 * j + 2] - pivots[3 * p + 2];
  for (let m = 0; m < 3; m++) {
    const cm = a[pa + 3 * m] * dx + a[pa + 3 * m + 1] * dy + a[pa + 3 * m + 2] * dz + t[pt + m];
    t[ti + m] = cm + step * q[qi + m];
  }
}

/** Steps 1-5 for every frame of a block and every bone, in index order (parents first). */
export function reconstruct(q: Int32Array, frames: number, parents: Int32Array, pivots: Float64Array,
                            orient: Float64Array, h: StreamHeader, firstFrame = 0): BlockMotion {
  const b = parents.length, c = h.planeCount;
  const g = new Float64Array(frames * b * 4);
  const t = new Float64Array(frames * b * 3);
  const a = new Float64Array(frames * b * 9);
  const s = h.scaleMode === SCALE_AXIS ? new Float64Array(frames * b * 3) : null;
  const r = new Float64Array(9), sm = new Float64Array(9);
  for (let f = 0; f < frames; f++) {
    for (let j = 0; j < b; j++) {
      const fj = f * b + j, qi = fj * c, p = parents[j], fp = f * b + p;
      rotation(h.rotationStep, q, qi + ROTATION_PLANE, g, 4 * fj, p < 0 ? -1 : 4 * fp);
      quatToMatrix(g, 4 * fj, r, 0);
      if (s) stretch(h.scaleStep, q, qi + SCALE_PLANE, r, orient, 9 * j, s, 3 * fj, a, 9 * fj, sm);
      else a.set(r, 9 * fj);
      pivot(h.translationStep, q, qi + TRANSLATION_PLANE, pivots, j, p, a, 9 * fp, t, 3 * fp, 3 * fj);
    }
  }
  const motion: BlockMotion = { frames, rotations: g, translations: t, scales: s, linear: a, matrices: new Float64Array(0) };
  motion.matrices = affineAll(motion, pivots, firstFrame);
  return motion;
}

/** All bone matrices of a block, [n][B][12], each entry checked: "Every entry of every bone
 * matrix [A_j | t_j - A_j p_j], computed in float64, MUST be finite and at most 2^48 in
 * magnitude ... otherwise the decoder reports CORRUPT". */
function affineAll(m: BlockMotion, pivots: Float64Array, firstFrame: number): Float64Array {
  const b = pivots.length / 3;
  const out = new Float64Array(m.frames * b * 12);
  for (let f = 0; f < m.frames; f++) {
    affineFrame(m, f, pivots, out.subarray(12 * b * f, 12 * b * (f + 1)));
  }
  for (let i = 0; i < out.length; i++) {
    if (!(Math.abs(out[i]) <= MAX_MAGNITUDE)) {
      const fj = Math.floor(i / 12);
      throw new CorruptError(`bone matrix has an entry beyond 2^48 or not finite: ${out[i]}`,
        { frame: firstFrame + Math.floor(fj / b), bone: fj % b });
    }
  }
  return out;
}

/** Bone matrices of frame `f` of a block: [B][12], row-major 3x4 [A_j | t_j - A_j p_j]. */
function affineFrame(m: BlockMotion, f: number, pivots: Float64Array, res: Float64Array): Float64Array {
  const b = pivots.length / 3;
  for (let j = 0; j < b; j++) {
    const ai = 9 * (f * b + j), ti = 3 * (f * b + j), o = 12 * j;
    const px = pivots[3 * j], py = pivots[3 * j + 1], pz = pivots[3 * j + 2];
    for (let i = 0; i < 3; i++) {
      const a0 = m.linear[ai + 3 * i], a1 = m.linear[ai + 3 * i + 1], a2 = m.linear[ai + 3 * i + 2];
      res[o + 4 * i] = a0; res[o + 4 * i + 1] = a1; res[o + 4 * i + 2] = a2;
      res[o + 4 * i + 3] = m.translations[ti + i] - (a0 * px + a1 * py + a2 * pz);
    }
  }
  return res;
}
