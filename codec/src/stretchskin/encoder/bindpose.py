"""Encoding the bind pose into a BIND payload (spec section 5).

Takes the rest positions and faces; gives the payload and what a decoder makes of it (the
payload is decoded by :func:`stretchskin.decode.bindpose.decode_bind_pose` before it is used, so
every later stage fits against the decoded positions).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..common.draco import extent as position_extent, grid_step
from ..decode.bindpose import decode_bind_pose
from ..errors import InputError

DRACO_COMPRESSION_LEVEL = 10      # Draco's slowest, smallest setting (encoder speed 0)


@dataclass(frozen=True)
class EncodedBindPose:
    """A BIND payload and what a decoder will make of it."""

    payload: bytes
    vertices: np.ndarray          # float32 [N, 3]: decoded rest positions, input order
    faces: np.ndarray             # int32 [M, 3]: decoded faces (Draco's order)
    storage_order: np.ndarray     # sigma
    quantization_bits: int

    @property
    def draco(self) -> bytes:
        return self.payload[4:4 + int.from_bytes(self.payload[:4], "little")]


def bits_for_error(vertices: np.ndarray, max_error: float) -> int:
    """Fewest Draco position bits whose rounding error is at most ``max_error`` (spec 11)."""
    extent = position_extent(vertices)
    if extent == 0:
        return 8
    for bits in range(4, 31):
        if 0.5 * np.sqrt(3) * grid_step(extent, bits) <= max_error:
            return bits
    raise InputError(f"max_error {max_error:g} is below what 30-bit Draco positions give for an extent of {extent:g}")


def encode_bind_pose(vertices, faces, quantization_bits: int) -> EncodedBindPose:
    """Draco-encode rest positions and faces with a source-index attribute; decode to check."""
    import DracoPy
    v = np.ascontiguousarray(vertices, dtype=np.float32)
    f = np.asarray(faces, dtype=np.int64)
    n = len(v)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError(f"faces: expected [M, 3] with M >= 1, got shape {list(f.shape)}")
    if f.min() < 0 or f.max() >= n:
        raise InputError(f"faces: indices must be in [0, {n})")
    degenerate = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    if degenerate.any():
        raise InputError(f"faces: face {int(np.argmax(degenerate))} is degenerate ({f[np.argmax(degenerate)].tolist()}); "
                         "Draco drops such faces, remove them first")
    if not 1 <= quantization_bits <= 30:
        raise InputError(f"quantization_bits must be 1..30, got {quantization_bits}")
    try:
        draco = DracoPy.encode(v, f.astype(np.uint32), quantization_bits=quantization_bits,
                               compression_level=DRACO_COMPRESSION_LEVEL,
                               generic_attributes={1: np.arange(n, dtype=np.uint32)[:, None]})
    except DracoPy.EncodingFailedException as exc:
        raise InputError(f"Draco could not encode the bind pose at {quantization_bits} position bits ({exc}): "
                         "its triangles may collapse on the quantization grid; give more bind bits") from None
    referenced = np.zeros(n, dtype=bool)
    referenced[f.ravel()] = True
    loose = np.flatnonzero(~referenced)
    rec = np.zeros(len(loose), dtype=np.dtype([("i", "<u4"), ("p", "<f4", 3)]))
    rec["i"] = loose
    rec["p"] = v[loose]
    payload = struct.pack("<I", len(draco)) + draco + struct.pack("<I", len(loose)) + rec.tobytes()
    try:
        bp = decode_bind_pose(memoryview(payload), 0, n, len(f))
    except Exception as exc:
        raise InputError(f"the Draco encoding of this mesh does not round-trip ({exc}); "
                         "duplicate faces are a common cause") from None
    return EncodedBindPose(payload, bp.vertices, bp.faces, bp.storage_order, quantization_bits)
