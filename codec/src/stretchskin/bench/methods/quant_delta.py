"""Uniform quantization + previous-frame delta + zigzag + byte planes + zstd, two ways.

* :class:`QuantDeltaZstd` (``quant-delta-zstd``, set by bits): each axis is quantized over its
  range in the whole animation (``step = range / (2^bits - 1)``), so every coordinate is within
  ``step / 2`` of the original.
* :class:`QuantDeltaBound` (``quant-delta-bound``, set by a bound ``E``): one grid of step
  ``2E`` for every coordinate, ``q = round(x / 2E)``, so every coordinate is within ``E``: the
  simplest coder that keeps the per-coordinate bound of SZ3, zfp and stretchskin's residual
  layer. The step is made smaller than ``2E`` by one float32 ulp of the largest coordinate on
  each side, so that the decoded float32 values keep the bound too.

In both, frame 0 is stored as is and every later frame as its difference from the previous
quantized frame (exact integer arithmetic); the differences are zigzag-mapped, split into byte
planes and compressed with zstd -19.
"""
from __future__ import annotations

import struct

import numpy as np
import zstandard

from ..measures import Check
from .base import BoundedMethod, Encoded, Method, pack_header, unpack_header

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


_BOUND = struct.Struct("<dB")   # step, layout
_LAYOUTS = ((2, 0, 1), (2, 1, 0))   # [F, N, 3] -> [axis, frame, vertex] or [axis, vertex, frame]
_MAX_DELTA = (1 << 31) - 1


class QuantDeltaBound(BoundedMethod):
    """Every coordinate within ``tolerance`` (scene units) on a grid of step (about) ``2 tolerance``.

    The zigzagged differences are laid out by coordinate plane, each plane (x, y, z) by frame
    then vertex or by vertex then frame, whichever zstd makes smaller (the two differ by up to
    20% either way on the shared sets: the chicken prefers vertex then frame, the horse and the
    worm frame then vertex); then split into 4 byte planes, as :class:`QuantDeltaZstd` does.
    """

    name = "quant-delta-bound"

    param = "bound"

    def __init__(self, tolerance: float, label: str | None = None, bound_rel: float | None = None,
                 level: int = 19):
        super().__init__(tolerance, label, bound_rel)
        self.level = level

    def step_for(self, positions) -> float:
        """``2 (E - u)``, ``u`` one float32 ulp of the largest |coordinate| plus ``E``: the grid's
        half step plus the float32 rounding of the decoded value stays within ``E``."""
        top = float(np.abs(positions).max(initial=0.0)) + self.tolerance
        ulp = float(np.spacing(np.float32(top)))
        if self.tolerance <= 2 * ulp:
            raise ValueError(f"bound {self.tolerance:.6g} is within 2 float32 ulps ({ulp:.3g}) of the "
                             f"coordinates (up to {top:.6g}): no grid can keep it")
        return 2.0 * (self.tolerance - ulp)

    def encode(self, positions, faces, **hints):
        step = self.step_for(positions)
        q = np.rint(np.asarray(positions, dtype=np.float64) / step).astype(np.int64)
        d = np.diff(q, axis=0, prepend=np.zeros_like(q[:1]))
        if d.size and int(np.abs(d).max()) > _MAX_DELTA:
            raise ValueError(f"bound {self.tolerance:.6g} too small for these coordinates: a grid index "
                             f"or its change between frames exceeds 2^31 - 1")
        u = ((d << 1) ^ (d >> 63)).astype(np.uint32)
        zc = zstandard.ZstdCompressor(level=self.level)
        best = None
        for layout, axes in enumerate(_LAYOUTS):
            planes = np.ascontiguousarray(np.transpose(u, axes)).view(np.uint8).reshape(-1, 4).T
            body = zc.compress(np.ascontiguousarray(planes).tobytes())
            if best is None or len(body) < len(best[1]):
                best = (layout, body)
        layout, body = best
        data = pack_header(b"QDB0", positions.shape) + _BOUND.pack(step, layout) + body
        return Encoded(data, Check("max_abs", self.tolerance), {"step": step, "layout": "3FN" if layout == 0 else "3NF"})

    def decode(self, data):
        f, n, body = unpack_header(b"QDB0", data)
        if len(body) < _BOUND.size:
            raise ValueError(f"stream ends inside its {_BOUND.size}-byte parameters")
        step, layout = _BOUND.unpack_from(body)
        if layout >= len(_LAYOUTS) or not (np.isfinite(step) and step > 0):
            raise ValueError(f"layout {layout} (expected 0 or 1), step {step!r} (expected > 0): corrupt stream")
        count = f * n * 3
        raw = zstandard.ZstdDecompressor().decompress(bytes(body[_BOUND.size:]), max_output_size=count * 4)
        if len(raw) != count * 4:
            raise ValueError(f"quantized body holds {len(raw)} bytes, expected {count * 4}")
        u = np.frombuffer(raw, np.uint8).reshape(4, count).T.copy().view(np.uint32)
        axes = _LAYOUTS[layout]
        shape = tuple((f, n, 3)[a] for a in axes)
        d = np.transpose(_unzigzag(u).reshape(shape).astype(np.int64), np.argsort(axes))
        q = np.cumsum(d, axis=0)
        return (q.astype(np.float64) * step).astype(np.float32)
