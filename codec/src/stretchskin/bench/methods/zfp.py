"""zfp (zfpy) in fixed-accuracy mode: every coordinate within ``tolerance``.

zfp is given the frames as a 2-D array [3 N, F]: one row per coordinate of a vertex (axis-major:
the x of every vertex, then y, then z), one column per frame, so that each of zfp's 4 x 4 blocks
holds 4 frames of 4 coordinates. Measured on the full horse-gallop, Sibernetic worm and pcow at
1e-2, 1e-3 and 1e-5 of the diagonal, this layout takes 40-55% of the bytes of the 3-D [3, N, F]
array (zfp pads the axis dimension of 3 to its block of 4, and the vertex dimension, in mesh
order, is not smooth) and 25-50% of those of [F, 3 N], the other layouts tried; sorting the
vertices along a Morton curve of the first frame saved 2-13% more, not enough to pay for storing
the order, and is not done. zfp's own header keeps the shape.

zfp's accuracy mode keeps every coordinate within ``tolerance`` (its error is 0.15-0.35 of it
on these sets): the round trip holds it to exactly that, with no slack.
"""
from __future__ import annotations

import numpy as np

from ..measures import Check
from .base import BoundedMethod, Encoded, optional_import


def _zfpy():
    return optional_import("zfpy")


class Zfp(BoundedMethod):
    name = "zfp"
    requires = ("zfpy",)

    def encode(self, positions, faces, **hints):
        f, n, _ = positions.shape
        arr = np.ascontiguousarray(np.transpose(positions, (2, 1, 0)).reshape(3 * n, f), dtype=np.float32)
        body = _zfpy().compress_numpy(arr, tolerance=self.tolerance)
        return Encoded(bytes(body), Check("max_abs", self.tolerance), {"tolerance": self.tolerance})

    def decode(self, data):
        arr = _zfpy().decompress_numpy(bytes(data))
        if arr.ndim != 2 or arr.shape[0] % 3:
            raise ValueError(f"zfp stream holds shape {arr.shape}, expected [3 N, F]")
        n, f = arr.shape[0] // 3, arr.shape[1]
        return np.ascontiguousarray(np.transpose(arr.reshape(3, n, f), (2, 1, 0)), dtype=np.float32)
