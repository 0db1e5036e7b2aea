/* bench.c - reconstruction speed of libstretchskin.
 *
 *   ssk-bench IN.ssk SECONDS OUT.f32
 *
 * Opens IN.ssk from memory once, then decodes all frames (ssk_decode_frames over the whole
 * range, block cache included) repeatedly for at least SECONDS, and prints one line:
 *   c frames=F vertices=N repeats=R seconds=S fps=X best_wall=W best_cpu=C
 * fps is over all repeats (wall clock); best_wall / best_cpu are the fastest single pass in
 * wall-clock and process CPU seconds (the latter is robust on a shared machine).
 * The last run's frames are written to OUT.f32 so the caller can check the round trip.
 *
 * A second line gives the throughput per core (one thread) of the reconstructed float32 bytes
 * against two baselines measured in the same process on the same bytes: memcpy of the frames,
 * and ZSTD_decompress of the frames compressed at level 19 (checked byte for byte):
 *   c-gbps bytes=B decode=X memcpy=Y zstd19=Z decode/memcpy=R1 decode/zstd19=R2
 * (GB/s = 1e9 bytes per second, from the fastest pass in process CPU time).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <zstd.h>

#include "stretchskin.h"

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static double cpu(void) {
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: ssk-bench IN.ssk SECONDS OUT.f32\n");
        return 64;
    }
    FILE *f = fopen(argv[1], "rb");
    if (!f) return 74;
    fseek(f, 0, SEEK_END);
    long size = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *data = malloc((size_t)size);
    if (fread(data, 1, (size_t)size, f) != (size_t)size) return 74;
    fclose(f);
    ssk_archive *a;
    int rc = ssk_open_memory(data, (size_t)size, NULL, &a);
    if (rc) {
        fprintf(stderr, "%s\n", ssk_error_message());
        return -rc;
    }
    uint32_t n = ssk_vertex_count(a), nf = ssk_frame_count(a);
    float *out = malloc((size_t)nf * n * 3 * sizeof(float));
    double budget = atof(argv[2]), t0 = now(), t;
    long repeats = 0;
    double best_wall = 1e30, best_cpu = 1e30;
    do {
        double w0 = now(), c0 = cpu();
        rc = ssk_decode_frames(a, 0, nf, out);
        double w1 = now() - w0, c1 = cpu() - c0;
        if (w1 < best_wall) best_wall = w1;
        if (c1 < best_cpu) best_cpu = c1;
        if (rc) {
            fprintf(stderr, "%s\n", ssk_archive_error_message(a));
            return -rc;
        }
        repeats++;
        t = now() - t0;
    } while (t < budget);
    printf("c frames=%u vertices=%u repeats=%ld seconds=%.4f fps=%.1f best_wall=%.6f best_cpu=%.6f\n", nf, n,
           repeats, t, nf * repeats / t, best_wall, best_cpu);
    /* the baselines, on the decoded bytes */
    const size_t bytes = (size_t)nf * n * 3 * sizeof(float);
    unsigned char *copy = malloc(bytes ? bytes : 1);
    size_t cap = ZSTD_compressBound(bytes);
    unsigned char *packed = malloc(cap);
    if (!copy || !packed) return 71;
    size_t packed_size = ZSTD_compress(packed, cap, out, bytes, 19);
    if (ZSTD_isError(packed_size)) return 70;
    double memcpy_cpu = 1e30, zstd_cpu = 1e30;
    for (double b0 = now(); now() - b0 < budget || memcpy_cpu == 1e30;) {
        double c0 = cpu();
        memcpy(copy, out, bytes);
        double c1 = cpu() - c0;
        if (c1 < memcpy_cpu) memcpy_cpu = c1;
    }
    for (double b0 = now(); now() - b0 < budget || zstd_cpu == 1e30;) {
        double c0 = cpu();
        size_t got = ZSTD_decompress(copy, bytes, packed, packed_size);
        double c1 = cpu() - c0;
        if (ZSTD_isError(got) || got != bytes || memcmp(copy, out, bytes)) {
            fprintf(stderr, "zstd round trip failed\n");
            return 70;
        }
        if (c1 < zstd_cpu) zstd_cpu = c1;
    }
    const double gb = bytes / 1e9;
    printf("c-gbps bytes=%zu decode=%.3f memcpy=%.3f zstd19=%.3f decode/memcpy=%.4f decode/zstd19=%.3f\n", bytes,
           gb / best_cpu, gb / memcpy_cpu, gb / zstd_cpu, memcpy_cpu / best_cpu, zstd_cpu / best_cpu);
    free(copy);
    free(packed);
    FILE *o = fopen(argv[3], "wb");
    fwrite(out, sizeof(float), (size_t)nf * n * 3, o);
    fclose(o);
    free(out);
    ssk_close(a);
    free(data);
    return 0;
}
