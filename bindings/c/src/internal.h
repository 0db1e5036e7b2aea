/* internal.h - shared state of the decoder's modules (not installed). */
#ifndef SSK_INTERNAL_H
#define SSK_INTERNAL_H

#include <stdint.h>
#include <stddef.h>
#include <stdio.h>
#include "stretchskin.h"
#include "layout.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct ssk_chunk {
    uint64_t offset;     /* file offset of Chunk_Type */
    uint32_t length;     /* payload length */
} ssk_chunk;

struct ssk_archive {
    ssk_limits limits;
    /* source: memory (mem != NULL or size 0) or file */
    const uint8_t *mem;
    FILE *file;
    uint64_t size;
    uint32_t minor;

    /* chunk table (section 3) */
    ssk_chunk crit[SSK_C_COUNT];       /* META..STRM, RSDL (when has_residual), SEND */
    uint8_t *payload[SSK_C_RSDL + 1];  /* file mode: owned copies of META..RSDL payloads */
    const uint8_t *pl[SSK_C_RSDL + 1]; /* CRC-checked payloads of META..RSDL */
    ssk_chunk pgrp[SSK_HARD_GROUPS];   /* PGRP chunks in file order (section 16) */
    uint8_t pgrp_kind[SSK_HARD_GROUPS]; /* their Kind as the scan read it (0 for an empty payload) */
    uint32_t npgrp;
    uint32_t nmoving;                  /* PGRP chunks of Kind 1 or 2: PBLK chunks per block */
    ssk_chunk *blocks;                 /* FBLK chunks in file order */
    ssk_chunk *rblocks;                /* rblocks[b]: the RBLK after blocks[b] (when has_residual) */
    ssk_chunk *pblocks;                /* pblocks[b nmoving + k]: the k-th PBLK after rblocks[b] */
    uint32_t nblocks;
    uint32_t cap_blocks;

    /* META (section 4) */
    uint32_t n, m, b, f;
    int has_times;
    double dt, t0, unit_m;
    double *times;                     /* [F] when has_times */
    char *unit, *producer;
    /* the surface's ids (section 16.1 Ids, Kind 0): source_ids, source_id_runs or 0..N-1, each
     * as its low 32 bits; nwide counts those outside 0..2^32-1 (CORRUPT in a file with PGRP
     * chunks), the first of them at vertex wide_vertex */
    uint32_t *surface_ids;             /* [N] */
    uint32_t nwide, wide_vertex;

    /* BIND (section 5) */
    float *rest;                       /* [N][3] */
    uint32_t *faces;                   /* [M][3] */
    uint32_t *sigma;                   /* [N] */

    /* BONE (section 6) */
    int32_t *parent;                   /* [B] */
    float *pivot_f;                    /* [B][3] as stored */
    float *orient_f;                   /* [B][4] as stored */
    double *pivot;                     /* [B][3] */
    double *orient_m;                  /* [B][9] O_j */

    /* SKIN (section 7) */
    uint32_t k, wmax;
    uint16_t *joints;                  /* [N][K] */
    uint16_t *wq;                      /* [N][K] */
    float *w;                          /* [N][K] */

    /* STRM (section 8) */
    uint32_t block_count;
    int scale_mode;
    double rstep, tstep, sstep;
    uint64_t *block_offset;            /* [Block_Count] */
    uint32_t *first_frame;             /* [Block_Count] */
    uint32_t *block_frames;            /* [Block_Count] */

    /* FBLK cache (section 9): one block's decompressed planes and a predictor cursor */
    int64_t cached;                    /* block index, -1 for none */
    uint8_t *bdata;                    /* decompressed Data */
    uint8_t width[SSK_MAX_PLANES];
    uint64_t plane_off[SSK_MAX_PLANES];
    int predictor;
    uint32_t bn;                       /* Block_Frames of the cached block */
    int64_t cursor;                    /* frame (in block) that q holds, -1 for none */
    int64_t *q, *q1, *q2;              /* [SSK_MAX_PLANES][B]: q[f], q[f-1], q[f-2] */
    /* a streamed block (stream.c, above SSK_STREAM_THRESHOLD): no bdata; q of the frames
     * win_first..win_first+win_count-1 (in block) kept from the last pass over its zstd frame */
    int streamed;
    uint32_t win_first, win_count;
    int32_t *keep;                     /* [win_count][planes][B] */
    void *dctx;                        /* ZSTD_DCtx */

    /* per-frame motion scratch (section 10), valid for frame motion_frame */
    int64_t motion_frame;
    double *g, *t, *s, *a;             /* [B][4], [B][3], [B][3], [B][9] */
    float *mat;                        /* [B][12] */
    double *mat64;                     /* [B][12] */

    struct ssk_skin_plan *plan;        /* skinning.c */

    /* RSDL (section 15.1) and the RBLK cache of the block in the FBLK cache (section 15.2) */
    int has_residual;
    double max_error;
    struct ssk_residual *res;          /* residual.c; NULL without a residual layer */
    double *pred64;                    /* [N][3] float64 prediction of one frame (residual archives) */
    double *w64;                       /* [N][K] W / W_max in float64 (residual archives) */

