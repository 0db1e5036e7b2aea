/* predictor.h - the predictors of spec section 9 ("Prediction"): q[f] of one plane and bone
 * (or, in an RBLK, one plane and vertex: section 15.2 step 3) from x[f], q[f-1] and q[f-2], in
 * exact integer arithmetic; and the plane values and zigzag that feed them.
 *
 * The Predictor values and their count are in layout.h (SSK_PREDICTOR_*); a new predictor adds
 * its value there and its formula here. Callers keep every |q| <= 2^28 (SSK_QMAX), so with
 * |x| < 2^31 no sum below leaves 64 bits.
 */
#ifndef SSK_PREDICTOR_H
#define SSK_PREDICTOR_H

#include <stdint.h>

#include "layout.h"

/* "Zigzag. x = (u >> 1) XOR -(u AND 1)" (section 9; section 15.2 step 1): |x| <= 2^31. */
static inline int64_t ssk__unzigzag(uint32_t u) { return (int64_t)(u >> 1) ^ -(int64_t)(u & 1); }

/* One unsigned value of a plane of width w (0, 1, 2 or 4 bytes, little-endian); 0 for width 0. */
static inline uint32_t ssk__plane_value(const uint8_t *p, unsigned w) {
    switch (w) {
    case 1: return p[0];
    case 2: return (uint32_t)p[0] | ((uint32_t)p[1] << 8);
    case 4: return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
    default: return 0;
    }
}

/* q[f] for frame f (in the block) of a valid Predictor (< SSK_PREDICTOR_COUNT). */
static inline int64_t ssk__predict(unsigned predictor, uint32_t f, int64_t x, int64_t q1, int64_t q2) {
    switch (predictor) {
    case SSK_PREDICTOR_NONE:          /* "0 (none) | x[0] | x[1] | x[f]" */
        return x;
    case SSK_PREDICTOR_PREVIOUS:      /* "1 (previous) | x[0] | q[0] + x[1] | q[f-1] + x[f]" */
        return f == 0 ? x : q1 + x;
    case SSK_PREDICTOR_LINEAR:        /* "2 (linear) | x[0] | q[0] + x[1] | 2 q[f-1] - q[f-2] + x[f]" */
        return f == 0 ? x : f == 1 ? q1 + x : 2 * q1 - q2 + x;
    default:                          /* not reached: a block with another Predictor is RESERVED */
        return x;
    }
}

#endif
