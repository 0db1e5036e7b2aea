/* layout.h - every constant of the format, for this binding: the single source, as
 * codec/src/stretchskin/container/layout.py is for the Python package (spec sections 2-12, 15, 16).
 *
 * Signature, chunk types, the sizes and field offsets of every fixed record, the assigned
 * values of every enumerated field, and the bounds and hard limits. The decoder's files use
 * these names and no literal of their own; a new predictor, scale mode or chunk changes this
 * file and the code that implements it. The format major version this library decodes is the
 * public SSK_VERSION_MAJOR of stretchskin.h.
 * (Not installed; included through internal.h, from C and from the C++ Draco shim.)
 */
#ifndef SSK_LAYOUT_H
#define SSK_LAYOUT_H

/* ---- section 2: signature and header ---------------------------------------------------- */
#define SSK_SIGNATURE_BYTES {0x89, 'S', 'S', 'K', '\r', '\n', 0x1a, '\n'}
#define SSK_SIGNATURE_SIZE 8u
#define SSK_HEADER_SIZE 12u              /* signature, Version_Major, Version_Minor, Flags (u16) */
#define SSK_HEADER_MAJOR_AT 8u
#define SSK_HEADER_MINOR_AT 9u
#define SSK_HEADER_FLAGS_AT 10u

/* ---- section 3: chunks ------------------------------------------------------------------- */
#define SSK_CHUNK_TYPE_SIZE 4u
#define SSK_CHUNK_HEAD 8u                /* Chunk_Type, Length (u32) */
#define SSK_CHUNK_LENGTH_AT 4u
#define SSK_CHUNK_CRC 4u
#define SSK_CHUNK_OVERHEAD (SSK_CHUNK_HEAD + SSK_CHUNK_CRC)
#define SSK_ANCILLARY_BIT 0x20u          /* bit 5 of the first type byte: 1 for ancillary chunks */

/* The critical chunks in the order they must appear: META..STRM once each, RSDL at most once
 * (version 1.1), PGRP 0..255 times (version 1.3, only with RSDL), FBLK Block_Count times, each
 * immediately followed by its RBLK exactly when RSDL is present and after it one PBLK per PGRP of
 * Kind 1 or 2, then SEND. */
enum {
    SSK_C_META, SSK_C_BIND, SSK_C_BONE, SSK_C_SKIN, SSK_C_STRM, SSK_C_RSDL, SSK_C_PGRP, SSK_C_FBLK, SSK_C_RBLK,
    SSK_C_PBLK, SSK_C_SEND, SSK_C_COUNT
};
static inline const char *ssk__chunk_name(int kind) {
    static const char *const names[SSK_C_COUNT] = {"META", "BIND", "BONE", "SKIN", "STRM", "RSDL",
                                                   "PGRP", "FBLK", "RBLK", "PBLK", "SEND"};
    return names[kind];
}
/* Step 5: "This check MUST be made before the next chunk header is read, except for FBLK, RBLK
 * and PBLK chunks: a decoder MAY postpone it until it decodes the block" - the chunk kinds whose
 * CRC the scan leaves to the block's decoding. */
static inline int ssk__crc_deferred(int kind) {
    return kind == SSK_C_FBLK || kind == SSK_C_RBLK || kind == SSK_C_PBLK;
}

/* ---- section 4: META --------------------------------------------------------------------- */
#define SSK_DT_MIN_EXPONENT (-40)        /* dt >= 2^-40 max(|t0|, |t0 + dt (F - 1)|) */

/* ---- section 5: BIND --------------------------------------------------------------------- */
#define SSK_BIND_HEAD 8u                 /* Draco_Size (u32) before the bitstream, Loose_Count (u32) after */
#define SSK_BIND_DRACO_AT 4u
#define SSK_LOOSE_RECORD 16u             /* Index (u32), X, Y, Z (f32) */
#define SSK_LOOSE_XYZ_AT 4u

/* ---- section 6: BONE --------------------------------------------------------------------- */
#define SSK_BONE_HEAD 4u                 /* Bone_Count (u32) */
#define SSK_BONE_RECORD 32u              /* Parent (i32), Pivot (3 f32), Orientation (4 f32) */
#define SSK_BONE_PIVOT_AT 4u
#define SSK_BONE_ORIENTATION_AT 16u
#define SSK_ORIENTATION_TOLERANCE 1e-3   /* abs(norm - 1) <= 1e-3 */