    /* particle groups (section 16, groups.c): the decoder's list, the surface first */
    struct ssk_group_data *groups;
    uint32_t ngroups;

    /* last error */
    int err;
    int64_t err_offset;
    char err_msg[320];
};

/* Blocks (FBLK, RBLK) whose payload or decompressed Data is larger than SSK_STREAM_THRESHOLD
 * bytes are not held whole: each pass streams their zstd frame in slices, checks every value
 * and keeps those of a window of frames, at most SSK_STREAM_KEEP bytes of them (at least one
 * frame). Both are compile-time settings so tests can lower them. */
#ifndef SSK_STREAM_THRESHOLD
#define SSK_STREAM_THRESHOLD (16u << 20)
#endif
#ifndef SSK_STREAM_KEEP
#define SSK_STREAM_KEEP (8u << 20)
#endif
/* The frames (in block) a pass keeps from frame `from` of a block of `frames`, `per_frame`
 * bytes each; 0 when from < 0 (a pass that only checks). */
static inline uint32_t ssk__window(int64_t from, uint32_t frames, size_t per_frame) {
    if (from < 0) return 0;
    const uint64_t fit = per_frame ? SSK_STREAM_KEEP / per_frame : frames;
    const uint64_t left = frames - (uint64_t)from;
    return (uint32_t)(fit < 1 ? 1 : fit < left ? fit : left);
}

