/* decode_minimal.c - a program built against an installed libstretchskin (install_test.sh).
 *
 *   decode_minimal IN.ssk EXPECTED.f32
 *
 * Opens IN.ssk, decodes every frame and compares frame 0 with the first frame of EXPECTED.f32
 * within the tolerance of spec section 10 (tau = 1e-5 D + 1e-6 X, D the rest-pose bounding-box
 * diagonal). Prints "frames F vertices N" and exits 0 when they agree, 1 otherwise. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include <stretchskin.h>

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: decode_minimal IN.ssk EXPECTED.f32\n");
        return 2;
    }
    ssk_archive *a;
    if (ssk_open_file(argv[1], NULL, &a) != SSK_OK) {
        fprintf(stderr, "decode_minimal: %s\n", ssk_error_message());
        return 1;
    }
    const uint32_t n = ssk_vertex_count(a), nf = ssk_frame_count(a);
    const size_t per = (size_t)n * 3;
    float *frames = malloc(per * nf * sizeof(float)), *expected = malloc(per * sizeof(float));
    FILE *e = fopen(argv[2], "rb");
    int ok = frames && expected && e && fread(expected, sizeof(float), per, e) == per;
    if (e) fclose(e);
    if (ok && ssk_decode_frames(a, 0, nf, frames) != SSK_OK) {
        fprintf(stderr, "decode_minimal: %s\n", ssk_archive_error_message(a));
        ok = 0;
    }
    if (ok) {
        const float *rest = ssk_rest_positions(a);
        double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY}, d2 = 0, x = 0;
        for (size_t i = 0; i < per; i++) {
            lo[i % 3] = fmin(lo[i % 3], rest[i]);
            hi[i % 3] = fmax(hi[i % 3], rest[i]);
            x = fmax(x, fabs(expected[i]));
        }
        for (int c = 0; c < 3; c++) d2 += (hi[c] - lo[c]) * (hi[c] - lo[c]);
        const double tau = 1e-5 * sqrt(d2) + 1e-6 * x;
        for (size_t i = 0; ok && i < per; i++)
            if (!(fabs((double)frames[i] - expected[i]) <= tau)) {
                fprintf(stderr, "decode_minimal: frame 0 value %zu is %g, expected %g\n", i, frames[i], expected[i]);
                ok = 0;
            }
    }
    if (ok) printf("frames %u vertices %u\n", nf, n);
    free(frames);
    free(expected);
    ssk_close(a);
    return ok ? 0 : 1;
}
