/* skinning.c - linear blend skinning (spec section 10, step 6): float32 (ssk__skin), and
 * float64 (ssk__skin64, with the weights W / W_max in float64 that residual.c prepares) for the
 * prediction of a file with a residual layer and of its particle groups (section 16.3).
 *
 * Takes the per-bone affine matrices M_j = [A_j | t_j - A_j p_j] (float32, the same ones
 * ssk_bone_matrices returns) and the rig; gives v'_i = sum_k (W_k / W_max) M_{J_k} [v_i; 1]
 * ("MAY compute step 6 in float32 with the products and sums in any order").
 *
 * Layout for speed (built once at open, ssk__skin_plan). Each vertex's nonzero influences are
 * merged per bone and sorted by bone: its key. Vertices are then split into
 *  - runs: at least RUN_MIN consecutive vertices (in vertex order) with the same key; simulation
 *    meshes are mostly made of these (the OpenWorm rig: 31 runs for 5,695 vertices);
 *  - groups: the other vertices, sorted by key; keys shared by at least GROUP_MIN of them;
 *  - the rest, one vertex at a time.
 * Runs and groups are stored structure-of-arrays (x, y, z, one weight plane per influence)
 * padded to LANES entries, so the frame loop handles LANES vertices at once with the bones'
 * matrices in registers; runs write their output in place, groups through a scratch buffer.
 * The vector code uses GCC/Clang vector extensions; on x86-64 an AVX2 clone is picked at run
 * time (no FMA contraction, so both clones give the same bits).
 */
#include "internal.h"

#include <stdlib.h>
#include <string.h>

#define LANES 8
#ifndef SSK_RUN_MIN           /* overridable to test the group and single-vertex paths */
#define SSK_RUN_MIN 16
#endif
#ifndef SSK_GROUP_MIN
#define SSK_GROUP_MIN 8
#endif
#define RUN_MIN SSK_RUN_MIN
#define GROUP_MIN SSK_GROUP_MIN

typedef struct block {
    uint32_t start;      /* first entry (multiple of LANES) */
    uint32_t count;      /* vertices */
    uint32_t padded;     /* count rounded up to LANES */
    uint32_t woff;       /* weights: c planes of `padded` floats at w + woff */
    uint32_t c;          /* influences (bones) */
    uint32_t first;      /* runs: first vertex; groups: unused */
    uint16_t joints[8];
} block;

struct ssk_skin_plan {
    uint32_t nruns, ngroups;
    block *blocks;             /* runs, then groups */
    float *x, *y, *z, *w;      /* entries; weights per block */
    uint32_t *idx;             /* groups: vertex of each entry */
    float *ox, *oy, *oz;       /* groups: per-frame scratch, one per entry */
    /* single vertices: CSR over merged influences */
    uint32_t nsmall;
    uint32_t *small_v, *small_start;
    uint16_t *small_j;
    float *small_w;
};

typedef struct vkey {     /* 40 bytes per vertex while the plan is built */
    uint32_t v;
    uint16_t c;
    uint16_t j[8];
    uint16_t q[8];       /* merged quantized weights (their sum is W_max <= 65535) */
} vkey;

static int same_key(const vkey *a, const vkey *b) {
    return a->c == b->c && memcmp(a->j, b->j, a->c * sizeof a->j[0]) == 0;
}

static int cmp_key(const void *pa, const void *pb) {
    const vkey *a = (const vkey *)pa, *b = (const vkey *)pb;
    if (a->c != b->c) return a->c < b->c ? -1 : 1;
    for (uint32_t k = 0; k < a->c; k++)
        if (a->j[k] != b->j[k]) return a->j[k] < b->j[k] ? -1 : 1;
    return a->v < b->v ? -1 : a->v > b->v;
}

void ssk__skin_plan_free(struct ssk_skin_plan *p) {
    if (!p) return;
    free(p->blocks);
    free(p->x);
    free(p->y);
    free(p->z);
    free(p->w);
    free(p->idx);
    free(p->ox);
    free(p->oy);
    free(p->oz);
    free(p->small_v);
    free(p->small_start);
    free(p->small_j);
    free(p->small_w);
    free(p);
}