/* ---- section 7: SKIN --------------------------------------------------------------------- */
#define SSK_SKIN_HEAD 4u                 /* Influences, Index_Size, Weight_Size, Reserved */
#define SSK_SKIN_INFLUENCES_AT 0u
#define SSK_SKIN_INDEX_SIZE_AT 1u        /* 1 (u8) or 2 (u16) */
#define SSK_SKIN_WEIGHT_SIZE_AT 2u       /* 1 (u8) or 2 (u16) */
#define SSK_SKIN_RESERVED_AT 3u
#define SSK_MAX_INFLUENCES 8u
#define SSK_U8_INDEX_MAX_BONES 256u      /* Index_Size 1 is allowed only when B <= 256 */
#define SSK_WEIGHT_MAX_U8 255u           /* W_max for Weight_Size 1 */
#define SSK_WEIGHT_MAX_U16 65535u        /* W_max for Weight_Size 2 */

/* ---- section 8: STRM --------------------------------------------------------------------- */
#define SSK_STRM_HEAD 36u
#define SSK_STRM_BLOCK_COUNT_AT 4u
#define SSK_STRM_SCALE_MODE_AT 8u
#define SSK_STRM_RESERVED_AT 9u          /* 3 bytes */
#define SSK_STRM_ROTATION_STEP_AT 12u
#define SSK_STRM_TRANSLATION_STEP_AT 20u
#define SSK_STRM_SCALE_STEP_AT 28u
#define SSK_STRM_ENTRY 16u               /* Block_Offset (u64), First_Frame (u32), Block_Frames (u32) */
#define SSK_STRM_ENTRY_AT(b) (SSK_STRM_HEAD + SSK_STRM_ENTRY * (b))   /* entry of block b: 36 + 16 b */
#define SSK_STRM_FIRST_FRAME_AT 8u       /* within an entry */
#define SSK_STRM_BLOCK_FRAMES_AT 12u
#define SSK_SCALE_NONE 0u                /* Scale_Mode values; others are RESERVED */
#define SSK_SCALE_AXIS 1u
#define SSK_SCALE_MODE_COUNT 2u

/* ---- section 9: FBLK --------------------------------------------------------------------- */
#define SSK_FBLK_HEAD 10u                /* First_Frame, Block_Frames (u32), Predictor, Plane_Count (u8) */
#define SSK_FBLK_BLOCK_FRAMES_AT 4u
#define SSK_FBLK_PREDICTOR_AT 8u
#define SSK_FBLK_PLANE_COUNT_AT 9u
#define SSK_FBLK_WIDTH_AT 10u
#define SSK_PREDICTOR_NONE 0u            /* Predictor values (src/predictor.h); others are RESERVED */
#define SSK_PREDICTOR_PREVIOUS 1u
#define SSK_PREDICTOR_LINEAR 2u
#define SSK_PREDICTOR_COUNT 3u
#define SSK_PLANE_ROTATION 0u            /* first plane of each quantity: 3 planes each */
#define SSK_PLANE_TRANSLATION 3u
#define SSK_PLANE_SCALE 6u
#define SSK_PLANES_NO_SCALE 6u           /* Plane_Count with Scale_Mode 0 */
#define SSK_PLANES_SCALE 9u              /* Plane_Count with Scale_Mode 1 */
#define SSK_MAX_PLANES 9u
#define SSK_MAX_WIDTH 4u
/* Width: bytes per value of a plane, 0, 1, 2 or 4 */
static inline int ssk__valid_width(unsigned w) { return w == 0 || w == 1 || w == 2 || w == 4; }
#define SSK_QMAX (1LL << 28)             /* |q| <= 2^28 */
#define SSK_MAX_LOG_SCALE 64.0           /* |Scale_Step q| <= 64 */

