/* meta_keys.c - map keys and extension values in META (spec section 4): "Map keys at every
 * depth MUST be strings, integers or nil"; a float, boolean, binary, extension, array or map
 * key is CORRUPT at any depth; a timestamp extension (type -1) has 4, 8 or 12 bytes and at most
 * 999,999,999 nanoseconds, else CORRUPT; unknown top-level keys (`__proto__` included) are ignored.
 *
 *   meta_keys VECTORS_DIR
 *
 * Takes valid/minimal.ssk and replaces its `"producer": "make_vectors minimal"` pair (30 bytes)
 * by one of the same length, the pad chosen so that no offset moves, and recomputes the META
 * CRC: `"stretch": {KEY: "pad"}` or `"stretch": {"a": [{KEY: "pad"}]}` for each key case,
 * `"x": {"k": VALUE, "p": "pad"}` (and nested likewise) for each value case, and
 * `"__proto__": "pad"`. Each case states the code the archive must open with. Ends with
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
    unsigned char bytes[16];
    size_t size;
    int code;             /* expected code */
} key_case;

/* one msgpack object each, used as a map key */
static const key_case KEYS[] = {
    {"fixstr", {0xa1, 'k'}, 2, SSK_OK},
    {"str8", {0xd9, 0x01, 'k'}, 3, SSK_OK},
    {"positive fixint", {0x07}, 1, SSK_OK},
    {"negative fixint", {0xff}, 1, SSK_OK},
    {"uint8", {0xcc, 0x80}, 2, SSK_OK},
    {"int8 of a positive value", {0xd0, 0x05}, 2, SSK_OK},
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

/* one msgpack object each, used as the value of key "k" */
static const key_case VALUES[] = {
    {"timestamp32", {0xd6, 0xff, 0x5f, 0, 0, 0}, 6, SSK_OK},
    /* timestamp64: nanoseconds in the upper 30 bits, 999,999,999 = 0x3b9ac9ff */
    {"timestamp64 with 999999999 ns", {0xd7, 0xff, 0xee, 0x6b, 0x27, 0xfc, 0, 0, 0, 1}, 10, SSK_OK},
    {"timestamp64 with 10^9 ns", {0xd7, 0xff, 0xee, 0x6b, 0x28, 0x00, 0, 0, 0, 1}, 10, SSK_ERR_CORRUPT},
    {"timestamp96 with 999999999 ns", {0xc7, 0x0c, 0xff, 0x3b, 0x9a, 0xc9, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff,
                                       0xff, 0xff}, 15, SSK_OK},
    {"timestamp96 with 10^9 ns", {0xc7, 0x0c, 0xff, 0x3b, 0x9a, 0xca, 0x00, 0, 0, 0, 0, 0, 0, 0, 1}, 15,
     SSK_ERR_CORRUPT},
    {"timestamp of 1 byte", {0xd4, 0xff, 0x00}, 3, SSK_ERR_CORRUPT},
    {"timestamp of 16 bytes", {0xd8, 0xff, 0}, 18, SSK_ERR_CORRUPT},
    {"timestamp of 5 bytes", {0xc7, 0x05, 0xff, 0, 0, 0, 0, 0}, 8, SSK_ERR_CORRUPT},
    {"another extension of 5 bytes", {0xc7, 0x05, 0x05, 0, 0, 0, 0, 0}, 8, SSK_OK},
};

static unsigned char *find(unsigned char *hay, size_t n, const unsigned char *needle, size_t k) {
    for (size_t i = 0; i + k <= n; i++)
        if (memcmp(hay + i, needle, k) == 0) return hay + i;
    return NULL;
}

/* Writes at w the pair "stretch": {KEY: pad} (as_value 0) or "x": {"k": VALUE, "p": pad}
 * (as_value 1), with nested the inner map in {"a": [...]}, filling exactly `room` bytes;
 * returns 0 if the case is too long for the room. */
static int write_pair(unsigned char *w, size_t room, const key_case *k, int nested, int as_value) {
    static const unsigned char stretch[] = {0xa7, 's', 't', 'r', 'e', 't', 'c', 'h'}, x[] = {0xa1, 'x'};
    static const unsigned char inner[] = {0x81, 0xa1, 'a', 0x91};   /* {"a": [ */
    unsigned char entry[64];
    size_t at = 0, size = 0;
    if (as_value) {
        entry[size++] = 0x82;
        entry[size++] = 0xa1;
        entry[size++] = 'k';
        memcpy(entry + size, k->bytes, k->size);
        size += k->size;
        entry[size++] = 0xa1;
        entry[size++] = 'p';
    } else {
        entry[size++] = 0x81;
        memcpy(entry + size, k->bytes, k->size);
        size += k->size;
    }
    /* a key's map is a known key's value; a value's is an unknown key's (shorter, checked alike) */
    const unsigned char *outer = as_value ? x : stretch;
    const size_t outer_size = as_value ? sizeof x : sizeof stretch;
    memcpy(w, outer, outer_size);
    at += outer_size;
    if (nested) {
        memcpy(w + at, inner, sizeof inner);
        at += sizeof inner;
    }
    if (at + size + 1 > room || room - at - size - 1 > 31) return 0;
    memcpy(w + at, entry, size);
    at += size;
    size_t pad = room - at - 1;                  /* a fixstr of `pad` bytes fills the rest */
    w[at++] = (unsigned char)(0xa0 | pad);
    memset(w + at, 'p', pad);
    return 1;
}

/* Writes at w the pair "__proto__": pad filling `room` bytes. */
static void write_proto(unsigned char *w, size_t room) {
    static const unsigned char proto[] = {0xa9, '_', '_', 'p', 'r', 'o', 't', 'o', '_', '_'};
    memcpy(w, proto, sizeof proto);
    size_t pad = room - sizeof proto - 1;
    w[sizeof proto] = (unsigned char)(0xa0 | pad);
    memset(w + sizeof proto + 1, 'p', pad);
}

static int passed, failed;

/* Opens d (its META CRC recomputed) and compares the code with `code`. */
static void check(unsigned char *d, size_t size, uint32_t meta_len, const char *what, const char *where, int code) {
    uLong crc = crc32(crc32(0L, Z_NULL, 0), d + META_AT, 4);
    crc = crc32(crc, d + META_AT + 8, meta_len);
    for (int b = 0; b < 4; b++) d[META_AT + 8 + meta_len + b] = (unsigned char)(crc >> (8 * b));
    ssk_archive *a;
    int rc = ssk_open_memory(d, size, NULL, &a);
    if (rc == SSK_OK) ssk_close(a);
    if (rc == code) {
        printf("PASS %s %s: %s\n", what, where, ssk_error_name(rc));
        passed++;
    } else {
        printf("FAIL %s %s: %s, expected %s (%s)\n", what, where, ssk_error_name(rc), ssk_error_name(code),
               rc ? ssk_error_message() : "");
        failed++;
    }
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
    unsigned char *d = malloc(size);
    for (int as_value = 0; as_value < 2; as_value++) {
        const key_case *cases = as_value ? VALUES : KEYS;
        const size_t count = as_value ? sizeof VALUES / sizeof VALUES[0] : sizeof KEYS / sizeof KEYS[0];
        for (size_t i = 0; i < count; i++)
            for (int nested = 0; nested < 2; nested++) {
                const key_case *k = &cases[i];
                char what[96];
                snprintf(what, sizeof what, "%s %s", k->what, as_value ? "value" : "key");
                memcpy(d, base, size);
                if (!write_pair(d + pair_at, room, k, nested, as_value)) {
                    printf("FAIL %s: the case does not fit\n", what);
                    failed++;
                    continue;
                }
                check(d, size, meta_len, what, nested ? "in a map in an array" : "in a map", k->code);
            }
    }
    memcpy(d, base, size);
    write_proto(d + pair_at, room);
    check(d, size, meta_len, "unknown top-level key", "__proto__", SSK_OK);
    free(d);
    free(base);
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
