"""Draco (DracoPy) per frame: each frame a Draco mesh of the fixed connectivity.

Two ways to keep the vertex order, both all-inclusive:

* ``order="preserve"``: DracoPy's ``preserve_order=True`` (sequential connectivity coding);
* ``order="perm"``: Draco's Edgebreaker mesh coder, which reorders (and, on non-manifold
  meshes, splits) vertices. Its order depends on the connectivity only, so it is found once,
  by matching a near-lossless (20-bit) encode of frame 0 to the input, and stored with the
  stream: for every input vertex, the index of a decoded point. In some frames Draco's order
  is not frame 0's (167 of the chicken's 400 frames, a mesh with coincident vertices; a
  collapsed edge does it too): the encoder decodes every frame it wrote and, where the
  connectivity or the error bound differs from frame 0's, stores that frame's own permutation (as its difference from frame 0's,
  zstd-compressed), or, if none can be found, the frame with ``preserve_order=True`` (one flag
  byte per frame says which).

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


def find_permutation(frame: np.ndarray, faces: np.ndarray, level: int) -> tuple[np.ndarray, np.ndarray]:
    """(for each input vertex the index of its point in Draco's mesh-coder decode order, the
    decoded faces) from a near-lossless encode of ``frame``."""
    pts, conn = _decode_frame(DracoPy.encode(frame, faces, quantization_bits=20, compression_level=level,
                                             preserve_order=False))
    dist, src = cKDTree(pts.astype(np.float64)).query(frame.astype(np.float64))
    scale = float(np.ptp(frame, axis=0).max()) or 1.0
    if dist.max() > 1e-4 * scale:
        raise ValueError(f"cannot match Draco's points to the input (worst distance {dist.max():.3g})")
    return src.astype(np.int32), conn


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

    def encode(self, positions, faces, **hints):
        lo = positions.reshape(-1, 3).min(0).astype(np.float64)
        rng = float((positions.reshape(-1, 3).max(0) - lo).max()) or 1.0
        step = rng / ((1 << self.bits) - 1)
        slack = float(np.spacing(np.float32(np.abs(positions).max()))) * 4
        bound = step / 2 * (1 + 1e-4) + slack
        opts = dict(quantization_bits=self.bits, compression_level=self.level, quantization_range=rng,
                    quantization_origin=lo.tolist())
        perm, conn = (find_permutation(positions[0], faces, self.level) if self.order == "perm" else (None, None))
        def fits(pts, fc, p, c, frame):
            return (np.array_equal(fc, c) and p.max() < len(pts)
                    and np.abs(pts[p].astype(np.float64) - frame).max() <= bound)

        parts, own, fallbacks = [], 0, 0
        zc = zstandard.ZstdCompressor(level=19)
        for frame in positions:
            blob = DracoPy.encode(frame, faces, preserve_order=perm is None, **opts)
            flag, extra = (1 if perm is None else 0), b""
            if perm is not None:
                pts, fc = _decode_frame(blob)
                if not fits(pts, fc, perm, conn, frame):
                    own_perm, own_conn = find_permutation(frame, faces, self.level)
                    if fits(pts, fc, own_perm, own_conn, frame):
                        delta = zc.compress((own_perm - perm).astype("<i4").tobytes())
                        flag, extra = 2, _U32.pack(len(delta)) + delta
                        own += 1
                    else:
                        blob, flag = DracoPy.encode(frame, faces, preserve_order=True, **opts), 1
                        fallbacks += 1
            parts += [bytes([flag]), extra, _U32.pack(len(blob)), blob]
        head = (zstandard.ZstdCompressor(level=19).compress(perm.astype("<i4").tobytes())
                if perm is not None else b"")
        data = b"".join([pack_header(b"DRC1", positions.shape), _U32.pack(len(head)), head] + parts)
        return Encoded(data, Check("max_abs", bound), {"step": step, "own_permutation_frames": own,
                                                       "preserve_order_frames": fallbacks
                                                       if perm is not None else len(positions)})

    def decode(self, data):
        f, n, body = unpack_header(b"DRC1", data)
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
            flag = body[pos]
            pos += 1
            if flag not in (0, 1, 2) or (flag != 1 and perm is None):
                raise ValueError(f"frame {i}: bad order flag {flag}")
            use = perm
            if flag == 2:
                (dl,) = _U32.unpack_from(body, pos)
                delta = np.frombuffer(zstandard.ZstdDecompressor().decompress(
                    body[pos + _U32.size:pos + _U32.size + dl], max_output_size=n * 4), dtype="<i4")
                if delta.shape != (n,):
                    raise ValueError(f"frame {i}: permutation holds {delta.size} entries, expected {n}")
                use = perm + delta
                pos += _U32.size + dl
            (ln,) = _U32.unpack_from(body, pos)
            pos += _U32.size
            pts, _ = _decode_frame(body[pos:pos + ln])
            pos += ln
            if flag != 1:
                if use.min(initial=0) < 0 or use.max(initial=-1) >= len(pts):
                    raise ValueError(f"frame {i}: {len(pts)} points, permutation out of range")
                pts = pts[use]
            if pts.shape != (n, 3):
                raise ValueError(f"frame {i}: Draco gave {pts.shape[0]} points, expected {n}")
            out[i] = pts
        if pos != len(body):
            raise ValueError(f"{len(body) - pos} bytes left after the last frame")
        return out
