/* Reading a whole file into memory, for the test programs (conformance, META keys, residual). */
#ifndef SSK_TESTS_READ_FILE_H
#define SSK_TESTS_READ_FILE_H
#include <stdio.h>
#include <stdlib.h>

/* The bytes of `path` (malloc'ed, at least 1 byte so an empty file is not NULL) and their count
 * in *size; NULL when the file cannot be opened or read. */
static inline unsigned char *read_all(const char *path, size_t *size) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t cap = 1 << 16, n = 0;
    unsigned char *buf = malloc(cap);
    while (buf) {
        if (n == cap) {
            unsigned char *bigger = realloc(buf, cap *= 2);
            if (!bigger) { free(buf); buf = NULL; break; }
            buf = bigger;
        }
        size_t got = fread(buf + n, 1, cap - n, f);
        n += got;
        if (got == 0) break;
    }
    if (buf && ferror(f)) { free(buf); buf = NULL; }
    fclose(f);
    *size = n;
    return buf;
}
#endif
