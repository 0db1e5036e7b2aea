/* residual_test.c - the residual layer (spec section 15) on archives this test writes itself.
 *
 *   ssk-residual-test VECTORS_DIR [OUT_DIR]
 *
 * Takes the 1.0 vectors valid/worm-100.ssk (4 blocks, no scale), valid/worm-scaled.ssk (5
 * blocks, scale) and valid/sibernetic-split.ssk (a loose vertex, so sigma is not the identity)
 * and adds a residual layer to each: RSDL after STRM, and after each FBLK an RBLK whose integers
 * q[c][e][f] the test chooses (smooth values, noise, an outlier vertex, a plane of width 0, a
 * block of zeros), coded with every Predictor and Spatial value (the encoder side of section 15.2
 * is written here: predictor residuals along frames, differences across vertices, zigzag,
 * the narrowest width, zstd), with the STRM Block_Offsets and every CRC recomputed. Each is
 * made twice: with byte planes, and with packed planes (version 1.4: Packing 0, 1, 2 and 4
 * over the planes and blocks, escape lists of every width), both Version_Minor 1. Then:
 *  - the decoded frames equal (float)(P + Step q) within one float32 ulp, where P is skinned here
 *    in float64 from the 1.0 archive's ssk_bone_matrices_f64, rest positions and weights;
 *  - ssk_skin_frames equals (float)P within one ulp (and the 1.0 archive's float32 frames are
 *    within tau_f of P), ssk_residual_frames equals (float)(Step q), ssk_max_error,
 *    ssk_has_residual and ssk_version_minor answer;
 *  - file mode equals memory mode, random access backwards within and across blocks;
 *  - every proper prefix is TRUNCATED (all of them for the small archive, a sample and every
 *    length near a chunk boundary for the others);
 *  - variants with one fault each give their code (chunk order, CRC, RSDL and RBLK fields, sizes,
 *    the 2^30 and 2^28 bounds, the caller's decompressed-size limit; Packing, Escapes, the
 *    padding bits, the count of escape fields, cap + x beyond 2^32 - 1), and variants that stay
 *    valid (ancillary chunks where allowed, |q| = 2^28, Version_Minor 0, a packed plane of
 *    width 0 with escapes) decode.
 * OUT_DIR, when given, receives the valid residual archives (for the fuzz corpus).
 * Ends with "N passed, M failed"; exit status 1 if any failed.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>
#include <zstd.h>

#include "stretchskin.h"
#include "read_file.h"

static int passed, failed;

static void result(int ok, const char *what, const char *detail) {
    if (ok) passed++;
    else failed++;
    printf("%s %s%s%s\n", ok ? "PASS" : "FAIL", what, detail && *detail ? ": " : "", detail ? detail : "");
}

/* ---- bytes ------------------------------------------------------------------------------- */
typedef struct bytes {
    uint8_t *p;
    size_t n, cap;
} bytes;

