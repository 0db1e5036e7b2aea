"""zstd (zstandard) on the raw little-endian float32 frames, lossless."""
from __future__ import annotations

import numpy as np
import zstandard

from ..measures import Check
from .base import Encoded, Method, pack_header, unpack_header


class ZstdFloat32(Method):
    name = "zstd-f32"
    lossless = True

    def __init__(self, level: int = 3):
        super().__init__(level=level)

    @property
    def curve(self) -> str:
        return f"zstd{self.params['level']}-f32"

    def encode(self, positions, faces, **hints):
        raw = np.ascontiguousarray(positions, "<f4").tobytes()
        body = zstandard.ZstdCompressor(level=self.params["level"]).compress(raw)
        return Encoded(pack_header(b"ZSF0", positions.shape) + body, Check("exact"))

    def decode(self, data):
        f, n, body = unpack_header(b"ZSF0", data)
        raw = zstandard.ZstdDecompressor().decompress(body, max_output_size=f * n * 12)
        if len(raw) != f * n * 12:
            raise ValueError(f"zstd gave {len(raw)} bytes, expected {f * n * 12}")
        return np.frombuffer(raw, dtype="<f4").reshape(f, n, 3).copy()
