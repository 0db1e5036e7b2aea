/* residual.c - RSDL and RBLK chunks: the residual layer (spec section 15; version 1.1), and the
 * RBLK payloads that particle groups hold (section 16): a PBLK's Residual and a PGRP's Positions.
 *
 * Takes the CRC-checked RSDL payload (Max_Error) and, per block, its RBLK payload; gives, for
 * each frame of the block, the integers q[c][e] of every vertex and the corrected positions
 * "P_c + Step q[c][e][f], computed in float64 from the prediction P of section 10 ... and
 * rounded to float32" (the float64 prediction is skinning.c's ssk__skin64). The same state,
 * made for G points in group order (sigma the identity) and the group's Max_Error, reads a
 * group's PBLK ("an RBLK payload (section 15.2) for the group's G points") and its Positions
 * (one frame, a prediction of 0).
 *
 * A plane is stored in one of two ways (Packing[c], version 1.4): byte planes, Width[c] of N n
 * bytes each (byte k of every value, in element order); or packed b-bit fields (b = 1, 2, 4),
 * ceil(b N n / 8) bytes, with an escape list of M[c] values (Escapes, at offset 24, Data then at
 * 36) as Width[c] byte planes of M[c] bytes: a field below cap = 2^b - 1 is the value, a field
 * equal to cap is cap plus the next value of the list. Data holds the planes' main parts (byte
 * planes, or fields) in plane order, then the packed planes' escape lists in plane order. With b
 * dividing 8 no field spans two bytes, so field k is read in place; its escape is found through
 * the count of escapes before it.
 *
 * Memory is bounded by the block and by N, never by N x Block_Frames: an RBLK is validated by
 * one pass over each of its decompressed planes (vertex-major, frame-fastest, as stored) that
 * keeps one running sum per frame of the block (and, for a packed plane, the count of escapes
 * seen, with each vertex's row's first escape index: N uint32), and its frames are then produced
 * by a cursor that holds q[f] and q[f-1] of every vertex (2 x 3 x N int32, since |q| <= 2^28, one
 * frame's y of one plane, N int64, and per packed plane and vertex the index of the escape that
 * the row's next escape field takes, N uint32) and replays the block from its first frame when a
 * caller goes back, as the FBLK cursor of stream.c does. A streamed RBLK (above
 * SSK_STREAM_THRESHOLD) is read by one decompressor per byte plane, or for a packed plane one for
 * its fields and one per byte plane of its escape list, each a sequential stream read in
 * lockstep with the rows of the pass.
 */
#include "internal.h"
#include "predictor.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

struct ssk_residual {
    uint32_t n;                         /* points: N, or a group's G */
    const uint32_t *sigma;              /* entry e belongs to point sigma[e]; NULL: to point e */
    double max_error;                   /* RSDL's, or the group's */
    char what[48];                      /* for messages: "RBLK of block 3", "PBLK of block 3 (group 1)" */
    int64_t cached;                     /* block whose RBLK is loaded, -1 for none */
    uint8_t *data;                      /* decompressed Data */
    uint64_t plane_off[SSK_RBLK_PLANES];   /* where each plane's main part starts in Data */
    uint64_t list_off[SSK_RBLK_PLANES];    /* where a packed plane's escape list starts */
    unsigned width[SSK_RBLK_PLANES];
    unsigned packing[SSK_RBLK_PLANES];  /* Packing: 0 byte planes, else bits per field */
    uint32_t escapes[SSK_RBLK_PLANES];  /* Escapes: M[c], 0 for byte planes */
    uint64_t fields_size[SSK_RBLK_PLANES];  /* a packed plane's field bytes, ceil(b N n / 8) */
    unsigned head;                      /* the bytes before Data: 24, or 36 with Escapes */
    double step;                        /* Step */
    unsigned predictor, spatial;
    uint32_t first, bn;                 /* First_Frame, Block_Frames */
    size_t plane_elements;              /* N n: the bytes of one byte plane */
    int64_t cursor;                     /* frame (in the block) that q holds, -1 for none */
    int32_t *q[SSK_RBLK_PLANES];        /* [N] per plane: q[c][e][cursor] */
    int32_t *q1[SSK_RBLK_PLANES];       /* [N] per plane: q[c][e][cursor - 1] */
    int64_t *y;                         /* [N] scratch: one frame's y of one plane */
    /* packed planes (a whole RBLK): allocated at the first, kept */
    uint32_t *esc_first[SSK_RBLK_PLANES];   /* [N] escapes of the plane before row e (the validation pass) */
    uint32_t *esc_at[SSK_RBLK_PLANES];      /* [N] the cursor: escapes before its element of row e */
    /* a streamed RBLK (above SSK_STREAM_THRESHOLD): no data; the q of frames
     * win_first..win_first+win_count-1 (in block) kept from the last pass */
    int streamed;
    uint32_t win_first, win_count;
    int32_t *keep;                      /* [win_count][3][N] */
};

/* ---- RSDL (section 15.1) ----------------------------------------------------------------- */

