"""SZ3 (pysz) in absolute error-bound mode: every coordinate within ``tolerance``.

The frames are given to SZ3 axis-major, as a [3, N, F] array (axis, vertex, frame), the
layout that compressed best of the four tried on the worm and the horse (time is the fastest,
smoothest dimension); the header keeps the shape.
"""
from __future__ import annotations

import numpy as np

from ..measures import Check
from .base import BoundedMethod, Encoded, optional_import, pack_header, unpack_header


def _pysz():
    return optional_import("pysz")


class SZ3(BoundedMethod):
    name = "sz3"
    requires = ("pysz",)

    def encode(self, positions, faces, **hints):
        pysz = _pysz()
        arr = np.ascontiguousarray(np.transpose(positions, (2, 1, 0)), dtype=np.float32)
        cfg = pysz.szConfig(arr.shape)
        cfg.errorBoundMode = pysz.szErrorBoundMode.ABS
        cfg.absErrorBound = self.tolerance
        body, _ratio = pysz.sz.compress(arr, cfg)
        # SZ3 bounds the error in float arithmetic; allow one float32 ulp of the largest value
        slack = float(np.spacing(np.float32(np.abs(positions).max())))
        return Encoded(pack_header(b"SZ30", positions.shape) + np.asarray(body, np.uint8).tobytes(),
                       Check("max_abs", self.tolerance + slack), {"tolerance": self.tolerance})

    def decode(self, data):
        pysz = _pysz()
        f, n, body = unpack_header(b"SZ30", data)
        arr, _cfg = pysz.sz.decompress(np.frombuffer(body, np.uint8), np.float32, (3, n, f))
        return np.ascontiguousarray(np.transpose(arr, (2, 1, 0)), dtype=np.float32)
