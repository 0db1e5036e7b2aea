/* skinning.c - linear blend skinning (spec section 10, step 6), float32.
 *
 * Takes the per-bone affine matrices M_j = [A_j | t_j - A_j p_j] (float32, the same ones
 * ssk_bone_matrices returns) and the rig; gives v'_i = sum_k (W_k / W_max) M_{J_k} [v_i; 1]
 * ("MAY compute step 6 in float32 with the products and sums in any order").
 *
 * Layout for speed (built once at open, ssk__skin_plan): each vertex's nonzero influences are
 * merged per bone and sorted by bone; vertices with the same set of bones form a group, stored
 * structure-of-arrays (x, y, z, one weight plane per influence) padded to 8 entries, so that
 * the frame loop runs over 8 vertices at once with the bones' matrices held in registers.
 * Groups of fewer than 8 vertices go to a per-vertex loop. The vector code uses GCC/Clang
 * vector extensions; on x86-64 an AVX2 clone is picked at run time (no FMA contraction, so
 * both clones give the same bits).
 */
#include "internal.h"

#include <stdlib.h>
#include <string.h>

#define LANES 8
#define SMALL_GROUP 8

typedef struct group {
    uint32_t start;      /* first entry (multiple of LANES) */
    uint32_t count;      /* vertices */
    uint32_t padded;     /* count rounded up to LANES */
    uint32_t woff;       /* weights: c planes of `padded` floats at w + woff */
    uint32_t c;          /* influences (bones) */
    uint16_t joints[8];
} group;