int ssk__parse_rsdl(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset) {
    const int64_t off = (int64_t)offset;
    /* "The payload length MUST be exactly 16 (CORRUPT)" */
    if (n != SSK_RSDL_SIZE)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "RSDL: expected %u bytes, found %zu", SSK_RSDL_SIZE, n);
    /* "Max_Error | the bound of section 11 in scene units, finite, > 0 and at most 2^48 (so that
     * decoded positions stay finite in float32)" */
    double max_error = ssk__f64(p + SSK_RSDL_MAX_ERROR_AT);
    if (!(isfinite(max_error) && max_error > 0 && max_error <= SSK_COORD_BOUND))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_RSDL_MAX_ERROR_AT,
                         "RSDL: Max_Error must be finite, > 0 and at most 2^48, found %g", max_error);
    /* "Reserved | MUST be 0 (RESERVED)" */
    for (unsigned i = 0; i < SSK_RSDL_RESERVED_SIZE; i++)
        if (p[SSK_RSDL_RESERVED_AT + i])
            return ssk__fail(a, SSK_ERR_RESERVED, off + SSK_RSDL_RESERVED_AT + i,
                             "RSDL: Reserved byte %u must be 0, found 0x%02x", i, p[SSK_RSDL_RESERVED_AT + i]);
    a->max_error = max_error;
    return SSK_OK;
}

void ssk__residual_free(struct ssk_residual *r) {
    if (!r) return;
    free(r->data);
    free(r->keep);
    for (unsigned c = 0; c < SSK_RBLK_PLANES; c++) {
        free(r->q[c]);
        free(r->q1[c]);
        free(r->esc_first[c]);
        free(r->esc_at[c]);
    }
    free(r->y);
    free(r);
}

/* The cursor's state, sized by the points (N confirmed by the bind pose, G by its Ids). */
struct ssk_residual *ssk__residual_new(ssk_archive *a, uint32_t n, const uint32_t *sigma, double max_error) {
    struct ssk_residual *r = (struct ssk_residual *)calloc(1, sizeof *r);
    const size_t nv = n ? n : 1;
    int ok = r != NULL;
    for (unsigned c = 0; ok && c < SSK_RBLK_PLANES; c++) {
        r->q[c] = (int32_t *)calloc(nv, sizeof(int32_t));
        r->q1[c] = (int32_t *)calloc(nv, sizeof(int32_t));
        ok = r->q[c] && r->q1[c];
    }
    if (ok) ok = (r->y = (int64_t *)malloc(nv * sizeof(int64_t))) != NULL;
    if (!ok) {
        ssk__residual_free(r);
        ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the residual state");
        return NULL;
    }
    r->n = n;
    r->sigma = sigma;
    r->max_error = max_error;
    r->cached = -1;
    r->cursor = -1;
    return r;
}

int ssk__residual_open(ssk_archive *a) {
    if (!(a->res = ssk__residual_new(a, a->n, a->sigma, a->max_error))) return SSK_ERR_NO_MEMORY;
    const size_t nv = a->n ? a->n : 1;
    a->pred64 = (double *)malloc(nv * 3 * sizeof(double));
    a->w64 = (double *)malloc(nv * a->k * sizeof(double));
    if (!a->pred64 || !a->w64)
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the prediction scratch");
    for (size_t i = 0; i < nv * a->k; i++) a->w64[i] = a->wq[i] / (double)a->wmax;   /* W_k / W_max */
    return SSK_OK;
}

void ssk__residual_drop(struct ssk_residual *r) {
    if (!r) return;
    free(r->data);
    r->data = NULL;
    free(r->keep);
    r->keep = NULL;
    r->streamed = 0;
    r->win_count = 0;
    r->cached = -1;
    r->cursor = -1;
}

/* ---- RBLK (section 15.2) ----------------------------------------------------------------- */

/* The header, in the order of the table, against the FBLK it follows (whose First_Frame and
 * Block_Frames, `first` and `nf`, equal the index's; a PGRP's Positions: 0 and 1) and r's Max_Error; sets r's fields and
 * *total, the bytes of Data. p holds the payload's first min(n, 36) bytes at least. */
