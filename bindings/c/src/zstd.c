/* zstd.c - one zstd frame checked against the size its structure implies (spec section 1).
 *
 * "a decoder MUST check the declared content size against that expectation before it
 * decompresses, and MUST report CORRUPT if they differ, if the payload holds anything after
 * the frame, or if decompression fails." The expectation is checked against the limit first
 * (LIMIT), so the output allocation is bounded by ssk_limits.max_decompressed.
 */
#include "internal.h"

#include <stdlib.h>
#include <zstd.h>

int ssk__zstd_exact(ssk_archive *a, const uint8_t *src, size_t src_size, uint64_t expected,
                    uint64_t offset, const char *where, uint8_t **out) {
    *out = NULL;
    if (expected > a->limits.max_decompressed)
        return ssk__fail(a, SSK_ERR_LIMIT, (int64_t)offset, "%s: %llu decompressed bytes exceed the limit %llu",
                         where, (unsigned long long)expected, (unsigned long long)a->limits.max_decompressed);
    unsigned long long declared = ZSTD_getFrameContentSize(src, src_size);
    if (declared == ZSTD_CONTENTSIZE_ERROR)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "%s: expected a zstd frame header", where);
    if (declared == ZSTD_CONTENTSIZE_UNKNOWN)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset,
                         "%s: the zstd frame declares no content size, expected %llu", where,
                         (unsigned long long)expected);
    if (declared != expected)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "%s: the zstd frame declares %llu bytes, expected %llu",
                         where, declared, (unsigned long long)expected);
    size_t frame = ZSTD_findFrameCompressedSize(src, src_size);
    if (ZSTD_isError(frame))
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "%s: the zstd frame is damaged or cut (%s)", where,
                         ZSTD_getErrorName(frame));
    if (frame != src_size)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)(offset + frame),
                         "%s: %zu bytes follow the zstd frame in the payload", where, src_size - frame);
    if (!a->dctx && !(a->dctx = ZSTD_createDCtx()))
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot create a zstd context");
    uint8_t *buf = (uint8_t *)malloc(expected ? (size_t)expected : 1);
    if (!buf) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate %llu bytes", (unsigned long long)expected);
    size_t got = ZSTD_decompressDCtx((ZSTD_DCtx *)a->dctx, buf, (size_t)expected, src, src_size);
    if (ZSTD_isError(got) || got != expected) {
        free(buf);
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "%s: the zstd frame does not decompress (%s)", where,
                         ZSTD_isError(got) ? ZSTD_getErrorName(got) : "short output");
    }
    *out = buf;
    return SSK_OK;
}
