/* reader.c - bounds-checked source access and the chunk scan (spec sections 2 and 3).
 *
 * Takes the archive's source (memory or a file); gives the chunk table: the offsets and
 * lengths of META, BIND, BONE, SKIN, STRM, the optional RSDL, the PGRP chunks (with the Kind of
 * each), SEND, of every FBLK and of the RBLK and PBLK chunks after each (when RSDL is present),
 * with the CRC of every chunk but FBLK, RBLK and PBLK checked (those are checked when their block
 * is decoded). Runs steps 1-6 of "Reading a
 * chunk" over the whole file before any payload is interpreted, as the reference does.
 */
#include "internal.h"

#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

static const uint8_t SIGNATURE[SSK_SIGNATURE_SIZE] = SSK_SIGNATURE_BYTES;
#define CRC_PIECE 65536u            /* file mode: bytes read at a time for a CRC */

static _Thread_local int tl_code;
static _Thread_local int64_t tl_offset = -1;
static _Thread_local char tl_msg[320];

int ssk__fail(ssk_archive *a, int code, int64_t offset, const char *fmt, ...) {
    char body[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(body, sizeof body, fmt, ap);
    va_end(ap);
    tl_code = code;
    tl_offset = offset;
    if (offset >= 0)
        snprintf(tl_msg, sizeof tl_msg, "[%s] %s (at byte offset %lld)", ssk_error_name(code), body,
                 (long long)offset);
    else
        snprintf(tl_msg, sizeof tl_msg, "[%s] %s", ssk_error_name(code), body);
    if (a) {
        a->err = code;
        a->err_offset = offset;
        memcpy(a->err_msg, tl_msg, sizeof a->err_msg);
    }
    return code;
}

const char *ssk_error_message(void) { return tl_msg; }
int64_t ssk_error_offset(void) { return tl_code ? tl_offset : -1; }

const char *ssk_error_name(int code) {
    switch (code) {
    case SSK_OK: return "OK";
    case SSK_ERR_NOT_ARCHIVE: return "NOT_ARCHIVE";
    case SSK_ERR_UNSUPPORTED_VERSION: return "UNSUPPORTED_VERSION";
    case SSK_ERR_RESERVED: return "RESERVED";
    case SSK_ERR_TRUNCATED: return "TRUNCATED";
    case SSK_ERR_CHECKSUM: return "CHECKSUM";
    case SSK_ERR_CORRUPT: return "CORRUPT";
    case SSK_ERR_LIMIT: return "LIMIT";
    case SSK_ERR_UNKNOWN_CRITICAL: return "UNKNOWN_CRITICAL";
    case SSK_ERR_CHUNK_ORDER: return "CHUNK_ORDER";
    case SSK_ERR_BIND_POSE: return "BIND_POSE";
    case SSK_ERR_ARGUMENT: return "ARGUMENT";
    case SSK_ERR_NO_MEMORY: return "NO_MEMORY";
    case SSK_ERR_IO: return "IO";
    default: return "UNKNOWN";
    }
}

float ssk__f32(const uint8_t *p) {
    uint32_t u = ssk__u32(p);
    float f;
    memcpy(&f, &u, 4);
    return f;
}

double ssk__f64(const uint8_t *p) {
    uint64_t u = ssk__u64(p);
    double d;
    memcpy(&d, &u, 8);
    return d;
}

/* Exactly `length` bytes at `offset`; the caller has checked offset + length <= size. In
 * memory mode *data points into the input and *owned is NULL; in file mode the bytes are read
 * into *owned (malloc'ed, the caller frees it). */
int ssk__read(ssk_archive *a, uint64_t offset, size_t length, const uint8_t **data, uint8_t **owned) {
    *owned = NULL;
    if (offset > a->size || length > a->size - offset)
        return ssk__fail(a, SSK_ERR_TRUNCATED, (int64_t)offset, "read of %zu bytes past the end", length);
    if (!a->file) {
        *data = a->mem ? a->mem + offset : (const uint8_t *)"";
        return SSK_OK;
    }
    uint8_t *buf = (uint8_t *)malloc(length ? length : 1);
    if (!buf) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate %zu bytes", length);
    int rc = ssk__read_into(a, offset, length, buf);
    if (rc) {
        free(buf);
        return rc;
    }
    *owned = buf;
    *data = buf;
    return SSK_OK;
}

int ssk__read_into(ssk_archive *a, uint64_t offset, size_t length, uint8_t *buf) {
    if (fseeko(a->file, (off_t)offset, SEEK_SET) != 0) return ssk__fail(a, SSK_ERR_IO, (int64_t)offset, "cannot seek");
    size_t got = fread(buf, 1, length, a->file);
    if (got != length) {
        if (ferror(a->file)) return ssk__fail(a, SSK_ERR_IO, (int64_t)offset, "read error");
        return ssk__fail(a, SSK_ERR_TRUNCATED, (int64_t)offset, "expected %zu bytes, the file gave %zu",
                         length, got);
    }
    return SSK_OK;
}

/* CRC-32 of `length` bytes at `offset`, read in pieces in file mode (no allocation sized by
 * the chunk). */
static int crc_range(ssk_archive *a, uint64_t offset, uint64_t length, uLong *crc) {
    if (!a->file) {
        const uint8_t *p = a->mem + offset;
        while (length) {
            uInt piece = length > (1u << 30) ? (1u << 30) : (uInt)length;   /* zlib takes uInt lengths */
            *crc = crc32(*crc, p, piece);
            p += piece;
            length -= piece;
        }
        return SSK_OK;
    }
    while (length) {
        size_t piece = length > CRC_PIECE ? CRC_PIECE : (size_t)length;
        const uint8_t *d;
        uint8_t *own;
        int rc = ssk__read(a, offset, piece, &d, &own);
        if (rc) return rc;
        *crc = crc32(*crc, d, (uInt)piece);
        free(own);
        offset += piece;
        length -= piece;
    }
    return SSK_OK;
}

/* Step 5: the CRC of chunk c (type and payload). */
static int check_crc(ssk_archive *a, const ssk_chunk *c, const uint8_t type[SSK_CHUNK_TYPE_SIZE],
                     const uint8_t *payload) {
    uLong crc = crc32(0L, Z_NULL, 0);
    crc = crc32(crc, type, SSK_CHUNK_TYPE_SIZE);
    uint64_t at = c->offset + SSK_CHUNK_HEAD;
    int rc;
    if (payload) {
        uint64_t left = c->length;
        const uint8_t *p = payload;
        crc = crc32(crc, p, (uInt)left); /* length <= 2^30 fits uInt */
    } else if ((rc = crc_range(a, at, c->length, &crc)) != 0) {
        return rc;
    }
    const uint8_t *d;
    uint8_t *own;
    if ((rc = ssk__read(a, at + c->length, SSK_CHUNK_CRC, &d, &own)) != 0) return rc;
    uint32_t stored = ssk__u32(d);
    free(own);
    if (stored != (uint32_t)crc)
        return ssk__fail(a, SSK_ERR_CHECKSUM, (int64_t)(at + c->length),
                         "chunk %.4s: CRC-32 stored 0x%08x, computed 0x%08x", (const char *)type, stored,
                         (unsigned)crc);
    return SSK_OK;
}

int ssk__chunk_crc(ssk_archive *a, const ssk_chunk *c, const char *type) {
    return check_crc(a, c, (const uint8_t *)type, a->file ? NULL : a->mem + c->offset + SSK_CHUNK_HEAD);
}

int ssk__chunk_payload(ssk_archive *a, const ssk_chunk *c, const char *type, const uint8_t **data,
                       uint8_t **owned) {
    int rc = ssk__read(a, c->offset + SSK_CHUNK_HEAD, c->length, data, owned);
    if (rc) return rc;
    rc = check_crc(a, c, (const uint8_t *)type, *data);
    if (rc) {
        free(*owned);
        *owned = NULL;
    }
    return rc;
}

/* Section 2: signature and header. */
static int read_header(ssk_archive *a) {
    size_t n = a->size < SSK_SIGNATURE_SIZE ? (size_t)a->size : SSK_SIGNATURE_SIZE;
    const uint8_t *d;
    uint8_t *own;
    int rc = ssk__read(a, 0, n, &d, &own);
    if (rc) return rc;
    int same = memcmp(d, SIGNATURE, n) == 0;
    free(own);
    if (!same) return ssk__fail(a, SSK_ERR_NOT_ARCHIVE, 0, "expected the signature \\x89SSK\\r\\n\\x1a\\n");
    if (a->size < SSK_HEADER_SIZE)
        return ssk__fail(a, SSK_ERR_TRUNCATED, (int64_t)a->size,
                         "expected a %u-byte signature and header, the input has %llu bytes", SSK_HEADER_SIZE,
                         (unsigned long long)a->size);
    if ((rc = ssk__read(a, SSK_SIGNATURE_SIZE, SSK_HEADER_SIZE - SSK_SIGNATURE_SIZE, &d, &own)) != 0) return rc;
    /* d holds bytes SSK_SIGNATURE_SIZE.. of the file */
    uint32_t major = d[SSK_HEADER_MAJOR_AT - SSK_SIGNATURE_SIZE], minor = d[SSK_HEADER_MINOR_AT - SSK_SIGNATURE_SIZE],
             flags = ssk__u16(d + SSK_HEADER_FLAGS_AT - SSK_SIGNATURE_SIZE);
    free(own);
    if (major != SSK_VERSION_MAJOR)
        return ssk__fail(a, SSK_ERR_UNSUPPORTED_VERSION, SSK_HEADER_MAJOR_AT,
                         "expected format version %u.x, found %u.%u",
                         SSK_VERSION_MAJOR, major, minor);
    if (flags != 0)
        return ssk__fail(a, SSK_ERR_RESERVED, SSK_HEADER_FLAGS_AT, "expected Flags = 0, found 0x%04x", flags);
    a->minor = minor;
    return SSK_OK;
}

static int is_letter(uint8_t c) { return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z'); }

static int add_block(ssk_archive *a, const ssk_chunk *c) {
    if (a->nblocks == a->cap_blocks) {
        /* at most size / SSK_CHUNK_OVERHEAD chunks exist, so this grows with the input, not with a header */
        uint32_t cap = a->cap_blocks ? a->cap_blocks * 2 : 16;
        if (cap < a->cap_blocks) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "too many blocks");
        ssk_chunk *nb = (ssk_chunk *)realloc(a->blocks, (size_t)cap * sizeof *nb);
        if (!nb) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot grow the block table");
        a->blocks = nb;
        ssk_chunk *nr = (ssk_chunk *)realloc(a->rblocks, (size_t)cap * sizeof *nr);
        if (!nr) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot grow the block table");
        a->rblocks = nr;
        /* the PGRP chunks all come before the first FBLK, so nmoving is final here */
        ssk_chunk *np = (ssk_chunk *)realloc(a->pblocks, (size_t)cap * (a->nmoving ? a->nmoving : 1) * sizeof *np);
        if (!np) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot grow the block table");
        a->pblocks = np;
        a->cap_blocks = cap;
    }
    a->rblocks[a->nblocks] = (ssk_chunk){0, 0};
    a->blocks[a->nblocks++] = *c;
    return SSK_OK;
}

/* Steps 1-4 of "Reading a chunk" for the chunk header at offset: its type and Length. */
static int chunk_head(ssk_archive *a, uint64_t offset, uint8_t type[SSK_CHUNK_TYPE_SIZE], uint32_t *length) {
    /* 1. fewer than 8 bytes left: TRUNCATED */
    uint64_t left = a->size - offset;
    if (left < SSK_CHUNK_HEAD)
        return ssk__fail(a, SSK_ERR_TRUNCATED, (int64_t)offset,
                         "expected a chunk header of %u bytes, %llu bytes left (the archive ends before SEND)",
                         SSK_CHUNK_HEAD, (unsigned long long)left);
    const uint8_t *d;
    uint8_t *own;
    int rc = ssk__read(a, offset, SSK_CHUNK_HEAD, &d, &own);
    if (rc) return rc;
    memcpy(type, d, SSK_CHUNK_TYPE_SIZE);
    *length = ssk__u32(d + SSK_CHUNK_LENGTH_AT);
    free(own);
    /* 2. a type byte that is not an ASCII letter: CORRUPT */
    for (unsigned i = 0; i < SSK_CHUNK_TYPE_SIZE; i++)
        if (!is_letter(type[i]))
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset,
                             "expected a chunk type of four ASCII letters, found byte 0x%02x", type[i]);
    /* 3. Length greater than 2^30 or than the caller's limit: LIMIT */
    if (*length > a->limits.max_chunk_length)
        return ssk__fail(a, SSK_ERR_LIMIT, (int64_t)offset + SSK_CHUNK_LENGTH_AT,
                         "chunk %.4s declares %u payload bytes, the limit is %u", (const char *)type, *length,
                         a->limits.max_chunk_length);
    /* 4. fewer than Length + 4 bytes left: TRUNCATED */
    if ((uint64_t)*length + SSK_CHUNK_CRC > left - SSK_CHUNK_HEAD)
        return ssk__fail(a, SSK_ERR_TRUNCATED, (int64_t)offset + SSK_CHUNK_LENGTH_AT,
                         "chunk %.4s declares %u payload bytes + %u CRC bytes, %llu bytes left", (const char *)type,
                         *length, SSK_CHUNK_CRC, (unsigned long long)(left - SSK_CHUNK_HEAD));
    return SSK_OK;
}