static void put(bytes *b, const void *d, size_t n) {
    if (b->n + n > b->cap) {
        b->cap = (b->n + n) * 2 + 64;
        b->p = realloc(b->p, b->cap);
    }
    if (n) memcpy(b->p + b->n, d, n);
    b->n += n;
}
static void put_u8(bytes *b, unsigned v) {
    uint8_t x = (uint8_t)v;
    put(b, &x, 1);
}
static void put_u32(bytes *b, uint32_t v) {
    for (int i = 0; i < 4; i++) put_u8(b, (v >> (8 * i)) & 0xff);
}
static void put_u64(bytes *b, uint64_t v) {
    for (int i = 0; i < 8; i++) put_u8(b, (unsigned)((v >> (8 * i)) & 0xff));
}
static void put_f64(bytes *b, double d) {
    uint64_t u;
    memcpy(&u, &d, 8);
    put_u64(b, u);
}
static uint32_t get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static void set_u32(uint8_t *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static void set_f64(uint8_t *p, double d) {
    uint64_t u;
    memcpy(&u, &d, 8);
    for (int i = 0; i < 8; i++) p[i] = (uint8_t)(u >> (8 * i));
}

/* ---- an archive as a list of chunks ------------------------------------------------------ */
#define MAX_CHUNKS 64
typedef struct chunk {
    char type[4];
    bytes data;
    int bad_crc;
} chunk;

typedef struct file {
    uint8_t header[12];
    chunk c[MAX_CHUNKS];
    int n;
} file;

static int parse_file(const uint8_t *d, size_t size, file *f) {
    memset(f, 0, sizeof *f);
    memcpy(f->header, d, 12);
    size_t at = 12;
    while (at + 12 <= size && f->n < MAX_CHUNKS) {
        uint32_t len = get_u32(d + at + 4);
        chunk *c = &f->c[f->n++];
        memcpy(c->type, d + at, 4);
        put(&c->data, d + at + 8, len);
        at += 12 + (size_t)len;
    }
    return at == size ? 0 : -1;
}

static void free_file(file *f) {
    for (int i = 0; i < f->n; i++) free(f->c[i].data.p);
    f->n = 0;
}

static void copy_file(const file *src, file *dst) {
    memcpy(dst->header, src->header, 12);
    dst->n = src->n;
    for (int i = 0; i < src->n; i++) {
        dst->c[i] = src->c[i];
        dst->c[i].data = (bytes){0};
        put(&dst->c[i].data, src->c[i].data.p, src->c[i].data.n);
    }
}

static int is(const chunk *c, const char *type) { return memcmp(c->type, type, 4) == 0; }

static int find(const file *f, const char *type, int nth) {
    for (int i = 0; i < f->n; i++)
        if (is(&f->c[i], type) && nth-- == 0) return i;
    return -1;
}

static void insert_chunk(file *f, int at, const char *type, const uint8_t *d, size_t n) {
    memmove(&f->c[at + 1], &f->c[at], (size_t)(f->n - at) * sizeof f->c[0]);
    f->n++;
    chunk *c = &f->c[at];
    memset(c, 0, sizeof *c);
    memcpy(c->type, type, 4);
    put(&c->data, d, n);
}

static void remove_chunk(file *f, int at) {
    free(f->c[at].data.p);
    memmove(&f->c[at], &f->c[at + 1], (size_t)(f->n - at - 1) * sizeof f->c[0]);
    f->n--;
}

/* The bytes: STRM's Block_Offset b points at the b-th FBLK, every CRC is computed (one bit of
 * it flipped where bad_crc is set). */
static bytes serialize(file *f) {
    uint64_t at = 12, fblk_at[MAX_CHUNKS];
    int nf = 0;
    for (int i = 0; i < f->n; i++) {
        if (is(&f->c[i], "FBLK")) fblk_at[nf++] = at;
        at += 12 + f->c[i].data.n;
    }
    int s = find(f, "STRM", 0);
    if (s >= 0)
        for (int b = 0; b < nf && 36 + 16 * (size_t)b + 8 <= f->c[s].data.n; b++)
            for (int k = 0; k < 8; k++) f->c[s].data.p[36 + 16 * b + k] = (uint8_t)(fblk_at[b] >> (8 * k));
    bytes out = {0};
    put(&out, f->header, 12);
    for (int i = 0; i < f->n; i++) {
        const chunk *c = &f->c[i];
        put(&out, c->type, 4);
        put_u32(&out, (uint32_t)c->data.n);
        put(&out, c->data.p, c->data.n);
        uLong crc = crc32(crc32(0L, Z_NULL, 0), (const Bytef *)c->type, 4);
        crc = crc32(crc, c->data.p ? c->data.p : (const Bytef *)"", (uInt)c->data.n);
        put_u32(&out, (uint32_t)crc ^ (c->bad_crc ? 1u : 0u));
    }
    return out;
}

/* ---- the encoder side of section 15.2 ---------------------------------------------------- */
typedef struct block_plan {
    uint32_t first, n;      /* from the FBLK */
    double step;
    unsigned predictor, spatial;
    unsigned packing[3];    /* 0: byte planes, else bits per field */
} block_plan;

/* Where rblk_payload put plane c in the decompressed Data: its main part at `at`, `w` byte
 * planes of N n values or (packed) `fields` bytes of fields, and a packed plane's escape list,
 * `w` byte planes of `m` values, at `list_at` (after every main part). */
typedef struct plane_info {
    size_t at, fields, list_at;
    unsigned b, w;
    uint32_t m;
} plane_info;
/* When set, rblk_payload lets it edit the decompressed Data before compressing it; with
 * g_bytes_only, every plane is coded as byte planes whatever the plan says. */
static void (*g_tamper)(uint8_t *data, size_t n, const plane_info *pi, uint32_t per);
static int g_bytes_only;

static uint32_t zigzag(int64_t x) { return (uint32_t)(((uint64_t)x << 1) ^ (uint64_t)(x >> 63)); }

/* d[c][e][f] (n frames) of the block's q: predictor residuals along frames, then (Spatial 1)
 * differences across entries. q is [3][N][F] for the whole archive. */
static int64_t *residual_ints(const int64_t *q, uint32_t nv, uint32_t nframes, const block_plan *bp) {
    const uint32_t n = bp->n;
    int64_t *t = malloc(sizeof(int64_t) * 3 * nv * n), *d = malloc(sizeof(int64_t) * 3 * nv * n);
    for (int c = 0; c < 3; c++)
        for (uint32_t e = 0; e < nv; e++) {
            const int64_t *row = q + ((size_t)c * nv + e) * nframes + bp->first;
            for (uint32_t f = 0; f < n; f++) {
                int64_t pred = 0;
                if (bp->predictor == 1 && f >= 1) pred = row[f - 1];
                if (bp->predictor == 2 && f == 1) pred = row[0];
                if (bp->predictor == 2 && f >= 2) pred = 2 * row[f - 1] - row[f - 2];
                t[((size_t)c * nv + e) * n + f] = row[f] - pred;
            }
        }
    for (int c = 0; c < 3; c++)
        for (uint32_t e = 0; e < nv; e++)
            for (uint32_t f = 0; f < n; f++) {
                size_t i = ((size_t)c * nv + e) * n + f;
                d[i] = t[i] - (bp->spatial && e > 0 ? t[i - n] : 0);
            }
    free(t);
    return d;
}

static unsigned narrowest(uint32_t mx) { return mx == 0 ? 0 : mx < 256 ? 1 : mx < 65536 ? 2 : 4; }

/* An RBLK payload from d[c][e][f]: per plane, the narrowest width as byte planes, or (Packing b)
 * b-bit fields, LSB-first, with the escapes u - cap (u >= cap = 2^b - 1) in a list of the
 * narrowest width after every plane's main part; zstd level 3. */
static bytes rblk_payload(const block_plan *bp, const int64_t *d, uint32_t nv) {
    const size_t per = (size_t)nv * bp->n;
    unsigned width[3], packing[3], any_packed = 0;
    uint32_t escapes[3] = {0, 0, 0};
    plane_info pi[3];
    bytes planes = {0}, lists = {0};
    for (int c = 0; c < 3; c++) {
        const unsigned b = packing[c] = g_bytes_only ? 0 : bp->packing[c];
        const uint32_t cap = b ? (1u << b) - 1 : 0;
        uint32_t mx = 0;
        for (size_t i = 0; i < per; i++) {
            const uint32_t u = zigzag(d[c * per + i]);
            if (!b && u > mx) mx = u;
            if (b && u >= cap && u - cap > mx) mx = u - cap;
        }
        width[c] = narrowest(mx);
        pi[c] = (plane_info){planes.n, 0, lists.n, b, width[c], 0};
        if (!b) {
            for (unsigned k = 0; k < width[c]; k++)      /* byte plane k: byte k of every value */
                for (size_t i = 0; i < per; i++) put_u8(&planes, (zigzag(d[c * per + i]) >> (8 * k)) & 0xff);
            continue;
        }
        any_packed = 1;
        const size_t fields = (b * per + 7) / 8, at = planes.n;
        uint32_t *list = malloc(sizeof(uint32_t) * (per ? per : 1)), m = 0;
        for (size_t i = 0; i < fields; i++) put_u8(&planes, 0);
        for (size_t i = 0; i < per; i++) {
            const uint32_t u = zigzag(d[c * per + i]), s = u < cap ? u : cap;
            planes.p[at + (b * i) / 8] |= (uint8_t)(s << ((b * i) % 8));
            if (s == cap) list[m++] = u - cap;
        }
        for (unsigned k = 0; k < width[c]; k++)          /* the escape list's byte planes */
            for (uint32_t j = 0; j < m; j++) put_u8(&lists, (list[j] >> (8 * k)) & 0xff);
        free(list);
        escapes[c] = m;
        pi[c].fields = fields;
        pi[c].m = m;
    }
    for (int c = 0; c < 3; c++) pi[c].list_at += planes.n;
    put(&planes, lists.p, lists.n);
    free(lists.p);
    if (g_tamper) g_tamper(planes.p, planes.n, pi, (uint32_t)per);
    bytes out = {0};
    put_u32(&out, bp->first);
    put_u32(&out, bp->n);
    put_f64(&out, bp->step);
    put_u8(&out, bp->predictor);
    put_u8(&out, bp->spatial);
    for (int c = 0; c < 3; c++) put_u8(&out, width[c]);
    for (int c = 0; c < 3; c++) put_u8(&out, packing[c]);
    if (any_packed)
        for (int c = 0; c < 3; c++) put_u32(&out, escapes[c]);
    size_t bound = ZSTD_compressBound(planes.n);
    uint8_t *z = malloc(bound);
    size_t zn = ZSTD_compress(z, bound, planes.p ? planes.p : (const void *)"", planes.n, 3);
    put(&out, z, zn);
    free(z);
    free(planes.p);
    return out;
}

/* ---- a residual archive from a 1.0 vector ------------------------------------------------ */
typedef struct residual_case {
    const char *name;
    char label[64];         /* name, or name-packed */
    int packed;
    uint8_t *base;          /* the 1.0 vector */
    size_t base_size;
    ssk_archive *a10;       /* it, opened */
    uint32_t nv, nframes, nblocks;
    double max_error, diag;  /* diag: of the rest pose's bounding box */
    block_plan plan[MAX_CHUNKS];
    int64_t *q;             /* [3][N][F] in storage order */
    file f;                 /* the residual archive, as chunks */
} residual_case;

/* Deterministic integers: smooth in e and f, some noise, one outlier vertex, a plane of zeros
 * (plane 1 of block 2) and a block of zeros (block 3). */
static int64_t choose_q(int c, uint32_t e, uint32_t f, uint32_t block) {
    if (block == 3 || (block == 2 && c == 1)) return 0;
    uint32_t h = (e * 2654435761u) ^ (f * 40503u) ^ ((uint32_t)c * 97u);
    h ^= h >> 13;
    h *= 0x5bd1e995u;
    h ^= h >> 15;
    double smooth = 6.0 * sin(0.013 * e + 0.21 * f + 1.7 * c) + 3.0 * cos(0.002 * e * (c + 1));
    int64_t q = (int64_t)llround(smooth) + (int64_t)(h % 3) - 1;
    if (e == 7) q += (c == 0 ? 150000 : c == 1 ? -40000 : 300) * (int64_t)(f % 5 + 1);
    return q;
}

static uint32_t block_of(const residual_case *rc, uint32_t frame) {
    for (uint32_t b = 0; b < rc->nblocks; b++)
        if (frame < rc->plan[b].first + rc->plan[b].n) return b;
    return rc->nblocks - 1;
}

/* variant shifts the Spatial values, so that the three cases together use all six
 * Predictor x Spatial pairs. */
static int build_case(residual_case *rc, const char *dir, const char *name, uint32_t variant, int packed) {
    char path[1024];
    static const unsigned PACKINGS[4] = {0, 1, 2, 4};
    memset(rc, 0, sizeof *rc);
    rc->name = name;
    rc->packed = packed;
    snprintf(rc->label, sizeof rc->label, "%s%s", name, packed ? "-packed" : "");
    snprintf(path, sizeof path, "%s/valid/%s.ssk", dir, name);
    if (!(rc->base = read_all(path, &rc->base_size))) return -1;
    if (ssk_open_memory(rc->base, rc->base_size, NULL, &rc->a10) != SSK_OK) return -1;
    if (parse_file(rc->base, rc->base_size, &rc->f) != 0) return -1;
    rc->nv = ssk_vertex_count(rc->a10);
    rc->nframes = ssk_frame_count(rc->a10);
    rc->nblocks = ssk_block_count(rc->a10);
    /* Max_Error: 1e-4 of the rest pose's bounding-box diagonal */
    const float *rest = ssk_rest_positions(rc->a10);
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t i = 0; i < rc->nv; i++)
        for (int c = 0; c < 3; c++) {
            lo[c] = fmin(lo[c], rest[3 * i + c]);
            hi[c] = fmax(hi[c], rest[3 * i + c]);
        }
    rc->diag = sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                    (hi[2] - lo[2]) * (hi[2] - lo[2]));
    rc->max_error = 1e-4 * rc->diag;
    for (uint32_t b = 0; b < rc->nblocks; b++) {
        const chunk *fb = &rc->f.c[find(&rc->f, "FBLK", (int)b)];
        block_plan *bp = &rc->plan[b];
        bp->first = get_u32(fb->data.p);
        bp->n = get_u32(fb->data.p + 4);
        bp->predictor = b % 3;
        bp->spatial = (b + variant) % 2;
        bp->step = 2 * rc->max_error * (b == 1 ? 1.0 : 0.5 + 0.1 * b);   /* block 1: Step = 2 Max_Error */
        for (int c = 0; c < 3; c++) bp->packing[c] = packed ? PACKINGS[(b + (uint32_t)c + variant) % 4] : 0;
    }
    rc->q = malloc(sizeof(int64_t) * 3 * rc->nv * rc->nframes);
    for (int c = 0; c < 3; c++)
        for (uint32_t e = 0; e < rc->nv; e++)
            for (uint32_t f = 0; f < rc->nframes; f++)
                rc->q[((size_t)c * rc->nv + e) * rc->nframes + f] = choose_q(c, e, f, block_of(rc, f));
    /* RSDL after STRM, an RBLK after each FBLK, Version_Minor 1 */
    bytes rsdl = {0};
    put_f64(&rsdl, rc->max_error);
    put_u64(&rsdl, 0);
    insert_chunk(&rc->f, find(&rc->f, "STRM", 0) + 1, "RSDL", rsdl.p, rsdl.n);
    free(rsdl.p);
    for (uint32_t b = 0; b < rc->nblocks; b++) {
        int64_t *d = residual_ints(rc->q, rc->nv, rc->nframes, &rc->plan[b]);
        bytes p = rblk_payload(&rc->plan[b], d, rc->nv);
        insert_chunk(&rc->f, find(&rc->f, "FBLK", (int)b) + 1, "RBLK", p.p, p.n);
        free(p.p);
        free(d);
    }
    /* Version_Minor 1 for both: the 1.0 vectors' other zstd frames have no content checksum,
     * which Version_Minor 4 would require, and a decoder reads Packing whatever the minor */
    rc->f.header[9] = 1;
    return 0;
}

