"""Per-axis uniform quantization to ``bits`` bits + temporal delta + zstd.

Each axis is quantized over its range in the whole animation (``step = range / (2^bits - 1)``),
so every coordinate is within ``step / 2`` of the original. Frame 0 is stored as is, every later
frame as its difference from the previous quantized frame (exact integer arithmetic); the
differences are zigzag-mapped, split into byte planes and compressed with zstd.
"""
from __future__ import annotations

import struct

import numpy as np
import zstandard

from ..measures import Check
from .base import Encoded, Method, pack_header, unpack_header

_PARAMS = struct.Struct("<B3d3d")   # bits, per-axis minimum, per-axis step


def _zigzag(d: np.ndarray) -> np.ndarray:
    return ((d << 1) ^ (d >> 31)).astype(np.uint32)


def _unzigzag(u: np.ndarray) -> np.ndarray:
    return (u >> 1).astype(np.int32) ^ -(u & 1).astype(np.int32)


def dequantize(q: np.ndarray, lo: np.ndarray, step: np.ndarray) -> np.ndarray:
    return (lo + q.astype(np.float64) * step).astype(np.float32)


class QuantDeltaZstd(Method):
    name = "quant-delta-zstd"

    def __init__(self, bits: int = 16, level: int = 19):
        super().__init__(bits=bits)
        if not 2 <= bits <= 24:
            raise ValueError(f"bits must be 2..24, got {bits}")
        self.bits, self.level = bits, level

    def encode(self, positions, faces, **hints):
        x = positions.astype(np.float64)
        lo = x.reshape(-1, 3).min(0)
        hi = x.reshape(-1, 3).max(0)
        levels = (1 << self.bits) - 1
        step = np.where(hi > lo, (hi - lo) / levels, 1.0)
        q = np.clip(np.rint((x - lo) / step), 0, levels).astype(np.int32)
        d = np.diff(q, axis=0, prepend=np.zeros_like(q[:1]))
        planes = _zigzag(d).view(np.uint8).reshape(-1, 4).T.copy()   # 4 byte planes
        body = zstandard.ZstdCompressor(level=self.level).compress(planes.tobytes())
        data = pack_header(b"QDZ0", positions.shape) + _PARAMS.pack(self.bits, *lo, *step) + body
        worst = float(np.max(np.abs(dequantize(q, lo, step).astype(np.float64) - x)))
        bound = max(float(step.max()) / 2, worst) * (1 + 1e-6) + 1e-12
        return Encoded(data, Check("max_abs", bound), {"step": float(step.max())})

    def decode(self, data):
        f, n, body = unpack_header(b"QDZ0", data)
        bits, *rest = _PARAMS.unpack_from(body)
        lo, step = np.array(rest[:3]), np.array(rest[3:])
        count = f * n * 3
        raw = zstandard.ZstdDecompressor().decompress(bytes(body[_PARAMS.size:]), max_output_size=count * 4)
        if len(raw) != count * 4:
            raise ValueError(f"quantized body holds {len(raw)} bytes, expected {count * 4}")
        u = np.frombuffer(raw, np.uint8).reshape(4, count).T.copy().view(np.uint32).reshape(f, n, 3)
        q = np.cumsum(_unzigzag(u), axis=0, dtype=np.int64)
        if q.min() < 0 or q.max() > (1 << bits) - 1:
            raise ValueError("quantized values outside 0..2^bits-1: corrupt stream")
        return dequantize(q, lo, step)