static uint32_t pad(uint32_t n) { return (n + LANES - 1) / LANES * LANES; }

/* Copies `count` vertices (keys[0..count)) into block b at entry `at`, weights at `wat`. */
static void fill(struct ssk_skin_plan *p, const ssk_archive *a, block *b, const vkey *keys, uint32_t count,
                 uint32_t at, uint32_t wat) {
    const double wmax = a->wmax;
    b->start = at;
    b->count = count;
    b->padded = pad(count);
    b->woff = wat;
    b->c = keys[0].c;
    memcpy(b->joints, keys[0].j, sizeof b->joints);
    for (uint32_t i = 0; i < count; i++) {
        uint32_t v = keys[i].v;
        p->x[at + i] = a->rest[3 * (size_t)v];
        p->y[at + i] = a->rest[3 * (size_t)v + 1];
        p->z[at + i] = a->rest[3 * (size_t)v + 2];
        for (uint32_t q = 0; q < b->c; q++) p->w[wat + q * b->padded + i] = (float)(keys[i].q[q] / wmax);
    }
}

/* Each vertex's key: its nonzero influences merged per bone, sorted by bone. */
static void vertex_keys(const ssk_archive *a, vkey *keys) {
    const uint32_t n = a->n, k = a->k;
    for (uint32_t i = 0; i < n; i++) {
        vkey *key = &keys[i];
        memset(key, 0, sizeof *key);
        key->v = i;
        for (uint32_t e = 0; e < k; e++) {
            uint32_t q = a->wq[(size_t)i * k + e];
            uint16_t j = a->joints[(size_t)i * k + e];
            if (!q) continue;
            uint32_t at = 0;
            while (at < key->c && key->j[at] < j) at++;
            if (at < key->c && key->j[at] == j) {
                key->q[at] = (uint16_t)(key->q[at] + q);
                continue;
            }
            memmove(key->j + at + 1, key->j + at, (key->c - at) * sizeof key->j[0]);
            memmove(key->q + at + 1, key->q + at, (key->c - at) * sizeof key->q[0]);
            key->j[at] = j;
            key->q[at] = (uint16_t)q;
            key->c++;
        }
    }
}

/* What the plan holds, counted before anything is allocated. */
typedef struct plan_size {
    uint32_t nruns, ngroups;       /* for the block array; fill_runs and fill_groups set the plan's */
    size_t entries, weights;       /* padded entries and weights of runs and groups */
    size_t small, small_inf;       /* single vertices and their influences */
} plan_size;

/* Runs, in vertex order: marks their vertices in in_run and counts them into *sz. */
static void count_runs(const vkey *keys, uint32_t n, uint8_t *in_run, plan_size *sz) {
    for (uint32_t s = 0, e; s < n; s = e) {
        for (e = s + 1; e < n && same_key(&keys[e], &keys[s]); e++) {
        }
        if (e - s >= RUN_MIN) {
            sz->nruns++;
            sz->entries += pad(e - s);
            sz->weights += (size_t)pad(e - s) * keys[s].c;
            memset(in_run + s, 1, e - s);
        }
    }
}

/* The other vertices, sorted by key: groups (keys shared by >= GROUP_MIN) and single vertices. */
static void count_groups(const vkey *others, uint32_t rest, plan_size *sz) {
    for (uint32_t s = 0, e; s < rest; s = e) {
        for (e = s + 1; e < rest && same_key(&others[e], &others[s]); e++) {
        }
        if (e - s >= GROUP_MIN) {
            sz->ngroups++;
            sz->entries += pad(e - s);
            sz->weights += (size_t)pad(e - s) * others[s].c;
        } else {
            sz->small += e - s;
            for (uint32_t i = s; i < e; i++) sz->small_inf += others[i].c;
        }
    }
}