static int rblk_header(ssk_archive *a, struct ssk_residual *r, const uint8_t *p, size_t n, int64_t off,
                       uint32_t first, uint32_t nf, uint64_t *total) {
    const char *what = r->what;
    if (n < SSK_RBLK_HEAD)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "%s: expected at least %u bytes of RBLK payload, found %zu", what,
                         SSK_RBLK_HEAD, n);
    /* "First_Frame | MUST equal that of the FBLK it follows"; "Block_Frames | n, MUST equal ..." */
    uint32_t rfirst = ssk__u32(p + SSK_RBLK_FIRST_FRAME_AT), rn = ssk__u32(p + SSK_RBLK_BLOCK_FRAMES_AT);
    if (rfirst != first)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_RBLK_FIRST_FRAME_AT, "%s: First_Frame is %u, expected %u", what,
                         rfirst, first);
    if (rn != nf)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_RBLK_BLOCK_FRAMES_AT, "%s: Block_Frames is %u, expected %u", what,
                         rn, nf);
    /* "Step | grid step in scene units: finite, > 0, and Step / 2 <= Max_Error" */
    double step = ssk__f64(p + SSK_RBLK_STEP_AT);
    if (!(isfinite(step) && step > 0 && step / 2 <= r->max_error))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_RBLK_STEP_AT,
                         "%s: Step must be finite, > 0 and at most 2 Max_Error = %.17g, found %.17g", what,
                         2 * r->max_error, step);
    /* "Predictor | 0, 1 or 2, along frames as in section 9; other values RESERVED" */
    unsigned predictor = p[SSK_RBLK_PREDICTOR_AT], spatial = p[SSK_RBLK_SPATIAL_AT];
    if (predictor >= SSK_PREDICTOR_COUNT)
        return ssk__fail(a, SSK_ERR_RESERVED, off + SSK_RBLK_PREDICTOR_AT, "%s: Predictor %u is not assigned", what,
                         predictor);
    /* "Spatial | 0 (none) or 1 (previous vertex in storage order); other values RESERVED" */
    if (spatial >= SSK_SPATIAL_COUNT)
        return ssk__fail(a, SSK_ERR_RESERVED, off + SSK_RBLK_SPATIAL_AT, "%s: Spatial %u is not assigned", what,
                         spatial);
    /* "Width | bytes per value of each coordinate plane: 0, 1, 2 or 4" */
    for (unsigned c = 0; c < SSK_RBLK_PLANES; c++) {
        unsigned w = p[SSK_RBLK_WIDTH_AT + c];
        if (!ssk__valid_width(w))
            return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_RBLK_WIDTH_AT + c,
                             "%s: plane %u has Width %u, expected 0, 1, 2 or 4", what, c, w);
        r->width[c] = w;
    }
    /* "Packing | per coordinate plane: 0 (byte planes) or 1, 2 or 4 (bits per field, version
     * 1.4); other values RESERVED" */
    int packed = 0;
    for (unsigned c = 0; c < SSK_RBLK_PLANES; c++) {
        unsigned b = p[SSK_RBLK_PACKING_AT + c];
        if (!ssk__valid_packing(b))
            return ssk__fail(a, SSK_ERR_RESERVED, off + SSK_RBLK_PACKING_AT + c,
                             "%s: plane %u has Packing %u, expected 0, 1, 2 or 4", what, c, b);
        r->packing[c] = b;
        packed |= b != SSK_PACKING_BYTES;
    }
    /* "Escapes | present only when some Packing[c] is not 0: M[c], the escape fields of plane c;
     * MUST be 0 when Packing[c] is 0, and at most N n" */
    const uint64_t per_plane = (uint64_t)r->n * nf;     /* <= 2^24 * 2^16 */
    r->head = packed ? SSK_RBLK_HEAD_ESCAPES : SSK_RBLK_HEAD;
    if (n < r->head)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "%s: expected at least %u bytes of RBLK payload with Escapes, found %zu",
                         what, SSK_RBLK_HEAD_ESCAPES, n);
    for (unsigned c = 0; c < SSK_RBLK_PLANES; c++) {
        const uint32_t m = packed ? ssk__u32(p + SSK_RBLK_ESCAPES_AT + 4 * c) : 0;
        if (m && r->packing[c] == SSK_PACKING_BYTES)
            return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_RBLK_ESCAPES_AT + 4 * c,
                             "%s: plane %u has Packing 0 and Escapes %u, expected 0", what, c, m);
        if (m > per_plane)
            return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_RBLK_ESCAPES_AT + 4 * c,
                             "%s: plane %u has Escapes %u, more than its N n = %llu values", what, c, m,
                             (unsigned long long)per_plane);
        r->escapes[c] = m;
    }
    /* "Data | zstd frame | decompresses to exactly sum_c S[c] bytes: S[c] = Width[c] N n when
     * Packing[c] is 0, else ceil(Packing[c] N n / 8) + Width[c] M[c]"; "Data holds first the
     * planes' main parts in order c = 0, 1, 2 (a plane of Packing 0: all its bytes; a packed
     * plane: its fields), then the escape lists of the packed planes in order c = 0, 1, 2" */
    uint64_t sum = 0;
    for (unsigned c = 0; c < SSK_RBLK_PLANES; c++) {
        const unsigned b = r->packing[c];
        r->plane_off[c] = sum;
        r->fields_size[c] = b ? (b * per_plane + 7) / 8 : 0;          /* <= 2^42 / 8 */
        sum += b ? r->fields_size[c] : r->width[c] * per_plane;       /* <= 3 * 4 * 2^40 */
    }
    for (unsigned c = 0; c < SSK_RBLK_PLANES; c++) {
        r->list_off[c] = sum;
        if (r->packing[c]) sum += (uint64_t)r->width[c] * r->escapes[c];   /* <= 3 * 4 * 2^32 more */
    }
    r->step = step;
    r->predictor = predictor;
    r->spatial = spatial;
    r->first = first;
    r->bn = nf;
    r->plane_elements = (size_t)per_plane;
    *total = sum;
    return SSK_OK;
}

/* A plane holds values: packed, or byte planes of width > 0 ("A plane of width 0 holds no bytes
 * and all its values are 0"). */
static inline int plane_stored(const struct ssk_residual *r, unsigned c) { return r->packing[c] || r->width[c]; }

/* log2 of the bits per field b (1, 2, 4): field k is bits b k .. b k + b - 1 */
static inline unsigned packing_shift(unsigned b) { return b == 1 ? 0u : b == 2 ? 1u : 2u; }

/* Element i of a plane of width w stored as byte planes of pn bytes each: "byte plane k holds
 * byte k (value 256^k) of every element, in element order, so u = sum_k B[k][e n + f] 256^k". */
static inline uint32_t byte_planes_value(const uint8_t *b, size_t i, size_t pn, unsigned w) {
    uint32_t u = b[i];
    if (w >= 2) u |= (uint32_t)b[pn + i] << 8;
    if (w == 4) u |= (uint32_t)b[2 * pn + i] << 16 | (uint32_t)b[3 * pn + i] << 24;
    return u;
}

/* x[f] = zigzag^-1(u[c][e][f]) for f = 0..n-1 of plane c, entry e ("at element e n + f"; step 1,
 * |x| <= 2^31), from b, where byte plane k of the row starts at b + k pn, with the width
 * constant in each loop. */
