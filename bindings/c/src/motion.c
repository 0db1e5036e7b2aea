/* motion.c - quantized values to bone transforms (spec section 10, steps 1-5), in float64.
 *
 * Takes the integers of one frame (the cursor of stream.c) and the rest bones; gives, per bone,
 * g_j (rotation), t_j (pivot position), s_j (scale), A_j = R_j S_j and the affine matrix
 * [A_j | t_j - A_j p_j] in float64 and float32.
 */
#include "internal.h"

#include <math.h>
#include <string.h>

/* R(w,x,y,z) of section 10 step 2, row-major. */
void ssk__quat_matrix(const double q[4], double m[9]) {
    double w = q[0], x = q[1], y = q[2], z = q[3];
    m[0] = 1 - 2 * (y * y + z * z); m[1] = 2 * (x * y - w * z);     m[2] = 2 * (x * z + w * y);
    m[3] = 2 * (x * y + w * z);     m[4] = 1 - 2 * (x * x + z * z); m[5] = 2 * (y * z - w * x);
    m[6] = 2 * (x * z - w * y);     m[7] = 2 * (y * z + w * x);     m[8] = 1 - 2 * (x * x + y * y);
}

static void matmul3(const double *x, const double *y, double *out) {
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            out[3 * r + c] = x[3 * r] * y[c] + x[3 * r + 1] * y[3 + c] + x[3 * r + 2] * y[6 + c];
}

/* Steps 1-2 for bone j: the local rotation l_j from the frame's integers, then g_j. */
static void rotation(ssk_archive *a, uint32_t j) {
    const uint32_t nb = a->b;
    const int32_t par = a->parent[j];
    double *g = a->g + 4 * j;
    /* 1. r_j = Rotation_Step * qr_j, theta = |r_j|; l_j = (cos(theta/2), sin(theta/2) r_j / theta),
     * l_j = (1, 0, 0, 0) when r_j = 0 (the reference uses (1, r/2) below theta 1e-12) */
    double r[3], l[4];
    for (int c = 0; c < 3; c++) r[c] = a->rstep * (double)a->q[(size_t)(SSK_PLANE_ROTATION + c) * nb + j];
    double theta = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
    double kf = theta < 1e-12 ? 0.5 : sin(0.5 * theta) / theta;
    l[0] = cos(0.5 * theta);
    l[1] = r[0] * kf;
    l[2] = r[1] * kf;
    l[3] = r[2] * kf;
    /* 2. g_j = l_j for a root, g_parent * l_j otherwise */
    if (par < 0) {
        memcpy(g, l, sizeof l);
    } else {
        const double *h = a->g + 4 * (size_t)par;
        g[0] = h[0] * l[0] - h[1] * l[1] - h[2] * l[2] - h[3] * l[3];
        g[1] = h[0] * l[1] + h[1] * l[0] + h[2] * l[3] - h[3] * l[2];
        g[2] = h[0] * l[2] - h[1] * l[3] + h[2] * l[0] + h[3] * l[1];
        g[3] = h[0] * l[3] + h[1] * l[2] - h[2] * l[1] + h[3] * l[0];
    }
}

/* Steps 3-4 for bone j: s_j and A_j = R_j S_j, with R_j = R(g_j). */
static void deformation(ssk_archive *a, uint32_t j) {
    const uint32_t nb = a->b;
    double *s = a->s + 3 * j, *A = a->a + 9 * j;
    double R[9];
    ssk__quat_matrix(a->g + 4 * j, R);
    /* 3. s_j = exp(Scale_Step qs_j), S_j = O_j diag(s_j) O_j^T; 4. A_j = R_j S_j */
    if (a->scale_mode == SSK_SCALE_AXIS) {
        const double *O = a->orient_m + 9 * j;
        double S[9];
        for (int c = 0; c < 3; c++) s[c] = exp(a->sstep * (double)a->q[(size_t)(SSK_PLANE_SCALE + c) * nb + j]);
        for (int x = 0; x < 3; x++)
            for (int y = 0; y < 3; y++)
                S[3 * x + y] = O[3 * x] * s[0] * O[3 * y] + O[3 * x + 1] * s[1] * O[3 * y + 1] +
                               O[3 * x + 2] * s[2] * O[3 * y + 2];
        matmul3(R, S, A);
    } else {
        s[0] = s[1] = s[2] = 1.0;
        memcpy(A, R, sizeof R);
    }
}