static void free_case(residual_case *rc) {
    free(rc->base);
    ssk_close(rc->a10);
    free(rc->q);
    free_file(&rc->f);
}

/* ---- checks ------------------------------------------------------------------------------ */

/* |got - want| within one float32 ulp of want. */
static int within_ulp(float got, float want) {
    if (got == want) return 1;
    return got == nextafterf(want, INFINITY) || got == nextafterf(want, -INFINITY);
}

/* Open + decode every frame (memory), the code; *nonfinite (if not NULL) counts the decoded
 * coordinates that are not finite. */
static int decode_count(const uint8_t *d, size_t n, const ssk_limits *lim, size_t *nonfinite) {
    uint8_t *copy = malloc(n ? n : 1);
    memcpy(copy, d, n);
    ssk_archive *a;
    int rc = ssk_open_memory(n ? copy : NULL, n, lim, &a);
    if (rc == SSK_OK) {
        float *out = malloc(sizeof(float) * 3 * ssk_vertex_count(a));
        for (uint32_t f = 0; f < ssk_frame_count(a) && rc == SSK_OK; f++) {
            rc = ssk_decode_frames(a, f, 1, out);
            for (size_t i = 0; rc == SSK_OK && nonfinite && i < 3 * (size_t)ssk_vertex_count(a); i++)
                *nonfinite += !isfinite(out[i]);
        }
        free(out);
        ssk_close(a);
    }
    free(copy);
    return rc;
}