static int plan_alloc(struct ssk_skin_plan *p, const plan_size *sz) {
    if (sz->entries > 0xffffffffu || sz->weights > 0xffffffffu) return 0;
    const size_t entries = sz->entries, small = sz->small, small_inf = sz->small_inf;
    p->blocks = (block *)malloc(((size_t)sz->nruns + sz->ngroups + 1) * sizeof(block));
    p->x = (float *)calloc(entries + 1, sizeof(float));
    p->y = (float *)calloc(entries + 1, sizeof(float));
    p->z = (float *)calloc(entries + 1, sizeof(float));
    p->w = (float *)calloc(sz->weights + 1, sizeof(float));
    p->idx = (uint32_t *)malloc((entries + 1) * sizeof(uint32_t));
    p->ox = (float *)malloc((entries + 1) * sizeof(float));
    p->oy = (float *)malloc((entries + 1) * sizeof(float));
    p->oz = (float *)malloc((entries + 1) * sizeof(float));
    p->small_v = (uint32_t *)malloc((small + 1) * sizeof(uint32_t));
    p->small_start = (uint32_t *)malloc((small + 1) * sizeof(uint32_t));
    p->small_j = (uint16_t *)malloc((small_inf + 1) * sizeof(uint16_t));
    p->small_w = (float *)malloc((small_inf + 1) * sizeof(float));
    return p->blocks && p->x && p->y && p->z && p->w && p->idx && p->ox && p->oy && p->oz && p->small_v &&
           p->small_start && p->small_j && p->small_w;
}

/* Where the next block's entries and weights go. */
typedef struct plan_cursor {
    uint32_t nb, at, wat;
} plan_cursor;

/* Runs: consecutive vertices with the same key (keys[0..nr) are the run vertices in order). Two
 * adjacent runs of different keys were counted as one split above, so nruns is set here. */
static void fill_runs(struct ssk_skin_plan *p, const ssk_archive *a, const vkey *keys, uint32_t nr,
                      plan_cursor *cur) {
    for (uint32_t s = 0, e; s < nr; s = e) {
        for (e = s + 1; e < nr && keys[e].v == keys[e - 1].v + 1 && same_key(&keys[e], &keys[s]); e++) {
        }
        block *b = &p->blocks[cur->nb++];
        fill(p, a, b, keys + s, e - s, cur->at, cur->wat);
        b->first = keys[s].v;
        for (uint32_t i = 0; i < b->padded; i++) p->idx[cur->at + i] = 0xffffffffu;
        cur->at += b->padded;
        cur->wat += b->c * b->padded;
    }
    p->nruns = cur->nb;
}

/* Groups and single vertices, from the other vertices sorted by key. */
static void fill_groups(struct ssk_skin_plan *p, const ssk_archive *a, const vkey *others, uint32_t rest,
                        plan_cursor *cur) {
    const double wmax = a->wmax;
    uint32_t sv = 0, si = 0;
    for (uint32_t s = 0, e; s < rest; s = e) {
        for (e = s + 1; e < rest && same_key(&others[e], &others[s]); e++) {
        }
        if (e - s < GROUP_MIN) {
            for (uint32_t i = s; i < e; i++) {
                p->small_v[sv] = others[i].v;
                p->small_start[sv++] = si;
                for (uint32_t q = 0; q < others[i].c; q++) {
                    p->small_j[si] = others[i].j[q];
                    p->small_w[si++] = (float)(others[i].q[q] / wmax);
                }
            }
            continue;
        }
        block *b = &p->blocks[cur->nb++];
        fill(p, a, b, others + s, e - s, cur->at, cur->wat);
        b->first = 0;
        for (uint32_t i = 0; i < b->padded; i++) p->idx[cur->at + i] = i < e - s ? others[s + i].v : 0xffffffffu;
        cur->at += b->padded;
        cur->wat += b->c * b->padded;
    }
    p->ngroups = cur->nb - p->nruns;
    p->nsmall = sv;
    p->small_start[sv] = si;
}