struct ssk_skin_plan {
    uint32_t ngroups;
    group *groups;
    float *x, *y, *z, *w;      /* entries; weights per group */
    uint32_t *idx;             /* vertex of each entry */
    float *ox, *oy, *oz;       /* per-frame scratch: group entries, then small-group vertices */
    uint32_t *pos;             /* [N]: scratch index of each vertex */
    uint32_t small_base;       /* scratch index of the first small-group vertex */
    /* vertices of small groups: CSR over merged influences */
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

static int cmp_key(const void *pa, const void *pb) {
    const vkey *a = (const vkey *)pa, *b = (const vkey *)pb;
    if (a->c != b->c) return a->c < b->c ? -1 : 1;
    for (uint32_t k = 0; k < a->c; k++)
        if (a->j[k] != b->j[k]) return a->j[k] < b->j[k] ? -1 : 1;
    return a->v < b->v ? -1 : a->v > b->v;
}

void ssk__skin_plan_free(struct ssk_skin_plan *p) {
    if (!p) return;
    free(p->groups);
    free(p->x);
    free(p->y);
    free(p->z);
    free(p->w);
    free(p->idx);
    free(p->ox);
    free(p->oy);
    free(p->oz);
    free(p->pos);
    free(p->small_v);
    free(p->small_start);
    free(p->small_j);
    free(p->small_w);
    free(p);
}

int ssk__skin_plan(ssk_archive *a) {
    const uint32_t n = a->n, k = a->k;
    vkey *keys = (vkey *)malloc((size_t)n * sizeof *keys);
    struct ssk_skin_plan *p = (struct ssk_skin_plan *)calloc(1, sizeof *p);
    if (!keys || !p) goto oom;
    for (uint32_t i = 0; i < n; i++) {
        vkey *key = &keys[i];
        key->v = i;
        key->c = 0;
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
    qsort(keys, n, sizeof *keys, cmp_key);
    /* count groups and entries */
    size_t entries = 0, weights = 0, small = 0, small_inf = 0;
    uint32_t ngroups = 0;
    for (uint32_t s = 0, e; s < n; s = e) {
        for (e = s + 1; e < n && keys[e].c == keys[s].c && memcmp(keys[e].j, keys[s].j, keys[s].c * 2) == 0; e++) {
        }
        uint32_t cnt = e - s;
        if (cnt < SMALL_GROUP) {
            small += cnt;
            small_inf += (size_t)cnt * keys[s].c;
        } else {
            size_t padded = (cnt + LANES - 1) / LANES * LANES;
            entries += padded;
            weights += padded * keys[s].c;
            ngroups++;
        }
    }
    if (entries > 0xffffffffu || weights > 0xffffffffu) goto oom;
    p->ngroups = ngroups;
    p->groups = (group *)malloc((ngroups ? ngroups : 1) * sizeof(group));
    p->x = (float *)calloc(entries + 1, sizeof(float));
    p->y = (float *)calloc(entries + 1, sizeof(float));
    p->z = (float *)calloc(entries + 1, sizeof(float));
    p->w = (float *)calloc(weights + 1, sizeof(float));
    p->idx = (uint32_t *)malloc((entries + 1) * sizeof(uint32_t));
    p->ox = (float *)malloc((entries + small + 1) * sizeof(float));
    p->oy = (float *)malloc((entries + small + 1) * sizeof(float));
    p->oz = (float *)malloc((entries + small + 1) * sizeof(float));
    p->pos = (uint32_t *)malloc(((size_t)n + 1) * sizeof(uint32_t));
    p->small_base = (uint32_t)entries;
    p->small_v = (uint32_t *)malloc((small + 1) * sizeof(uint32_t));
    p->small_start = (uint32_t *)malloc((small + 1) * sizeof(uint32_t));
    p->small_j = (uint16_t *)malloc((small_inf + 1) * sizeof(uint16_t));
    p->small_w = (float *)malloc((small_inf + 1) * sizeof(float));
    if (!p->groups || !p->x || !p->ox || !p->oy || !p->oz || !p->pos || !p->y || !p->z || !p->w || !p->idx || !p->small_v || !p->small_start ||
        !p->small_j || !p->small_w)
        goto oom;
    const double wmax = a->wmax;
    uint32_t g = 0, at = 0, wat = 0, sv = 0, si = 0;
    for (uint32_t s = 0, e; s < n; s = e) {
        for (e = s + 1; e < n && keys[e].c == keys[s].c && memcmp(keys[e].j, keys[s].j, keys[s].c * 2) == 0; e++) {
        }
        uint32_t cnt = e - s, c = keys[s].c;
        if (cnt < SMALL_GROUP) {
            for (uint32_t i = s; i < e; i++) {
                p->pos[keys[i].v] = (uint32_t)entries + sv;
                p->small_v[sv] = keys[i].v;
                p->small_start[sv++] = si;
                for (uint32_t q = 0; q < c; q++) {
                    p->small_j[si] = keys[i].j[q];
                    p->small_w[si++] = (float)(keys[i].q[q] / wmax);
                }
            }
            continue;
        }
        group *gr = &p->groups[g++];
        gr->start = at;
        gr->count = cnt;
        gr->padded = (cnt + LANES - 1) / LANES * LANES;
        gr->woff = wat;
        gr->c = c;
        memcpy(gr->joints, keys[s].j, sizeof gr->joints);
        for (uint32_t i = 0; i < gr->padded; i++) {
            uint32_t v = i < cnt ? keys[s + i].v : 0xffffffffu;
            p->idx[at + i] = v;
            if (i < cnt) {
                p->pos[v] = at + i;
                p->x[at + i] = a->rest[3 * (size_t)v];
                p->y[at + i] = a->rest[3 * (size_t)v + 1];
                p->z[at + i] = a->rest[3 * (size_t)v + 2];
                for (uint32_t q = 0; q < c; q++) p->w[wat + q * gr->padded + i] = (float)(keys[s + i].q[q] / wmax);
            }
        }
        at += gr->padded;
        wat += c * gr->padded;
    }
    p->nsmall = sv;
    p->small_start[sv] = si;
    free(keys);
    a->plan = p;
    return SSK_OK;
oom:
    free(keys);
    ssk__skin_plan_free(p);
    return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the skinning plan");
}

typedef float v8 __attribute__((vector_size(32)));

#if defined(__x86_64__) && defined(__has_attribute)
#if __has_attribute(target_clones) && !defined(__SANITIZE_ADDRESS__) && !defined(SSK_NO_CLONES)
#define SSK_CLONES __attribute__((target_clones("avx2", "default")))
#endif
#endif
#ifndef SSK_CLONES
#define SSK_CLONES
#endif

SSK_CLONES
static void skin_groups(const struct ssk_skin_plan *p, const float *mat, float *ox, float *oy, float *oz) {
    for (uint32_t g = 0; g < p->ngroups; g++) {
        const group *gr = &p->groups[g];
        const uint32_t at = gr->start;
        const float *ws = p->w + gr->woff;
        for (uint32_t e = 0; e < gr->padded; e += LANES) {
            v8 X, Y, Z, OX = {0}, OY = {0}, OZ = {0};
            memcpy(&X, p->x + at + e, sizeof X);
            memcpy(&Y, p->y + at + e, sizeof Y);
            memcpy(&Z, p->z + at + e, sizeof Z);
            for (uint32_t q = 0; q < gr->c; q++) {
                const float *m = mat + 12 * (size_t)gr->joints[q];
                v8 W;
                memcpy(&W, ws + (size_t)q * gr->padded + e, sizeof W);
                OX += W * (m[0] * X + m[1] * Y + m[2] * Z + m[3]);
                OY += W * (m[4] * X + m[5] * Y + m[6] * Z + m[7]);
                OZ += W * (m[8] * X + m[9] * Y + m[10] * Z + m[11]);
            }
            memcpy(ox + at + e, &OX, sizeof OX);
            memcpy(oy + at + e, &OY, sizeof OY);
            memcpy(oz + at + e, &OZ, sizeof OZ);
        }
    }
}

void ssk__skin(const ssk_archive *a, const float *mat, float *out) {
    const struct ssk_skin_plan *p = a->plan;
    float *ox = p->ox, *oy = p->oy, *oz = p->oz;
    /* pass 1: groups, 8 vertices at a time, into the structure-of-arrays scratch */
    skin_groups(p, mat, ox, oy, oz);
    /* vertices of small groups, one at a time */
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
        ox[p->small_base + s] = sx;
        oy[p->small_base + s] = sy;
        oz[p->small_base + s] = sz;
    }
    /* pass 2: to vertex order, interleaved, writing the output sequentially */
    const uint32_t n = a->n;
    const uint32_t *pos = p->pos;
    for (uint32_t v = 0; v < n; v++) {
        const uint32_t e = pos[v];
        out[3 * (size_t)v] = ox[e];
        out[3 * (size_t)v + 1] = oy[e];
        out[3 * (size_t)v + 2] = oz[e];
    }
}
