/* stream.c - STRM and FBLK chunks: stream parameters, block index, quantized values
 * (spec sections 8 and 9). A block of a file with a residual layer is loaded with its RBLK
 * (residual.c), so a block is either entirely valid or reported.
 *
 * Takes the CRC-checked STRM payload and F from META; gives the steps and the block index.
 * For a block: reads its FBLK payload, checks its CRC before using any byte of it, checks the
 * header against the index, decompresses the planes (exact size) and runs the predictor
 * (predictor.h) over the whole block once to enforce the bounds on q. Frames are then produced
 * by a cursor that replays the predictor (advance), so no array sized B x Block_Frames x 9 is
 * ever allocated.
 */
#include "internal.h"
#include "predictor.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---- STRM (section 8) ------------------------------------------------------------------ */

/* Offset in the payload of field `at` of index entry b. */
static int64_t entry_at(uint32_t b, uint32_t at) { return (int64_t)SSK_STRM_ENTRY_AT((int64_t)b) + at; }

/* The fixed fields: counts, Scale_Mode, Reserved and the three steps. */
static int strm_fields(ssk_archive *a, const uint8_t *p, size_t n, int64_t off) {
    if (n < SSK_STRM_HEAD)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "STRM: expected at least %u bytes, found %zu", SSK_STRM_HEAD, n);
    uint32_t fcount = ssk__u32(p), bcount = ssk__u32(p + SSK_STRM_BLOCK_COUNT_AT);
    uint32_t mode = p[SSK_STRM_SCALE_MODE_AT];
    const uint8_t *reserved = p + SSK_STRM_RESERVED_AT;
    double rstep = ssk__f64(p + SSK_STRM_ROTATION_STEP_AT), tstep = ssk__f64(p + SSK_STRM_TRANSLATION_STEP_AT),
           sstep = ssk__f64(p + SSK_STRM_SCALE_STEP_AT);
    if (fcount != a->f)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "STRM: Frame_Count %u differs from META frame_count %u", fcount,
                         a->f);
    if (bcount < 1 || bcount > fcount)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_STRM_BLOCK_COUNT_AT, "STRM: Block_Count must be 1..%u, found %u",
                         fcount, bcount);
    /* "The payload length MUST be exactly 36 + 16 Block_Count" */
    if ((uint64_t)n != SSK_STRM_ENTRY_AT((uint64_t)bcount))
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "STRM: expected %llu bytes for %u blocks, found %zu",
                         (unsigned long long)SSK_STRM_ENTRY_AT((uint64_t)bcount), bcount, n);
    if (mode >= SSK_SCALE_MODE_COUNT)
        return ssk__fail(a, SSK_ERR_RESERVED, off + SSK_STRM_SCALE_MODE_AT, "STRM: Scale_Mode %u is not assigned",
                         mode);
    if (reserved[0] || reserved[1] || reserved[2])
        return ssk__fail(a, SSK_ERR_RESERVED, off + SSK_STRM_RESERVED_AT,
                         "STRM: Reserved bytes must be 0, found %02x%02x%02x", reserved[0], reserved[1], reserved[2]);
    if (!(isfinite(rstep) && rstep > 0))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_STRM_ROTATION_STEP_AT,
                         "STRM: Rotation_Step must be finite and > 0, found %g", rstep);
    if (!(isfinite(tstep) && tstep > 0))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_STRM_TRANSLATION_STEP_AT,
                         "STRM: Translation_Step must be finite and > 0, found %g", tstep);
    if (mode == SSK_SCALE_AXIS && !(isfinite(sstep) && sstep > 0))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_STRM_SCALE_STEP_AT,
                         "STRM: Scale_Step must be finite and > 0 with Scale_Mode %u, found %g", SSK_SCALE_AXIS, sstep);
    if (mode == SSK_SCALE_NONE && sstep != 0)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_STRM_SCALE_STEP_AT,
                         "STRM: Scale_Step must be 0 with Scale_Mode %u, found %g", SSK_SCALE_NONE, sstep);
    a->block_count = bcount;
    a->scale_mode = (int)mode;
    a->rstep = rstep;
    a->tstep = tstep;
    a->sstep = sstep;
    return SSK_OK;
}