/* The decoded frames against (float)(P + Step q), and the API around them. */
static void check_values(residual_case *rc, const bytes *data, const char *out_dir) {
    char what[128], detail[512] = "";
    snprintf(what, sizeof what, "valid %s+residual", rc->label);
    ssk_archive *a;
    int code = ssk_open_memory(data->p, data->n, NULL, &a);
    if (code != SSK_OK) {
        result(0, what, ssk_error_message());
        return;
    }
    const uint32_t nv = rc->nv, nf = rc->nframes, k = ssk_influence_count(rc->a10), nb = ssk_bone_count(rc->a10);
    const size_t per = (size_t)nv * 3;
    const float *rest = ssk_rest_positions(rc->a10);
    const uint16_t *joints = ssk_skin_joints(rc->a10), *wq = ssk_skin_weights_quantized(rc->a10);
    const uint32_t *sigma = ssk_storage_order(rc->a10);
    const double wmax = ssk_weight_max(rc->a10);
    float *got = malloc(sizeof(float) * per * nf), *skin = malloc(sizeof(float) * per), *skin10 = malloc(sizeof(float) * per),
          *res = malloc(sizeof(float) * per);
    double *mat = malloc(sizeof(double) * 12 * nb), *pred = malloc(sizeof(double) * per);
    int ok = ssk_has_residual(a) == 1 && ssk_max_error(a) == rc->max_error &&
             ssk_version_minor(a) == rc->f.header[9] &&
             ssk_has_residual(rc->a10) == 0 && ssk_max_error(rc->a10) == 0.0;
    if (!ok) snprintf(detail, sizeof detail, "has_residual / max_error / version_minor");
    size_t exact = 0, total = 0;
    for (uint32_t f = 0; ok && f < nf; f++) {
        if (ssk_decode_frames(a, f, 1, got + per * f) || ssk_bone_matrices_f64(rc->a10, f, mat) ||
            ssk_skin_frames(a, f, 1, skin) || ssk_decode_frames(rc->a10, f, 1, skin10) ||
            ssk_residual_frames(a, f, 1, res)) {
            ok = 0;
            snprintf(detail, sizeof detail, "frame %u: %s", f, ssk_error_message());
            break;
        }
        /* the float32 skinning of the 1.0 archive: within tau_f = 1e-5 D + 1e-6 (X_f + T_f) of the
         * float64 prediction (spec 10) */
        double xf = 0, tf = 0, worst32 = 0;
        for (uint32_t j = 0; j < nb; j++)
            for (int r = 0; r < 3; r++) tf = fmax(tf, fabs(mat[12 * j + 4 * r + 3]));
        /* P in float64, here: sum_k (W_k / W_max) M_{J_k} [v; 1] */
        for (uint32_t i = 0; i < nv; i++)
            for (int c = 0; c < 3; c++) {
                double s = 0;
                for (uint32_t j = 0; j < k; j++) {
                    const double *m = mat + 12 * joints[i * k + j] + 4 * c;
                    s += wq[i * k + j] / wmax *
                         (m[0] * rest[3 * i] + m[1] * rest[3 * i + 1] + m[2] * rest[3 * i + 2] + m[3]);
                }
                pred[3 * i + c] = s;
                xf = fmax(xf, fabs(s));
            }
        for (size_t i = 0; i < per; i++) {
            worst32 = fmax(worst32, fabs((double)skin10[i] - pred[i]));
            if (!within_ulp(skin[i], (float)pred[i])) {
                ok = 0;
                snprintf(detail, sizeof detail, "frame %u vertex %zu: ssk_skin_frames %.9g, P %.9g", f, i / 3,
                         skin[i], pred[i]);
                break;
            }
        }
        if (ok && !(worst32 <= 1e-5 * rc->diag + 1e-6 * (xf + tf))) {
            ok = 0;
            snprintf(detail, sizeof detail, "frame %u: the 1.0 archive's float32 frames are %.3g from P", f, worst32);
        }
        if (!ok) break;
        const double step = rc->plan[block_of(rc, f)].step;
        for (uint32_t e = 0; e < nv && ok; e++)
            for (int c = 0; c < 3; c++) {
                const uint32_t v = sigma[e];
                const double r = step * (double)rc->q[((size_t)c * nv + e) * nf + f];
                const float want = (float)(pred[3 * v + c] + r), g = got[per * f + 3 * v + c];
                total++;
                exact += g == want;
                if (!within_ulp(g, want) || res[3 * v + c] != (float)r) {
                    ok = 0;
                    snprintf(detail, sizeof detail,
                             "frame %u vertex %u coordinate %d: decoded %.9g, P + Step q = %.9g, residual %.9g "
                             "(expected %.9g)", f, v, c, g, want, res[3 * v + c], (float)r);
                    break;
                }
            }
    }
    if (ok) snprintf(detail, sizeof detail, "%u frames, %zu of %zu coordinates bit-equal to (float)(P + Step q)", nf,
                     exact, total);
    result(ok, what, detail);

    /* random access: backwards across and within blocks, from memory and from a file */
    char path[1200];
    snprintf(path, sizeof path, "%s/residual-%s.ssk", out_dir, rc->label);
    FILE *fp = fopen(path, "wb");
    int wrote = fp && fwrite(data->p, 1, data->n, fp) == data->n;
    if (fp) fclose(fp);
    ssk_archive *b = NULL;
    int rok = ok && wrote && ssk_open_file(path, NULL, &b) == SSK_OK;
    const uint32_t order[] = {nf - 1, 0, nf / 2, nf / 2 > 0 ? nf / 2 - 1 : 0, nf - 1, 1 % nf, 0};
    for (size_t i = 0; rok && i < sizeof order / sizeof order[0]; i++) {
        const uint32_t f = order[i];
        rok = ssk_decode_frames(a, f, 1, skin) == SSK_OK && memcmp(skin, got + per * f, per * sizeof(float)) == 0 &&
              ssk_decode_frames(b, f, 1, skin) == SSK_OK && memcmp(skin, got + per * f, per * sizeof(float)) == 0;
    }
    /* several frames in one call, across a block boundary */
    float *many = malloc(sizeof(float) * per * nf);
    rok = rok && ssk_decode_frames(b, 0, nf, many) == SSK_OK && memcmp(many, got, per * nf * sizeof(float)) == 0;
    rok = rok && ssk_verify(b) == SSK_OK;
    free(many);
    snprintf(what, sizeof what, "random access %s+residual", rc->label);
    result(rok, what, wrote ? "memory and file, backwards within and across blocks" : "cannot write the archive");
    if (b) ssk_close(b);
    /* the archives without a residual: ssk_residual_frames gives zeros */
    if (ssk_residual_frames(rc->a10, 0, 1, res) == SSK_OK) {
        int zeros = 1;
        for (size_t i = 0; i < per; i++) zeros &= res[i] == 0.0f;
        snprintf(what, sizeof what, "1.0 %s: ssk_residual_frames", rc->name);
        result(zeros, what, zeros ? "zeros" : "not zeros");
    }
    free(got);
    free(skin);
    free(skin10);
    free(res);
    free(mat);
    free(pred);
    ssk_close(a);
}

/* Every proper prefix is TRUNCATED; all of them, or (sample) a stride and every length within
 * 16 bytes of a chunk boundary. */
static void check_prefixes(residual_case *rc, const bytes *data, int sample) {
    size_t bad = 0, tried = 0, first_bad = 0;
    int bad_code = 0;
    size_t at = 12, boundaries[MAX_CHUNKS + 1];
    int nb = 0;
    for (int i = 0; i < rc->f.n; i++) {
        boundaries[nb++] = at;
        at += 12 + rc->f.c[i].data.n;
    }
    for (size_t len = 0; len < data->n; len++) {
        int near = !sample;
        for (int i = 0; i < nb && !near; i++) near = len + 16 >= boundaries[i] && len <= boundaries[i] + 16;
        if (!near && len % 97 != 0 && len + 64 < data->n) continue;
        tried++;
        int code = decode_count(data->p, len, NULL, NULL);
        if (code != SSK_ERR_TRUNCATED && !bad++) {
            first_bad = len;
            bad_code = code;
        }
    }
    char what[128], detail[256];
    snprintf(what, sizeof what, "prefixes %s+residual", rc->label);
    if (bad)
        snprintf(detail, sizeof detail, "%zu of %zu prefixes not TRUNCATED, first of length %zu gave %s", bad, tried,
                 first_bad, ssk_error_name(bad_code));
    else
        snprintf(detail, sizeof detail, "%zu of %zu prefixes tried, all TRUNCATED", tried, data->n);
    result(bad == 0, what, detail);
}