static void plane_row(const uint8_t *b, size_t pn, unsigned w, uint32_t nf, int64_t *x) {
    switch (w) {
    case 1: for (uint32_t f = 0; f < nf; f++) x[f] = ssk__unzigzag(byte_planes_value(b, f, pn, 1)); break;
    case 2: for (uint32_t f = 0; f < nf; f++) x[f] = ssk__unzigzag(byte_planes_value(b, f, pn, 2)); break;
    default: for (uint32_t f = 0; f < nf; f++) x[f] = ssk__unzigzag(byte_planes_value(b, f, pn, 4)); break;
    }
}

/* Where the rows of a plane come from: the decompressed Data, or (a streamed RBLK) one zstd
 * stream per byte plane of the plane being read, each advanced to its byte plane's start
 * (plane_off + k N n) and then read in lockstep, n bytes per entry; for a packed plane, one
 * stream for its fields (from plane_off, the row's field bytes at a time) and one per byte plane
 * of its escape list (from list_off + k M, the row's escapes at a time). */
typedef struct rblk_rows {
    int streamed;
    ssk_zstream z[1 + SSK_MAX_WIDTH];   /* byte planes 0..w-1; packed: the fields, then the escapes' byte planes */
    unsigned open;                      /* streams open */
    uint8_t *bytes;                     /* [SSK_MAX_WIDTH][n]: a row's bytes of each byte plane */
    uint8_t *fields;                    /* [ceil(4 n / 8) + 1]: a row's field bytes */
    uint64_t fields_read;               /* field bytes of the plane read from the stream */
    uint8_t last;                       /* the last of them */
    uint64_t escapes;                   /* packed: the escape fields of the plane before the row */
} rblk_rows;

/* Row e of packed plane c into x (step 1), for e = 0.. in order: "Field k (of element k) is the
 * b-bit value s[k] held in bits b k to b k + b - 1 of the field bytes, bit i being bit i mod 8
 * (value 2^(i mod 8)) of byte floor(i / 8) ... With cap = 2^b - 1: a field s[k] < cap gives
 * u = s[k]; a field s[k] = cap is an escape and gives u = cap + x, where x is the next value of
 * the escape list". The row's escapes are counted first, so that a stream never reads past the
 * M[c] values of the list; a whole RBLK records where each row's escapes begin. */
static int packed_row(ssk_archive *a, struct ssk_residual *r, rblk_rows *rows, int64_t off, unsigned c, uint32_t e,
                      int64_t *x) {
    const uint32_t nf = r->bn, m = r->escapes[c];
    const unsigned b = r->packing[c], lb = packing_shift(b), w = r->width[c], cap = (1u << b) - 1;
    const uint64_t bit = (uint64_t)e * nf << lb;                    /* the row's first bit, b e n */
    const uint64_t lo = bit >> 3, hi = (bit + ((uint64_t)nf << lb) + 7) >> 3;   /* its bytes: lo..hi-1 */
    const uint8_t *fb;
    if (!rows->streamed) {
        fb = r->data + r->plane_off[c] + lo;
    } else {
        /* the row's first byte is the previous row's last when they share it */
        uint8_t *buf = rows->fields;
        const size_t shared = lo < rows->fields_read;             /* then lo = fields_read - 1 */
        if (shared) buf[0] = rows->last;
        int rc = ssk__zstream_read(&rows->z[0], buf + shared, (size_t)(hi - lo) - shared);
        if (rc) return rc;
        rows->fields_read = hi;
        rows->last = buf[hi - lo - 1];
        fb = buf;
    }
    const size_t bit0 = (size_t)(bit & 7);
    uint32_t k = 0;                                                 /* the row's escapes */
    for (uint32_t f = 0; f < nf; f++) {
        const size_t i = bit0 + ((size_t)f << lb);
        k += ((fb[i >> 3] >> (i & 7)) & cap) == cap;
    }
    /* "The number of escape fields MUST equal M[c]" (more of them: here; fewer: after the last row) */
    if (rows->escapes + k > m)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "%s: plane %u has more escape fields than its Escapes, %u (entry %u)",
                         r->what, c, m, e);
    /* "The escape list is M[c] values stored as the byte planes above: Width[c] byte planes of M[c]
     * bytes each; with Width[c] 0 it holds no bytes and every x is 0" */
    const uint8_t *eb;
    size_t j, pn;                                                   /* the next escape: value j of eb */
    if (!rows->streamed) {
        eb = r->data + r->list_off[c];
        j = (size_t)rows->escapes;                                  /* <= M <= the Data's bytes */
        pn = m;
        r->esc_first[c][e] = (uint32_t)rows->escapes;
    } else {
        for (unsigned t = 0; t < w && k; t++) {
            int rc = ssk__zstream_read(&rows->z[1 + t], rows->bytes + (size_t)t * nf, k);
            if (rc) return rc;
        }
        eb = rows->bytes;
        j = 0;
        pn = nf;
    }
    uint32_t taken = 0;
    for (uint32_t f = 0; f < nf; f++) {
        const size_t i = bit0 + ((size_t)f << lb);
        uint32_t u = (fb[i >> 3] >> (i & 7)) & cap;
        if (u == cap) {
            const uint32_t xv = w ? byte_planes_value(eb, j + taken, pn, w) : 0;
            /* "every cap + x MUST be below 2^32" (checked before the sum is formed) */
            if (xv > UINT32_MAX - cap)
                return ssk__fail(a, SSK_ERR_CORRUPT, off,
                                 "%s: plane %u: escape %llu has x = %u, so cap %u + x is beyond 2^32 - 1 (entry %u, frame %u)",
                                 r->what, c, (unsigned long long)(rows->escapes + taken), xv, cap, e, r->first + f);
            taken++;
            u += xv;
        }
        x[f] = ssk__unzigzag(u);
    }
    rows->escapes += k;
    if (e + 1 == r->n) {
        /* "the bits after the last field, up to the end of its byte, MUST be 0" */
        const size_t end = bit0 + ((size_t)nf << lb);
        if ((end & 7) && fb[end >> 3] >> (end & 7))
            return ssk__fail(a, SSK_ERR_CORRUPT, off, "%s: plane %u: the bits after the last field are 0x%02x, not 0",
                             r->what, c, (unsigned)(fb[end >> 3] >> (end & 7)));
        if (rows->escapes != m)
            return ssk__fail(a, SSK_ERR_CORRUPT, off, "%s: plane %u has %llu escape fields, its Escapes says %u", r->what,
                             c, (unsigned long long)rows->escapes, m);
    }
    return SSK_OK;
}

