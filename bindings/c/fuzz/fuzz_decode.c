/* fuzz_decode.c - libFuzzer target over the whole decode path: ssk_open_memory, then every
 * frame through ssk_decode_frames, the bone matrices of the last frame, random access back to
 * frame 0, and every particle group's info and frames (last frame first, then the first).
 *
 * Each input is decoded twice: as it is, and (when that fails with CHECKSUM) from a copy whose
 * chunk CRCs the harness has recomputed, so that mutations reach the payload parsers instead of
 * stopping at the CRC check. The copy is malloc'ed at its exact size, so ASan sees any read past
 * the end. Limits are lowered (vertices, frames, decompressed size) so that a small input cannot
 * ask for minutes of legitimate work; the code paths are the same as with the hard limits.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#include "stretchskin.h"
#include "../tests/fuzz_limits.h"

static int decode(const uint8_t *data, size_t size) {
    ssk_limits lim;
    ssk_fuzz_limits(&lim);
    ssk_archive *a;
    int rc = ssk_open_memory(data, size, &lim, &a);
    if (rc != SSK_OK) return rc;
    uint32_t n = ssk_vertex_count(a), nf = ssk_frame_count(a), b = ssk_bone_count(a);
    float *out = (float *)malloc((size_t)n * 3 * sizeof(float));
    float *mat = (float *)malloc((size_t)b * 12 * sizeof(float));
    for (uint32_t f = 0; f < nf && rc == 0; f++) rc = ssk_decode_frames(a, f, 1, out);
    if (rc == 0) rc = ssk_bone_matrices(a, nf - 1, mat);
    if (rc == 0) rc = ssk_decode_frames(a, 0, 1, out);
    for (uint32_t g = 1; rc == 0 && g < ssk_group_count(a); g++) {
        ssk_group info;
        rc = ssk_group_info(a, g, &info);
        float *pos = rc ? NULL : (float *)malloc((size_t)info.count * 3 * sizeof(float));
        if (pos) rc = ssk_decode_group_frames(a, g, nf - 1, 1, pos);
        for (uint32_t f = 0; pos && rc == 0 && f < nf; f++) rc = ssk_decode_group_frames(a, g, f, 1, pos);
        free(pos);
    }
    (void)ssk_archive_error_message(a);
    free(out);
    free(mat);
    ssk_close(a);
    return rc;
}

static void fix_crcs(uint8_t *p, size_t size) {
    size_t at = 12;
    while (size >= at && size - at >= 12) {
        uint32_t len = (uint32_t)p[at + 4] | ((uint32_t)p[at + 5] << 8) | ((uint32_t)p[at + 6] << 16) |
                       ((uint32_t)p[at + 7] << 24);
        if (len > size - at - 12) return;
        uLong crc = crc32(crc32(0L, Z_NULL, 0), p + at, 4);
        crc = crc32(crc, p + at + 8, len);
        uint8_t *c = p + at + 8 + len;
        c[0] = (uint8_t)crc;
        c[1] = (uint8_t)(crc >> 8);
        c[2] = (uint8_t)(crc >> 16);
        c[3] = (uint8_t)(crc >> 24);
        at += 12 + (size_t)len;
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (decode(data, size) != SSK_ERR_CHECKSUM) return 0;
    uint8_t *copy = (uint8_t *)malloc(size);
    memcpy(copy, data, size);
    fix_crcs(copy, size);
    decode(copy, size);
    free(copy);
    return 0;
}
