"""SKIN chunk: quantized skinning weights (spec section 7)."""
from __future__ import annotations

import numpy as np

from ..container import layout
from ..errors import CorruptError, ReservedValueError
from .zstd import decompress_exact


def parse_skin(payload, offset: int, vertex_count: int, bone_count: int, storage_order, limits: layout.Limits,
               minor: int):
    """Return (indices int32 [N,K], quantized weights uint16 [N,K], weight max) in vertex order
    (``minor``: the file's Version_Minor, which decides whether the zstd checksum is required)."""
    if len(payload) < layout.SKIN_HEAD.size:
        raise CorruptError(f"SKIN: expected at least 4 bytes, found {len(payload)}", offset=offset)
    k, isz, wsz, reserved = layout.SKIN_HEAD.unpack(payload[:4])
    if not 1 <= k <= layout.MAX_INFLUENCES:
        raise CorruptError(f"SKIN: Influences must be 1..8, found {k}", offset=offset)
    if isz not in (1, 2) or (isz == 1 and bone_count > 256):
        raise CorruptError(f"SKIN: Index_Size {isz} is not valid for {bone_count} bones", offset=offset + 1)
    if wsz not in (1, 2):
        raise CorruptError(f"SKIN: Weight_Size must be 1 or 2, found {wsz}", offset=offset + 2)
    if reserved:
        raise ReservedValueError(f"SKIN: Reserved byte must be 0, found {reserved}", offset=offset + 3)
    n = vertex_count
    expected = n * k * (isz + wsz)
    data = decompress_exact(payload[4:], expected, offset + 4, "SKIN", limits, minor)
    idx = np.frombuffer(data, dtype=f"<u{isz}", count=n * k).reshape(k, n)
    w = np.frombuffer(data, dtype=f"<u{wsz}", count=n * k, offset=n * k * isz).reshape(k, n)
    if idx.max() >= bone_count:
        e = int(np.argmax((idx >= bone_count).any(0)))
        raise CorruptError(f"SKIN: vertex {int(storage_order[e])} names bone {int(idx[:, e].max())}, "
                           f"expected < {bone_count}", offset=offset + 4)
    wmax = layout.WEIGHT_MAX[wsz]
    sums = w.astype(np.int64).sum(0)
    if (sums != wmax).any():
        e = int(np.argmax(sums != wmax))
        raise CorruptError(f"SKIN: weights of vertex {int(storage_order[e])} sum to {int(sums[e])}, expected {wmax}",
                           offset=offset + 4)
    indices = np.empty((n, k), dtype=np.int32)
    weights = np.empty((n, k), dtype=np.uint16)
    indices[storage_order] = idx.T
    weights[storage_order] = w.T
    return indices, weights, wmax