/* Row e of plane c into x, for e = 0.. in order. */
static int rblk_row(ssk_archive *a, struct ssk_residual *r, rblk_rows *rows, int64_t off, unsigned c, uint32_t e,
                    int64_t *x) {
    const uint32_t nf = r->bn;
    if (r->packing[c]) return packed_row(a, r, rows, off, c, e, x);
    if (!rows->streamed) {
        plane_row(r->data + r->plane_off[c] + (size_t)e * nf, r->plane_elements, r->width[c], nf, x);
        return SSK_OK;
    }
    for (unsigned k = 0; k < r->width[c]; k++) {
        int rc = ssk__zstream_read(&rows->z[k], rows->bytes + (size_t)k * nf, nf);
        if (rc) return rc;
    }
    plane_row(rows->bytes, nf, r->width[c], nf, x);
    return SSK_OK;
}

static void close_rows(rblk_rows *rows) {
    while (rows->open) ssk__zstream_close(&rows->z[--rows->open]);
}

/* Opens one stream at `skip` bytes into Data. */
static int open_row_stream(ssk_archive *a, const struct ssk_residual *r, rblk_rows *rows, uint64_t at, uint64_t size,
                           uint64_t skip) {
    int rc = ssk__zstream_open(a, &rows->z[rows->open], at, size, r->what);
    if (rc) return rc;
    rows->open++;
    return ssk__zstream_skip(&rows->z[rows->open - 1], skip);
}

/* Opens the streams of plane c, each at its start: byte plane k at plane_off + k N n; a packed
 * plane's fields at plane_off and byte plane k of its escape list (none when M is 0) at
 * list_off + k M. */
static int open_rows(ssk_archive *a, const struct ssk_residual *r, rblk_rows *rows, unsigned c, uint64_t at,
                     uint64_t size) {
    int rc = SSK_OK;
    if (!r->packing[c]) {
        for (unsigned k = 0; k < r->width[c] && !rc; k++)
            rc = open_row_stream(a, r, rows, at, size, r->plane_off[c] + (uint64_t)k * r->plane_elements);
        return rc;
    }
    rc = open_row_stream(a, r, rows, at, size, r->plane_off[c]);
    for (unsigned k = 0; k < r->width[c] && r->escapes[c] && !rc; k++)
        rc = open_row_stream(a, r, rows, at, size, r->list_off[c] + (uint64_t)k * r->escapes[c]);
    return rc;
}

/* Steps 1-3 over plane c with their bounds, before any of its values is used, in one pass that
 * reports what the spec's order (step 2 over the whole plane, then step 3) reports:
 * - step 2: "with Spatial 1, y[e][f] = y[e][f] + y[e-1][f] ...; with Spatial 0, y stays as it is.
 *   Every |y| MUST then be at most 2^30", checked as each running sum is formed (so every
 *   partial sum held is below 2^32); sum[f] is the running sum of frame f over the entries seen;
 * - step 3: "every |q| MUST be at most 2^28"; the first violation is reported only once every
 *   y of the plane is known to be within its bound.
 * (Every error of a plane is CORRUPT, so the order of these and of a packed plane's own checks
 * does not change the code.) The q of the window's frames go to r->keep (a streamed RBLK). y is
 * scratch for one entry's n values. */
