/* ssk-batch - the batch decoder of the differential fuzz harness (tools/difffuzz.py).
 *
 *   ssk-batch [--tag TAG] < PATHS
 *
 * Reads input paths from standard input, one a line, until EOF. For each it opens the file with
 * the fuzz limits (tests/fuzz_limits.h: N <= 2^16, M <= 2^17, F <= 2^12, frames per block <=
 * 2^10, one zstd frame <= 2^24 bytes decompressed; the spec's hard limits otherwise), decodes
 * every frame in order (block by block in file order, with the residual when the file has one,
 * in the input's vertex order), then every frame of each particle group after the surface (spec
 * section 16, in the decoder's list order, each in group order), and when all succeeded writes
 * them as raw little-endian float32 to PATH.TAG.f32 (TAG: "c" unless --tag says otherwise): the
 * surface's [F][N][3], then [F][G][3] for each group after it. It then prints one line,
 * "CODE PATH", and flushes: CODE is the spec's positive code of section 13, 0 on success, 99
 * for any failure that is not a decoding error (a file that cannot be read or written, memory).
 * The frames go to PATH.TAG.f32.part first, renamed when complete, so no partial output is left
 * under the final name. Bad input never ends the program; it exits 0 at EOF (64 for a usage
 * error).
 */
#define _POSIX_C_SOURCE 200809L

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "stretchskin.h"
#include "f32le.h"
#include "fuzz_limits.h"

#define OTHER_FAILURE 99

/* The batch code of a library return value: the spec code, or OTHER_FAILURE for API errors. */
static int batch_code(int rc) { return rc <= SSK_ERR_NOT_ARCHIVE && rc >= SSK_ERR_BIND_POSE ? -rc : rc ? OTHER_FAILURE : 0; }

/* Decodes every frame of every group of the open archive a (group 0, the surface, first) into
 * `out`; returns the batch code. */
static int decode_to(ssk_archive *a, FILE *out) {
    int code = 0;
    for (uint32_t g = 0, ng = ssk_group_count(a); code == 0 && g < ng; g++) {
        ssk_group info;
        if (ssk_group_info(a, g, &info)) return OTHER_FAILURE;
        const size_t per = (size_t)info.count * 3;
        float *buf = (float *)malloc(per * sizeof(float));
        if (!buf) return OTHER_FAILURE;
        for (uint32_t f = 0, nf = ssk_frame_count(a); code == 0 && f < nf; f++) {
            int rc = ssk_decode_group_frames(a, g, f, 1, buf);
            if (rc) code = batch_code(rc);
            else if (!ssk_write_f32le(out, buf, per)) code = OTHER_FAILURE;
        }
        free(buf);
    }
    return code;
}

/* Opens, decodes and writes one input; returns the batch code. */
static int one(const char *path, const char *tag, const ssk_limits *lim) {
    ssk_archive *a;
    int rc = ssk_open_file(path, lim, &a);
    if (rc) return batch_code(rc);
    const size_t name_size = strlen(path) + strlen(tag) + 16;
    char *final = (char *)malloc(name_size), *part = (char *)malloc(name_size);
    int code = OTHER_FAILURE;
    if (final && part) {
        snprintf(final, name_size, "%s.%s.f32", path, tag);
        snprintf(part, name_size, "%s.part", final);
        FILE *out = fopen(part, "wb");
        if (out) {
            code = decode_to(a, out);
            if (fclose(out) != 0 && code == 0) code = OTHER_FAILURE;
            if (code == 0 && rename(part, final) != 0) code = OTHER_FAILURE;
            if (code != 0) remove(part);
        }
    }
    free(final);
    free(part);
    ssk_close(a);
    return code;
}

int main(int argc, char **argv) {
    const char *tag = "c";
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--tag") == 0 && i + 1 < argc) {
            tag = argv[++i];
        } else {
            fprintf(stderr, "usage: ssk-batch [--tag TAG] < PATHS\n");
            return 64;
        }
    }
    ssk_limits lim;
    ssk_fuzz_limits(&lim);
    size_t cap = 0;
    char *line = NULL;
    ssize_t len;
    while ((len = getline(&line, &cap, stdin)) >= 0) {
        while (len > 0 && (line[len - 1] == '\n' || line[len - 1] == '\r')) line[--len] = 0;
        printf("%d %s\n", one(line, tag, &lim), line);
        fflush(stdout);
    }
    free(line);
    return 0;
}