/* Where the scan stands in the critical order (step 6). */
typedef struct scan_state {
    int position;        /* META..STRM: the next expected of them; SSK_C_RSDL once STRM was seen */
    int need_rblk;       /* the previous chunk was an FBLK of a file with RSDL */
    uint32_t need_pblk;  /* PBLK chunks still due after the last RBLK */
    int first;           /* the chunk is the first of the file */
} scan_state;

/* What may come after STRM, for messages. */
static const char *expected_after_strm(const ssk_archive *a) {
    if (a->nblocks == 0) return a->has_residual ? "PGRP or at least one FBLK" : "RSDL or at least one FBLK";
    return "FBLK or SEND";
}

/* Step 6: chunk c of critical kind `kind` (-1 for none) in the critical order of section 3. */
static int place_chunk(ssk_archive *a, const ssk_chunk *c, const uint8_t type[SSK_CHUNK_TYPE_SIZE], int kind,
                       scan_state *st) {
    const int64_t offset = (int64_t)c->offset;
    if (type[0] & SSK_ANCILLARY_BIT) {
        if (st->first)
            return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset, "expected chunk META first, found ancillary %.4s",
                             (const char *)type);
        /* "except between an FBLK and its RBLK and among the PBLK chunks that follow it" */
        if (st->need_rblk)
            return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset,
                             "expected chunk RBLK right after the FBLK of block %u, found ancillary %.4s",
                             a->nblocks - 1, (const char *)type);
        if (st->need_pblk)
            return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset,
                             "expected chunk PBLK %u of block %u right after its RBLK, found ancillary %.4s",
                             a->nmoving - st->need_pblk, a->nblocks - 1, (const char *)type);
        return SSK_OK;
    }
    if (kind < 0)
        return ssk__fail(a, SSK_ERR_UNKNOWN_CRITICAL, offset, "critical chunk %.4s is not defined by format %u.%u",
                         (const char *)type, SSK_VERSION_MAJOR, a->minor);
    if (st->need_rblk) {
        /* "an FBLK not followed by an RBLK in a file with RSDL" is CHUNK_ORDER */
        if (kind != SSK_C_RBLK)
            return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset, "expected chunk RBLK right after the FBLK of block %u, found %.4s",
                             a->nblocks - 1, (const char *)type);
        a->rblocks[a->nblocks - 1] = *c;
        st->need_rblk = 0;
        st->need_pblk = a->nmoving;
        return SSK_OK;
    }
    if (st->need_pblk) {
        /* "an RBLK followed by more or fewer PBLK chunks than the file has PGRP chunks whose Kind
         * is 1 or 2" is CHUNK_ORDER */
        if (kind != SSK_C_PBLK)
            return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset,
                             "expected chunk PBLK %u of block %u (%u PGRP chunks of Kind 1 or 2), found %.4s",
                             a->nmoving - st->need_pblk, a->nblocks - 1, a->nmoving, (const char *)type);
        a->pblocks[(size_t)(a->nblocks - 1) * a->nmoving + a->nmoving - st->need_pblk--] = *c;
        return SSK_OK;
    }
    if (st->position < SSK_C_RSDL) {                 /* META..STRM, once each in this order */
        if (kind != st->position)
            return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset, "expected chunk %s, found %.4s",
                             ssk__chunk_name(st->position), (const char *)type);
        a->crit[kind] = *c;
        st->position++;
        return SSK_OK;
    }
    if (kind == SSK_C_RSDL && a->nblocks == 0 && !a->has_residual) {   /* optional, after STRM */
        a->crit[kind] = *c;
        a->has_residual = 1;
        return SSK_OK;
    }
    if (kind == SSK_C_PGRP) {
        /* "a PGRP in a file without RSDL, a PGRP after the first FBLK" are CHUNK_ORDER */
        if (!a->has_residual) return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset, "found chunk PGRP in a file without RSDL");
        if (a->nblocks > 0)
            return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset, "found chunk PGRP after the first FBLK");
        if (a->npgrp == SSK_HARD_GROUPS)
            return ssk__fail(a, SSK_ERR_LIMIT, offset, "more than %u PGRP chunks", SSK_HARD_GROUPS);
        /* "a decoder reads Kind (the first payload byte) of each PGRP chunk after that chunk's CRC
         * check (step 5); ... a PGRP payload of 0 bytes [counts] as Kind 0" */
        uint8_t kind_byte = 0;
        if (c->length) {
            const uint8_t *d;
            uint8_t *own;
            int rc = ssk__read(a, c->offset + SSK_CHUNK_HEAD + SSK_PGRP_KIND_AT, 1, &d, &own);
            if (rc) return rc;
            kind_byte = d[0];
            free(own);
        }
        a->pgrp[a->npgrp] = *c;
        a->pgrp_kind[a->npgrp++] = kind_byte;
        a->nmoving += ssk__kind_moves(kind_byte);
        return SSK_OK;
    }
    if (kind == SSK_C_FBLK) {
        st->need_rblk = a->has_residual;
        return add_block(a, c);
    }
    if (kind == SSK_C_SEND && a->nblocks > 0) {
        a->crit[kind] = *c;
        return SSK_OK;
    }
    /* "an RBLK in a file without RSDL" is CHUNK_ORDER */
    if (kind == SSK_C_RBLK && !a->has_residual)
        return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset, "found chunk RBLK in a file without RSDL");
    if (kind == SSK_C_PBLK)
        return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset,
                         "found chunk PBLK where none is due (after an RBLK: one per PGRP of Kind 1 or 2, %u here)",
                         a->nmoving);
    return ssk__fail(a, SSK_ERR_CHUNK_ORDER, offset, "expected chunk %s, found %.4s", expected_after_strm(a),
                     (const char *)type);
}