static int rblk_plane(ssk_archive *a, struct ssk_residual *r, int64_t off, unsigned c, int64_t *sum, int64_t *y,
                      rblk_rows *rows) {
    const uint32_t nv = r->n, nf = r->bn;
    const char *noun = r->sigma ? "vertex" : "point";
    const int spatial = r->spatial == SSK_SPATIAL_PREVIOUS;
    int64_t bad_q = 0;                                  /* the first |q| beyond 2^28, if any */
    uint32_t bad_e = 0, bad_f = 0;
    memset(sum, 0, (size_t)nf * sizeof *sum);
    for (uint32_t e = 0; e < nv; e++) {
        int rc = rblk_row(a, r, rows, off, c, e, y);    /* 1. y = zigzag^-1(u), |y| <= 2^31 */
        if (rc) return rc;
        for (uint32_t f = 0; f < nf; f++) {
            const int64_t s = spatial ? sum[f] + y[f] : y[f];   /* 2. y[e][f] + y[e-1][f] */
            if (s > SSK_RESIDUAL_SUM_MAX || s < -SSK_RESIDUAL_SUM_MAX)
                return ssk__fail(a, SSK_ERR_CORRUPT, off,
                                 "%s: plane %u: %s %lld at entry %u (%s %u), frame %u, beyond 2^30", r->what, c,
                                 spatial ? "the running sum over the points reaches" : "a value is", (long long)s, e,
                                 noun, r->sigma ? r->sigma[e] : e, r->first + f);
            y[f] = sum[f] = s;
        }
        if (bad_q) continue;
        /* 3. q[e][0..n-1] from y[e][0..n-1] by the Predictor's rule of section 9 */
        int64_t q1 = 0, q2 = 0;
        for (uint32_t f = 0; f < nf; f++) {
            const int64_t q = ssk__predict(r->predictor, f, y[f], q1, q2);
            if (q > SSK_QMAX || q < -SSK_QMAX) {
                bad_q = q, bad_e = e, bad_f = f;
                break;
            }
            if (f - r->win_first < r->win_count)
                r->keep[((size_t)(f - r->win_first) * SSK_RBLK_PLANES + c) * nv + e] = (int32_t)q;
            q2 = q1;
            q1 = q;
        }
    }
    if (bad_q)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "%s: plane %u value %lld exceeds 2^28 in magnitude (%s %u, frame %u)",
                         r->what, c, (long long)bad_q, noun, r->sigma ? r->sigma[bad_e] : bad_e, r->first + bad_f);
    return SSK_OK;
}

/* Steps 1-3 over every plane, plane by plane, from the whole Data, or (at != 0) from the zstd
 * frame of `size` bytes at file offset `at`, whose end is checked after the last plane. */
static int rblk_values(ssk_archive *a, struct ssk_residual *r, int64_t off, uint64_t at, uint64_t size) {
    const uint32_t nf = r->bn;
    const size_t nv = r->n ? r->n : 1;
    int64_t *scratch = (int64_t *)malloc(2 * (size_t)nf * sizeof *scratch);    /* Block_Frames <= 65536 */
    rblk_rows rows = {.streamed = at != 0, .open = 0,
                      .bytes = at ? (uint8_t *)malloc((size_t)SSK_MAX_WIDTH * nf) : NULL,
                      .fields = at ? (uint8_t *)malloc((size_t)(SSK_PACKING_MAX * nf + 7) / 8 + 1) : NULL};
    int ok = scratch && (!at || (rows.bytes && rows.fields));
    /* a whole RBLK's packed planes: where each row's escapes begin, and the cursor's place in them */
    for (unsigned c = 0; ok && !at && c < SSK_RBLK_PLANES; c++)
        if (r->packing[c] && !r->esc_first[c]) {
            r->esc_first[c] = (uint32_t *)malloc(nv * sizeof(uint32_t));
            r->esc_at[c] = (uint32_t *)malloc(nv * sizeof(uint32_t));
            ok = r->esc_first[c] && r->esc_at[c];
        }
    if (!ok) {
        free(scratch);
        free(rows.bytes);
        free(rows.fields);
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the running sums of %s", r->what);
    }
    /* the plane whose last stream ends where Data does: the last with an escape list of some
     * bytes (its last byte plane), else the last with a main part (its last byte plane, or its
     * fields) */
    unsigned last = SSK_RBLK_PLANES, last_list = SSK_RBLK_PLANES;
    for (unsigned c = 0; c < SSK_RBLK_PLANES; c++) {
        if (r->packing[c] ? r->fields_size[c] != 0 : r->width[c] != 0) last = c;
        if (r->packing[c] && r->width[c] && r->escapes[c]) last_list = c;
    }
    if (last_list < SSK_RBLK_PLANES) last = last_list;
    int rc = SSK_OK;
    for (unsigned c = 0; c < SSK_RBLK_PLANES && !rc; c++) {
        if (!plane_stored(r, c)) continue;              /* "all its values are 0" */
        rows.fields_read = 0;
        rows.escapes = 0;
        if (at) rc = open_rows(a, r, &rows, c, at, size);
        if (!rc) rc = rblk_plane(a, r, off, c, scratch, scratch + nf, &rows);
        /* that plane's last stream (opened last) ends where Data does */
        if (!rc && at && c == last && rows.open) rc = ssk__zstream_finish(&rows.z[rows.open - 1]);
        close_rows(&rows);
    }
    free(scratch);
    free(rows.bytes);
    free(rows.fields);
    return rc;
}

/* A pass over a streamed RBLK keeping the window from frame `from` (-1: none). */
static int stream_pass(ssk_archive *a, struct ssk_residual *r, int64_t off, uint64_t at, uint64_t size, int64_t from) {
    const size_t per_frame = (size_t)SSK_RBLK_PLANES * r->n * sizeof(int32_t);
    free(r->keep);
    r->win_first = from < 0 ? 0 : (uint32_t)from;
    r->win_count = ssk__window(from, r->bn, per_frame);
    r->keep = (int32_t *)calloc(r->win_count ? (size_t)r->win_count * per_frame : 1, 1);
    if (!r->keep) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the window of %s", r->what);
    return rblk_values(a, r, off, at, size);
}

/* Decodes the RBLK payload whose header (p[0..36), or all of a shorter payload) is at file
 * offset off, `size` bytes (p holding them all unless the payload is big), for frames
 * first..first+nf-1: whole, or streamed keeping the window from frame `frame`. */
