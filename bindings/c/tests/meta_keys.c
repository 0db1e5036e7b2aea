/* meta_keys.c - map keys in META (spec section 4): "Map keys at every depth MUST be strings,
 * integers or nil (not arrays or maps)"; anything else is CORRUPT, at any depth.
 *
 *   meta_keys VECTORS_DIR
 *
 * Takes valid/minimal.ssk and replaces its `"producer": "make_vectors minimal"` pair (30 bytes)
 * by `"stretch": {KEY: "pad"}` or `"stretch": {"a": [{KEY: "pad"}]}` of the same length, the
 * pad chosen so that no offset moves, and recomputes the META CRC. Each KEY is one msgpack
 * object; the archive must open with SSK_OK for strings, integers and nil and fail with
 * SSK_ERR_CORRUPT for floats, booleans, binaries, extensions, arrays and maps. Ends with
 * "N passed, M failed"; exit status 1 if any failed.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#include "stretchskin.h"
#include "read_file.h"

#define META_AT 12        /* META is the first chunk of minimal.ssk */

typedef struct key_case {
    const char *what;
    unsigned char bytes[12];
    size_t size;
    int code;             /* expected code */
} key_case;

static const key_case CASES[] = {
    {"fixstr", {0xa1, 'k'}, 2, SSK_OK},
    {"str8", {0xd9, 0x01, 'k'}, 3, SSK_OK},
    {"positive fixint", {0x07}, 1, SSK_OK},
    {"negative fixint", {0xff}, 1, SSK_OK},
    {"uint8", {0xcc, 0x80}, 2, SSK_OK},
    {"uint64", {0xcf, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff}, 9, SSK_OK},
    {"int64", {0xd3, 0x80, 0, 0, 0, 0, 0, 0, 0}, 9, SSK_OK},
    {"nil", {0xc0}, 1, SSK_OK},
    {"float32", {0xca, 0x3f, 0x80, 0, 0}, 5, SSK_ERR_CORRUPT},
    {"float64", {0xcb, 0x3f, 0xf0, 0, 0, 0, 0, 0, 0}, 9, SSK_ERR_CORRUPT},
    {"true", {0xc3}, 1, SSK_ERR_CORRUPT},
    {"false", {0xc2}, 1, SSK_ERR_CORRUPT},
    {"bin8", {0xc4, 0x01, 'k'}, 3, SSK_ERR_CORRUPT},
    {"fixext1", {0xd4, 0x05, 0x00}, 3, SSK_ERR_CORRUPT},
    {"ext8", {0xc7, 0x01, 0x05, 0x00}, 4, SSK_ERR_CORRUPT},
    {"timestamp32", {0xd6, 0xff, 0, 0, 0, 0}, 6, SSK_ERR_CORRUPT},
    {"array", {0x91, 0x01}, 2, SSK_ERR_CORRUPT},
    {"map", {0x81, 0x01, 0x01}, 3, SSK_ERR_CORRUPT},
};

static unsigned char *find(unsigned char *hay, size_t n, const unsigned char *needle, size_t k) {
    for (size_t i = 0; i + k <= n; i++)
        if (memcmp(hay + i, needle, k) == 0) return hay + i;
    return NULL;
}

/* Writes at w the pair "stretch": {"a": [{KEY: pad}]} (nested) or "stretch": {KEY: pad} filling
 * exactly `room` bytes; returns 0 if the key is too long for the room. */
static int write_pair(unsigned char *w, size_t room, const key_case *k, int nested) {
    static const unsigned char stretch[] = {0xa7, 's', 't', 'r', 'e', 't', 'c', 'h'};
    static const unsigned char inner[] = {0x81, 0xa1, 'a', 0x91};   /* {"a": [ */
    size_t at = 0;
    memcpy(w, stretch, sizeof stretch);
    at += sizeof stretch;
    if (nested) {
        memcpy(w + at, inner, sizeof inner);
        at += sizeof inner;
    }
    w[at++] = 0x81;
    memcpy(w + at, k->bytes, k->size);
    at += k->size;
    if (at + 1 > room || room - at - 1 > 31) return 0;
    size_t pad = room - at - 1;                  /* a fixstr of `pad` bytes fills the rest */
    w[at++] = (unsigned char)(0xa0 | pad);
    memset(w + at, 'p', pad);
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: meta_keys VECTORS_DIR\n");
        return 2;
    }
    char path[4096];
    snprintf(path, sizeof path, "%s/valid/minimal.ssk", argv[1]);
    size_t size;
    unsigned char *base = read_all(path, &size);
    static const unsigned char producer[] = {0xa8, 'p', 'r', 'o', 'd', 'u', 'c', 'e', 'r', 0xb4};
    unsigned char *hit = base ? find(base, size, producer, sizeof producer) : NULL;
    if (!hit || memcmp(base + META_AT, "META", 4) != 0) {
        fprintf(stderr, "meta_keys: %s is not the minimal.ssk this test expects\n", path);
        return 1;
    }
    const size_t pair_at = (size_t)(hit - base), room = sizeof producer + 20;   /* key + 20-byte value */
    const uint32_t meta_len = (uint32_t)base[META_AT + 4] | (uint32_t)base[META_AT + 5] << 8 |
                              (uint32_t)base[META_AT + 6] << 16 | (uint32_t)base[META_AT + 7] << 24;
    int passed = 0, failed = 0;
    unsigned char *d = malloc(size);
    for (size_t i = 0; i < sizeof CASES / sizeof CASES[0]; i++)
        for (int nested = 0; nested < 2; nested++) {
            const key_case *k = &CASES[i];
            memcpy(d, base, size);
            if (!write_pair(d + pair_at, room, k, nested)) {
                printf("FAIL %s: the key does not fit\n", k->what);
                failed++;
                continue;
            }
            uLong crc = crc32(crc32(0L, Z_NULL, 0), d + META_AT, 4);
            crc = crc32(crc, d + META_AT + 8, meta_len);
            for (int b = 0; b < 4; b++) d[META_AT + 8 + meta_len + b] = (unsigned char)(crc >> (8 * b));
            ssk_archive *a;
            int rc = ssk_open_memory(d, size, NULL, &a);
            if (rc == SSK_OK) ssk_close(a);
            const char *where = nested ? "in a map in an array" : "in a map";
            if (rc == k->code) {
                printf("PASS %s key %s: %s\n", k->what, where, ssk_error_name(rc));
                passed++;
            } else {
                printf("FAIL %s key %s: %s, expected %s (%s)\n", k->what, where, ssk_error_name(rc),
                       ssk_error_name(k->code), rc ? ssk_error_message() : "");
                failed++;
            }
        }
    free(d);
    free(base);
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
