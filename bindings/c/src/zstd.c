/* zstd.c - one zstd frame checked against the size its structure implies (spec section 1),
 * decompressed whole or read as a stream in bounded slices.
 *
 * "a decoder MUST check the declared content size against that expectation before it
 * decompresses, and MUST report CORRUPT if they differ, if the payload holds anything after
 * the frame, or if decompression fails." Specification 1.2 adds: Dictionary_ID absent or 0 and
 * the header's reserved bit 0 (CORRUPT); Window_Size at most 2^23 (LIMIT); from Version_Minor 2
 * the Content_Checksum_flag set (CORRUPT without it), the checksum verified (libzstd verifies
 * it whenever the flag is set; nothing here turns that off). The checks run in the spec's order:
 * the expectation against the caller's limit (LIMIT, so no allocation exceeds
 * ssk_limits.max_decompressed), the frame header (CORRUPT), the declared size (CORRUPT), the
 * window (LIMIT), the checksum flag (CORRUPT), the frame's end against the payload's (CORRUPT),
 * decompression and checksum (CORRUPT).
 *
 * The header is parsed here (RFC 8878 section 3.1.1.1), not by libzstd, which would report a
 * reserved bit, a skippable frame and a dictionary alike.
 */
#include "internal.h"

#include <stdlib.h>
#include <string.h>
#include <zstd.h>

/* RFC 8878 3.1.1: Magic_Number, then the Frame_Header_Descriptor and its optional fields */
#define ZSTD_MAGIC 0xFD2FB528u
#define FHD_AT 4u
#define FHD_FCS_FLAG(d) ((d) >> 6)               /* Frame_Content_Size_flag: field of 0/1, 2, 4, 8 bytes */
#define FHD_SINGLE_SEGMENT 0x20u
#define FHD_RESERVED 0x08u
#define FHD_CHECKSUM 0x04u
#define FHD_DICTIONARY_FLAG(d) ((d) & 3u)        /* Dictionary_ID_flag: field of 0, 1, 2, 4 bytes */
#define FCS_2_BYTES_OFFSET 256u                  /* a 2-byte Frame_Content_Size is stored minus 256 */
#define WINDOW_LOG_MIN 10u
#define HEADER_MAX 18u                           /* 4 + 1 + 1 + 4 + 8 */

static uint64_t le(const uint8_t *p, unsigned bytes) {
    uint64_t v = 0;
    for (unsigned i = bytes; i-- > 0;) v = (v << 8) | p[i];
    return v;
}

/* The frame header at head[0..avail) (avail: the payload's first bytes, at most HEADER_MAX),
 * checked against `expected` bytes in the spec's order up to the checksum flag. */
static int check_header(ssk_archive *a, const uint8_t *head, size_t avail, uint64_t expected, uint64_t offset,
                        const char *where) {
    if (expected > a->limits.max_decompressed)
        return ssk__fail(a, SSK_ERR_LIMIT, (int64_t)offset, "%s: %llu decompressed bytes exceed the limit %llu",
                         where, (unsigned long long)expected, (unsigned long long)a->limits.max_decompressed);
    if (avail < FHD_AT + 1 || ssk__u32(head) != ZSTD_MAGIC)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "%s: expected a zstd frame header (magic 0x%08X)",
                         where, ZSTD_MAGIC);
    const unsigned fhd = head[FHD_AT], single = (fhd & FHD_SINGLE_SEGMENT) != 0;
    static const unsigned dict_bytes[4] = {0, 1, 2, 4}, fcs_bytes[4] = {0, 2, 4, 8};
    const unsigned dsize = dict_bytes[FHD_DICTIONARY_FLAG(fhd)];
    const unsigned fsize = FHD_FCS_FLAG(fhd) == 0 && single ? 1 : fcs_bytes[FHD_FCS_FLAG(fhd)];
    const size_t need = FHD_AT + 1 + !single + dsize + fsize;
    if (fhd & FHD_RESERVED)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset + FHD_AT,
                         "%s: the zstd frame header's reserved bit is set", where);
    if (avail < need)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "%s: the zstd frame header is cut (%zu of %zu bytes)",
                         where, avail, need);
    const uint8_t *p = head + FHD_AT + 1;
    const unsigned window_descriptor = single ? 0 : *p++;
    const uint64_t dictionary = le(p, dsize);
    p += dsize;
    if (dictionary != 0)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset,
                         "%s: the zstd frame needs dictionary %llu, expected none", where,
                         (unsigned long long)dictionary);
    if (fsize == 0)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset,
                         "%s: the zstd frame declares no content size, expected %llu", where,
                         (unsigned long long)expected);
    const uint64_t declared = le(p, fsize) + (fsize == 2 ? FCS_2_BYTES_OFFSET : 0);
    if (declared != expected)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "%s: the zstd frame declares %llu bytes, expected %llu",
                         where, (unsigned long long)declared, (unsigned long long)expected);
    /* RFC 8878 3.1.1.1.2: Window_Size = 2^(10 + Exponent) + 2^(10 + Exponent) / 8 * Mantissa;
     * "for a single-segment frame Window_Size is its Frame_Content_Size" */
    uint64_t window = declared;
    if (!single) {
        const uint64_t base = 1ull << (WINDOW_LOG_MIN + (window_descriptor >> 3));
        window = base + base / 8 * (window_descriptor & 7u);
    }
    if (window > SSK_HARD_ZSTD_WINDOW)
        return ssk__fail(a, SSK_ERR_LIMIT, (int64_t)offset + FHD_AT,
                         "%s: the zstd frame's window of %llu bytes exceeds the limit %u", where,
                         (unsigned long long)window, SSK_HARD_ZSTD_WINDOW);
    if (a->minor >= SSK_MINOR_ZSTD_CHECKSUM && !(fhd & FHD_CHECKSUM))
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset + FHD_AT,
                         "%s: the zstd frame has no content checksum, which is required from specification 1.%u",
                         where, SSK_MINOR_ZSTD_CHECKSUM);
    return SSK_OK;
}

