"""Integer attributes and samplers for smaller files (docs/gltf.md, "Quantization").

Takes float rest positions, unit normals and unit quaternions; gives the integers glTF stores
under KHR_mesh_quantization (positions, normals) or in core glTF (normalized i16 rotation
samplers, glTF 2.0 section 3.11), and for positions the 4x4 map from the integers back to scene
units (folded into the inverse bind matrices by :mod:`.export`, because glTF ignores the node
transform of a skinned mesh).
"""
from __future__ import annotations

import numpy as np

from ..common.draco import grid_step


def position_grid(vertices: np.ndarray, *, lo: int = 8, hi: int = 16, ulps: float = 4.0):
    """The Draco grid the archive's bind pose lies on (spec section 5), if any.

    Draco quantizes positions to ``origin + k * extent / (2^bits - 1)``, with ``origin`` the
    per-axis minimum and ``extent`` the largest axis range. Returns ``(bits, origin, step)``
    for the smallest ``bits`` in ``lo..hi`` whose grid holds every vertex to within ``ulps``
    float32 units in the last place of the largest coordinate (Draco dequantizes in float32),
    and to within 1/20 of a step, else None.
    """
    v = np.asarray(vertices, dtype=np.float64)
    origin = v.min(0)
    extent = float((v.max(0) - origin).max())
    if not extent > 0:
        return None
    slack = ulps * float(np.spacing(np.float32(np.abs(v).max())))
    for bits in range(lo, hi + 1):
        step = grid_step(extent, bits)
        q = (v - origin) / step
        off = float(np.abs(q - np.round(q)).max())
        if off <= 0.05 and off * step <= slack:
            return bits, origin, step
    return None


def quantize_positions(vertices: np.ndarray):
    """Positions as integers and the 4x4 matrix ``Q`` with ``[v; 1] = Q [q; 1]``.

    On the archive's own Draco grid (:func:`position_grid`) the integers are the grid indices,
    u16, and the positions come back to float32 rounding. Otherwise i16 on a per-axis grid of
    65535 steps over the bounding box (error at most half a step per axis).
    """
    v = np.asarray(vertices, dtype=np.float64)
    deq = np.eye(4)
    grid = position_grid(v)
    if grid is not None:
        _, origin, step = grid
        q = np.round((v - origin) / step).astype(np.uint16)
        deq[:3, :3] *= step
        deq[:3, 3] = origin
        return q, deq
    lo, hi = v.min(0), v.max(0)
    centre = 0.5 * (lo + hi)
    step = (hi - lo) / 65534.0
    step[~(step > 0)] = 1.0
    q = np.clip(np.round((v - centre) / step), -32767, 32767).astype(np.int16)
    deq[:3, :3] = np.diag(step)
    deq[:3, 3] = centre
    return q, deq


def quantize_normals(normals: np.ndarray) -> np.ndarray:
    """Unit normals as normalized i8 [N, 3]: ``round(127 n)``."""
    return np.clip(np.round(np.asarray(normals, dtype=np.float64) * 127.0), -127, 127).astype(np.int8)


def quantize_rotations(q: np.ndarray) -> np.ndarray:
    """Unit quaternions as normalized i16: ``round(32767 q)`` (read back as ``c / 32767``)."""
    return np.clip(np.round(np.asarray(q, dtype=np.float64) * 32767.0), -32767, 32767).astype(np.int16)