/* ---- one fault each ---------------------------------------------------------------------- */
typedef void (*edit_fn)(residual_case *rc, file *f);

static chunk *rblk(file *f, int b) { return &f->c[find(f, "RBLK", b)]; }

static void e_no_rsdl(residual_case *rc, file *f) { remove_chunk(f, find(f, "RSDL", 0)); }
static void e_no_rblk(residual_case *rc, file *f) { remove_chunk(f, find(f, "RBLK", 1)); }
static void e_rblk_last_missing(residual_case *rc, file *f) { remove_chunk(f, find(f, "RBLK", (int)rc->nblocks - 1)); }
static void e_ancillary_before_rblk(residual_case *rc, file *f) {
    insert_chunk(f, find(f, "RBLK", 0), "teSt", (const uint8_t *)"x", 1);
}
static void e_ancillary_after_rblk(residual_case *rc, file *f) {
    insert_chunk(f, find(f, "RBLK", 0) + 1, "teSt", (const uint8_t *)"x", 1);
}
static void e_ancillary_around_rsdl(residual_case *rc, file *f) {
    insert_chunk(f, find(f, "RSDL", 0) + 1, "teSt", (const uint8_t *)"x", 1);
    insert_chunk(f, find(f, "RSDL", 0), "teSt", (const uint8_t *)"y", 1);
}
static void e_rsdl_at_end(residual_case *rc, file *f) {
    int r = find(f, "RSDL", 0);
    chunk keep = f->c[r];
    memmove(&f->c[r], &f->c[r + 1], (size_t)(f->n - r - 1) * sizeof f->c[0]);
    f->c[f->n - 1] = f->c[f->n - 2];      /* SEND moves up one */
    f->c[f->n - 2] = keep;
}
static void e_rsdl_before_strm(residual_case *rc, file *f) {
    int r = find(f, "RSDL", 0), s = find(f, "STRM", 0);
    chunk t = f->c[r];
    f->c[r] = f->c[s];
    f->c[s] = t;
}
static void e_rsdl_twice(residual_case *rc, file *f) {
    int r = find(f, "RSDL", 0);
    insert_chunk(f, r + 1, "RSDL", f->c[r].data.p, f->c[r].data.n);
}
static void e_rblk_twice(residual_case *rc, file *f) {
    int r = find(f, "RBLK", 0);
    insert_chunk(f, r + 1, "RBLK", f->c[r].data.p, f->c[r].data.n);
}
static void e_rblk_before_fblk(residual_case *rc, file *f) {
    int r = find(f, "RBLK", 0), b = find(f, "FBLK", 0);
    chunk t = f->c[r];
    f->c[r] = f->c[b];
    f->c[b] = t;
}
static void e_rblk_crc(residual_case *rc, file *f) { rblk(f, 1)->bad_crc = 1; }
static void e_rsdl_crc(residual_case *rc, file *f) { f->c[find(f, "RSDL", 0)].bad_crc = 1; }
static void e_rsdl_length(residual_case *rc, file *f) { f->c[find(f, "RSDL", 0)].data.n = 15; }
static void e_rsdl_zero(residual_case *rc, file *f) { set_f64(f->c[find(f, "RSDL", 0)].data.p, 0.0); }
static void e_rsdl_nan(residual_case *rc, file *f) { set_f64(f->c[find(f, "RSDL", 0)].data.p, NAN); }
static void e_rsdl_inf(residual_case *rc, file *f) { set_f64(f->c[find(f, "RSDL", 0)].data.p, INFINITY); }
static void e_rsdl_reserved(residual_case *rc, file *f) { f->c[find(f, "RSDL", 0)].data.p[15] = 1; }
static void e_rblk_short(residual_case *rc, file *f) { rblk(f, 0)->data.n = 23; }
static void e_rblk_first(residual_case *rc, file *f) { set_u32(rblk(f, 1)->data.p, rc->plan[1].first + 1); }
static void e_rblk_frames(residual_case *rc, file *f) { set_u32(rblk(f, 1)->data.p + 4, rc->plan[1].n - 1); }
static void e_rblk_step_big(residual_case *rc, file *f) {
    set_f64(rblk(f, 0)->data.p + 8, nextafter(2 * rc->max_error, INFINITY));
}
static void e_rblk_step_zero(residual_case *rc, file *f) { set_f64(rblk(f, 0)->data.p + 8, 0.0); }
static void e_rblk_step_neg(residual_case *rc, file *f) { set_f64(rblk(f, 0)->data.p + 8, -rc->max_error); }
static void e_rblk_step_nan(residual_case *rc, file *f) { set_f64(rblk(f, 0)->data.p + 8, NAN); }
static void e_rblk_predictor(residual_case *rc, file *f) { rblk(f, 0)->data.p[16] = 3; }
static void e_rblk_spatial(residual_case *rc, file *f) { rblk(f, 0)->data.p[17] = 2; }
static void e_rblk_width(residual_case *rc, file *f) { rblk(f, 0)->data.p[18] = 3; }
static void e_rblk_width_lies(residual_case *rc, file *f) {
    chunk *r = rblk(f, 0);
    r->data.p[19] = r->data.p[19] == 1 ? 2 : 1;   /* the zstd frame's content size no longer matches */
}
static void e_rblk_reserved(residual_case *rc, file *f) { rblk(f, 0)->data.p[23] = 0x80; }
static void e_rblk_trailing(residual_case *rc, file *f) { put_u8(&rblk(f, 0)->data, 0); }
static void e_rblk_garbage(residual_case *rc, file *f) {
    chunk *r = rblk(f, 0);
    for (size_t i = 24 + 12; i < r->data.n; i++) r->data.p[i] ^= 0x5a;
}

