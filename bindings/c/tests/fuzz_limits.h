/* Decoding limits shared by the libFuzzer target and the differential test's code printer, the same
 * as FUZZ_LIMITS in tools/fuzz_decoder.py, so that C and Python meet the same limits. */
#ifndef SSK_FUZZ_LIMITS_H
#define SSK_FUZZ_LIMITS_H
#include "stretchskin.h"

static inline void ssk_fuzz_limits(ssk_limits *lim) {
    ssk_limits_default(lim);
    lim->max_vertices = 1u << 16;
    lim->max_faces = 1u << 17;
    lim->max_frames = 1u << 12;
    lim->max_block_frames = 1u << 10;
    lim->max_decompressed = 1u << 24;
}
#endif
