/*
 * stretchskin.h - C11 decoder for stretchskin archives (.ssk), format version 1.x.
 *
 * The format is defined by format-spec/spec.md ("the spec"); section numbers below refer to it.
 *
 * SAFETY. Every function that takes archive bytes (ssk_open_memory, ssk_open_file) and every
 * function that decodes frame blocks (ssk_decode_frames, ssk_skin_frames, ssk_residual_frames,
 * ssk_decode_group_frames, ssk_bone_matrices, ssk_bone_motion, ssk_verify) is SAFE ON UNTRUSTED INPUT: any byte sequence gives either success or one of
 * the negative codes below, never a crash, an out-of-bounds access, or an allocation whose
 * size comes from a header before that size was checked against the bytes present and the
 * limits (spec section 12). Memory grows with what the input actually holds, within the
 * limits: the decompressed zstd payloads of SKIN and of frame blocks up to 16 MiB (each at most
 * ssk_limits.max_decompressed; larger blocks are streamed: at most 8 MiB of zstd window per
 * stream, 4 streams at once, and 8 MiB of kept values per block, so one frame of any file
 * decodes within about 64 MB beyond the arrays sized by N, K and B), the Draco
 * library's own allocations (which it bounds by the bitstream it is given), arrays sized by N,
 * M, K and B once those are confirmed by the decoded Draco mesh and the chunk sizes (roughly
 * 60 + 12 K bytes per vertex with the skinning plan, plus 80 bytes per vertex while opening;
 * 56 + 8 K more per vertex with a residual layer, whose frames come from a cursor over the block, never
 * from an array of N x Block_Frames), and msgpack-c's object tree (at most about 48 bytes per
 * META payload byte, freed at open); with particle groups (spec section 16), per particle of a
 * group its id and attribute (8 bytes), its positions (12), and for a moving group its weights
 * (10 K) and the state of its residual cursor (56), plus 4 bytes per particle of all groups while
 * opening (the check that ids are distinct).
 *
 * Preconditions on the CALLER (violating them is undefined behaviour, not a decode error):
 *  - pointer arguments documented as "must not be NULL" are valid;
 *  - output buffers have at least the documented number of elements;
 *  - an ssk_archive is used by one thread at a time (decoding keeps a block cache in it);
 *    distinct archives may be used from distinct threads concurrently;
 *  - for ssk_open_memory, the bytes stay valid and unchanged until ssk_close.
 * Functions check their arguments where that is cheap (NULL archive, frame ranges) and
 * return SSK_ERR_ARGUMENT then.
 *
 * ERRORS. Functions that can fail return int: 0 (SSK_OK) or a negative code. Codes -1..-10 are
 * minus the codes of spec section 13 and are stable; codes <= -100 are API errors of this
 * library (no file-format meaning). Each failure records, per thread, a message and the file
 * offset of the structure at fault (ssk_error_message, ssk_error_offset); decode functions
 * that take an archive also record them in the archive (ssk_archive_error_*).
 *
 * All multi-byte outputs are in host byte order (the file's little-endian values are
 * converted). Matrices are row-major.
 */
#ifndef STRETCHSKIN_H
#define STRETCHSKIN_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SSK_VERSION_MAJOR 1   /* format major version this library decodes */
#define SSK_VERSION_MINOR 3   /* format minor version it was written against (any minor decodes) */
#define SSK_LIBRARY_VERSION "0.1.0"

/* ---- error codes (spec section 13, negated) ------------------------------------------- */
enum {
    SSK_OK = 0,
    SSK_ERR_NOT_ARCHIVE = -1,          /* the signature is wrong */
    SSK_ERR_UNSUPPORTED_VERSION = -2,  /* Version_Major is not 1 */
    SSK_ERR_RESERVED = -3,             /* a reserved field is not 0 / unassigned enum value */
    SSK_ERR_TRUNCATED = -4,            /* the input ends before a structure or before SEND */
    SSK_ERR_CHECKSUM = -5,             /* a chunk's CRC-32 does not match */
    SSK_ERR_CORRUPT = -6,              /* a value violates a constraint of the spec */
    SSK_ERR_LIMIT = -7,                /* a count or length exceeds a limit (section 12) */
    SSK_ERR_UNKNOWN_CRITICAL = -8,     /* a critical chunk of unknown type */
    SSK_ERR_CHUNK_ORDER = -9,          /* a critical chunk missing, repeated or out of order */
    SSK_ERR_BIND_POSE = -10,           /* the bind pose fails section 5 */
    /* API errors of this library (not file-format errors) */
    SSK_ERR_ARGUMENT = -100,           /* NULL archive/pointer or frame range outside 0..F */
    SSK_ERR_NO_MEMORY = -101,          /* an allocation failed (sizes were within the limits) */
    SSK_ERR_IO = -102                  /* the file cannot be opened, sized or read */
};

