"""fpzip (Lindstrom & Isenburg 2006) at full precision: lossless float32 predictive coding."""
from __future__ import annotations

import numpy as np

from ..measures import Check
from .base import Encoded, Method, optional_import


def _fpzip():
    return optional_import("fpzip")


class Fpzip(Method):
    name = "fpzip"
    requires = ("fpzip",)
    lossless = True

    def encode(self, positions, faces, **hints):
        # fpzip stores the array shape in its own header
        data = _fpzip().compress(np.ascontiguousarray(positions, np.float32), precision=0, order="C")
        return Encoded(bytes(data), Check("exact"))

    def decode(self, data):
        out = _fpzip().decompress(data, order="C")
        if out.ndim == 4 and out.shape[0] == 1:
            out = out[0]
        return np.ascontiguousarray(out, dtype=np.float32)