/* Records an error in the thread and in a (may be NULL); returns code. */
int ssk__fail(ssk_archive *a, int code, int64_t offset, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

/* One particle group of the decoder's list (section 16.1; groups.c). The surface (list index 0)
 * borrows the archive's arrays. */
typedef struct ssk_group_data {
    unsigned kind;                     /* 0 surface, 1 interior, 2 carried, 3 static */
    uint32_t count;                    /* G */
    double max_error;
    char name[SSK_PGRP_NAME_MAX + 1];
    uint32_t index;                    /* its group index (the PGRP's place among the PGRP chunks) */
    uint32_t moving;                   /* Kinds 1, 2: which PBLK of a block is its own */
    uint32_t *ids;                     /* [G] */
    float *attribute;                  /* [G] or NULL */
    float *positions;                  /* [G][3]: Kinds 1, 2 the rest positions u_e, Kind 3 every frame's */
    uint32_t k;                        /* Kinds 1, 2: influences */
    uint16_t *joints;                  /* [G][K] */
    double *w64;                       /* [G][K] W / W_max */
    struct ssk_residual *res;          /* Kinds 1, 2: the PBLK of the loaded block */
    double *pred64;                    /* [G][3] */
} ssk_group_data;

/* little-endian readers */
static inline uint16_t ssk__u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static inline uint32_t ssk__u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static inline uint64_t ssk__u64(const uint8_t *p) { return ssk__u32(p) | ((uint64_t)ssk__u32(p + 4) << 32); }
float ssk__f32(const uint8_t *p);
double ssk__f64(const uint8_t *p);

/* reader.c: source access and the chunk scan (sections 2, 3) */
int ssk__read(ssk_archive *a, uint64_t offset, size_t length, const uint8_t **data, uint8_t **owned);
/* file mode: exactly `length` bytes at `offset` into buf */
int ssk__read_into(ssk_archive *a, uint64_t offset, size_t length, uint8_t *buf);
/* Step 5 for chunk c without holding its payload (read in slices in file mode) */
int ssk__chunk_crc(ssk_archive *a, const ssk_chunk *c, const char *type);
int ssk__scan(ssk_archive *a);
int ssk__chunk_payload(ssk_archive *a, const ssk_chunk *c, const char *type, const uint8_t **data,
                       uint8_t **owned);

/* zstd.c: one zstd frame of exactly `expected` bytes (section 1). *out is malloc'ed. */
int ssk__zstd_exact(ssk_archive *a, const uint8_t *src, size_t src_size, uint64_t expected,
                    uint64_t offset, const char *where, uint8_t **out);
/* The checks of section 1 that the frame header allows (limit, header, declared size, window,
 * checksum flag) for the frame filling the `size` bytes at file offset `at`; what the stream
 * functions below check as they read is the rest. */
int ssk__zstd_check(ssk_archive *a, uint64_t at, uint64_t size, uint64_t expected, const char *where);
/* A zstd frame read in bounded slices of its compressed bytes (memory: in place; file: read
 * SLICE bytes at a time): open, then read/skip its content in order, then finish, which checks
 * that the frame ends (its checksum verified) where the payload does. Any failure: CORRUPT. */
typedef struct ssk_zstream {
    ssk_archive *a;
    void *ds;                          /* ZSTD_DStream */
    uint64_t at, end;                  /* file offsets: the next compressed byte to read, the payload's end */
    uint64_t offset;                   /* where the frame starts, for messages */
    uint8_t *in;                       /* file mode: the slice buffer */
    const uint8_t *src;                /* the current slice */
    size_t in_pos, in_len;
    int ended;                         /* the frame is completely decoded */
    char where[32];
} ssk_zstream;
int ssk__zstream_open(ssk_archive *a, ssk_zstream *z, uint64_t at, uint64_t size, const char *where);
int ssk__zstream_read(ssk_zstream *z, uint8_t *out, size_t n);
int ssk__zstream_skip(ssk_zstream *z, uint64_t n);
int ssk__zstream_finish(ssk_zstream *z);
void ssk__zstream_close(ssk_zstream *z);    /* also after a failed open; idempotent */

/* meta.c (section 4) */
int ssk__parse_meta(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset);
/* bindpose.cpp (section 5) */
int ssk__parse_bind(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset);
/* bones.c (section 6) */
int ssk__parse_bones(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset);
/* skin.c (section 7) */
int ssk__parse_skin(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset);
/* A SKIN payload for `points` points, entry e belonging to point sigma[e] (e when sigma is NULL):
 * *k, *wmax and joints, quantized weights [points][K] (malloc'ed) in point order. `what` names
 * it in messages ("SKIN", "PGRP 1 Weights"). */
int ssk__parse_weights(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset, uint32_t points,
                       const uint32_t *sigma, const char *what, uint32_t *k, uint32_t *wmax, uint16_t **joints,
                       uint16_t **wq);
/* stream.c (sections 8, 9) */
int ssk__parse_strm(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset);
/* Loads block `block` (FBLK and, with a residual layer, RBLK), all its values checked, so that
 * frame `frame` (in block) can be produced; frame -1: only load and check. */
int ssk__load_block(ssk_archive *a, uint32_t block, int64_t frame);
uint32_t ssk__block_of(const ssk_archive *a, uint32_t frame);
/* a->q := q of frame f_in_block of the loaded block (for a streamed one, within its window) */
void ssk__advance(ssk_archive *a, uint32_t f_in_block);
/* motion.c (section 10 steps 1-5): motion of frame `frame` into a->g/t/s/a/mat */
int ssk__motion(ssk_archive *a, uint32_t frame);
/* the 2^48 bound of section 10 over every frame of the block being loaded (its FBLK decoded) */
int ssk__block_motion(ssk_archive *a, uint32_t block);
/* skinning.c (section 10 step 6) */
int ssk__skin_plan(ssk_archive *a);
void ssk__skin_plan_free(struct ssk_skin_plan *p);
void ssk__skin(const ssk_archive *a, const float *mat, float *out);
/* float64 skinning, the prediction P of a residual archive or of a group: [n][3] of the points
 * rest [n][3] with k influences (joints, w64 = W / W_max, [n][k]) */
void ssk__skin64(const float *rest, uint32_t n, uint32_t k, const uint16_t *joints, const double *w64,
                 const double *mat64, double *out);
/* residual.c (section 15) */
int ssk__parse_rsdl(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset);
int ssk__residual_open(ssk_archive *a);             /* the surface's state, after BIND and RSDL */
/* The state of a residual over n points, entry e belonging to point sigma[e] (e when sigma is
 * NULL), read with max_error; NULL when out of memory (recorded). */
struct ssk_residual *ssk__residual_new(ssk_archive *a, uint32_t n, const uint32_t *sigma, double max_error);
void ssk__residual_free(struct ssk_residual *r);
/* Block `block`'s RBLK (group < 0) or PBLK of group index `group` in chunk c (its CRC checked
 * here), as ssk__load_block; a streamed one is passed over again when `frame` is outside its
 * window */
int ssk__load_residual(ssk_archive *a, struct ssk_residual *r, const ssk_chunk *c, int64_t group, uint32_t block,
                       int64_t frame);
void ssk__residual_drop(struct ssk_residual *r);     /* forget the cached block */
/* frame `frame` of the loaded block: out[v][c] = P + Step q (float64, rounded to float32), or
 * Step q alone when pred is NULL; pred and out are [n][3] in point order */
void ssk__residual_frame(struct ssk_residual *r, uint32_t frame, const double *pred, float *out);
/* A PGRP's Positions (section 16.1): the RBLK payload p[0..n) at file offset `offset` for
 * `points` points, one frame, read with max_error, as float32 Step q (each |Step q| <= 2^48)
 * into out [points][3]. */
int ssk__residual_positions(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset, uint32_t points,
                            double max_error, const char *what, float *out);
/* groups.c (section 16): the PGRP chunks after RSDL, then the list of groups (the surface first) */
int ssk__groups_open(ssk_archive *a);
void ssk__groups_free(ssk_archive *a);
/* loads and checks every PBLK of block `block` (ssk_verify) */
int ssk__verify_groups(ssk_archive *a, uint32_t block);
void ssk__groups_drop(ssk_archive *a);
/* frame `frame` of list entry `group` (>= 1): [G][3] float32 into out (section 16.3) */
int ssk__group_frame(ssk_archive *a, uint32_t group, uint32_t frame, float *out);
/* meta.c: the UTF-8 rule of msgpack strings (RFC 3629: no overlong form, no surrogate, <= U+10FFFF) */
int ssk__utf8_valid(const uint8_t *s, size_t n);

#ifdef __cplusplus
}
#endif
#endif
