/* f32le.h - writing float32 values as little-endian bytes, for the command-line tools. */
#ifndef SSK_TOOLS_F32LE_H
#define SSK_TOOLS_F32LE_H
#include <stdint.h>
#include <stdio.h>

/* Writes v[0..count) to out as little-endian float32, byte-swapping v in place on a big-endian
 * host. Returns 1 when every value was written. */
static inline int ssk_write_f32le(FILE *out, float *v, size_t count) {
    const uint16_t one = 1;
    if (*(const uint8_t *)&one != 1) {
        uint8_t *b = (uint8_t *)v;
        for (size_t i = 0; i < count; i++) {
            uint8_t t0 = b[4 * i], t1 = b[4 * i + 1];
            b[4 * i] = b[4 * i + 3];
            b[4 * i + 1] = b[4 * i + 2];
            b[4 * i + 2] = t1;
            b[4 * i + 3] = t0;
        }
    }
    return fwrite(v, sizeof(float), count, out) == count;
}
#endif