/* Name of a code: "NOT_ARCHIVE", ..., "BIND_POSE", "OK", "ARGUMENT", "NO_MEMORY", "IO", or
 * "UNKNOWN" for any other value. Never NULL; a static string. Thread-safe. */
const char *ssk_error_name(int code);

/* Message of the last failure in the calling thread ("" if none). The pointer stays valid
 * until the next failing call in this thread. */
const char *ssk_error_message(void);

/* File offset of the structure at fault in the last failure in the calling thread, or -1 when
 * the failure concerns no byte of a file (SSK_ERR_ARGUMENT, SSK_ERR_NO_MEMORY, ...). */
int64_t ssk_error_offset(void);

/* ---- limits (spec section 12) ---------------------------------------------------------- */
typedef struct ssk_limits {
    uint32_t max_chunk_length;   /* hard limit 2^30 bytes */
    uint32_t max_vertices;       /* N, hard limit 2^24 */
    uint32_t max_faces;          /* M, hard limit 2^25 */
    uint32_t max_bones;          /* B, hard limit 4096 */
    uint32_t max_frames;         /* F, hard limit 2^28 */
    uint32_t max_block_frames;   /* frames in one block, hard limit 65536 */
    uint64_t max_decompressed;   /* decompressed bytes of one zstd frame, hard limit 2^30 */
    uint32_t max_depth;          /* msgpack nesting depth, hard limit 32 */
} ssk_limits;

/* Fills *limits with the hard limits. limits must not be NULL. */
void ssk_limits_default(ssk_limits *limits);

/* ---- opening ---------------------------------------------------------------------------- */
typedef struct ssk_archive ssk_archive;

/* Opens an archive held in memory. Safe on untrusted input.
 *
 * Runs spec section 3 steps 1-6 over the whole file (signature, header, every chunk header,
 * the CRC of every chunk but FBLK, RBLK and PBLK, chunk order), then decodes and checks META,
 * BIND, BONE, SKIN, STRM, RSDL when present and every PGRP (step 7), the block index against the
 * FBLK chunks found, and that the particle ids of all groups are distinct. FBLK payloads, with
 * the RBLK after each in a file with a residual layer, are read, CRC-checked and decoded when a
 * frame in them is first asked for (or by ssk_verify); a PBLK, when a frame of its group in its
 * block is (ssk_decode_group_frames, or ssk_verify).
 *
 * data:   the archive's bytes; may be NULL only when size is 0. NOT copied: it must stay valid
 *         and unchanged until ssk_close(*out).
 * limits: NULL for the hard limits, else caller limits; any field above its hard limit is
 *         treated as the hard limit (a caller can lower limits, never raise them).
 * out:    must not be NULL; receives the archive on success, NULL on failure.
 * Returns SSK_OK or a negative code; on failure nothing stays allocated. */
int ssk_open_memory(const void *data, size_t size, const ssk_limits *limits, ssk_archive **out);

/* Opens an archive file by path (read with random access; it is not loaded whole: opening
 * reads the header of every chunk and the payload of every chunk but FBLK (for its CRC, in
 * 64 KiB pieces for ancillary chunks); a frame block is read when used). Safe on untrusted
 * input. The file is kept open until ssk_close; if it shrinks meanwhile, reads report
 * SSK_ERR_TRUNCATED (or SSK_ERR_CHECKSUM if it changed). path must not be NULL.
 * Returns SSK_OK, a negative format code, or SSK_ERR_IO if it cannot be opened or read. */