int ssk__skin_plan(ssk_archive *a) {
    const uint32_t n = a->n;
    vkey *keys = (vkey *)malloc((size_t)n * sizeof *keys), *others = NULL;
    uint8_t *in_run = (uint8_t *)calloc(n ? n : 1, 1);
    struct ssk_skin_plan *p = (struct ssk_skin_plan *)calloc(1, sizeof *p);
    plan_size sz = {0};
    if (!keys || !in_run || !p) goto oom;
    vertex_keys(a, keys);
    count_runs(keys, n, in_run, &sz);
    /* the other vertices, by key (a copy, then the runs' keys compacted to the front) */
    uint32_t rest = 0;
    for (uint32_t i = 0; i < n; i++) rest += !in_run[i];
    others = (vkey *)malloc((size_t)(rest ? rest : 1) * sizeof *others);
    if (!others) goto oom;
    uint32_t nr = 0, no = 0;
    for (uint32_t i = 0; i < n; i++) {
        if (in_run[i]) keys[nr++] = keys[i];          /* nr <= i: reads ahead of writes */
        else others[no++] = keys[i];
    }
    qsort(others, rest, sizeof *others, cmp_key);
    count_groups(others, rest, &sz);
    if (!plan_alloc(p, &sz)) goto oom;
    plan_cursor cur = {0, 0, 0};
    fill_runs(p, a, keys, nr, &cur);
    fill_groups(p, a, others, rest, &cur);
    free(keys);
    free(others);
    free(in_run);
    a->plan = p;
    return SSK_OK;
oom:
    free(keys);
    free(others);
    free(in_run);
    ssk__skin_plan_free(p);
    return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the skinning plan");
}

typedef float v8 __attribute__((vector_size(32)));
typedef int32_t v8i __attribute__((vector_size(32)));

/* Two-input shuffle of 8 floats: lane i of the result is lane m_i of the concatenation a:b. */
#if defined(__clang__)
#define SHUF(a, b, m0, m1, m2, m3, m4, m5, m6, m7) __builtin_shufflevector(a, b, m0, m1, m2, m3, m4, m5, m6, m7)
#else
#define SHUF(a, b, m0, m1, m2, m3, m4, m5, m6, m7) __builtin_shuffle(a, b, (v8i){m0, m1, m2, m3, m4, m5, m6, m7})
#endif

#if defined(__x86_64__) && defined(__has_attribute)
#if __has_attribute(target_clones) && !defined(__SANITIZE_ADDRESS__) && !defined(SSK_NO_CLONES)
#define SSK_CLONES __attribute__((target_clones("avx2", "default")))
#endif
#endif
#ifndef SSK_CLONES
#define SSK_CLONES
#endif

/* Runs write interleaved xyz straight into out; groups write the scratch ox/oy/oz. */
SSK_CLONES
static void skin_blocks(const struct ssk_skin_plan *p, const float *mat, float *out) {
    const uint32_t nb = p->nruns + p->ngroups;
    for (uint32_t bi = 0; bi < nb; bi++) {
        const block *b = &p->blocks[bi];
        const uint32_t at = b->start;
        const float *ws = p->w + b->woff;
        const int run = bi < p->nruns;
        for (uint32_t e = 0; e < b->padded; e += LANES) {
            v8 X, Y, Z, OX = {0}, OY = {0}, OZ = {0};
            memcpy(&X, p->x + at + e, sizeof X);
            memcpy(&Y, p->y + at + e, sizeof Y);
            memcpy(&Z, p->z + at + e, sizeof Z);
            for (uint32_t q = 0; q < b->c; q++) {
                const float *m = mat + 12 * (size_t)b->joints[q];
                v8 W;
                memcpy(&W, ws + (size_t)q * b->padded + e, sizeof W);
                OX += W * (m[0] * X + m[1] * Y + m[2] * Z + m[3]);
                OY += W * (m[4] * X + m[5] * Y + m[6] * Z + m[7]);
                OZ += W * (m[8] * X + m[9] * Y + m[10] * Z + m[11]);
            }
            if (!run) {
                memcpy(p->ox + at + e, &OX, sizeof OX);
                memcpy(p->oy + at + e, &OY, sizeof OY);
                memcpy(p->oz + at + e, &OZ, sizeof OZ);
                continue;
            }
            float *o = out + 3 * ((size_t)b->first + e);
            if (b->count - e >= LANES) {
                /* interleave x, y, z of 8 vertices into 24 floats (3 x 8 transpose) */
                v8 t0 = SHUF(OX, OY, 0, 8, 0, 1, 9, 1, 2, 10);
                v8 t1 = SHUF(OX, OY, 2, 3, 11, 3, 4, 12, 4, 5);
                v8 t2 = SHUF(OX, OY, 13, 5, 6, 14, 6, 7, 15, 7);
                v8 r0 = SHUF(t0, OZ, 0, 1, 8, 3, 4, 9, 6, 7);
                v8 r1 = SHUF(t1, OZ, 10, 1, 2, 11, 4, 5, 12, 7);
                v8 r2 = SHUF(t2, OZ, 0, 13, 2, 3, 14, 5, 6, 15);
                memcpy(o, &r0, sizeof r0);
                memcpy(o + 8, &r1, sizeof r1);
                memcpy(o + 16, &r2, sizeof r2);
            } else {
                for (uint32_t l = 0; l < b->count - e; l++) {
                    o[3 * l] = OX[l];
                    o[3 * l + 1] = OY[l];
                    o[3 * l + 2] = OZ[l];
                }
            }
        }
    }
}