/* Replaces block 0's RBLK by one coded from d, which `poke` edits first. */
static void recode_rblk0(residual_case *rc, file *f, unsigned spatial, void (*poke)(int64_t *d, const residual_case *rc)) {
    /* recoded as Predictor 0, so that y (with Spatial 1 the running sum over the entries) is q */
    block_plan bp = rc->plan[0];
    bp.predictor = 0;
    bp.spatial = spatial;
    int64_t *d = residual_ints(rc->q, rc->nv, rc->nframes, &bp);
    poke(d, rc);
    bytes p = rblk_payload(&bp, d, rc->nv);
    chunk *r = rblk(f, 0);
    free(r->data.p);
    r->data = p;
    free(d);
}
/* With Spatial 1: y[c][e][f] = target, y[c][e+1][f] unchanged. */
static void set_y(int64_t *d, const residual_case *rc, int c, uint32_t e, uint32_t f, int64_t target) {
    const size_t n = rc->plan[0].n, at = ((size_t)c * rc->nv + e) * n + f;
    int64_t before = 0;
    for (uint32_t k = 0; k < e; k++) before += d[((size_t)c * rc->nv + k) * n + f];
    const int64_t old = d[at];
    d[at] = target - before;
    d[at + n] += old - d[at];
}
/* plane 0, frame 0: y = 2^28 at entry 0, then the running sum 2^30 + 1 at entry 1 */
static void poke_sum(int64_t *d, const residual_case *rc) {
    set_y(d, rc, 0, 0, 0, 1LL << 28);
    set_y(d, rc, 0, 1, 0, (1LL << 30) + 1);
}
/* plane 0, frame 0: q = 2^28 + 1 at entry 2, then the running sum 2^30 + 1 at entry 10 */
static void poke_q_then_sum(int64_t *d, const residual_case *rc) {
    set_y(d, rc, 0, 2, 0, (1LL << 28) + 1);
    set_y(d, rc, 0, 10, 0, (1LL << 30) + 1);
}
/* plane 2, entry 5, frame 0: q = 2^28 + 1 */
static void poke_q(int64_t *d, const residual_case *rc) { set_y(d, rc, 2, 5, 0, (1LL << 28) + 1); }
/* plane 1, entry 3, frame 1: q = -2^28 exactly (valid) */
static void poke_q_edge(int64_t *d, const residual_case *rc) { set_y(d, rc, 1, 3, 1, -(1LL << 28)); }
/* With Spatial 0: plane 1, entry 4, frame 2: y = 2^30 + 1 */
static void poke_y(int64_t *d, const residual_case *rc) { d[((size_t)rc->nv + 4) * rc->plan[0].n + 2] = (1LL << 30) + 1; }
static void e_sum_bound(residual_case *rc, file *f) { recode_rblk0(rc, f, 1, poke_sum); }
static void e_q_bound(residual_case *rc, file *f) { recode_rblk0(rc, f, 1, poke_q); }
static void e_q_edge(residual_case *rc, file *f) { recode_rblk0(rc, f, 1, poke_q_edge); }
static void e_q_then_sum(residual_case *rc, file *f) { recode_rblk0(rc, f, 1, poke_q_then_sum); }
static void e_y_bound(residual_case *rc, file *f) { recode_rblk0(rc, f, 0, poke_y); }
static void e_minor_0(residual_case *rc, file *f) { f->header[9] = 0; }

/* ---- packed planes (version 1.4) ---- */
static void e_packing_3(residual_case *rc, file *f) { rblk(f, 0)->data.p[21] = 3; }
static void e_packing_8(residual_case *rc, file *f) { rblk(f, 1)->data.p[23] = 8; }
static void e_packing_before_escapes(residual_case *rc, file *f) {
    rblk(f, 0)->data.p[22] = 3;
    set_u32(rblk(f, 0)->data.p + 24, 0xffffffffu);
}
static void e_width_before_packing(residual_case *rc, file *f) {
    rblk(f, 0)->data.p[18] = 3;
    rblk(f, 0)->data.p[21] = 3;
}
static void e_packed_short(residual_case *rc, file *f) { rblk(f, 0)->data.n = 35; }
/* a plane of Packing 0 in a block with Escapes: M of it 1 */
static void e_escapes_unpacked(residual_case *rc, file *f) {
    for (uint32_t b = 0; b < rc->nblocks; b++)
        for (int c = 0; c < 3; c++)
            if (rc->plan[b].packing[c] == 0 && (rc->plan[b].packing[0] || rc->plan[b].packing[1] || rc->plan[b].packing[2])) {
                set_u32(rblk(f, (int)b)->data.p + 24 + 4 * c, 1);
                return;
            }
}
static void e_escapes_beyond(residual_case *rc, file *f) {
    set_u32(rblk(f, 0)->data.p + 24, rc->nv * rc->plan[0].n + 1);
}
static void e_escapes_plus_one(residual_case *rc, file *f) {
    uint8_t *p = rblk(f, 0)->data.p + 24;
    set_u32(p, get_u32(p) + 1);
}
/* a 1.3 payload (byte planes) whose Packing[0] is set: its zstd frame's magic is read as Escapes */
static void e_packing_in_bytes(residual_case *rc, file *f) { rblk(f, 0)->data.p[21] = 1; }

/* Replaces block b's RBLK by one of Predictor 0, the given Spatial and Packing, whose
 * decompressed Data `tamper` edits (and whose d `poke` edits, when not NULL; block 0 only). */
static void recode_block(residual_case *rc, file *f, int b, unsigned spatial, unsigned p0, unsigned p1, unsigned p2,
                         void (*tamper)(uint8_t *, size_t, const plane_info *, uint32_t),
                         void (*poke)(int64_t *d, const residual_case *rc)) {
    block_plan bp = rc->plan[b];
    bp.predictor = 0;
    bp.spatial = spatial;
    bp.packing[0] = p0, bp.packing[1] = p1, bp.packing[2] = p2;
    int64_t *d = residual_ints(rc->q, rc->nv, rc->nframes, &bp);
    if (poke) poke(d, rc);
    g_tamper = tamper;
    bytes p = rblk_payload(&bp, d, rc->nv);
    g_tamper = NULL;
    chunk *r = rblk(f, b);
    free(r->data.p);
    r->data = p;
    free(d);
}
static uint32_t field_of(const uint8_t *data, const plane_info *pi, size_t i) {
    return (data[pi->at + pi->b * i / 8] >> (pi->b * i % 8)) & ((1u << pi->b) - 1);
}
static void set_field(uint8_t *data, const plane_info *pi, size_t i, uint32_t s) {
    uint8_t *byte = data + pi->at + pi->b * i / 8;
    const unsigned sh = pi->b * i % 8, cap = (1u << pi->b) - 1;
    *byte = (uint8_t)((*byte & ~(cap << sh)) | (s << sh));
}
/* the first bit after the last field of the first plane that has one (b N n not a multiple of 8:
 * the last block of worm-100, 5695 vertices x 4 frames) */
