/* codes.c - prints, for each file named on the command line, the spec code (positive, 0 for
 * success) that libstretchskin gives for open + decode of every frame, one line per file:
 * "CODE PATH". Used by tests/differential.py to compare with the Python reference decoder.
 * Limits as in tools/fuzz_decoder.py: N <= 2^16, M <= 2^17, F <= 2^12, block frames <= 2^10,
 * 16 MiB per zstd frame. */
#include <stdio.h>
#include <stdlib.h>

#include "stretchskin.h"
#include "fuzz_limits.h"

int main(int argc, char **argv) {
    ssk_limits lim;
    ssk_fuzz_limits(&lim);
    for (int i = 1; i < argc; i++) {
        ssk_archive *a;
        int rc = ssk_open_file(argv[i], &lim, &a);
        if (rc == 0) {
            uint32_t n = ssk_vertex_count(a), nf = ssk_frame_count(a);
            float *out = malloc((size_t)n * 3 * sizeof(float));
            for (uint32_t f = 0; f < nf && rc == 0; f++) rc = ssk_decode_frames(a, f, 1, out);
            free(out);
            ssk_close(a);
        }
        printf("%d %s\n", -rc, argv[i]);
    }
    return 0;
}
