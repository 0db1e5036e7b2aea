"""Draco facts that the bind pose (spec section 5), its error bound (spec section 11) and the glTF
export share: attribute codes and the position grid.

Draco quantizes positions to ``origin + k * step`` with ``origin`` the per-axis minimum,
``extent`` the largest axis range and ``step = extent / (2^bits - 1)``.

>>> grid_step(1023.0, 10)
1.0
"""
from __future__ import annotations

import numpy as np

# attribute type and data type codes (draco/attributes/geometry_attribute.h, draco/core/draco_types.h)
DRACO_POSITION = 0
DRACO_NORMAL = 1
DRACO_GENERIC = 4
DRACO_UINT32 = 6


def extent(vertices) -> float:
    """The largest axis range of ``vertices`` [N, 3] (0 for a single point)."""
    v = np.asarray(vertices, dtype=np.float64)
    return float((v.max(0) - v.min(0)).max())


def grid_step(extent: float, bits: int) -> float:
    """Draco's position step for ``bits`` quantization bits over ``extent``."""
    return extent / ((1 << bits) - 1)
