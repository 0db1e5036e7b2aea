"""Draco (DracoPy) per frame: each frame a Draco mesh of the fixed connectivity.

Two ways to keep the vertex order, both all-inclusive:

* ``order="preserve"``: DracoPy's ``preserve_order=True`` (sequential connectivity coding);
* ``order="perm"``: Draco's Edgebreaker mesh coder, which reorders (and, on non-manifold
  meshes, splits) vertices. Its order depends on the connectivity only, so it is found once,
  by matching a near-lossless (24-bit) encode of three frames to the input, and stored with
  the stream: for every input vertex, the index of a decoded point.

Quantization uses one grid for all frames (the animation's bounding cube), so every coordinate
is within half a quantization step of the original.
"""
from __future__ import annotations

import struct

import DracoPy
import numpy as np
import zstandard
from scipy.spatial import cKDTree

from ..measures import Check
from .base import Encoded, Method, pack_header, unpack_header

_U32 = struct.Struct("<I")


def _decode_frame(blob: bytes) -> tuple[np.ndarray, np.ndarray]:
    mesh = DracoPy.decode(blob)
    return np.asarray(mesh.points, dtype=np.float32).reshape(-1, 3), np.asarray(mesh.faces).reshape(-1, 3)


def find_permutation(positions: np.ndarray, faces: np.ndarray, level: int) -> np.ndarray:
    """For each input vertex, the index of its point in Draco's (mesh-coder) decode order."""
    picks = sorted({0, positions.shape[0] // 2, positions.shape[0] - 1})
    decoded, conn = [], None
    for f in picks:
        pts, fc = _decode_frame(DracoPy.encode(positions[f], faces, quantization_bits=24,
                                               compression_level=level, preserve_order=False))
        if conn is not None and not np.array_equal(fc, conn):
            raise ValueError("Draco's vertex order changed between frames of the same connectivity")
        conn = fc
        decoded.append(pts)
    key_in = np.concatenate([positions[f] for f in picks], axis=1).astype(np.float64)
    key_out = np.concatenate(decoded, axis=1).astype(np.float64)
    dist, src = cKDTree(key_out).query(key_in)
    scale = float(np.ptp(positions[picks[0]], axis=0).max()) or 1.0
    if dist.max() > 1e-4 * scale:
        raise ValueError(f"cannot match Draco's points to the input (worst distance {dist.max():.3g})")
    return src.astype(np.int32)


class DracoFrames(Method):
    name = "draco"

    def __init__(self, bits: int = 14, order: str = "perm", level: int = 10):
        super().__init__(bits=bits, order=order)
        if order not in ("preserve", "perm"):
            raise ValueError(f"order must be 'preserve' or 'perm', got {order!r}")
        self.bits, self.order, self.level = bits, order, level

    @property
    def curve(self) -> str:
        return f"draco-{self.order}"

    def encode(self, positions, faces):
        lo = positions.reshape(-1, 3).min(0).astype(np.float64)
        rng = float((positions.reshape(-1, 3).max(0) - lo).max()) or 1.0
        blobs = [DracoPy.encode(frame, faces, quantization_bits=self.bits, compression_level=self.level,
                                quantization_range=rng, quantization_origin=lo.tolist(),
                                preserve_order=self.order == "preserve") for frame in positions]
        if self.order == "perm":
            perm = find_permutation(positions, faces, self.level)
            head = zstandard.ZstdCompressor(level=19).compress(perm.astype("<i4").tobytes())
        else:
            head = b""
        parts = [pack_header(b"DRC0", positions.shape), _U32.pack(len(head)), head]
        for blob in blobs:
            parts += [_U32.pack(len(blob)), blob]
        step = rng / ((1 << self.bits) - 1)
        slack = float(np.spacing(np.float32(np.abs(positions).max()))) * 4
        return Encoded(b"".join(parts), Check("max_abs", step / 2 * (1 + 1e-4) + slack), {"step": step})

    def decode(self, data):
        f, n, body = unpack_header(b"DRC0", data)
        body = bytes(body)
        (hl,), pos = _U32.unpack_from(body), _U32.size
        perm = None
        if hl:
            perm = np.frombuffer(zstandard.ZstdDecompressor().decompress(body[pos:pos + hl], max_output_size=n * 4),
                                 dtype="<i4")
            if perm.shape != (n,):
                raise ValueError(f"permutation holds {perm.size} entries, expected {n}")
        pos += hl
        out = np.empty((f, n, 3), np.float32)
        for i in range(f):
            (ln,) = _U32.unpack_from(body, pos)
            pos += _U32.size
            pts, _ = _decode_frame(body[pos:pos + ln])
            pos += ln
            if perm is not None:
                if perm.max(initial=-1) >= len(pts):
                    raise ValueError(f"frame {i}: {len(pts)} points, permutation needs {perm.max() + 1}")
                pts = pts[perm]
            if pts.shape != (n, 3):
                raise ValueError(f"frame {i}: Draco gave {pts.shape[0]} points, expected {n}")
            out[i] = pts
        if pos != len(body):
            raise ValueError(f"{len(body) - pos} bytes left after the last frame")
        return out