/* The block index: entries read, then checked (tiling, limits, offsets). */
static int strm_index(ssk_archive *a, const uint8_t *p, int64_t off) {
    const uint32_t bcount = a->block_count, fcount = a->f;
    /* bcount entries are present in the payload: the allocations are bounded by its length */
    a->block_offset = (uint64_t *)malloc((size_t)bcount * sizeof(uint64_t));
    a->first_frame = (uint32_t *)malloc((size_t)bcount * sizeof(uint32_t));
    a->block_frames = (uint32_t *)malloc((size_t)bcount * sizeof(uint32_t));
    if (!a->block_offset || !a->first_frame || !a->block_frames)
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "STRM: cannot allocate the block index");
    for (uint32_t b = 0; b < bcount; b++) {
        const uint8_t *e = p + entry_at(b, 0);
        a->block_offset[b] = ssk__u64(e);
        a->first_frame[b] = ssk__u32(e + SSK_STRM_FIRST_FRAME_AT);
        a->block_frames[b] = ssk__u32(e + SSK_STRM_BLOCK_FRAMES_AT);
    }
    for (uint32_t b = 0; b < bcount; b++)
        if (a->block_offset[b] >= (1ull << 62))      /* so that offset arithmetic cannot overflow */
            return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_STRM_HEAD, "STRM: a Block_Offset is beyond any file");
    /* "Block_Frames: frames in block b, 1 <= Block_Frames <= 65536" */
    for (uint32_t b = 0; b < bcount; b++)
        if (a->block_frames[b] < 1 || a->block_frames[b] > SSK_HARD_BLOCK_FRAMES)
            return ssk__fail(a, SSK_ERR_CORRUPT, off + entry_at(b, SSK_STRM_BLOCK_FRAMES_AT),
                             "STRM: block %u has %u frames, expected 1..%u", b, a->block_frames[b],
                             SSK_HARD_BLOCK_FRAMES);
    for (uint32_t b = 0; b < bcount; b++)
        if (a->block_frames[b] > a->limits.max_block_frames)
            return ssk__fail(a, SSK_ERR_LIMIT, off + entry_at(b, SSK_STRM_BLOCK_FRAMES_AT),
                             "STRM: block %u has %u frames, the limit is %u", b, a->block_frames[b],
                             a->limits.max_block_frames);
    /* "First_Frame of block 0 is 0; First_Frame of block b+1 is First_Frame + Block_Frames of
     * block b; the last block ends at F" */
    uint64_t expect = 0;
    for (uint32_t b = 0; b < bcount; b++) {
        if (a->first_frame[b] != expect)
            return ssk__fail(a, SSK_ERR_CORRUPT, off + entry_at(b, SSK_STRM_FIRST_FRAME_AT),
                             "STRM: blocks must tile frames 0..%u in order; block %u starts at %u", fcount - 1, b,
                             a->first_frame[b]);
        expect += a->block_frames[b];
    }
    if (expect != fcount)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + entry_at(bcount - 1, SSK_STRM_FIRST_FRAME_AT),
                         "STRM: blocks must tile frames 0..%u in order; they end at %llu", fcount - 1,
                         (unsigned long long)expect);
    /* "Block_Offset values strictly increase" */
    for (uint32_t b = 1; b < bcount; b++)
        if (a->block_offset[b] <= a->block_offset[b - 1])
            return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_STRM_HEAD,
                             "STRM: Block_Offset values must strictly increase");
    return SSK_OK;
}

int ssk__parse_strm(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset) {
    int rc = strm_fields(a, p, n, (int64_t)offset);
    return rc ? rc : strm_index(a, p, (int64_t)offset);
}

/* ---- FBLK (section 9) ------------------------------------------------------------------ */