int ssk_open_file(const char *path, const ssk_limits *limits, ssk_archive **out);

/* Frees the archive and everything it owns (all pointers returned by accessors become
 * invalid). NULL is a no-op. */
void ssk_close(ssk_archive *archive);

/* Per-archive record of the last failure of a function given this archive (code, message,
 * offset as for ssk_error_*). archive must not be NULL. */
int ssk_archive_error(const ssk_archive *archive);
const char *ssk_archive_error_message(const ssk_archive *archive);
int64_t ssk_archive_error_offset(const ssk_archive *archive);

/* ---- counts and header values (archive must not be NULL; these cannot fail) ------------- */
uint32_t ssk_vertex_count(const ssk_archive *archive);     /* N */
uint32_t ssk_face_count(const ssk_archive *archive);       /* M */
uint32_t ssk_bone_count(const ssk_archive *archive);       /* B */
uint32_t ssk_frame_count(const ssk_archive *archive);      /* F */
uint32_t ssk_influence_count(const ssk_archive *archive);  /* K, influences per vertex */
uint32_t ssk_block_count(const ssk_archive *archive);      /* FBLK chunks */
uint32_t ssk_version_minor(const ssk_archive *archive);    /* Version_Minor of the file */
int ssk_scale_mode(const ssk_archive *archive);            /* STRM Scale_Mode: 0 or 1 */
/* 1 when the file has a residual layer (an RSDL chunk, spec section 15), else 0. */
int ssk_has_residual(const ssk_archive *archive);
/* RSDL Max_Error (scene units, finite, > 0): every coordinate ssk_decode_frames gives is within
 * it of the writer's input (spec section 11). 0 when the file has no residual layer, whose
 * frames carry no bound. */
double ssk_max_error(const ssk_archive *archive);
uint64_t ssk_file_size(const ssk_archive *archive);

/* ---- rig (pointers owned by the archive, valid until ssk_close) ------------------------- */
/* Rest positions v_i, float32 [N][3], in the input's vertex order (spec section 5). */
const float *ssk_rest_positions(const ssk_archive *archive);
/* Faces, uint32 [M][3] vertex indices, in Draco's order (spec section 5 rule 5). */
const uint32_t *ssk_faces(const ssk_archive *archive);
/* Storage order sigma, uint32 [N] (spec section 5): SKIN entry e belongs to vertex sigma[e]. */
const uint32_t *ssk_storage_order(const ssk_archive *archive);
/* Skin joints, uint16 [N][K] bone indices (< B), vertex-major, in vertex order. */
const uint16_t *ssk_skin_joints(const ssk_archive *archive);
/* Skin weights, float32 [N][K] = quantized weight / W_max (each row sums to 1 up to rounding). */
const float *ssk_skin_weights(const ssk_archive *archive);
/* Quantized skin weights, uint16 [N][K]; each row sums to exactly ssk_weight_max(). */
const uint16_t *ssk_skin_weights_quantized(const ssk_archive *archive);
uint32_t ssk_weight_max(const ssk_archive *archive);       /* 255 or 65535 */
/* Bone parents, int32 [B]: -1 for a root, else 0 <= parent[j] < j. */
const int32_t *ssk_bone_parents(const ssk_archive *archive);
/* Rest pivots p_j, float32 [B][3], as stored. */
const float *ssk_bone_pivots(const ssk_archive *archive);
/* Rest orientations o_j, float32 [B][4] (w, x, y, z), as stored (norm within 1e-3 of 1;
 * the decoder normalises them in float64). */
const float *ssk_bone_orientations(const ssk_archive *archive);

/* ---- metadata (spec section 4) ---------------------------------------------------------- */
/* The META payload (one msgpack map, checked), for keys this API does not expose. *size
 * receives its length. Valid until ssk_close. archive and size must not be NULL. */
