/* stream.c - STRM and FBLK chunks: stream parameters, block index, quantized values
 * (spec sections 8 and 9).
 *
 * Takes the CRC-checked STRM payload and F from META; gives the steps and the block index.
 * For a block: reads its FBLK payload, checks its CRC before using any byte of it, checks the
 * header against the index, decompresses the planes (exact size) and runs the predictor over
 * the whole block once to enforce |q| <= 2^28. Frames are then produced by a cursor that
 * replays the predictor (advance), so no array sized B x Block_Frames x 9 is ever allocated.
 */
#include "internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define STRM_HEAD 36u

int ssk__parse_strm(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset) {
    const int64_t off = (int64_t)offset;
    if (n < STRM_HEAD) return ssk__fail(a, SSK_ERR_CORRUPT, off, "STRM: expected at least 36 bytes, found %zu", n);
    uint32_t fcount = ssk__u32(p), bcount = ssk__u32(p + 4);
    uint32_t mode = p[8];
    double rstep = ssk__f64(p + 12), tstep = ssk__f64(p + 20), sstep = ssk__f64(p + 28);
    if (fcount != a->f)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "STRM: Frame_Count %u differs from META frame_count %u", fcount, a->f);
    if (bcount < 1 || bcount > fcount)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + 4, "STRM: Block_Count must be 1..%u, found %u", fcount, bcount);
    /* "The payload length MUST be exactly 36 + 16 Block_Count" */
    if ((uint64_t)n != STRM_HEAD + 16 * (uint64_t)bcount)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "STRM: expected %llu bytes for %u blocks, found %zu",
                         (unsigned long long)(STRM_HEAD + 16 * (uint64_t)bcount), bcount, n);
    if (mode > 1) return ssk__fail(a, SSK_ERR_RESERVED, off + 8, "STRM: Scale_Mode %u is not assigned", mode);
    if (p[9] || p[10] || p[11])
        return ssk__fail(a, SSK_ERR_RESERVED, off + 9, "STRM: Reserved bytes must be 0, found %02x%02x%02x", p[9],
                         p[10], p[11]);
    if (!(isfinite(rstep) && rstep > 0))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + 12, "STRM: Rotation_Step must be finite and > 0, found %g", rstep);
    if (!(isfinite(tstep) && tstep > 0))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + 20, "STRM: Translation_Step must be finite and > 0, found %g", tstep);
    if (mode == 1 && !(isfinite(sstep) && sstep > 0))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + 28,
                         "STRM: Scale_Step must be finite and > 0 with Scale_Mode 1, found %g", sstep);
    if (mode == 0 && sstep != 0)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + 28, "STRM: Scale_Step must be 0 with Scale_Mode 0, found %g", sstep);
    /* bcount entries are present in the payload: the allocations are bounded by its length */
    a->block_offset = (uint64_t *)malloc((size_t)bcount * sizeof(uint64_t));
    a->first_frame = (uint32_t *)malloc((size_t)bcount * sizeof(uint32_t));
    a->block_frames = (uint32_t *)malloc((size_t)bcount * sizeof(uint32_t));
    if (!a->block_offset || !a->first_frame || !a->block_frames)
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "STRM: cannot allocate the block index");
    for (uint32_t b = 0; b < bcount; b++) {
        const uint8_t *e = p + STRM_HEAD + 16 * (size_t)b;
        a->block_offset[b] = ssk__u64(e);
        a->first_frame[b] = ssk__u32(e + 8);
        a->block_frames[b] = ssk__u32(e + 12);
    }
    for (uint32_t b = 0; b < bcount; b++)
        if (a->block_offset[b] >= (1ull << 62))
            return ssk__fail(a, SSK_ERR_CORRUPT, off + STRM_HEAD, "STRM: a Block_Offset is beyond any file");
    /* "Block_Frames: frames in block b, 1 <= Block_Frames <= 65536" */
    for (uint32_t b = 0; b < bcount; b++)
        if (a->block_frames[b] < 1 || a->block_frames[b] > SSK_HARD_BLOCK_FRAMES)
            return ssk__fail(a, SSK_ERR_CORRUPT, off + STRM_HEAD + 16 * (int64_t)b + 12,
                             "STRM: block %u has %u frames, expected 1..65536", b, a->block_frames[b]);
    for (uint32_t b = 0; b < bcount; b++)
        if (a->block_frames[b] > a->limits.max_block_frames)
            return ssk__fail(a, SSK_ERR_LIMIT, off + STRM_HEAD + 16 * (int64_t)b + 12,
                             "STRM: block %u has %u frames, the limit is %u", b, a->block_frames[b],
                             a->limits.max_block_frames);
    /* "First_Frame of block 0 is 0; First_Frame of block b+1 is First_Frame + Block_Frames of
     * block b; the last block ends at F" */
    uint64_t expect = 0;
    for (uint32_t b = 0; b < bcount; b++) {
        if (a->first_frame[b] != expect)
            return ssk__fail(a, SSK_ERR_CORRUPT, off + STRM_HEAD + 16 * (int64_t)b + 8,
                             "STRM: blocks must tile frames 0..%u in order; block %u starts at %u", fcount - 1, b,
                             a->first_frame[b]);
        expect += a->block_frames[b];
    }
    if (expect != fcount)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + STRM_HEAD + 16 * (int64_t)(bcount - 1) + 8,
                         "STRM: blocks must tile frames 0..%u in order; they end at %llu", fcount - 1,
                         (unsigned long long)expect);
    /* "Block_Offset values strictly increase" */
    for (uint32_t b = 1; b < bcount; b++)
        if (a->block_offset[b] <= a->block_offset[b - 1])
            return ssk__fail(a, SSK_ERR_CORRUPT, off + STRM_HEAD, "STRM: Block_Offset values must strictly increase");
    a->block_count = bcount;
    a->scale_mode = (int)mode;
    a->rstep = rstep;
    a->tstep = tstep;
    a->sstep = sstep;
    return SSK_OK;
}

