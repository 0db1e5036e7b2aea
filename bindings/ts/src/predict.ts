/**
 * Prediction in time and zigzag coding of quantized integers (spec section 9).
 *
 * Takes the residuals x of one plane and bone over the n frames of a block; gives back, in
 * place, the quantized values q, in exact integer arithmetic (float64 holds every intermediate
 * value exactly: |x| <= 2^31, and each step is checked before the next). The counterpart of
 * the Python package's `common/predict.py` and of `bindings/c/src/stream.c`'s `predict`.
 * Adding a predictor means a value in layout.ts's PREDICTORS and a branch in {@link unpredict}.
 */
import { PREDICTOR_LINEAR, PREDICTOR_NONE, PREDICTOR_PREVIOUS, QMAX } from "./layout.js";

/** "x = (u >> 1) XOR -(u AND 1) (so 0, 1, 2, 3, 4 map to 0, -1, 1, -2, 2)", for u < 2^32. */
export const unzigzag = (u: number): number => (u >>> 1) ^ -(u & 1);

/**
 * Undo `predictor` over `x[0..n-1]` in place, so that x holds q. Returns -1, or the first frame
 * at which "|q| <= 2^28" fails (for the linear predictor also its running difference
 * `d[f] = q[f] - q[f-1]` beyond 2^29, which the constraint rules out); x is then converted up
 * to that frame only.
 */
export function unpredict(predictor: number, x: Float64Array, n: number): number {
  switch (predictor) {
    case PREDICTOR_NONE:            // q[f] = x[f]
      for (let f = 0; f < n; f++) if (Math.abs(x[f]) > QMAX) return f;
      return -1;
    case PREDICTOR_PREVIOUS: {      // q[0] = x[0], q[f] = q[f-1] + x[f]
      let q = 0;
      for (let f = 0; f < n; f++) {
        q += x[f];
        if (Math.abs(q) > QMAX) return f;
        x[f] = q;
      }
      return -1;
    }
    case PREDICTOR_LINEAR: {        // q[0] = x[0], q[1] = q[0] + x[1], q[f] = 2 q[f-1] - q[f-2] + x[f]
      if (n > 0 && Math.abs(x[0]) > QMAX) return 0;
      let q = n > 0 ? x[0] : 0, d = 0;
      for (let f = 1; f < n; f++) {
        // 2 q[f-1] - q[f-2] + x[f] = q[f-1] + d[f], with d[f] = d[f-1] + x[f] and d[1] = x[1]
        d += x[f];
        if (Math.abs(d) > 2 * QMAX) return f;
        q += d;
        if (Math.abs(q) > QMAX) return f;
        x[f] = q;
      }
      return -1;
    }
    default:
      throw new RangeError(`predictor ${predictor} is not assigned (layout.ts PREDICTORS)`);
  }
}