int ssk__zstd_check(ssk_archive *a, uint64_t at, uint64_t size, uint64_t expected, const char *where) {
    const uint8_t *head;
    uint8_t *own;
    const size_t avail = size < HEADER_MAX ? (size_t)size : HEADER_MAX;
    int rc = ssk__read(a, at, avail, &head, &own);
    if (rc) return rc;
    rc = check_header(a, head, avail, expected, at, where);
    free(own);
    return rc;
}

int ssk__zstd_exact(ssk_archive *a, const uint8_t *src, size_t src_size, uint64_t expected,
                    uint64_t offset, const char *where, uint8_t **out) {
    *out = NULL;
    int rc = check_header(a, src, src_size < HEADER_MAX ? src_size : HEADER_MAX, expected, offset, where);
    if (rc) return rc;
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

/* ---- streaming ------------------------------------------------------------------------- */

#define SLICE (1u << 17)                         /* compressed bytes read at a time in file mode */

int ssk__zstream_open(ssk_archive *a, ssk_zstream *z, uint64_t at, uint64_t size, const char *where) {
    memset(z, 0, sizeof *z);
    z->a = a;
    z->at = at;
    z->end = at + size;
    z->offset = at;
    snprintf(z->where, sizeof z->where, "%s", where);
    if (!(z->ds = ZSTD_createDStream()) || (a->file && !(z->in = (uint8_t *)malloc(SLICE)))) {
        ssk__zstream_close(z);
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "%s: cannot create a zstd stream", where);
    }
    return SSK_OK;
}

void ssk__zstream_close(ssk_zstream *z) {
    ZSTD_freeDStream((ZSTD_DStream *)z->ds);
    free(z->in);
    z->ds = NULL;
    z->in = NULL;
}

/* More compressed input once the slice is used up; *more is 0 when the payload has none left. */
static int refill(ssk_zstream *z, int *more) {
    *more = 1;
    if (z->in_pos < z->in_len) return SSK_OK;
    if (z->at == z->end) return (*more = 0), SSK_OK;
    const size_t piece = z->end - z->at > SLICE ? SLICE : (size_t)(z->end - z->at);
    if (z->a->file) {
        int rc = ssk__read_into(z->a, z->at, piece, z->in);
        if (rc) return rc;
        z->src = z->in;
    } else {
        z->src = z->a->mem + z->at;
    }
    z->at += piece;
    z->in_pos = 0;
    z->in_len = piece;
    return SSK_OK;
}

/* Decompresses into out[0..n) until it is full or the frame ends; *got: the bytes made. */
static int pump(ssk_zstream *z, uint8_t *out, size_t n, size_t *got) {
    ZSTD_outBuffer ob = {out, n, 0};
    while (ob.pos < ob.size && !z->ended) {
        int more, rc = refill(z, &more);
        if (rc) return rc;
        if (!more)
            return ssk__fail(z->a, SSK_ERR_CORRUPT, (int64_t)z->offset,
                             "%s: the zstd frame is cut: the payload ends inside it", z->where);
        ZSTD_inBuffer ib = {z->src, z->in_len, z->in_pos};
        size_t r = ZSTD_decompressStream((ZSTD_DStream *)z->ds, &ob, &ib);
        z->in_pos = ib.pos;
        if (ZSTD_isError(r))
            return ssk__fail(z->a, SSK_ERR_CORRUPT, (int64_t)z->offset, "%s: the zstd frame does not decompress (%s)",
                             z->where, ZSTD_getErrorName(r));
        z->ended = r == 0;     /* "the frame is completely decoded and fully flushed" (checksum verified) */
    }
    *got = ob.pos;
    return SSK_OK;
}

int ssk__zstream_read(ssk_zstream *z, uint8_t *out, size_t n) {
    size_t got;
    int rc = pump(z, out, n, &got);
    if (rc) return rc;
    if (got != n)
        return ssk__fail(z->a, SSK_ERR_CORRUPT, (int64_t)z->offset,
                         "%s: the zstd frame decompresses to fewer bytes than it declares", z->where);
    return SSK_OK;
}

int ssk__zstream_skip(ssk_zstream *z, uint64_t n) {
    uint8_t scratch[4096];
    while (n) {
        const size_t piece = n > sizeof scratch ? sizeof scratch : (size_t)n;
        int rc = ssk__zstream_read(z, scratch, piece);
        if (rc) return rc;
        n -= piece;
    }
    return SSK_OK;
}

int ssk__zstream_finish(ssk_zstream *z) {
    uint8_t extra;          /* a byte made here is one more than the frame declares */
    size_t got = 0;
    int rc = pump(z, &extra, 1, &got);
    if (rc) return rc;
    if (got)
        return ssk__fail(z->a, SSK_ERR_CORRUPT, (int64_t)z->offset,
                         "%s: the zstd frame decompresses to more bytes than it declares", z->where);
    const uint64_t left = (z->in_len - z->in_pos) + (z->end - z->at);
    if (left)
        return ssk__fail(z->a, SSK_ERR_CORRUPT, (int64_t)(z->end - left),
                         "%s: %llu bytes follow the zstd frame in the payload", z->where, (unsigned long long)left);
    return SSK_OK;
}