void ssk__skin(const ssk_archive *a, const float *mat, float *out) {
    const struct ssk_skin_plan *p = a->plan;
    skin_blocks(p, mat, out);
    /* groups: scratch to vertex positions */
    for (uint32_t g = p->nruns; g < p->nruns + p->ngroups; g++) {
        const block *b = &p->blocks[g];
        for (uint32_t e = b->start; e < b->start + b->count; e++) {
            float *o = out + 3 * (size_t)p->idx[e];
            o[0] = p->ox[e];
            o[1] = p->oy[e];
            o[2] = p->oz[e];
        }
    }
    /* single vertices */
    for (uint32_t s = 0; s < p->nsmall; s++) {
        const uint32_t v = p->small_v[s];
        const float x = a->rest[3 * (size_t)v], y = a->rest[3 * (size_t)v + 1], z = a->rest[3 * (size_t)v + 2];
        float sx = 0, sy = 0, sz = 0;
        for (uint32_t e = p->small_start[s]; e < p->small_start[s + 1]; e++) {
            const float *m = mat + 12 * (size_t)p->small_j[e], w = p->small_w[e];
            sx += w * (m[0] * x + m[1] * y + m[2] * z + m[3]);
            sy += w * (m[4] * x + m[5] * y + m[6] * z + m[7]);
            sz += w * (m[8] * x + m[9] * y + m[10] * z + m[11]);
        }
        float *o = out + 3 * (size_t)v;
        o[0] = sx;
        o[1] = sy;
        o[2] = sz;
    }
}

/* Step 6 in float64, the prediction P of a file with a residual layer (and of a particle group,
 * section 16.3): "it MUST be computed in float64 (or better), the products and sums in any order"
 * (within tau_r of the exact P). mat64 holds the float64 matrices [A_j | t_j - A_j p_j]; out is
 * [n][3] in point order. */
void ssk__skin64(const float *rest, uint32_t n, uint32_t k, const uint16_t *joints, const double *w64,
                 const double *mat64, double *out) {
    for (uint32_t i = 0; i < n; i++) {
        const double x = rest[3 * (size_t)i], y = rest[3 * (size_t)i + 1], z = rest[3 * (size_t)i + 2];
        double sx = 0, sy = 0, sz = 0;
        for (uint32_t e = 0; e < k; e++) {
            const double w = w64[(size_t)i * k + e];        /* W_k / W_max */
            if (w == 0) continue;                           /* a zero weight adds exactly 0 */
            const double *m = mat64 + 12 * (size_t)joints[(size_t)i * k + e];
            sx += w * (m[0] * x + m[1] * y + m[2] * z + m[3]);
            sy += w * (m[4] * x + m[5] * y + m[6] * z + m[7]);
            sz += w * (m[8] * x + m[9] * y + m[10] * z + m[11]);
        }
        out[3 * (size_t)i] = sx;
        out[3 * (size_t)i + 1] = sy;
        out[3 * (size_t)i + 2] = sz;
    }
}