const uint8_t *ssk_metadata_msgpack(const ssk_archive *archive, size_t *size);
/* 1 when the file gives per-frame `times`, 0 when it gives `dt` (and `t0`). */
int ssk_has_frame_times(const ssk_archive *archive);
/* Time of frame f in seconds: t0 + f dt, or times[f]. NaN if f >= F. */
double ssk_frame_time(const ssk_archive *archive, uint32_t frame);
/* Times of frames first..first+count-1 into out[count]. SSK_ERR_ARGUMENT if outside 0..F. */
int ssk_frame_times(ssk_archive *archive, uint32_t first, uint32_t count, double *out);
/* Optional string keys `unit` (default "unit") and `producer` (NULL if absent), NUL-terminated
 * copies (a string holding a NUL byte is cut there). Valid until ssk_close. */
const char *ssk_meta_unit(const ssk_archive *archive);
const char *ssk_meta_producer(const ssk_archive *archive);
/* `unit_m` (metres per unit), or 0 when absent. */
double ssk_meta_unit_m(const ssk_archive *archive);

/* ---- frames (spec sections 9, 10 and 15). Safe on untrusted input. ---------------------
 * A frame's block is read, CRC-checked and fully validated (every |q| <= 2^28; with a residual
 * layer its RBLK too, every running sum |y| <= 2^30 and |q| <= 2^28) before any of its values is
 * used; the last block used is cached, so reading frames in increasing order costs one pass
 * over each block. Errors of a block (CHECKSUM, CORRUPT, RESERVED, LIMIT, TRUNCATED when a file
 * shrank), its RBLK's included, are returned by every call that needs the block. */

/* Per-bone affine matrices [A_j | t_j - A_j p_j] of one frame, float32 [B][3][4] row-major,
 * such that v'_i = sum_k w_k M_{J_k} [v_i; 1] (GPU skinning). Computed in float64 (spec 10
 * steps 1-5) and rounded. out must hold 12 B floats. */
int ssk_bone_matrices(ssk_archive *archive, uint32_t frame, float *out);
/* The same in float64. out must hold 12 B doubles. */
int ssk_bone_matrices_f64(ssk_archive *archive, uint32_t frame, double *out);
/* The motion of each bone in one frame (spec 10): rotation g_j (w, x, y, z) [B][4], pivot
 * world position t_j [B][3], scale factors s_j [B][3] (1 when Scale_Mode is 0). Any output
 * pointer may be NULL to skip it. */
int ssk_bone_motion(ssk_archive *archive, uint32_t frame, double *rotation, double *translation,
                    double *scale);

/* The decoded positions of frames first..first+count-1, float32 [count][N][3] frame-major in
 * vertex order, into out (3 N count floats).
 *  - Without a residual layer: CPU skinning (spec 10 step 6) in float32 with the same matrices
 *    as ssk_bone_matrices (within tau_f of the exact result, spec 10).
 *  - With a residual layer (ssk_has_residual): the prediction P skinned in float64 with the
 *    matrices of ssk_bone_matrices_f64, plus Step q of the block's RBLK, in float64, rounded to
 *    float32 (spec 15.2): every coordinate within Max_Error (ssk_max_error) of the writer's input.
 * SSK_ERR_ARGUMENT if first + count > F or out is NULL with count > 0. On a decode error, the
 * frames before the failing one are written.
 * Cost: one block decompression per block touched (the last block stays cached), then per frame
 * O(B) for the bone transforms, O(N K) for skinning and O(N) for the residual; reading a frame
 * earlier in the cached block than the previous one replays the block's predictors from its
 * first frame. */
int ssk_decode_frames(ssk_archive *archive, uint32_t first, uint32_t count, float *out);

/* The skinned prediction alone, without the residual (the same layout, arguments and errors as
 * ssk_decode_frames; a residual archive's RBLK is validated too): for a file without a residual
 * layer exactly ssk_decode_frames's values; for one with it, the prediction P of spec 10
 * skinned in float64 and rounded to float32, what ssk_decode_frames adds Step q to. It is within
 * tau_f of the exact skinning, not within Max_Error of the writer's input. */
int ssk_skin_frames(ssk_archive *archive, uint32_t first, uint32_t count, float *out);

/* The residual alone: Step q[c][e][f] of each vertex (spec 15.2), computed in float64 and
 * rounded to float32, [count][N][3] frame-major in vertex order (the same layout, arguments and
 * errors as ssk_decode_frames); all zeros for a file without a residual layer. A viewer adds it
 * to its own (GPU, float32) skinning of ssk_bone_matrices, or to ssk_skin_frames; the sum is
 * then within tau_f (spec 10) of ssk_decode_frames. */