/* ---- section 15: RSDL and RBLK, the residual layer -------------------------------------- */
#define SSK_RSDL_SIZE 16u                /* Max_Error (f64, <= SSK_COORD_BOUND), Reserved (8 bytes): exactly */
#define SSK_RSDL_MAX_ERROR_AT 0u
#define SSK_RSDL_RESERVED_AT 8u
#define SSK_RSDL_RESERVED_SIZE 8u
#define SSK_RBLK_HEAD 24u                /* First_Frame, Block_Frames, Step, Predictor, Spatial, Width[3], Packing[3] */
#define SSK_RBLK_FIRST_FRAME_AT 0u
#define SSK_RBLK_BLOCK_FRAMES_AT 4u
#define SSK_RBLK_STEP_AT 8u
#define SSK_RBLK_PREDICTOR_AT 16u        /* the Predictor values of section 9 (SSK_PREDICTOR_*) */
#define SSK_RBLK_SPATIAL_AT 17u
#define SSK_RBLK_WIDTH_AT 18u
#define SSK_RBLK_PACKING_AT 21u          /* Packing[3] (version 1.4; before it, Reserved bytes that were 0) */
#define SSK_RBLK_ESCAPES_AT 24u          /* Escapes: u32[3], present only when some Packing is not 0 (1.4) */
#define SSK_RBLK_HEAD_ESCAPES 36u        /* the bytes before Data when Escapes is present */
#define SSK_RBLK_PLANES 3u               /* x, y, z of the scene axes */
#define SSK_PACKING_BYTES 0u             /* Packing 0: byte planes; 1, 2 or 4: bits per field; others are RESERVED */
#define SSK_PACKING_MAX 4u
static inline int ssk__valid_packing(unsigned b) { return b == 0 || b == 1 || b == 2 || b == 4; }
#define SSK_SPATIAL_NONE 0u              /* Spatial values; others are RESERVED */
#define SSK_SPATIAL_PREVIOUS 1u          /* previous vertex in storage order */
#define SSK_SPATIAL_COUNT 2u
#define SSK_RESIDUAL_SUM_MAX (1LL << 30) /* |y| <= 2^30 after step 2 (the running sum with Spatial 1) */

/* ---- section 16: PGRP and PBLK, particle groups ------------------------------------------- */
#define SSK_PGRP_HEAD 16u                /* Kind, Name_Size, Reserved[2], Count (u32), Max_Error (f64) */
#define SSK_PGRP_KIND_AT 0u
#define SSK_PGRP_NAME_SIZE_AT 1u
#define SSK_PGRP_RESERVED_AT 2u
#define SSK_PGRP_RESERVED_SIZE 2u
#define SSK_PGRP_COUNT_AT 4u
#define SSK_PGRP_MAX_ERROR_AT 8u
#define SSK_PGRP_NAME_AT 16u             /* Name_Size bytes, then the four fields */
#define SSK_PGRP_NAME_MAX 64u            /* 1 <= Name_Size <= 64 */
#define SSK_PGRP_NAME_MIN_BYTE 0x20u     /* "no byte below 0x20" */
#define SSK_PGRP_FIELD_SIZE 4u           /* each field: Size (u32), then Size bytes */
#define SSK_SURFACE_NAME "surface"       /* the surface group's name without a Kind 0 PGRP */
#define SSK_KIND_SURFACE 0u              /* Kind values; others are RESERVED */
#define SSK_KIND_INTERIOR 1u
#define SSK_KIND_CARRIED 2u
#define SSK_KIND_STATIC 3u
#define SSK_KIND_COUNT 4u
/* Kinds 1 and 2 move: one PBLK per block each (a PGRP payload of 0 bytes counts as Kind 0) */
static inline int ssk__kind_moves(unsigned kind) { return kind == SSK_KIND_INTERIOR || kind == SSK_KIND_CARRIED; }
#define SSK_PBLK_HEAD 4u                 /* Group (u32), then an RBLK payload */

/* ---- sections 5, 10 and 15.1: the bound of rest positions, bone-matrix entries and Max_Error */
#define SSK_COORD_BOUND 281474976710656.0   /* 2^48 */

/* ---- section 12: hard limits --------------------------------------------------------------- */
#define SSK_HARD_CHUNK_LENGTH (1u << 30)
#define SSK_HARD_VERTICES (1u << 24)
#define SSK_HARD_FACES (1u << 25)
#define SSK_HARD_BONES 4096u
#define SSK_HARD_FRAMES (1u << 28)
#define SSK_HARD_BLOCK_FRAMES 65536u
#define SSK_HARD_DECOMPRESSED (1ull << 30)
#define SSK_HARD_DEPTH 32u
#define SSK_HARD_GROUPS 255u            /* PGRP chunks */
#define SSK_HARD_GROUP_COUNT (1u << 24)  /* Count of a particle group */
#define SSK_HARD_ZSTD_WINDOW (1u << 23)  /* Window_Size of a zstd frame (a single-segment frame: its content size) */

/* ---- section 1: zstd frames ---------------------------------------------------------------- */
#define SSK_MINOR_ZSTD_CHECKSUM 2u       /* from Version_Minor 2 every zstd frame carries a content checksum */

#endif