static void t_padding(uint8_t *data, size_t n, const plane_info *pi, uint32_t per) {
    for (int c = 0; c < 3; c++)
        if (pi[c].b && (pi[c].b * (size_t)per) % 8) {
            data[pi[c].at + pi[c].b * (size_t)per / 8] |= (uint8_t)(1u << (pi[c].b * (size_t)per % 8));
            return;
        }
    fprintf(stderr, "residual_test: no padding bits to set (N n = %u)\n", per);
}
/* plane 0: its first field below cap becomes an escape (one more than Escapes says) */
static void t_extra_escape(uint8_t *data, size_t n, const plane_info *pi, uint32_t per) {
    for (size_t i = 0; i < per; i++)
        if (field_of(data, &pi[0], i) != (1u << pi[0].b) - 1) {
            set_field(data, &pi[0], i, (1u << pi[0].b) - 1);
            return;
        }
}
/* plane 0: its last escape becomes 0 (one fewer than Escapes says) */
static void t_missing_escape(uint8_t *data, size_t n, const plane_info *pi, uint32_t per) {
    for (size_t i = per; i-- > 0;)
        if (field_of(data, &pi[0], i) == (1u << pi[0].b) - 1) {
            set_field(data, &pi[0], i, 0);
            return;
        }
}
/* plane 0's first escape value x := 2^32 - cap (needs Width 4), or 2^32 - 1 - cap */
static void set_escape0(uint8_t *data, const plane_info *pi, uint32_t x) {
    if (pi[0].w != 4 || pi[0].m == 0) {
        fprintf(stderr, "residual_test: plane 0 has Width %u and %u escapes, not 4 and some\n", pi[0].w, pi[0].m);
        return;
    }
    for (unsigned k = 0; k < 4; k++) data[pi[0].list_at + (size_t)k * pi[0].m] = (uint8_t)(x >> (8 * k));
}
static void t_escape_wraps(uint8_t *data, size_t n, const plane_info *pi, uint32_t per) {
    set_escape0(data, pi, 0xffffffffu - ((1u << pi[0].b) - 1) + 1);
}
static void t_escape_top(uint8_t *data, size_t n, const plane_info *pi, uint32_t per) {
    set_escape0(data, pi, 0xffffffffu - ((1u << pi[0].b) - 1));
}
/* plane 1: every zigzag value in 0..15, 15 included, so that Packing 4 gives escapes of width 0 */
static void poke_nibbles(int64_t *d, const residual_case *rc) {
    const uint32_t n = rc->plan[0].n;
    for (uint32_t e = 0; e < rc->nv; e++)
        for (uint32_t f = 0; f < n; f++) {
            const uint32_t u = (e * 7 + f) % 16;
            d[((size_t)rc->nv + e) * n + f] = (int64_t)(u >> 1) ^ -(int64_t)(u & 1);
        }
}
static void e_padding(residual_case *rc, file *f) { recode_block(rc, f, (int)rc->nblocks - 1, 1, 1, 1, 1, t_padding, NULL); }
static void e_extra_escape(residual_case *rc, file *f) { recode_block(rc, f, 0, 1, 2, 4, 1, t_extra_escape, NULL); }
static void e_missing_escape(residual_case *rc, file *f) { recode_block(rc, f, 0, 0, 4, 2, 0, t_missing_escape, NULL); }
static void e_escape_wraps(residual_case *rc, file *f) { recode_block(rc, f, 0, 0, 4, 4, 4, t_escape_wraps, NULL); }
static void e_escape_top(residual_case *rc, file *f) { recode_block(rc, f, 0, 0, 1, 0, 2, t_escape_top, NULL); }
static void e_escapes_width_0(residual_case *rc, file *f) { recode_block(rc, f, 0, 1, 2, 4, 0, NULL, poke_nibbles); }
static void e_packed_1_2_4(residual_case *rc, file *f) { recode_block(rc, f, 0, 1, 1, 2, 4, NULL, NULL); }
static void e_max_error_2_48(residual_case *rc, file *f) {
    set_f64(f->c[find(f, "RSDL", 0)].data.p, 0x1p48);
    set_f64(rblk(f, 0)->data.p + 8, 0x1p49);
}
static void e_max_error_beyond(residual_case *rc, file *f) {
    set_f64(f->c[find(f, "RSDL", 0)].data.p, nextafter(0x1p48, INFINITY));
}

typedef struct fault {
    const char *what;
    edit_fn edit;
    int code;
    const char *message;    /* a part of the message that names the check, or NULL */
    int finite;             /* valid, and every decoded coordinate must be finite */
    int only;               /* 0: both cases; BYTES: the byte-plane case only; PACKED: the packed one */
    int same;               /* valid, and every frame equals that of the edit with byte planes only */
} fault;
enum { BOTH, BYTES, PACKED };

static const fault FAULTS[] = {
    {"RBLK in a file without RSDL", e_no_rsdl, SSK_ERR_CHUNK_ORDER, "without RSDL"},
    {"FBLK of block 1 not followed by its RBLK", e_no_rblk, SSK_ERR_CHUNK_ORDER, "expected chunk RBLK"},
    {"the last FBLK followed by SEND", e_rblk_last_missing, SSK_ERR_CHUNK_ORDER, "found SEND"},
    {"ancillary chunk between FBLK and RBLK", e_ancillary_before_rblk, SSK_ERR_CHUNK_ORDER, "found ancillary"},
    {"RSDL after the blocks", e_rsdl_at_end, SSK_ERR_CHUNK_ORDER, "without RSDL"},
    {"RSDL before STRM", e_rsdl_before_strm, SSK_ERR_CHUNK_ORDER},
    {"RSDL twice", e_rsdl_twice, SSK_ERR_CHUNK_ORDER},
    {"two RBLKs after one FBLK", e_rblk_twice, SSK_ERR_CHUNK_ORDER},
    {"RBLK before its FBLK", e_rblk_before_fblk, SSK_ERR_CHUNK_ORDER},
    {"RBLK CRC", e_rblk_crc, SSK_ERR_CHECKSUM},
    {"RSDL CRC", e_rsdl_crc, SSK_ERR_CHECKSUM},
    {"RSDL of 15 bytes", e_rsdl_length, SSK_ERR_CORRUPT},
    {"Max_Error 0", e_rsdl_zero, SSK_ERR_CORRUPT},
    {"Max_Error NaN", e_rsdl_nan, SSK_ERR_CORRUPT},
    {"Max_Error infinite", e_rsdl_inf, SSK_ERR_CORRUPT},
    {"RSDL Reserved", e_rsdl_reserved, SSK_ERR_RESERVED},
    {"RBLK of 23 bytes", e_rblk_short, SSK_ERR_CORRUPT},
    {"RBLK First_Frame", e_rblk_first, SSK_ERR_CORRUPT},
    {"RBLK Block_Frames", e_rblk_frames, SSK_ERR_CORRUPT},
    {"Step / 2 > Max_Error by one ulp", e_rblk_step_big, SSK_ERR_CORRUPT, "Step"},
    {"Step 0", e_rblk_step_zero, SSK_ERR_CORRUPT},
    {"Step negative", e_rblk_step_neg, SSK_ERR_CORRUPT},
    {"Step NaN", e_rblk_step_nan, SSK_ERR_CORRUPT},
    {"RBLK Predictor 3", e_rblk_predictor, SSK_ERR_RESERVED},
    {"RBLK Spatial 2", e_rblk_spatial, SSK_ERR_RESERVED},
    {"RBLK Width 3", e_rblk_width, SSK_ERR_CORRUPT},
    {"RBLK Width lies (zstd content size)", e_rblk_width_lies, SSK_ERR_CORRUPT, "declares", 0, BYTES},
    {"RBLK Reserved", e_rblk_reserved, SSK_ERR_RESERVED},
    {"RBLK byte after the zstd frame", e_rblk_trailing, SSK_ERR_CORRUPT},
    {"RBLK zstd garbage", e_rblk_garbage, SSK_ERR_CORRUPT},
    {"running sum 2^30 + 1", e_sum_bound, SSK_ERR_CORRUPT, "running sum"},
    {"|q| = 2^28 + 1", e_q_bound, SSK_ERR_CORRUPT, "exceeds 2^28"},
    {"|q| = 2^28 + 1 at an entry before a running sum 2^30 + 1 (step 2 over the plane comes first)", e_q_then_sum,
     SSK_ERR_CORRUPT, "running sum"},
    {"|q| = 2^28 (valid)", e_q_edge, SSK_OK},
    {"ancillary chunk after an RBLK (valid)", e_ancillary_after_rblk, SSK_OK},
    {"ancillary chunks around RSDL (valid)", e_ancillary_around_rsdl, SSK_OK},
    {"Version_Minor 0 with RSDL (valid: any minor decodes)", e_minor_0, SSK_OK},
    {"Max_Error 2^48, Step 2^49 (valid, every coordinate finite)", e_max_error_2_48, SSK_OK, NULL, 1},
    {"Max_Error beyond 2^48 by one ulp", e_max_error_beyond, SSK_ERR_CORRUPT, "2^48"},
    {"Spatial 0, |y| = 2^30 + 1", e_y_bound, SSK_ERR_CORRUPT, "beyond 2^30"},
    {"Packing 1 in a payload without Escapes (its zstd frame read as Escapes)", e_packing_in_bytes, SSK_ERR_CORRUPT,
     "Escapes", 0, BYTES},
    {"RBLK Packing 3", e_packing_3, SSK_ERR_RESERVED, "Packing", 0, PACKED},
    {"RBLK Packing 8", e_packing_8, SSK_ERR_RESERVED, "Packing", 0, PACKED},
    {"RBLK Packing 3 before Escapes beyond N n (Packing first)", e_packing_before_escapes, SSK_ERR_RESERVED, "Packing", 0,
     PACKED},
    {"RBLK Width 3 before Packing 3 (Width first)", e_width_before_packing, SSK_ERR_CORRUPT, "Width", 0, PACKED},
    {"packed RBLK of 35 bytes", e_packed_short, SSK_ERR_CORRUPT, "with Escapes", 0, PACKED},
    {"Escapes 1 for a plane of Packing 0", e_escapes_unpacked, SSK_ERR_CORRUPT, "Packing 0 and Escapes", 0, PACKED},
    {"Escapes N n + 1", e_escapes_beyond, SSK_ERR_CORRUPT, "more than its N n", 0, PACKED},
    {"Escapes one more (the zstd content size)", e_escapes_plus_one, SSK_ERR_CORRUPT, NULL, 0, PACKED},
    {"a padding bit after the last field set", e_padding, SSK_ERR_CORRUPT, "after the last field", 0, PACKED},
    {"one escape field more than Escapes", e_extra_escape, SSK_ERR_CORRUPT, "more escape fields", 0, PACKED},
    {"one escape field fewer than Escapes", e_missing_escape, SSK_ERR_CORRUPT, "its Escapes says", 0, PACKED},
    {"cap + x = 2^32", e_escape_wraps, SSK_ERR_CORRUPT, "beyond 2^32 - 1", 0, PACKED},
    {"cap + x = 2^32 - 1 (then |y| = 2^31, beyond 2^30)", e_escape_top, SSK_ERR_CORRUPT, "beyond 2^30", 0, PACKED},
    {"a packed plane of Width 0 with escapes (valid, equal to byte planes)", e_escapes_width_0, SSK_OK, NULL, 0, PACKED,
     1},
    {"Packing 1, 2, 4 with Spatial 1 (valid, equal to byte planes)", e_packed_1_2_4, SSK_OK, NULL, 0, PACKED, 1},
};