uint32_t ssk__block_of(const ssk_archive *a, uint32_t frame) {
    uint32_t lo = 0, hi = a->block_count;     /* first_frame[lo] <= frame < first_frame[hi] */
    while (hi - lo > 1) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (a->first_frame[mid] <= frame) lo = mid;
        else hi = mid;
    }
    return lo;
}

/* x of plane c, bone j, frame f (in the cached block): "element j n + f" of the plane. */
static inline int64_t xval(const ssk_archive *a, int c, uint32_t j, uint32_t f) {
    int w = a->width[c];
    if (!w) return 0;
    return ssk__unzigzag(ssk__plane_value(a->bdata + a->plane_off[c] + ((uint64_t)j * a->bn + f) * (uint64_t)w,
                                          (unsigned)w));
}

static unsigned plane_count(const ssk_archive *a) {
    return a->scale_mode == SSK_SCALE_AXIS ? SSK_PLANES_SCALE : SSK_PLANES_NO_SCALE;
}

void ssk__advance(ssk_archive *a, uint32_t f) {
    const unsigned planes = plane_count(a);
    const uint32_t b = a->b;
    if (a->cursor < 0 || (int64_t)f < a->cursor) {
        a->cursor = -1;
    }
    while (a->cursor < (int64_t)f) {
        uint32_t g = (uint32_t)(a->cursor + 1);
        for (unsigned c = 0; c < planes; c++)
            for (uint32_t j = 0; j < b; j++) {
                size_t i = (size_t)c * b + j;
                int64_t q = ssk__predict((unsigned)a->predictor, g, xval(a, (int)c, j, g), a->q[i], a->q1[i]);
                a->q2[i] = a->q1[i];
                a->q1[i] = a->q[i];
                a->q[i] = q;
            }
        a->cursor = g;
    }
}

/* The block header (First_Frame, Block_Frames, Predictor, Plane_Count, Width) against the
 * index and the stream; sets a->width, a->plane_off and *total, the bytes Data decompresses to. */
static int block_header(ssk_archive *a, uint32_t block, const uint8_t *p, size_t n, int64_t off, uint64_t *total) {
    const uint32_t first = a->first_frame[block], nf = a->block_frames[block];
    if (n < SSK_FBLK_HEAD)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "FBLK: expected at least %u bytes, found %zu", SSK_FBLK_HEAD, n);
    uint32_t bfirst = ssk__u32(p), bn = ssk__u32(p + SSK_FBLK_BLOCK_FRAMES_AT);
    uint32_t predictor = p[SSK_FBLK_PREDICTOR_AT], planes = p[SSK_FBLK_PLANE_COUNT_AT];
    const uint32_t want_planes = plane_count(a);
    if (bfirst != first || bn != nf)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "FBLK: block %u declares frames %u+%u, the index says %u+%u", block,
                         bfirst, bn, first, nf);
    /* "Predictor | 0, 1 or 2; other values RESERVED" */
    if (predictor >= SSK_PREDICTOR_COUNT)
        return ssk__fail(a, SSK_ERR_RESERVED, off + SSK_FBLK_PREDICTOR_AT,
                         "FBLK: Predictor %u is not assigned (block %u)",
                         predictor, block);
    /* "Plane_Count | C: MUST be 6 when Scale_Mode is 0, 9 when it is 1" */
    if (planes != want_planes)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_FBLK_PLANE_COUNT_AT, "FBLK: Plane_Count must be %u, found %u",
                         want_planes, planes);
    if (n < SSK_FBLK_WIDTH_AT + planes)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_FBLK_WIDTH_AT, "FBLK: payload ends inside the Width table");
    uint64_t per_plane = (uint64_t)a->b * nf, sum = 0;
    for (uint32_t i = 0; i < planes; i++) {
        uint8_t w = p[SSK_FBLK_WIDTH_AT + i];
        if (!ssk__valid_width(w))
            return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_FBLK_WIDTH_AT + i,
                             "FBLK: plane %u has Width %u, expected 0, 1, 2 or 4", i, w);
        a->width[i] = w;
        a->plane_off[i] = sum;
        sum += w * per_plane;           /* <= 9 * 4 * 4096 * 65536: no overflow */
    }
    a->predictor = (int)predictor;
    *total = sum;
    return SSK_OK;
}

