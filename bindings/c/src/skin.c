/* skin.c - SKIN chunk: quantized skinning weights (spec section 7).
 *
 * Takes the CRC-checked SKIN payload, N and B from META and sigma from BIND; gives joints and
 * quantized weights [N][K] in vertex order, and float weights W / W_max.
 */
#include "internal.h"

#include <stdlib.h>

int ssk__parse_skin(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset) {
    const int64_t off = (int64_t)offset;
    if (n < SSK_SKIN_HEAD)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "SKIN: expected at least %u bytes, found %zu", SSK_SKIN_HEAD, n);
    uint32_t k = p[SSK_SKIN_INFLUENCES_AT], isz = p[SSK_SKIN_INDEX_SIZE_AT], wsz = p[SSK_SKIN_WEIGHT_SIZE_AT],
             reserved = p[SSK_SKIN_RESERVED_AT];
    if (k < 1 || k > SSK_MAX_INFLUENCES)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_INFLUENCES_AT, "SKIN: Influences must be 1..%u, found %u",
                         SSK_MAX_INFLUENCES, k);
    /* "1 (u8, allowed only when B <= 256) or 2 (u16)" */
    if ((isz != 1 && isz != 2) || (isz == 1 && a->b > SSK_U8_INDEX_MAX_BONES))
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_INDEX_SIZE_AT,
                         "SKIN: Index_Size %u is not valid for %u bones", isz, a->b);
    if (wsz != 1 && wsz != 2)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_WEIGHT_SIZE_AT,
                         "SKIN: Weight_Size must be 1 or 2, found %u", wsz);
    if (reserved)
        return ssk__fail(a, SSK_ERR_RESERVED, off + SSK_SKIN_RESERVED_AT, "SKIN: Reserved byte must be 0, found %u",
                         reserved);
    const size_t nv = a->n, nk = nv * k;              /* N <= 2^24, K <= 8 */
    /* "decompresses to exactly N K (Index_Size + Weight_Size) bytes" */
    uint8_t *data;
    int rc = ssk__zstd_exact(a, p + SSK_SKIN_HEAD, n - SSK_SKIN_HEAD, (uint64_t)nk * (isz + wsz),
                             offset + SSK_SKIN_HEAD, "SKIN", &data);
    if (rc) return rc;
    const uint8_t *jp = data, *wp = data + nk * isz;
    /* "every J[k][e] < B (also where the weight is 0)" */
    for (size_t e = 0; e < nv; e++)
        for (uint32_t c = 0; c < k; c++) {
            size_t i = c * nv + e;
            uint32_t j = isz == 1 ? jp[i] : ssk__u16(jp + 2 * i);
            if (j >= a->b) {
                free(data);
                return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_HEAD,
                                 "SKIN: vertex %u names bone %u, expected < %u", a->sigma[e], j, a->b);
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
            return ssk__fail(a, SSK_ERR_CORRUPT, off + SSK_SKIN_HEAD,
                             "SKIN: weights of vertex %u sum to %u, expected %u",
                             a->sigma[e], sum, wmax);
        }
    }
    a->k = k;
    a->wmax = wmax;
    a->joints = (uint16_t *)malloc(nk * sizeof(uint16_t));
    a->wq = (uint16_t *)malloc(nk * sizeof(uint16_t));
    a->w = (float *)malloc(nk * sizeof(float));
    if (!a->joints || !a->wq || !a->w) {
        free(data);
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "SKIN: out of memory");
    }
    /* "element e of plane k belongs to vertex sigma[e]" */
    for (size_t e = 0; e < nv; e++) {
        size_t v = a->sigma[e];
        for (uint32_t c = 0; c < k; c++) {
            size_t i = c * nv + e;
            uint16_t j = isz == 1 ? jp[i] : ssk__u16(jp + 2 * i);
            uint16_t w = wsz == 1 ? wp[i] : ssk__u16(wp + 2 * i);
            a->joints[v * k + c] = j;
            a->wq[v * k + c] = w;
            a->w[v * k + c] = (float)((double)w / wmax);
        }
    }
    free(data);
    return SSK_OK;
}