int ssk_residual_frames(ssk_archive *archive, uint32_t first, uint32_t count, float *out);

/* Reads and validates every frame block now (CRC, header, zstd, |q| bound), with its RBLK and
 * PBLK chunks in a file with a residual layer (CRC, header, zstd, running-sum and |q| bounds). */
int ssk_verify(ssk_archive *archive);

/* ---- particle groups (spec section 16, format 1.3) ---------------------------------------
 * A file lists its particles in groups: group 0 is the surface (the mesh of every function
 * above), then one group per PGRP chunk that is not the surface's, in file order. A file
 * without PGRP chunks (any file before 1.3) has the surface group alone. */

/* The number of groups, the surface included: 1 + the PGRP chunks of Kind 1, 2 or 3. */
uint32_t ssk_group_count(const ssk_archive *archive);

/* Kind of a group (PGRP Kind). */
enum { SSK_GROUP_SURFACE = 0, SSK_GROUP_INTERIOR = 1, SSK_GROUP_CARRIED = 2, SSK_GROUP_STATIC = 3 };

/* What a group is, as ssk_group_info gives it (pointers owned by the archive, valid until
 * ssk_close). */
typedef struct ssk_group {
    const char *name;       /* UTF-8, NUL-terminated, 1..64 bytes, distinct across groups; the
                               surface's is its Kind 0 PGRP's Name, else "surface" */
    int kind;               /* SSK_GROUP_*: 0 surface, 1 interior, 2 carried, 3 static */
    uint32_t count;         /* G, the group's particles (N for the surface) */
    double max_error;       /* the group's bound (scene units): every coordinate
                               ssk_decode_group_frames gives is within it of the writer's input;
                               the surface's is RSDL's Max_Error (ssk_max_error: 0 without RSDL) */
    const uint32_t *ids;    /* [G] particle ids in group order (e.g. Sibernetic indices), distinct
                               across all groups of a file with PGRP chunks; the surface's, in
                               vertex order, are META's source_ids or source_id_runs, or 0..N-1
                               (in a file without PGRP chunks an id outside 0..2^32-1, which
                               META allows there, is given as its low 32 bits) */
    const float *attribute; /* [G] one finite float32 per particle (vertex order for the
                               surface), NULL when the group has none */
} ssk_group;

/* Fills *out for group 0..ssk_group_count()-1. Cannot fail otherwise: SSK_ERR_ARGUMENT for a
 * NULL archive or out, or a group out of range (recorded in the thread only). */
int ssk_group_info(const ssk_archive *archive, uint32_t group, ssk_group *out);

/* The positions of group `group` in frames first..first+count-1, float32 [count][G][3]
 * frame-major in group order, into out (3 G count floats). Group 0 is the surface: exactly
 * ssk_decode_frames. Interior and carried groups (Kinds 1, 2): their rest positions skinned in
 * float64 with their own weights and the bone matrices of ssk_bone_matrices_f64, plus Step q of
 * their PBLK, rounded to float32 (spec 16.3); static groups (Kind 3): their stored positions in
 * every frame. For a moving group, each frame's block is read and validated as for
 * ssk_decode_frames (FBLK, RBLK), then the group's own PBLK of that block (CRC, header, zstd,
 * running-sum and |q| bounds; the last block used stays cached per group); other groups' PBLK
 * chunks are not read (ssk_verify reads them all), nor a static group's blocks, whose positions
 * were checked at open. SSK_ERR_ARGUMENT for a group out of range,
 * first + count > F, or out NULL with count > 0. On a decode error, the frames before the
 * failing one are written. Cost per frame: O(B) for the bone transforms (shared by the groups of
 * a frame only when the frame is decoded for one group after another), O(G K) skinning, O(G). */
int ssk_decode_group_frames(ssk_archive *archive, uint32_t group, uint32_t first, uint32_t count, float *out);

#ifdef __cplusplus
}
#endif
#endif /* STRETCHSKIN_H */