/* One pass of the predictor over the cached block, before any of its values is used:
 * "Every q MUST satisfy |q| <= 2^28, and every value of planes 6-8 MUST satisfy
 * |Scale_Step q| <= 64". With the bound checked at every step, 2 q[f-1] - q[f-2] + x stays
 * within 64 bits. */
static int block_values(ssk_archive *a, uint32_t block, int64_t off) {
    const uint32_t first = a->first_frame[block], nf = a->bn, planes = plane_count(a);
    for (uint32_t ci = 0; ci < planes; ci++) {
        if (!a->width[ci]) continue;
        const int scale = ci >= SSK_PLANE_SCALE;
        for (uint32_t j = 0; j < a->b; j++) {
            int64_t q1 = 0, q2 = 0;
            for (uint32_t f = 0; f < nf; f++) {
                int64_t q = ssk__predict((unsigned)a->predictor, f, xval(a, (int)ci, j, f), q1, q2);
                if (q > SSK_QMAX || q < -SSK_QMAX)
                    return ssk__fail(a, SSK_ERR_CORRUPT, off,
                                     "FBLK: plane %u value %lld exceeds 2^28 in magnitude (frame %u, bone %u)", ci,
                                     (long long)q, first + f, j);
                if (scale && !(fabs((double)q * a->sstep) <= SSK_MAX_LOG_SCALE))
                    return ssk__fail(a, SSK_ERR_CORRUPT, off,
                                     "FBLK: log-scale %g is beyond +-%g (plane %u, frame %u, bone %u)",
                                     (double)q * a->sstep, SSK_MAX_LOG_SCALE, ci, first + f, j);
                q2 = q1;
                q1 = q;
            }
        }
    }
    return SSK_OK;
}

int ssk__load_block(ssk_archive *a, uint32_t block) {
    if (a->cached == (int64_t)block) return SSK_OK;
    a->cached = -1;
    a->cursor = -1;
    a->motion_frame = -1;
    free(a->bdata);
    a->bdata = NULL;
    ssk__residual_drop(a);
    const ssk_chunk *c = &a->blocks[block];
    const int64_t off = (int64_t)c->offset + SSK_CHUNK_HEAD;
    const uint8_t *p;
    uint8_t *own;
    /* "MUST make [the CRC check] before it uses any byte of that payload" */
    int rc = ssk__chunk_payload(a, c, ssk__chunk_name(SSK_C_FBLK), &p, &own);
    if (rc) return rc;
    uint64_t total = 0;
    rc = block_header(a, block, p, c->length, off, &total);
    if (rc) {
        free(own);
        return rc;
    }
    const size_t data_at = SSK_FBLK_WIDTH_AT + plane_count(a);
    char where[32];
    snprintf(where, sizeof where, "FBLK %u", block);
    rc = ssk__zstd_exact(a, p + data_at, c->length - data_at, total, (uint64_t)off + data_at, where, &a->bdata);
    free(own);
    if (rc) return rc;
    /* With a residual layer, the bound on the block's bone matrices (section 10) over all its
     * frames, then its RBLK, which follows its FBLK in the file (section 15.2): the order of the
     * reference decoder, which checks the matrices of the frames it reconstructs before it parses
     * their RBLK (the spec orders neither). */
    a->bn = a->block_frames[block];
    if ((rc = block_values(a, block, off)) != 0 ||
        (a->has_residual && ((rc = ssk__block_motion(a, block)) != 0 || (rc = ssk__load_residual(a, block)) != 0))) {
        free(a->bdata);
        a->bdata = NULL;
        return rc;
    }
    a->cached = block;
    return SSK_OK;
}