int ssk__scan(ssk_archive *a) {
    int rc = read_header(a);
    if (rc) return rc;
    uint64_t offset = SSK_HEADER_SIZE;
    scan_state st = {SSK_C_META, 0, 0, 1};
    for (;; st.first = 0) {
        uint8_t type[SSK_CHUNK_TYPE_SIZE];
        uint32_t length = 0;
        if ((rc = chunk_head(a, offset, type, &length)) != 0) return rc;
        ssk_chunk c = {offset, length};
        int kind = -1;
        for (int i = 0; i < SSK_C_COUNT; i++)
            if (memcmp(type, ssk__chunk_name(i), SSK_CHUNK_TYPE_SIZE) == 0) kind = i;
        /* 5. CRC, before the next chunk header is read (FBLK, RBLK: when their block is decoded) */
        if (!(kind >= 0 && ssk__crc_deferred(kind)) && (rc = check_crc(a, &c, type, NULL)) != 0) return rc;
        if ((rc = place_chunk(a, &c, type, kind, &st)) != 0) return rc;
        offset += SSK_CHUNK_OVERHEAD + (uint64_t)length;
        if (kind == SSK_C_SEND) {
            if (length != 0)
                return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)c.offset + SSK_CHUNK_LENGTH_AT,
                                 "chunk SEND must be empty, it declares %u bytes", length);
            if (offset != a->size)
                return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset,
                                 "expected the end of the file after SEND, found %llu more bytes",
                                 (unsigned long long)(a->size - offset));
            return SSK_OK;
        }
    }
}
