/* archive.c - opening an archive and the public API (spec sections 2-10, 15, 16).
 *
 * ssk_open_* scans the chunk table (reader.c), decodes everything before the first block and
 * checks it (meta.c, bindpose.cpp, bones.c, skin.c, stream.c, residual.c, groups.c) and the block
 * index against the FBLK chunks found; frame blocks (with their RBLK and PBLK chunks) are read,
 * CRC-checked and decoded when a frame in them is asked for (stream.c, residual.c, groups.c,
 * motion.c, skinning.c).
 */
#include "internal.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <zstd.h>

void ssk_limits_default(ssk_limits *l) {
    l->max_chunk_length = SSK_HARD_CHUNK_LENGTH;
    l->max_vertices = SSK_HARD_VERTICES;
    l->max_faces = SSK_HARD_FACES;
    l->max_bones = SSK_HARD_BONES;
    l->max_frames = SSK_HARD_FRAMES;
    l->max_block_frames = SSK_HARD_BLOCK_FRAMES;
    l->max_decompressed = SSK_HARD_DECOMPRESSED;
    l->max_depth = SSK_HARD_DEPTH;
}

#define CLAMP(field)                                                                                            \
    if (user->field < hard.field) out->field = user->field
static void apply_limits(ssk_limits *out, const ssk_limits *user) {
    ssk_limits hard;
    ssk_limits_default(&hard);
    *out = hard;
    if (!user) return;
    CLAMP(max_chunk_length);
    CLAMP(max_vertices);
    CLAMP(max_faces);
    CLAMP(max_bones);
    CLAMP(max_frames);
    CLAMP(max_block_frames);
    CLAMP(max_decompressed);
    CLAMP(max_depth);
}

void ssk_close(ssk_archive *a) {
    if (!a) return;
    if (a->file) fclose(a->file);
    for (int i = 0; i <= SSK_C_RSDL; i++) free(a->payload[i]);
    free(a->blocks);
    free(a->rblocks);
    free(a->pblocks);
    free(a->times);
    free(a->unit);
    free(a->producer);
    free(a->surface_ids);
    ssk__groups_free(a);
    free(a->rest);
    free(a->faces);
    free(a->sigma);
    free(a->parent);
    free(a->pivot_f);
    free(a->orient_f);
    free(a->pivot);
    free(a->orient_m);
    free(a->joints);
    free(a->wq);
    free(a->w);
    free(a->block_offset);
    free(a->first_frame);
    free(a->block_frames);
    free(a->bdata);
    free(a->keep);
    free(a->q);
    free(a->q1);
    free(a->q2);
    free(a->g);
    free(a->t);
    free(a->s);
    free(a->a);
    free(a->mat);
    free(a->mat64);
    ZSTD_freeDCtx((ZSTD_DCtx *)a->dctx);
    ssk__skin_plan_free(a->plan);
    ssk__residual_free(a->res);
    free(a->pred64);
    free(a->w64);
    free(a);
}

