"""Packed fields of the residual layer (spec 15.2, version 1.4): ``b``-bit fields, ``b`` of 1, 2 or
4, the element with the lower index in the lower bits of its byte, and byte planes.

The encoder packs with :func:`pack_fields` and :func:`byte_planes`; the decoder unpacks with
:func:`unpack_fields` and :func:`from_byte_planes`.

>>> import numpy as np
>>> s = np.array([1, 2, 3, 0, 3], dtype=np.uint8)
>>> pack_fields(s, 2).hex()
'3903'
>>> unpack_fields(np.frombuffer(pack_fields(s, 2), np.uint8), 2, 5).tolist()
[1, 2, 3, 0, 3]
>>> from_byte_planes(np.frombuffer(byte_planes(np.array([1, 258]), 2), np.uint8), 2, 2).tolist()
[1, 258]
"""
from __future__ import annotations

import numpy as np

__all__ = ["field_bytes", "pack_fields", "unpack_fields", "padding_bits", "byte_planes", "from_byte_planes"]


def field_bytes(bits: int, count: int) -> int:
    """``ceil(bits count / 8)``: the bytes of ``count`` fields."""
    return (bits * count + 7) // 8


def pack_fields(s: np.ndarray, bits: int) -> bytes:
    """The fields ``s`` (each below ``2^bits``) packed, the padding bits 0."""
    per = 8 // bits
    s = np.asarray(s, dtype=np.uint8).reshape(-1)
    pad = (-len(s)) % per
    if pad:
        s = np.concatenate([s, np.zeros(pad, np.uint8)])
    s = s.reshape(-1, per)
    out = s[:, 0].copy()
    for k in range(1, per):
        out |= s[:, k] << np.uint8(bits * k)
    return out.tobytes()


def _table(bits: int, size: int) -> np.ndarray:
    """[256] little-endian integers of ``8 / bits`` fields of ``size`` bytes each: field ``k`` of
    entry ``v`` is field ``k`` of the byte value ``v``, so that ``table[data].view(uint)`` unpacks
    ``data``."""
    v = np.arange(256, dtype=np.uint64)
    per = 8 // bits
    entry = sum(((v >> np.uint64(bits * k)) & np.uint64((1 << bits) - 1)) << np.uint64(8 * size * k) for k in range(per))
    return entry.astype(f"<u{per * size}")


_TABLES = {(bits, size): _table(bits, size) for bits in (2, 4) for size in (1, 2)}


def unpack_fields(data: np.ndarray, bits: int, count: int, dtype=np.uint8) -> np.ndarray:
    """The first ``count`` ``bits``-bit fields of the bytes ``data`` (uint8), as ``dtype`` (uint8 or
    uint16)."""
    size = np.dtype(dtype).itemsize
    if bits == 1:
        out = np.unpackbits(data, bitorder="little", count=count)
        return out if size == 1 else out.astype(dtype)
    return _TABLES[bits, size][data].view(f"<u{size}")[:count]


def padding_bits(data: np.ndarray, bits: int, count: int) -> int:
    """The bits after the last of ``count`` fields, up to the end of its byte (spec: MUST be 0)."""
    used = (bits * count) % 8
    return int(data[-1]) >> used if used and len(data) else 0


def byte_planes(values: np.ndarray, width: int) -> bytes:
    """``values`` as ``width`` byte planes (byte ``k`` of every value, in order); width 0: none."""
    if not width:
        return b""
    v = np.ascontiguousarray(np.asarray(values).reshape(-1).astype(f"<u{width}"))
    return np.ascontiguousarray(v.view(np.uint8).reshape(-1, width).T).tobytes()


def from_byte_planes(data: np.ndarray, width: int, count: int) -> np.ndarray:
    """``count`` values (int64) from ``width`` byte planes of ``count`` bytes each."""
    out = np.zeros(count, dtype=np.int64)
    for k in range(width):
        out |= data[k * count:(k + 1) * count].astype(np.int64) << (8 * k)
    return out