uint32_t ssk__block_of(const ssk_archive *a, uint32_t frame) {
    uint32_t lo = 0, hi = a->block_count;     /* first_frame[lo] <= frame < first_frame[hi] */
    while (hi - lo > 1) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (a->first_frame[mid] <= frame) lo = mid;
        else hi = mid;
    }
    return lo;
}

static inline int64_t unzigzag(uint32_t u) { return (int64_t)(u >> 1) ^ -(int64_t)(u & 1); }

static inline uint32_t value(const uint8_t *p, int w) {
    switch (w) {
    case 1: return p[0];
    case 2: return ssk__u16(p);
    case 4: return ssk__u32(p);
    default: return 0;
    }
}

/* q of frame f (in block) from q[f-1], q[f-2], for plane c and bone j. */
static inline int64_t predict(int predictor, uint32_t f, int64_t x, int64_t q1, int64_t q2) {
    if (predictor == 0 || f == 0) return x;
    if (predictor == 1 || f == 1) return q1 + x;
    return 2 * q1 - q2 + x;
}

static inline int64_t xval(const ssk_archive *a, int c, uint32_t j, uint32_t f) {
    int w = a->width[c];
    if (!w) return 0;
    return unzigzag(value(a->bdata + a->plane_off[c] + ((uint64_t)j * a->bn + f) * (uint64_t)w, w));
}

void ssk__advance(ssk_archive *a, uint32_t f) {
    const int planes = a->scale_mode ? 9 : 6;
    const uint32_t b = a->b;
    if (a->cursor < 0 || (int64_t)f < a->cursor) {
        a->cursor = -1;
    }
    while (a->cursor < (int64_t)f) {
        uint32_t g = (uint32_t)(a->cursor + 1);
        for (int c = 0; c < planes; c++)
            for (uint32_t j = 0; j < b; j++) {
                size_t i = (size_t)c * b + j;
                int64_t q = predict(a->predictor, g, xval(a, c, j, g), a->q[i], a->q1[i]);
                a->q2[i] = a->q1[i];
                a->q1[i] = a->q[i];
                a->q[i] = q;
            }
        a->cursor = g;
    }
}