static int open_common(ssk_archive *a) {
    int rc = ssk__scan(a);
    if (rc) return rc;
    /* payloads of META..STRM and RSDL: in memory mode the scan has checked their CRCs; in file
     * mode they are read again and re-checked (the file may have changed) */
    for (int i = 0; i <= SSK_C_RSDL; i++) {
        const ssk_chunk *c = &a->crit[i];
        if (i == SSK_C_RSDL && !a->has_residual) continue;
        if (a->file) {
            if ((rc = ssk__chunk_payload(a, c, ssk__chunk_name(i), &a->pl[i], &a->payload[i])) != 0) return rc;
        } else {
            a->pl[i] = a->mem + c->offset + SSK_CHUNK_HEAD;
        }
    }
#define PL(i) a->pl[i], a->crit[i].length, a->crit[i].offset + SSK_CHUNK_HEAD
    if ((rc = ssk__parse_meta(a, PL(SSK_C_META))) != 0) return rc;
    if ((rc = ssk__parse_bind(a, PL(SSK_C_BIND))) != 0) return rc;
    if ((rc = ssk__parse_bones(a, PL(SSK_C_BONE))) != 0) return rc;
    if ((rc = ssk__parse_skin(a, PL(SSK_C_SKIN))) != 0) return rc;
    if ((rc = ssk__parse_strm(a, PL(SSK_C_STRM))) != 0) return rc;
    /* STRM's index against the FBLK chunks found, then RSDL, which follows STRM */
    const int64_t strm = (int64_t)a->crit[SSK_C_STRM].offset + SSK_CHUNK_HEAD;
    if (a->nblocks != a->block_count)
        return ssk__fail(a, SSK_ERR_CORRUPT, strm + SSK_STRM_BLOCK_COUNT_AT,
                         "STRM lists %u blocks, the file has %u FBLK chunks",
                         a->block_count, a->nblocks);
    for (uint32_t b = 0; b < a->block_count; b++)
        if (a->blocks[b].offset != a->block_offset[b])
            return ssk__fail(a, SSK_ERR_CORRUPT, strm + SSK_STRM_ENTRY_AT((int64_t)b),
                             "STRM: Block_Offset of block %u is %llu, the FBLK chunk is at %llu", b,
                             (unsigned long long)a->block_offset[b], (unsigned long long)a->blocks[b].offset);
    if (a->has_residual && (rc = ssk__parse_rsdl(a, PL(SSK_C_RSDL))) != 0) return rc;
#undef PL
    for (int i = SSK_C_BIND; i <= SSK_C_RSDL; i++) {  /* keep only META's payload */
        free(a->payload[i]);
        a->payload[i] = NULL;
        a->pl[i] = NULL;
    }
    /* per-frame scratch, sized by B (checked against BONE's payload) */
    const size_t nb = a->b;
    a->q = (int64_t *)calloc(SSK_MAX_PLANES * nb, sizeof(int64_t));
    a->q1 = (int64_t *)calloc(SSK_MAX_PLANES * nb, sizeof(int64_t));
    a->q2 = (int64_t *)calloc(SSK_MAX_PLANES * nb, sizeof(int64_t));
    a->g = (double *)malloc(4 * nb * sizeof(double));
    a->t = (double *)malloc(3 * nb * sizeof(double));
    a->s = (double *)malloc(3 * nb * sizeof(double));
    a->a = (double *)malloc(9 * nb * sizeof(double));
    a->mat = (float *)malloc(12 * nb * sizeof(float));
    a->mat64 = (double *)malloc(12 * nb * sizeof(double));
    if (!a->q || !a->q1 || !a->q2 || !a->g || !a->t || !a->s || !a->a || !a->mat || !a->mat64)
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the frame scratch");
    if (a->has_residual && (rc = ssk__residual_open(a)) != 0) return rc;
    /* the PGRP chunks, which follow RSDL (section 16.1) */
    if ((rc = ssk__groups_open(a)) != 0) return rc;
    return ssk__skin_plan(a);
}

static ssk_archive *new_archive(const ssk_limits *limits) {
    ssk_archive *a = (ssk_archive *)calloc(1, sizeof *a);
    if (!a) return NULL;
    apply_limits(&a->limits, limits);
    a->cached = -1;
    a->cursor = -1;
    a->motion_frame = -1;
    a->err_offset = -1;
    return a;
}

int ssk_open_memory(const void *data, size_t size, const ssk_limits *limits, ssk_archive **out) {
    if (!out) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "out is NULL");
    *out = NULL;
    if (!data && size) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "data is NULL");
    ssk_archive *a = new_archive(limits);
    if (!a) return ssk__fail(NULL, SSK_ERR_NO_MEMORY, -1, "cannot allocate the archive");
    a->mem = (const uint8_t *)data;
    a->size = size;
    int rc = open_common(a);
    if (rc) {
        ssk_close(a);
        return rc;
    }
    *out = a;
    return SSK_OK;
}

int ssk_open_file(const char *path, const ssk_limits *limits, ssk_archive **out) {
    if (!out) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "out is NULL");
    *out = NULL;
    if (!path) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "path is NULL");
    FILE *f = fopen(path, "rb");
    if (!f) {
        char why[128] = "unknown error";
        strerror_r(errno, why, sizeof why);      /* the XSI strerror_r (_POSIX_C_SOURCE) */
        return ssk__fail(NULL, SSK_ERR_IO, -1, "cannot open %s: %s", path, why);
    }
    struct stat st;
    if (fstat(fileno(f), &st) != 0 || !S_ISREG(st.st_mode) || st.st_size < 0) {
        fclose(f);
        return ssk__fail(NULL, SSK_ERR_IO, -1, "%s is not a regular file", path);
    }
    ssk_archive *a = new_archive(limits);
    if (!a) {
        fclose(f);
        return ssk__fail(NULL, SSK_ERR_NO_MEMORY, -1, "cannot allocate the archive");
    }
    a->file = f;
    a->size = (uint64_t)st.st_size;
    int rc = open_common(a);
    if (rc) {
        ssk_close(a);
        return rc;
    }
    *out = a;
    return SSK_OK;
}

