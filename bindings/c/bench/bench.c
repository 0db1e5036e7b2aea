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
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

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
    FILE *o = fopen(argv[3], "wb");
    fwrite(out, sizeof(float), (size_t)nf * n * 3, o);
    fclose(o);
    free(out);
    ssk_close(a);
    free(data);
    return 0;
}