/* Step 5 for bone j: t_j. */
static void pivot_position(ssk_archive *a, uint32_t j) {
    const uint32_t nb = a->b;
    const int32_t par = a->parent[j];
    double *t = a->t + 3 * j;
    /* 5. t_j = c_j + Translation_Step * qt_j, c_j = p_j for a root and
     * A_parent (p_j - p_parent) + t_parent otherwise */
    const double *p = a->pivot + 3 * j;
    double cj[3];
    if (par < 0) {
        memcpy(cj, p, sizeof cj);
    } else {
        const double *pp = a->pivot + 3 * (size_t)par, *Ap = a->a + 9 * (size_t)par, *tp = a->t + 3 * (size_t)par;
        double d[3] = {p[0] - pp[0], p[1] - pp[1], p[2] - pp[2]};
        for (int c = 0; c < 3; c++) cj[c] = Ap[3 * c] * d[0] + Ap[3 * c + 1] * d[1] + Ap[3 * c + 2] * d[2] + tp[c];
    }
    for (int c = 0; c < 3; c++) t[c] = cj[c] + a->tstep * (double)a->q[(size_t)(SSK_PLANE_TRANSLATION + c) * nb + j];
}

/* The affine [A_j | t_j - A_j p_j] of bone j in float64 and float32; -1 if an entry is out of
 * bounds (its index in *bad). */
static int affine(ssk_archive *a, uint32_t j, int *bad) {
    const double *A = a->a + 9 * j, *t = a->t + 3 * j, *p = a->pivot + 3 * j;
    double *m = a->mat64 + 12 * j;
    float *mf = a->mat + 12 * j;
    for (int c = 0; c < 3; c++) {
        m[4 * c] = A[3 * c];
        m[4 * c + 1] = A[3 * c + 1];
        m[4 * c + 2] = A[3 * c + 2];
        m[4 * c + 3] = t[c] - (A[3 * c] * p[0] + A[3 * c + 1] * p[1] + A[3 * c + 2] * p[2]);
    }
    /* "Every entry of every bone matrix [A_j | t_j - A_j p_j], computed in float64, MUST be
     * finite and at most 2^48 in magnitude" (checked before the float32 conversion) */
    for (int c = 0; c < 12; c++) {
        if (!(fabs(m[c]) <= SSK_COORD_BOUND)) {
            *bad = c;
            return -1;
        }
        mf[c] = (float)m[c];
    }
    return 0;
}

/* Steps 1-5 for every bone of the frame the cursor holds (frame `frame` of block `block`). */
static int bones(ssk_archive *a, uint32_t block, uint32_t frame) {
    a->motion_frame = -1;          /* the scratch is overwritten below */
    for (uint32_t j = 0; j < a->b; j++) {     /* parents come first */
        rotation(a, j);
        deformation(a, j);
        pivot_position(a, j);
        int bad;
        if (affine(a, j, &bad))
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)a->blocks[block].offset,
                             "bone matrix entry %g is beyond 2^48 or not finite (frame %u, bone %u)",
                             a->mat64[12 * (size_t)j + bad], frame, j);
    }
    return SSK_OK;
}

int ssk__motion(ssk_archive *a, uint32_t frame) {
    if (a->motion_frame == (int64_t)frame) return SSK_OK;
    uint32_t block = ssk__block_of(a, frame);
    int rc = ssk__load_block(a, block, frame - a->first_frame[block]);
    if (rc) return rc;
    ssk__advance(a, frame - a->first_frame[block]);
    if ((rc = bones(a, block, frame)) != 0) return rc;
    a->motion_frame = frame;
    return SSK_OK;
}

int ssk__block_motion(ssk_archive *a, uint32_t block) {
    for (uint32_t f = 0; f < a->bn; f++) {
        ssk__advance(a, f);
        int rc = bones(a, block, a->first_frame[block] + f);
        if (rc) return rc;
    }
    a->motion_frame = -1;
    return SSK_OK;
}
