/**
 * Linear blend skinning on the CPU (spec section 10, step 6).
 *
 * Takes the rest positions, the influences and the bone matrices of one frame ([B][12],
 * row-major 3x4 [A_j | t_j - A_j p_j]); gives
 * `v'_i = sum_k (W_k / W_max) (A_{J_k} (v_i - p_{J_k}) + t_{J_k})` as the sum over influences
 * of `W_k / W_max` times `M_{J_k} [v_i; 1]` (the spec allows any order of products and sums in
 * step 6), computed in float64 and either rounded once to float32 ({@link Skinner.positions})
 * or kept in float64 ({@link Skinner.prediction}: the prediction of an archive with a residual
 * layer, which spec section 10 requires in float64, within tau_r = 2^-40 (V + X_f + T_f); this
 * sum errs by a few float64 ulps of V + X_f + T_f).
 */

export class Skinner {
  /** Per vertex and influence: the weight W_k / W_max, and 12 J_k (the offset of its matrix). */
  private readonly w: Float64Array;
  private readonly at: Int32Array;

  constructor(readonly rest: Float32Array, readonly indices: Uint16Array, quantizedWeights: Uint16Array,
              weightMax: number, readonly influences: number) {
    this.w = new Float64Array(quantizedWeights.length);
    this.at = new Int32Array(quantizedWeights.length);
    for (let i = 0; i < quantizedWeights.length; i++) {
      this.w[i] = quantizedWeights[i] / weightMax;
      this.at[i] = 12 * indices[i];
    }
  }

  /** Skinned positions of one frame, rounded to float32, into `out` (allocated when not given). */
  positions(m: Float64Array, out?: Float32Array): Float32Array {
    return this.skin(m, out ?? new Float32Array(this.rest.length));
  }

  /** Skinned positions of one frame in float64 (the prediction P of spec section 10). */
  prediction(m: Float64Array, out?: Float64Array): Float64Array {
    return this.skin(m, out ?? new Float64Array(this.rest.length));
  }

  private skin<T extends Float32Array | Float64Array>(m: Float64Array, res: T): T {
    const rest = this.rest, at = this.at, w = this.w, k = this.influences;
    const n = rest.length / 3;
    for (let i = 0, e = 0, v = 0; i < n; i++, v += 3) {
      const x = rest[v], y = rest[v + 1], z = rest[v + 2];
      let ox = 0, oy = 0, oz = 0;
      for (const end = e + k; e < end; e++) {
        const wc = w[e], o = at[e];
        ox += wc * (m[o] * x + m[o + 1] * y + m[o + 2] * z + m[o + 3]);
        oy += wc * (m[o + 4] * x + m[o + 5] * y + m[o + 6] * z + m[o + 7]);
        oz += wc * (m[o + 8] * x + m[o + 9] * y + m[o + 10] * z + m[o + 11]);
      }
      res[v] = ox; res[v + 1] = oy; res[v + 2] = oz;
    }
    return res;
  }
}