int ssk_archive_error(const ssk_archive *a) { return a ? a->err : SSK_ERR_ARGUMENT; }
const char *ssk_archive_error_message(const ssk_archive *a) { return a ? a->err_msg : ""; }
int64_t ssk_archive_error_offset(const ssk_archive *a) { return a && a->err ? a->err_offset : -1; }

uint32_t ssk_vertex_count(const ssk_archive *a) { return a->n; }
uint32_t ssk_face_count(const ssk_archive *a) { return a->m; }
uint32_t ssk_bone_count(const ssk_archive *a) { return a->b; }
uint32_t ssk_frame_count(const ssk_archive *a) { return a->f; }
uint32_t ssk_influence_count(const ssk_archive *a) { return a->k; }
uint32_t ssk_block_count(const ssk_archive *a) { return a->block_count; }
uint32_t ssk_version_minor(const ssk_archive *a) { return a->minor; }
int ssk_scale_mode(const ssk_archive *a) { return a->scale_mode; }
int ssk_has_residual(const ssk_archive *a) { return a->has_residual; }
double ssk_max_error(const ssk_archive *a) { return a->has_residual ? a->max_error : 0.0; }
uint64_t ssk_file_size(const ssk_archive *a) { return a->size; }

const float *ssk_rest_positions(const ssk_archive *a) { return a->rest; }
const uint32_t *ssk_faces(const ssk_archive *a) { return a->faces; }
const uint32_t *ssk_storage_order(const ssk_archive *a) { return a->sigma; }
const uint16_t *ssk_skin_joints(const ssk_archive *a) { return a->joints; }
const float *ssk_skin_weights(const ssk_archive *a) { return a->w; }
const uint16_t *ssk_skin_weights_quantized(const ssk_archive *a) { return a->wq; }
uint32_t ssk_weight_max(const ssk_archive *a) { return a->wmax; }
const int32_t *ssk_bone_parents(const ssk_archive *a) { return a->parent; }
const float *ssk_bone_pivots(const ssk_archive *a) { return a->pivot_f; }
const float *ssk_bone_orientations(const ssk_archive *a) { return a->orient_f; }

const uint8_t *ssk_metadata_msgpack(const ssk_archive *a, size_t *size) {
    *size = a->crit[SSK_C_META].length;
    return a->pl[SSK_C_META];
}
int ssk_has_frame_times(const ssk_archive *a) { return a->has_times; }
double ssk_frame_time(const ssk_archive *a, uint32_t f) {
    if (f >= a->f) return NAN;
    return a->has_times ? a->times[f] : a->t0 + a->dt * (double)f;
}
int ssk_frame_times(ssk_archive *a, uint32_t first, uint32_t count, double *out) {
    if (!a) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "archive is NULL");
    if ((uint64_t)first + count > a->f || (count && !out))
        return ssk__fail(a, SSK_ERR_ARGUMENT, -1, "frames %u+%u outside 0:%u", first, count, a->f);
    for (uint32_t i = 0; i < count; i++) out[i] = ssk_frame_time(a, first + i);
    return SSK_OK;
}
const char *ssk_meta_unit(const ssk_archive *a) { return a->unit ? a->unit : "unit"; }
const char *ssk_meta_producer(const ssk_archive *a) { return a->producer; }
double ssk_meta_unit_m(const ssk_archive *a) { return a->unit_m; }

static int check_frame(ssk_archive *a, uint32_t frame, const void *out) {
    if (!a) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "archive is NULL");
    if (frame >= a->f) return ssk__fail(a, SSK_ERR_ARGUMENT, -1, "frame %u outside 0:%u", frame, a->f);
    if (!out) return ssk__fail(a, SSK_ERR_ARGUMENT, -1, "output is NULL");
    return SSK_OK;
}

int ssk_bone_matrices(ssk_archive *a, uint32_t frame, float *out) {
    int rc = check_frame(a, frame, out);
    if (rc || (rc = ssk__motion(a, frame)) != 0) return rc;
    memcpy(out, a->mat, (size_t)a->b * 12 * sizeof(float));
    return SSK_OK;
}

int ssk_bone_matrices_f64(ssk_archive *a, uint32_t frame, double *out) {
    int rc = check_frame(a, frame, out);
    if (rc || (rc = ssk__motion(a, frame)) != 0) return rc;
    memcpy(out, a->mat64, (size_t)a->b * 12 * sizeof(double));
    return SSK_OK;
}