static int rblk_decode(ssk_archive *a, struct ssk_residual *r, const uint8_t *p, uint64_t size, int big, int64_t off,
                       uint32_t first, uint32_t nf, int64_t frame) {
    uint64_t total = 0;
    int rc = rblk_header(a, r, p, size, off, first, nf, &total);
    if (rc) return rc;
    /* "Data | zstd frame | decompresses to exactly sum_c S[c] bytes", at offset 24, or 36 with Escapes */
    const uint64_t data_at = (uint64_t)off + r->head, data_size = size - r->head;
    if (!big && total <= SSK_STREAM_THRESHOLD) {
        rc = ssk__zstd_exact(a, p + r->head, data_size, total, data_at, r->what, &r->data);
        return rc ? rc : rblk_values(a, r, off, 0, 0);
    }
    r->streamed = 1;
    rc = ssk__zstd_check(a, data_at, data_size, total, r->what);
    return rc ? rc : stream_pass(a, r, off, data_at, data_size, frame);
}

/* "Group | the group index of that PGRP chunk (CORRUPT otherwise)" */
static int pblk_group(ssk_archive *a, const uint8_t *p, size_t n, int64_t off, int64_t group, const char *what) {
    if (n < SSK_PBLK_HEAD)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "%s: expected at least %u bytes, found %zu", what, SSK_PBLK_HEAD, n);
    const uint32_t g = ssk__u32(p);
    if (g != group)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "%s: Group is %u, expected %lld (the PGRP chunk it belongs to)",
                         what, g, (long long)group);
    return SSK_OK;
}

int ssk__load_residual(ssk_archive *a, struct ssk_residual *r, const ssk_chunk *c, int64_t group, uint32_t block,
                       int64_t frame) {
    const char *type = ssk__chunk_name(group < 0 ? SSK_C_RBLK : SSK_C_PBLK);
    const uint32_t skip = group < 0 ? 0 : SSK_PBLK_HEAD;             /* PBLK: Group, then the RBLK payload */
    const int64_t off = (int64_t)c->offset + SSK_CHUNK_HEAD + skip;  /* the RBLK payload */
    if (r->cached == (int64_t)block) {
        if (!r->streamed || frame < 0 || (uint64_t)frame - r->win_first < r->win_count) return SSK_OK;
        int rc = ssk__chunk_crc(a, c, type);
        if (!rc) rc = stream_pass(a, r, off, (uint64_t)off + r->head, c->length - skip - r->head, frame);
        if (rc) ssk__residual_drop(r);
        return rc;
    }
    ssk__residual_drop(r);
    if (group < 0) snprintf(r->what, sizeof r->what, "RBLK of block %u", block);
    else snprintf(r->what, sizeof r->what, "PBLK of block %u (group %lld)", block, (long long)group);
    const uint8_t *p;
    uint8_t *own = NULL;
    /* "MUST make [the CRC check] before it uses any byte of that payload" (deferred by the scan as
     * for FBLK, layout.h ssk__crc_deferred); a payload that would be streamed is checked in
     * slices, then its header read */
    const int big = c->length > SSK_STREAM_THRESHOLD;
    int rc = big ? ssk__chunk_crc(a, c, type) : ssk__chunk_payload(a, c, type, &p, &own);
    const size_t head = c->length < skip + SSK_RBLK_HEAD_ESCAPES ? c->length : skip + SSK_RBLK_HEAD_ESCAPES;
    if (!rc && big) rc = ssk__read(a, c->offset + SSK_CHUNK_HEAD, head, &p, &own);
    if (!rc && group >= 0) rc = pblk_group(a, p, c->length, off - skip, group, r->what);
    if (!rc) rc = rblk_decode(a, r, p + skip, c->length - skip, big, off, a->first_frame[block],
                              a->block_frames[block], frame);
    free(own);
    if (rc) {
        ssk__residual_drop(r);
        return rc;
    }
    /* a plane of width 0 (byte planes) keeps q = 0 for the whole block */
    for (unsigned k = 0; k < SSK_RBLK_PLANES; k++)
        if (!plane_stored(r, k)) {
            memset(r->q[k], 0, (size_t)r->n * sizeof(int32_t));
            memset(r->q1[k], 0, (size_t)r->n * sizeof(int32_t));
        }
    r->cached = block;
    r->cursor = -1;
    return SSK_OK;
}

/* y[e][g] of plane c for every entry e (steps 1-2) into y, the plane's bytes read with a
 * constant width W. */
#define PLANE_YS(W)                                                                                                 \
    for (uint32_t e = 0; e < nv; e++, i += stride) {                                                                \
        int64_t x = ssk__unzigzag(byte_planes_value(b, i, pn, W));                                                  \
        y[e] = spatial ? (running += x) : x;                                                                        \
    }

/* The same for a packed plane of b = 2^LB bits per field, cap = 2^b - 1: field i of fb, or for
 * an escape cap + value at[e] of the escape list (eb, M values per byte plane, width w), at[e]
 * then moving to the row's next escape. */
#define PACKED_YS(LB)                                                                                               \
    for (uint32_t e = 0; e < nv; e++, i += stride) {                                                                \
        const size_t bit = i << (LB);                                                                               \
        uint32_t u = (fb[bit >> 3] >> (bit & 7)) & cap;                                                             \
        if (u == cap) {                                                                                             \
            if (w) u += byte_planes_value(eb, at[e], m, w);                                                         \
            at[e]++;                                                                                                \
        }                                                                                                           \
        int64_t x = ssk__unzigzag(u);                                                                               \
        y[e] = spatial ? (running += x) : x;                                                                        \
    }