int ssk__load_block(ssk_archive *a, uint32_t block) {
    if (a->cached == (int64_t)block) return SSK_OK;
    a->cached = -1;
    a->cursor = -1;
    a->motion_frame = -1;
    free(a->bdata);
    a->bdata = NULL;
    const ssk_chunk *c = &a->blocks[block];
    const int64_t off = (int64_t)c->offset + SSK_CHUNK_HEAD;
    const uint32_t first = a->first_frame[block], nf = a->block_frames[block];
    const uint8_t *p;
    uint8_t *own;
    /* "MUST make [the CRC check] before it uses any byte of that payload" */
    int rc = ssk__chunk_payload(a, c, "FBLK", &p, &own);
    if (rc) return rc;
    size_t n = c->length;
    if (n < 10) {
        free(own);
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "FBLK: expected at least 10 bytes, found %zu", n);
    }
    uint32_t bfirst = ssk__u32(p), bn = ssk__u32(p + 4);
    uint32_t predictor = p[8], planes = p[9];
    const uint32_t want_planes = a->scale_mode ? 9 : 6;
    if (bfirst != first || bn != nf) {
        free(own);
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "FBLK: block %u declares frames %u+%u, the index says %u+%u", block,
                         bfirst, bn, first, nf);
    }
    if (predictor > 2) {
        free(own);
        return ssk__fail(a, SSK_ERR_RESERVED, off + 8, "FBLK: Predictor %u is not assigned (block %u)", predictor, block);
    }
    if (planes != want_planes) {
        free(own);
        return ssk__fail(a, SSK_ERR_CORRUPT, off + 9, "FBLK: Plane_Count must be %u, found %u", want_planes, planes);
    }
    if (n < 10 + planes) {
        free(own);
        return ssk__fail(a, SSK_ERR_CORRUPT, off + 10, "FBLK: payload ends inside the Width table");
    }
    uint64_t per_plane = (uint64_t)a->b * nf, total = 0;
    for (uint32_t i = 0; i < planes; i++) {
        uint8_t w = p[10 + i];
        if (w != 0 && w != 1 && w != 2 && w != 4) {
            free(own);
            return ssk__fail(a, SSK_ERR_CORRUPT, off + 10 + i, "FBLK: plane %u has Width %u, expected 0, 1, 2 or 4", i, w);
        }
        a->width[i] = w;
        a->plane_off[i] = total;
        total += w * per_plane;           /* <= 9 * 4 * 4096 * 65536: no overflow */
    }
    uint8_t *data;
    char where[32];
    snprintf(where, sizeof where, "FBLK %u", block);
    rc = ssk__zstd_exact(a, p + 10 + planes, n - 10 - planes, total, (uint64_t)off + 10 + planes, where, &data);
    free(own);
    if (rc) return rc;
    a->bdata = data;
    a->bn = nf;
    a->predictor = (int)predictor;
    /* "Every q MUST satisfy |q| <= 2^28": one pass over the block before any value is used.
     * With the bound checked at every step, 2 q[f-1] - q[f-2] + x stays within 64 bits. */
    for (uint32_t ci = 0; ci < planes; ci++) {
        if (!a->width[ci]) continue;
        for (uint32_t j = 0; j < a->b; j++) {
            int64_t q1 = 0, q2 = 0;
            for (uint32_t f = 0; f < nf; f++) {
                int64_t q = predict(a->predictor, f, xval(a, (int)ci, j, f), q1, q2);
                if (q > SSK_QMAX || q < -SSK_QMAX) {
                    free(a->bdata);
                    a->bdata = NULL;
                    return ssk__fail(a, SSK_ERR_CORRUPT, off,
                                     "FBLK: plane %u value %lld exceeds 2^28 in magnitude (frame %u, bone %u)", ci,
                                     (long long)q, first + f, j);
                }
                q2 = q1;
                q1 = q;
            }
        }
    }
    /* "every value of planes 6-8 MUST satisfy |Scale_Step q| <= 64" */
    for (uint32_t ci = 6; ci < planes; ci++) {
        if (!a->width[ci]) continue;
        for (uint32_t j = 0; j < a->b; j++) {
            int64_t q1 = 0, q2 = 0;
            for (uint32_t f = 0; f < nf; f++) {
                int64_t q = predict(a->predictor, f, xval(a, (int)ci, j, f), q1, q2);
                if (!(fabs((double)q * a->sstep) <= 64.0)) {
                    free(a->bdata);
                    a->bdata = NULL;
                    return ssk__fail(a, SSK_ERR_CORRUPT, off,
                                     "FBLK: log-scale %g is beyond +-64 (plane %u, frame %u, bone %u)",
                                     (double)q * a->sstep, ci, first + f, j);
                }
                q2 = q1;
                q1 = q;
            }
        }
    }
    a->cached = block;
    return SSK_OK;
}
