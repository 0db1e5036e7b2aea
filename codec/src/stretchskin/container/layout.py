"""Container layout: the single source of the format's constants (spec sections 2-12).

Everything that names a byte of the format (signature, version, chunk types, field sizes,
enumerated values, value bounds, limits) is defined here and nowhere else in the Python package;
``bindings/ts/src/layout.ts`` and ``bindings/c/src/layout.h`` are its counterparts.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

SIGNATURE = b"\x89SSK\r\n\x1a\n"
VERSION_MAJOR = 1
VERSION_MINOR = 2                              # what a writer writes for a file without particle groups (spec 2)
VERSION_MINOR_GROUPS = 3                       # ... and for a file with particle groups (1.3, spec section 16)
VERSION_MINOR_PACKED = 4                       # ... and for a file with a packed residual plane (1.4, spec 15.2)
VERSION_MINOR_CHECKSUM = 2                     # from this minor on every zstd frame has its checksum (spec 1)
HEADER = struct.Struct("<BBH")                 # Version_Major, Version_Minor, Flags
HEADER_SIZE = len(SIGNATURE) + HEADER.size     # 12

CHUNK_HEAD = struct.Struct("<4sI")            # Chunk_Type, Length
CHUNK_CRC = struct.Struct("<I")
CHUNK_OVERHEAD = CHUNK_HEAD.size + CHUNK_CRC.size

META = b"META"
BIND = b"BIND"
BONE = b"BONE"
SKIN = b"SKIN"
STRM = b"STRM"
FBLK = b"FBLK"
SEND = b"SEND"
RSDL = b"RSDL"                                 # residual parameters (1.1, spec section 15)
RBLK = b"RBLK"                                 # the residual of one block (1.1)
PGRP = b"PGRP"                                 # one particle group (1.3, spec section 16)
PBLK = b"PBLK"                                 # a moving group's residual for one block (1.3)
#: Critical chunks that come once each, in this order, before the frame blocks (spec section 3).
FIXED_ORDER = (META, BIND, BONE, SKIN, STRM)
#: Every critical chunk type of the format (order: FIXED_ORDER, optional RSDL, FBLK [RBLK] x
#: Block_Count, SEND).
CRITICAL_TYPES = FIXED_ORDER + (RSDL, PGRP, FBLK, RBLK, PBLK, SEND)
#: Chunks whose CRC a decoder may check when it decodes them rather than when it scans.
LAZY_TYPES = (FBLK, RBLK, PBLK)

BONE_RECORD = struct.Struct("<i3f4f")          # Parent, Pivot, Orientation
LOOSE_RECORD = struct.Struct("<I3f")           # Index, X, Y, Z
SKIN_HEAD = struct.Struct("<BBBB")             # Influences, Index_Size, Weight_Size, Reserved
STRM_HEAD = struct.Struct("<IIB3sddd")         # Frame_Count, Block_Count, Scale_Mode, Reserved, steps
STRM_ENTRY = struct.Struct("<QII")             # Block_Offset, First_Frame, Block_Frames
FBLK_HEAD = struct.Struct("<IIBB")             # First_Frame, Block_Frames, Predictor, Plane_Count
RSDL_PAYLOAD = struct.Struct("<d8s")           # Max_Error, Reserved (spec 15.1)
RBLK_HEAD = struct.Struct("<IIdBB3s3s")        # First_Frame, Block_Frames, Step, Predictor, Spatial, Width, Packing
RBLK_ESCAPES = struct.Struct("<3I")           # Escapes, after RBLK_HEAD when some Packing is not 0 (1.4)
PGRP_HEAD = struct.Struct("<BB2sId")           # Kind, Name_Size, Reserved, Count, Max_Error (spec 16.1)
FIELD_SIZE = struct.Struct("<I")               # the Size before each of PGRP's four fields
PBLK_HEAD = struct.Struct("<I")                # Group (spec 16.2)

SCALE_NONE = 0                                 # Scale_Mode (spec 8)
SCALE_AXIS = 1
PLANES = {SCALE_NONE: 6, SCALE_AXIS: 9}         # Plane_Count for each Scale_Mode (spec 9)
PREDICTOR_NONE, PREDICTOR_PREVIOUS, PREDICTOR_LINEAR = 0, 1, 2
PREDICTORS = (PREDICTOR_NONE, PREDICTOR_PREVIOUS, PREDICTOR_LINEAR)   # the assigned Predictor values
PLANE_WIDTHS = (0, 1, 2, 4)
QMAX = 1 << 28                                 # |q| bound of every quantized value (spec 9)
MAX_LOG_SCALE = 64.0                           # |Scale_Step q| bound of planes 6-8 (spec 9)
MAX_MAGNITUDE = 2.0 ** 48                      # bone-matrix entries and rest coordinates (spec 5, 10)
MAX_INFLUENCES = 8                             # K (spec 7)
INDEX_SIZES = (1, 2)
WEIGHT_MAX = {1: 255, 2: 65535}                # by Weight_Size (spec 7)
MAX_U8_BONES = 256                             # Index_Size 1 only when B <= 256 (spec 7)
SPATIAL_NONE, SPATIAL_PREVIOUS = 0, 1          # RBLK Spatial (spec 15.2)
SPATIALS = (SPATIAL_NONE, SPATIAL_PREVIOUS)
PACKINGS = (0, 1, 2, 4)                        # RBLK Packing: byte planes, or bits per field (spec 15.2)
RESIDUAL_SUM_MAX = 1 << 30                     # |y| after the spatial running sum (spec 15.2)
MAX_ZSTD_WINDOW = 1 << 23                      # Window_Size of every zstd frame (spec 1, 12)
KIND_SURFACE, KIND_INTERIOR, KIND_CARRIED, KIND_STATIC = 0, 1, 2, 3    # PGRP Kind (spec 16.1)
KINDS = {KIND_SURFACE: "surface", KIND_INTERIOR: "interior", KIND_CARRIED: "carried", KIND_STATIC: "static"}
MOVING_KINDS = (KIND_INTERIOR, KIND_CARRIED)   # the kinds with a PBLK per block
MAX_GROUPS = 255                               # PGRP chunks (spec 12)
MAX_GROUP_COUNT = 1 << 24                      # Count of one group (spec 12)
MAX_GROUP_NAME = 64                            # Name_Size (spec 16.1)
SURFACE_NAME = "surface"                       # the surface group's name without a Kind 0 PGRP


def pgrp_moving(payload) -> bool:
    """Whether a PGRP chunk's payload has a PBLK per block: its Kind (first byte, an empty
    payload counting as Kind 0) is 1 or 2 (spec section 3)."""
    return len(payload) > 0 and payload[0] in MOVING_KINDS


def strm_entry_offset(block: int) -> int:
    """Offset in the STRM payload of block ``block``'s index entry (spec 8: ``36 + 16 b``)."""
    return STRM_HEAD.size + STRM_ENTRY.size * block


def is_critical(chunk_type: bytes) -> bool:
    """Bit 5 of the first type byte is 0 (an upper-case letter): spec section 3."""
    return not (chunk_type[0] & 0x20)


def crc32(chunk_type: bytes, payload) -> int:
    """CRC-32 of Chunk_Type followed by Payload (spec section 3)."""
    return zlib.crc32(payload, zlib.crc32(chunk_type)) & 0xFFFFFFFF


@dataclass(frozen=True)
class Limits:
    """Hard limits of spec section 12; a caller may lower any of them (never raise them)."""

    max_chunk_length: int = 1 << 30
    max_vertices: int = 1 << 24
    max_faces: int = 1 << 25
    max_bones: int = 4096
    max_frames: int = 1 << 28
    max_block_frames: int = 65536
    max_decompressed: int = 1 << 30
    max_depth: int = 32

    def __post_init__(self):
        hard = Limits.__dataclass_fields__
        for name, f in hard.items():
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0 or value > f.default:
                raise ValueError(f"Limits.{name} must be an int in [0, {f.default}], got {value!r}")


HARD_LIMITS = Limits()
