/* skin.c - SKIN chunk: quantized skinning weights (spec section 7), and the same payload as the
 * Weights of a particle group (section 16.1: "a SKIN payload (section 7) for G points").
 *
 * Takes the CRC-checked SKIN payload, N and B from META and sigma from BIND; gives joints and
 * quantized weights [N][K] in vertex order, and float weights W / W_max.
 */
#include "internal.h"

#include <stdlib.h>

int ssk__parse_weights(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset, uint32_t points,
                       const uint32_t *sigma, const char *what, uint32_t *k_out, uint32_t *wmax_out,
                       uint16_t **joints, uint16_t **wq) {
    const int64_t off = (int64_t)offset;
    const char *noun = sigma ? "vertex" : "point";
    if (n < SSK_SKIN_HEAD)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "%s: expected at least %u bytes, found %zu", what, SSK_SKIN_HEAD, n);
    uint32_t k = p[SSK_SKIN_INFLUENCES_AT], isz = p[SSK_SKIN_INDEX_SIZE_AT], wsz = p[SSK_SKIN_WEIGHT_SIZE_AT],
             reserved = p[SSK_SKIN_RESERVED_AT];
    if (k < 1 || k > SSK_MAX_INFLUENCES)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_INFLUENCES_AT, "%s: Influences must be 1..%u, found %u",
                         what, SSK_MAX_INFLUENCES, k);
    /* "1 (u8, allowed only when B <= 256) or 2 (u16)" */
    if ((isz != 1 && isz != 2) || (isz == 1 && a->b > SSK_U8_INDEX_MAX_BONES))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_INDEX_SIZE_AT,
                         "%s: Index_Size %u is not valid for %u bones", what, isz, a->b);
    if (wsz != 1 && wsz != 2)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_WEIGHT_SIZE_AT,
                         "%s: Weight_Size must be 1 or 2, found %u", what, wsz);
    if (reserved)
        return ssk__fail(a, SSK_ERR_RESERVED, off + SSK_SKIN_RESERVED_AT, "%s: Reserved byte must be 0, found %u",
                         what, reserved);
    const size_t nv = points, nk = nv * k;            /* N, G <= 2^24, K <= 8 */
    /* "decompresses to exactly N K (Index_Size + Weight_Size) bytes" */
    uint8_t *data;
    int rc = ssk__zstd_exact(a, p + SSK_SKIN_HEAD, n - SSK_SKIN_HEAD, (uint64_t)nk * (isz + wsz),
                             offset + SSK_SKIN_HEAD, what, &data);
    if (rc) return rc;
    const uint8_t *jp = data, *wp = data + nk * isz;
    /* "every J[k][e] < B (also where the weight is 0)" */
    for (size_t e = 0; e < nv; e++)
        for (uint32_t c = 0; c < k; c++) {
            size_t i = c * nv + e;
            uint32_t j = isz == 1 ? jp[i] : ssk__u16(jp + 2 * i);
            if (j >= a->b) {
                free(data);
                return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_HEAD, "%s: %s %u names bone %u, expected < %u",
                                 what, noun, sigma ? sigma[e] : (uint32_t)e, j, a->b);
            }
        }
    /* "sum_k W[k][e] = W_max exactly for every e" */
    const uint32_t wmax = wsz == 1 ? SSK_WEIGHT_MAX_U8 : SSK_WEIGHT_MAX_U16;
    for (size_t e = 0; e < nv; e++) {
        uint32_t sum = 0;
        for (uint32_t c = 0; c < k; c++) {
            size_t i = c * nv + e;
            sum += wsz == 1 ? wp[i] : ssk__u16(wp + 2 * i);
        }
        if (sum != wmax) {
            free(data);
            return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_HEAD, "%s: weights of %s %u sum to %u, expected %u",
                             what, noun, sigma ? sigma[e] : (uint32_t)e, sum, wmax);
        }
    }
    *joints = (uint16_t *)malloc((nk ? nk : 1) * sizeof(uint16_t));
    *wq = (uint16_t *)malloc((nk ? nk : 1) * sizeof(uint16_t));
    if (!*joints || !*wq) {
        free(data);
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "%s: out of memory", what);
    }
    /* "element e of plane k belongs to vertex sigma[e]" */
    for (size_t e = 0; e < nv; e++) {
        size_t v = sigma ? sigma[e] : e;
        for (uint32_t c = 0; c < k; c++) {
            size_t i = c * nv + e;
            (*joints)[v * k + c] = isz == 1 ? jp[i] : ssk__u16(jp + 2 * i);
            (*wq)[v * k + c] = wsz == 1 ? wp[i] : ssk__u16(wp + 2 * i);
        }
    }
    free(data);
    *k_out = k;
    *wmax_out = wmax;
    return SSK_OK;
}

int ssk__parse_skin(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset) {
    int rc = ssk__parse_weights(a, p, n, offset, a->n, a->sigma, "SKIN", &a->k, &a->wmax, &a->joints, &a->wq);
    if (rc) return rc;
    const size_t nk = (size_t)a->n * a->k;
    a->w = (float *)malloc(nk * sizeof(float));
    if (!a->w) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "SKIN: out of memory");
    for (size_t i = 0; i < nk; i++) a->w[i] = (float)((double)a->wq[i] / a->wmax);
    return SSK_OK;
}
