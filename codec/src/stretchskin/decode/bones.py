"""BONE chunk: parents, rest pivots, rest orientations (spec section 6)."""
from __future__ import annotations

import numpy as np

from ..container import layout
from ..errors import CorruptError


def parse_bones(payload, offset: int, bone_count: int):
    """Return (parents int32 [B], pivots float64 [B,3], orientations float64 [B,4] normalised)."""
    n = len(payload)
    if n != 4 + layout.BONE_RECORD.size * bone_count:
        raise CorruptError(f"BONE: expected {4 + 32 * bone_count} bytes for {bone_count} bones, found {n}", offset=offset)
    count = int.from_bytes(payload[:4], "little")
    if count != bone_count:
        raise CorruptError(f"BONE: Bone_Count {count} differs from META bone_count {bone_count}", offset=offset)
    rec = np.frombuffer(payload, dtype=np.dtype([("parent", "<i4"), ("pivot", "<f4", 3), ("ori", "<f4", 4)]),
                        count=bone_count, offset=4)
    parents = rec["parent"].astype(np.int32)
    j = np.arange(bone_count)
    bad = ~((parents == -1) | ((parents >= 0) & (parents < j)))
    if bad.any():
        b = int(np.argmax(bad))
        raise CorruptError(f"BONE: bone {b} has parent {parents[b]}, expected -1 or 0..{b - 1}",
                           offset=offset + 4 + 32 * b, bone=b)
    pivots = rec["pivot"].astype(np.float64)     # float32 -> float64 is exact (NaN stays NaN)
    ori = rec["ori"].astype(np.float64)
    finite = np.isfinite(pivots).all(1) & np.isfinite(ori).all(1)
    if not finite.all():
        b = int(np.argmin(finite))
        raise CorruptError(f"BONE: bone {b} has a non-finite pivot or orientation", offset=offset + 8 + 32 * b, bone=b)
    with np.errstate(over="ignore", invalid="ignore"):
        norm = np.linalg.norm(ori, axis=1)
    off = np.abs(norm - 1) > 1e-3
    if off.any():
        b = int(np.argmax(off))
        raise CorruptError(f"BONE: bone {b} orientation has norm {norm[b]:.6g}, expected 1 within 1e-3",
                           offset=offset + 20 + 32 * b, bone=b)
    return parents, pivots, ori / norm[:, None]
