/* bones.c - BONE chunk: parents, rest pivots, rest orientations (spec section 6).
 *
 * Takes the CRC-checked BONE payload and B from META; gives parent[B], the stored float32
 * pivots and orientations, and in float64 the pivots p_j and O_j = R(o_j / |o_j|).
 */
#include "internal.h"

#include <math.h>
#include <stdlib.h>

void ssk__quat_matrix(const double q[4], double m[9]);

int ssk__parse_bones(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset) {
    const uint32_t b = a->b;       /* <= 4096: no overflow below */
    /* "The payload length MUST be exactly 4 + 32 B" */
    const size_t want = SSK_BONE_HEAD + SSK_BONE_RECORD * (size_t)b;
    if (n != want)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "BONE: expected %zu bytes for %u bones, found %zu", want,
                         b, n);
    uint32_t count = ssk__u32(p);
    if (count != b)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "BONE: Bone_Count %u differs from META bone_count %u",
                         count, b);
    a->parent = (int32_t *)malloc(b * sizeof(int32_t));
    a->pivot_f = (float *)malloc(b * 3 * sizeof(float));
    a->orient_f = (float *)malloc(b * 4 * sizeof(float));
    a->pivot = (double *)malloc(b * 3 * sizeof(double));
    a->orient_m = (double *)malloc(b * 9 * sizeof(double));
    if (!a->parent || !a->pivot_f || !a->orient_f || !a->pivot || !a->orient_m)
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "BONE: out of memory");
    /* Parent: "-1 for a root, else 0 <= Parent < j" */
    for (uint32_t j = 0; j < b; j++) {
        const uint8_t *r = p + SSK_BONE_HEAD + SSK_BONE_RECORD * (size_t)j;
        int32_t parent = (int32_t)ssk__u32(r);
        if (!(parent == -1 || (parent >= 0 && (uint32_t)parent < j)))
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)(offset + SSK_BONE_HEAD + SSK_BONE_RECORD * j),
                             "BONE: bone %u has parent %d, expected -1 or 0..%d", j, parent, (int)j - 1);
        a->parent[j] = parent;
        for (int c = 0; c < 3; c++) a->pivot_f[3 * j + c] = ssk__f32(r + SSK_BONE_PIVOT_AT + 4 * c);
        for (int c = 0; c < 4; c++) a->orient_f[4 * j + c] = ssk__f32(r + SSK_BONE_ORIENTATION_AT + 4 * c);
    }
    /* Pivot and Orientation: finite */
    for (uint32_t j = 0; j < b; j++) {
        int ok = 1;
        for (int c = 0; c < 3; c++) ok &= isfinite(a->pivot_f[3 * j + c]) != 0;
        for (int c = 0; c < 4; c++) ok &= isfinite(a->orient_f[4 * j + c]) != 0;
        if (!ok)
            return ssk__fail(a, SSK_ERR_CORRUPT,
                             (int64_t)(offset + SSK_BONE_HEAD + SSK_BONE_PIVOT_AT + SSK_BONE_RECORD * j),
                             "BONE: bone %u has a non-finite pivot or orientation", j);
    }
    /* "abs(norm - 1) <= 1e-3"; "Decoders normalise o_j (in float64) and use O_j = R(o_j / |o_j|)" */
    for (uint32_t j = 0; j < b; j++) {
        double q[4], ss = 0;
        for (int c = 0; c < 4; c++) {
            q[c] = a->orient_f[4 * j + c];
            ss += q[c] * q[c];
        }
        double norm = sqrt(ss);
        if (!(fabs(norm - 1) <= SSK_ORIENTATION_TOLERANCE))
            return ssk__fail(a, SSK_ERR_CORRUPT,
                             (int64_t)(offset + SSK_BONE_HEAD + SSK_BONE_ORIENTATION_AT + SSK_BONE_RECORD * j),
                             "BONE: bone %u orientation has norm %.6g, expected 1 within %g", j, norm,
                             SSK_ORIENTATION_TOLERANCE);
        for (int c = 0; c < 4; c++) q[c] /= norm;
        ssk__quat_matrix(q, a->orient_m + 9 * j);
        for (int c = 0; c < 3; c++) a->pivot[3 * j + c] = a->pivot_f[3 * j + c];
    }
    return SSK_OK;
}