/* Moves the cursor to frame f of the loaded block (values validated by rblk_values). y is
 * scratch for N int64. */
static void advance(struct ssk_residual *r, uint32_t f, int64_t *y) {
    const uint32_t nv = r->n;
    const int spatial = r->spatial == SSK_SPATIAL_PREVIOUS;
    if (r->streamed) {                                  /* the window holds f (ssk__load_residual) */
        const int32_t *k = r->keep + (size_t)(f - r->win_first) * SSK_RBLK_PLANES * nv;
        for (unsigned c = 0; c < SSK_RBLK_PLANES; c++) memcpy(r->q[c], k + (size_t)c * nv, nv * sizeof(int32_t));
        return;
    }
    if (r->cursor > (int64_t)f) r->cursor = -1;         /* back: replay from the first frame */
    if (r->cursor < 0)                                  /* frame 0 next: each row's escapes from its first */
        for (unsigned c = 0; c < SSK_RBLK_PLANES; c++)
            if (r->packing[c]) memcpy(r->esc_at[c], r->esc_first[c], (size_t)nv * sizeof(uint32_t));
    while (r->cursor < (int64_t)f) {
        const uint32_t g = (uint32_t)(r->cursor + 1);
        for (unsigned c = 0; c < SSK_RBLK_PLANES; c++) {
            const unsigned w = r->width[c];
            if (!plane_stored(r, c)) continue;
            /* "at element e n + f": entry 0 of frame g, then every n-th element */
            const uint8_t *b = r->data + r->plane_off[c];
            const size_t pn = r->plane_elements, stride = r->bn;
            size_t i = g;
            int64_t running = 0;
            if (r->packing[c]) {
                /* "a field s[k] = cap is an escape and gives u = cap + x, where x is the next value of
                 * the escape list": the row's next, at[e], counted from the row's first */
                const uint8_t *fb = b, *eb = r->data + r->list_off[c];
                const uint32_t cap = (1u << r->packing[c]) - 1;
                const size_t m = r->escapes[c];
                uint32_t *at = r->esc_at[c];
                switch (r->packing[c]) {
                case 1: PACKED_YS(0) break;
                case 2: PACKED_YS(1) break;
                default: PACKED_YS(2) break;
                }
            } else {
                switch (w) {
                case 1: PLANE_YS(1) break;
                case 2: PLANE_YS(2) break;
                default: PLANE_YS(4) break;
                }
            }
            int32_t *q = r->q[c], *q1 = r->q1[c];
            for (uint32_t e = 0; e < nv; e++) {         /* step 3, |q| <= 2^28 */
                const int32_t next = (int32_t)ssk__predict(r->predictor, g, y[e], q[e], q1[e]);
                q1[e] = q[e];
                q[e] = next;
            }
        }
        r->cursor = g;
    }
}
#undef PLANE_YS
#undef PACKED_YS

void ssk__residual_frame(struct ssk_residual *r, uint32_t frame, const double *pred, float *out) {
    advance(r, frame - r->first, r->y);
    const double step = r->step;
    const int32_t *qx = r->q[0], *qy = r->q[1], *qz = r->q[2];
    /* "Frame First_Frame + f of vertex sigma[e] then has coordinate c equal to P_c + Step q[c][e][f]" */
    for (uint32_t e = 0; e < r->n; e++) {
        const size_t v = r->sigma ? r->sigma[e] : e;
        const double dx = step * qx[e], dy = step * qy[e], dz = step * qz[e];
        if (pred) {
            out[3 * v] = (float)(pred[3 * v] + dx);
            out[3 * v + 1] = (float)(pred[3 * v + 1] + dy);
            out[3 * v + 2] = (float)(pred[3 * v + 2] + dz);
        } else {
            out[3 * v] = (float)dx;
            out[3 * v + 1] = (float)dy;
            out[3 * v + 2] = (float)dz;
        }
    }
}

/* Section 16.1 Positions: "an RBLK payload (section 15.2) with First_Frame 0, Block_Frames 1 and G
 * points in group order, read with this group's Max_Error and with a prediction of 0: point e
 * has coordinate c equal to Step q[c][e][0] computed in float64, which MUST be at most 2^48 in
 * magnitude (CORRUPT), then rounded to float32". */
int ssk__residual_positions(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset, uint32_t points,
                            double max_error, const char *what, float *out) {
    struct ssk_residual *r = ssk__residual_new(a, points, NULL, max_error);
    if (!r) return SSK_ERR_NO_MEMORY;
    snprintf(r->what, sizeof r->what, "%s", what);
    int rc = rblk_decode(a, r, p, n, 0, (int64_t)offset, 0, 1, 0);
    if (!rc) {
        advance(r, 0, r->y);
        for (uint32_t e = 0; e < points && !rc; e++)
            for (unsigned c = 0; c < SSK_RBLK_PLANES && !rc; c++) {
                const double v = plane_stored(r, c) ? r->step * r->q[c][e] : 0.0;
                if (!(fabs(v) <= SSK_COORD_BOUND))
                    rc = ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset,
                                   "%s: coordinate %u of point %u is %g, beyond 2^48", what, c, e, v);
                else out[3 * (size_t)e + c] = (float)v;
            }
    }
    ssk__residual_free(r);
    return rc;
}
