"""Raw float32 frames: the reference every ratio is taken against (ratio 1 plus an 12-byte header)."""
from __future__ import annotations

import numpy as np

from ..measures import Check
from .base import Encoded, Method, pack_header, unpack_header


class RawFloat32(Method):
    name = "raw-f32"
    lossless = True

    def encode(self, positions, faces, **hints):
        return Encoded(pack_header(b"RAW0", positions.shape) + np.ascontiguousarray(positions, "<f4").tobytes(),
                       Check("exact"))

    def decode(self, data):
        f, n, body = unpack_header(b"RAW0", data)
        if len(body) != f * n * 12:
            raise ValueError(f"raw body holds {len(body)} bytes, expected {f * n * 12}")
        return np.frombuffer(body, dtype="<f4").reshape(f, n, 3).astype(np.float32)
