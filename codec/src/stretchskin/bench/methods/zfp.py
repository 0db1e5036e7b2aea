"""zfp (zfpy) in fixed-accuracy mode: every coordinate within ``tolerance``.

The frames are given to zfp axis-major, as a [3, N, F] array (axis, vertex, frame), the same
layout as SZ3 (the four layouts tried differ by under 2% for zfp); zfp's own header keeps the shape.
"""
from __future__ import annotations

import numpy as np

from ..measures import Check
from .base import Encoded, Method, optional_import


def _zfpy():
    return optional_import("zfpy")


class Zfp(Method):
    name = "zfp"
    requires = ("zfpy",)

    def __init__(self, tolerance: float, label: str | None = None):
        super().__init__(tol=label if label is not None else f"{tolerance:.3g}")
        self.tolerance = float(tolerance)

    def encode(self, positions, faces, **hints):
        arr = np.ascontiguousarray(np.transpose(positions, (2, 1, 0)), dtype=np.float32)
        body = _zfpy().compress_numpy(arr, tolerance=self.tolerance)
        slack = float(np.spacing(np.float32(np.abs(positions).max())))
        return Encoded(bytes(body), Check("max_abs", self.tolerance + slack), {"tolerance": self.tolerance})

    def decode(self, data):
        arr = _zfpy().decompress_numpy(bytes(data))
        if arr.ndim != 3 or arr.shape[0] != 3:
            raise ValueError(f"zfp stream holds shape {arr.shape}, expected [3, N, F]")
        return np.ascontiguousarray(np.transpose(arr, (2, 1, 0)), dtype=np.float32)