int ssk_bone_motion(ssk_archive *a, uint32_t frame, double *rotation, double *translation, double *scale) {
    int rc = check_frame(a, frame, "");
    if (rc || (rc = ssk__motion(a, frame)) != 0) return rc;
    if (rotation) memcpy(rotation, a->g, (size_t)a->b * 4 * sizeof(double));
    if (translation) memcpy(translation, a->t, (size_t)a->b * 3 * sizeof(double));
    if (scale) memcpy(scale, a->s, (size_t)a->b * 3 * sizeof(double));
    return SSK_OK;
}

static int check_frames(ssk_archive *a, uint32_t first, uint32_t count, const float *out) {
    if (!a) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "archive is NULL");
    if ((uint64_t)first + count > a->f || (count && !out))
        return ssk__fail(a, SSK_ERR_ARGUMENT, -1, "frames %u+%u outside 0:%u", first, count, a->f);
    return SSK_OK;
}

/* Frames first..first+count-1 skinned (section 10) and, for a file with a residual layer and
 * `residual` set, corrected (section 15.2); the skin alone is rounded once from float64 then. */
static int skinned_frames(ssk_archive *a, uint32_t first, uint32_t count, float *out, int residual) {
    int rc = check_frames(a, first, count, out);
    if (rc) return rc;
    const size_t per = (size_t)a->n * 3;
    for (uint32_t i = 0; i < count; i++) {
        float *o = out + per * i;
        if ((rc = ssk__motion(a, first + i)) != 0) return rc;
        if (!a->has_residual) {
            ssk__skin(a, a->mat, o);
            continue;
        }
        /* section 10 "With a residual layer": the prediction in float64, then section 15.2 */
        ssk__skin64(a->rest, a->n, a->k, a->joints, a->w64, a->mat64, a->pred64);
        if (residual) {
            ssk__residual_frame(a->res, first + i, a->pred64, o);
        } else {
            for (size_t k = 0; k < per; k++) o[k] = (float)a->pred64[k];
        }
    }
    return SSK_OK;
}

int ssk_decode_frames(ssk_archive *a, uint32_t first, uint32_t count, float *out) {
    return skinned_frames(a, first, count, out, 1);
}

int ssk_skin_frames(ssk_archive *a, uint32_t first, uint32_t count, float *out) {
    return skinned_frames(a, first, count, out, 0);
}

int ssk_residual_frames(ssk_archive *a, uint32_t first, uint32_t count, float *out) {
    int rc = check_frames(a, first, count, out);
    if (rc) return rc;
    const size_t per = (size_t)a->n * 3;
    for (uint32_t i = 0; i < count; i++) {
        const uint32_t frame = first + i;
        const uint32_t block = ssk__block_of(a, frame);
        if ((rc = ssk__load_block(a, block, frame - a->first_frame[block])) != 0) return rc;
        if (a->has_residual) ssk__residual_frame(a->res, frame, NULL, out + per * i);
        else memset(out + per * i, 0, per * sizeof(float));
    }
    return SSK_OK;
}

/* ---- particle groups (section 16) ---------------------------------------------------------- */

uint32_t ssk_group_count(const ssk_archive *a) { return a->ngroups; }

int ssk_group_info(const ssk_archive *a, uint32_t group, ssk_group *out) {
    if (!a || !out) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "archive or out is NULL");
    if (group >= a->ngroups) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "group %u outside 0:%u", group, a->ngroups);
    const ssk_group_data *g = &a->groups[group];
    out->name = g->name;
    out->kind = (int)g->kind;
    out->count = g->count;
    out->max_error = g->max_error;
    out->ids = g->ids;
    out->attribute = g->attribute;
    return SSK_OK;
}

int ssk_decode_group_frames(ssk_archive *a, uint32_t group, uint32_t first, uint32_t count, float *out) {
    if (!a) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "archive is NULL");
    if (group >= a->ngroups) return ssk__fail(a, SSK_ERR_ARGUMENT, -1, "group %u outside 0:%u", group, a->ngroups);
    if (group == 0) return ssk_decode_frames(a, first, count, out);
    int rc = check_frames(a, first, count, out);
    const size_t per = (size_t)a->groups[group].count * 3;
    for (uint32_t i = 0; !rc && i < count; i++) rc = ssk__group_frame(a, group, first + i, out + per * i);
    return rc;
}

int ssk_verify(ssk_archive *a) {
    if (!a) return ssk__fail(NULL, SSK_ERR_ARGUMENT, -1, "archive is NULL");
    for (uint32_t b = 0; b < a->block_count; b++) {
        int rc = ssk__load_block(a, b, -1);
        if (!rc) rc = ssk__verify_groups(a, b);
        if (rc) return rc;
    }
    return SSK_OK;
}
