/* stream.c - STRM and FBLK chunks: stream parameters, block index, quantized values
 * (spec sections 8 and 9). A block of a file with a residual layer is loaded with its RBLK
 * (residual.c), so a block is either entirely valid or reported; a particle group's PBLK of the
 * block is loaded with it when the group is asked for (groups.c).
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

static unsigned plane_count(const ssk_archive *a) {
    return a->scale_mode == SSK_SCALE_AXIS ? SSK_PLANES_SCALE : SSK_PLANES_NO_SCALE;
}

/* x of plane c, bone j, frame f (in the cached block): "element j n + f" of the plane. */
static inline int64_t xval(const ssk_archive *a, int c, uint32_t j, uint32_t f) {
    int w = a->width[c];
    if (!w) return 0;
    return ssk__unzigzag(ssk__plane_value(a->bdata + a->plane_off[c] + ((uint64_t)j * a->bn + f) * (uint64_t)w,
                                          (unsigned)w));
}

void ssk__advance(ssk_archive *a, uint32_t f) {
    const unsigned planes = plane_count(a);
    const uint32_t b = a->b;
    if (a->streamed) {              /* the window holds f (ssk__load_block) */
        const int32_t *k = a->keep + (size_t)(f - a->win_first) * planes * b;
        for (size_t i = 0; i < (size_t)planes * b; i++) a->q[i] = k[i];
        return;
    }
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

/* Where the x of one plane and bone come from: the decompressed block, or its zstd frame read
 * in order (planes in order, bones in order, frames fastest: the order of Data). */
typedef struct fblk_rows {
    ssk_zstream *z;                    /* NULL: a->bdata */
    uint8_t *bytes;                    /* stream: [4 n] */
} fblk_rows;

/* x[0..n) of plane c (width > 0), bone j, for j = 0.. in order and c in order. */
static int fblk_row(ssk_archive *a, fblk_rows *rows, unsigned c, uint32_t j, int64_t *x) {
    const uint32_t nf = a->bn;
    const unsigned w = a->width[c];
    if (!rows->z) {
        for (uint32_t f = 0; f < nf; f++) x[f] = xval(a, (int)c, j, f);
        return SSK_OK;
    }
    int rc = ssk__zstream_read(rows->z, rows->bytes, (size_t)w * nf);
    if (rc) return rc;
    for (uint32_t f = 0; f < nf; f++) x[f] = ssk__unzigzag(ssk__plane_value(rows->bytes + (size_t)f * w, w));
    return SSK_OK;
}

/* One pass of the predictor over the block, before any of its values is used:
 * "Every q MUST satisfy |q| <= 2^28, and every value of planes 6-8 MUST satisfy
 * |Scale_Step q| <= 64". With the bound checked at every step, 2 q[f-1] - q[f-2] + x stays
 * within 64 bits. The q of the window's frames go to a->keep (a streamed block). x is scratch
 * for n values. */
static int block_values(ssk_archive *a, uint32_t block, int64_t off, fblk_rows *rows, int64_t *x) {
    const uint32_t first = a->first_frame[block], nf = a->bn, planes = plane_count(a), nb = a->b;
    for (uint32_t ci = 0; ci < planes; ci++) {
        if (!a->width[ci]) continue;
        const int scale = ci >= SSK_PLANE_SCALE;
        for (uint32_t j = 0; j < nb; j++) {
            int rc = fblk_row(a, rows, ci, j, x);
            if (rc) return rc;
            int64_t q1 = 0, q2 = 0;
            for (uint32_t f = 0; f < nf; f++) {
                int64_t q = ssk__predict((unsigned)a->predictor, f, x[f], q1, q2);
                if (q > SSK_QMAX || q < -SSK_QMAX)
                    return ssk__fail(a, SSK_ERR_CORRUPT, off,
                                     "FBLK: plane %u value %lld exceeds 2^28 in magnitude (frame %u, bone %u)", ci,
                                     (long long)q, first + f, j);
                if (scale && !(fabs((double)q * a->sstep) <= SSK_MAX_LOG_SCALE))
                    return ssk__fail(a, SSK_ERR_CORRUPT, off,
                                     "FBLK: log-scale %g is beyond +-%g (plane %u, frame %u, bone %u)",
                                     (double)q * a->sstep, SSK_MAX_LOG_SCALE, ci, first + f, j);
                if (f - a->win_first < a->win_count)
                    a->keep[((size_t)(f - a->win_first) * planes + ci) * nb + j] = (int32_t)q;   /* |q| <= 2^28 */
                q2 = q1;
                q1 = q;
            }
        }
    }
    return SSK_OK;
}

/* One pass over the zstd frame of a streamed block (Data at file offset `at`, `size` bytes),
 * keeping the q of frames from..: every value checked, as for a whole block. */
static int stream_pass(ssk_archive *a, uint32_t block, int64_t off, uint64_t at, uint64_t size, int64_t from) {
    const size_t per_frame = (size_t)plane_count(a) * a->b * sizeof(int32_t);
    free(a->keep);
    a->win_first = from < 0 ? 0 : (uint32_t)from;
    a->win_count = ssk__window(from, a->bn, per_frame);
    a->keep = (int32_t *)calloc(a->win_count ? (size_t)a->win_count * per_frame : 1, 1);
    uint8_t *bytes = (uint8_t *)malloc((size_t)SSK_MAX_WIDTH * a->bn);
    int64_t *x = (int64_t *)malloc((size_t)a->bn * sizeof *x);
    char where[32];
    snprintf(where, sizeof where, "FBLK %u", block);
    ssk_zstream z;
    int rc = !a->keep || !bytes || !x ? ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the scratch of %s", where)
                                      : ssk__zstream_open(a, &z, at, size, where);
    if (!rc) {
        fblk_rows rows = {&z, bytes};
        rc = block_values(a, block, off, &rows, x);
        if (!rc) rc = ssk__zstream_finish(&z);
        ssk__zstream_close(&z);
    }
    free(bytes);
    free(x);
    return rc;
}

/* Forgets the cached block. */
static void drop_block(ssk_archive *a) {
    a->cached = -1;
    a->cursor = -1;
    a->motion_frame = -1;
    a->streamed = 0;
    a->win_count = 0;
    free(a->bdata);
    a->bdata = NULL;
    free(a->keep);
    a->keep = NULL;
    ssk__residual_drop(a->res);
    ssk__groups_drop(a);
}

/* Reads, checks and decodes the FBLK of `block`: whole, or, above SSK_STREAM_THRESHOLD, one
 * stream pass keeping the window from frame `frame`. */
static int load_fblk(ssk_archive *a, uint32_t block, int64_t frame) {
    const ssk_chunk *c = &a->blocks[block];
    const int64_t off = (int64_t)c->offset + SSK_CHUNK_HEAD;
    const uint8_t *p;
    uint8_t *own = NULL;
    /* "MUST make [the CRC check] before it uses any byte of that payload": a payload that would
     * be streamed is CRC-checked in slices, then its header read */
    const int big = c->length > SSK_STREAM_THRESHOLD;
    int rc = big ? ssk__chunk_crc(a, c, ssk__chunk_name(SSK_C_FBLK))
                 : ssk__chunk_payload(a, c, ssk__chunk_name(SSK_C_FBLK), &p, &own);
    if (!rc && big) rc = ssk__read(a, (uint64_t)off, SSK_FBLK_WIDTH_AT + SSK_MAX_PLANES, &p, &own);
    uint64_t total = 0;
    if (!rc) rc = block_header(a, block, p, c->length, off, &total);
    a->bn = a->block_frames[block];
    const size_t data_at = SSK_FBLK_WIDTH_AT + plane_count(a);
    char where[32];
    snprintf(where, sizeof where, "FBLK %u", block);
    if (!rc && !big && total <= SSK_STREAM_THRESHOLD) {
        rc = ssk__zstd_exact(a, p + data_at, c->length - data_at, total, (uint64_t)off + data_at, where, &a->bdata);
        free(own);
        int64_t *x = rc ? NULL : (int64_t *)malloc((size_t)a->bn * sizeof *x);
        if (!rc && !x) rc = ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the scratch of %s", where);
        fblk_rows rows = {NULL, NULL};
        if (!rc) rc = block_values(a, block, off, &rows, x);
        free(x);
        return rc;
    }
    free(own);
    if (rc) return rc;
    a->streamed = 1;
    rc = ssk__zstd_check(a, (uint64_t)off + data_at, c->length - data_at, total, where);
    return rc ? rc : stream_pass(a, block, off, (uint64_t)off + data_at, c->length - data_at, frame);
}

int ssk__load_block(ssk_archive *a, uint32_t block, int64_t frame) {
    int rc = SSK_OK;
    if (a->cached == (int64_t)block) {
        if (frame < 0) return SSK_OK;
        /* a streamed FBLK or RBLK whose window does not hold the frame: another pass */
        if (a->streamed && (uint64_t)frame - a->win_first >= a->win_count) {
            const ssk_chunk *c = &a->blocks[block];
            const uint64_t data_at = c->offset + SSK_CHUNK_HEAD + SSK_FBLK_WIDTH_AT + plane_count(a);
            rc = ssk__chunk_crc(a, c, ssk__chunk_name(SSK_C_FBLK));
            if (!rc) rc = stream_pass(a, block, (int64_t)(c->offset + SSK_CHUNK_HEAD), data_at,
                                      c->offset + SSK_CHUNK_HEAD + c->length - data_at, frame);
        }
        if (!rc && a->has_residual) rc = ssk__load_residual(a, a->res, &a->rblocks[block], -1, block, frame);
        if (rc) drop_block(a);
        return rc;
    }
    drop_block(a);
    /* With a residual layer and a whole FBLK, the bound on the block's bone matrices (section
     * 10) over all its frames, then its RBLK, which follows its FBLK in the file (section 15.2):
     * the order of the reference decoder, which checks the matrices of the frames it
     * reconstructs before it parses their RBLK (the spec orders neither). A streamed FBLK
     * holds the motion of its window only: its matrices are checked as its frames are made.
     * A group's PBLK is loaded when a frame of that group is asked for (groups.c). */
    if ((rc = load_fblk(a, block, frame)) != 0 ||
        (a->has_residual && ((!a->streamed && (rc = ssk__block_motion(a, block)) != 0) ||
                             (rc = ssk__load_residual(a, a->res, &a->rblocks[block], -1, block, frame)) != 0))) {
        drop_block(a);
        return rc;
    }
    a->cached = block;
    return SSK_OK;
}