/* Every frame of d (memory) into *out, malloc'ed; the code. */
static int decode_all(const bytes *d, float **out, size_t *floats) {
    ssk_archive *a;
    *out = NULL;
    int rc = ssk_open_memory(d->p, d->n, NULL, &a);
    if (rc) return rc;
    *floats = (size_t)3 * ssk_vertex_count(a) * ssk_frame_count(a);
    *out = malloc(sizeof(float) * (*floats ? *floats : 1));
    rc = ssk_decode_frames(a, 0, ssk_frame_count(a), *out);
    ssk_close(a);
    return rc;
}

static void check_faults(residual_case *rc) {
    for (size_t i = 0; i < sizeof FAULTS / sizeof FAULTS[0]; i++) {
        if (FAULTS[i].only == (rc->packed ? BYTES : PACKED)) continue;
        file f;
        copy_file(&rc->f, &f);
        FAULTS[i].edit(rc, &f);
        bytes d = serialize(&f);
        size_t nonfinite = 0;
        int code = decode_count(d.p, d.n, NULL, &nonfinite);
        int ok = code == FAULTS[i].code && (!FAULTS[i].message || strstr(ssk_error_message(), FAULTS[i].message)) &&
                 (!FAULTS[i].finite || nonfinite == 0);
        int same = 1;
        if (ok && FAULTS[i].same) {
            /* the same edit with byte planes: the same frames, bit for bit */
            file g;
            copy_file(&rc->f, &g);
            g_bytes_only = 1;
            FAULTS[i].edit(rc, &g);
            g_bytes_only = 0;
            bytes e = serialize(&g);
            float *x = NULL, *y = NULL;
            size_t nx = 0, ny = 0;
            same = decode_all(&d, &x, &nx) == SSK_OK && decode_all(&e, &y, &ny) == SSK_OK && nx == ny &&
                   memcmp(x, y, nx * sizeof(float)) == 0 && e.n != d.n;
            free(x);
            free(y);
            free(e.p);
            free_file(&g);
            ok = same;
        }
        char what[160], detail[512];
        snprintf(what, sizeof what, "%s %s: %s", FAULTS[i].code ? "invalid" : "valid", rc->label, FAULTS[i].what);
        snprintf(detail, sizeof detail, "%s%s%s", code == FAULTS[i].code ? "" : "expected ",
                 code == FAULTS[i].code ? "" : ssk_error_name(FAULTS[i].code), code == FAULTS[i].code ? "" : ", got ");
        size_t len = strlen(detail);
        snprintf(detail + len, sizeof detail - len, "%s", code ? ssk_error_message() : "OK");
        if (FAULTS[i].finite) {
            len = strlen(detail);
            snprintf(detail + len, sizeof detail - len, ", %zu coordinates not finite", nonfinite);
        }
        if (FAULTS[i].same) {
            len = strlen(detail);
            snprintf(detail + len, sizeof detail - len, ", %s", same ? "frames equal to byte planes'" :
                     "frames differ from byte planes' (or the payloads do not)");
        }
        result(ok, what, detail);
        free(d.p);
        free_file(&f);
    }
    /* the caller's limit on decompressed bytes reaches the RBLK (the other zstd frames are smaller) */
    bytes d = serialize(&rc->f);
    ssk_limits lim;
    ssk_limits_default(&lim);
    lim.max_decompressed = 100000;
    int code = decode_count(d.p, d.n, &lim, NULL);
    char what[160];
    snprintf(what, sizeof what, "invalid %s: RBLK beyond the caller's max_decompressed", rc->label);
    result(code == SSK_ERR_LIMIT && strstr(ssk_error_message(), "RBLK"), what, ssk_error_message());
    free(d.p);
}

int main(int argc, char **argv) {
    if (argc < 2 || argc > 3) {
        fprintf(stderr, "usage: ssk-residual-test VECTORS_DIR [OUT_DIR]\n");
        return 2;
    }
    const char *out_dir = argc == 3 ? argv[2] : "/tmp";
    static const char *const NAMES[] = {"sibernetic-split", "worm-100", "worm-scaled"};
    for (size_t j = 0; j < 2 * sizeof NAMES / sizeof NAMES[0]; j++) {
        const size_t i = j % (sizeof NAMES / sizeof NAMES[0]);
        residual_case rc;
        if (build_case(&rc, argv[1], NAMES[i], (uint32_t)i, j >= sizeof NAMES / sizeof NAMES[0]) != 0) {
            result(0, NAMES[i], "cannot read or open the 1.0 vector");
            free_case(&rc);
            continue;
        }
        bytes data = serialize(&rc.f);
        check_values(&rc, &data, out_dir);
        check_prefixes(&rc, &data, i != 0);
        if (strcmp(NAMES[i], "worm-100") == 0) check_faults(&rc);
        free(data.p);
        free_case(&rc);
    }
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
