"""PCA of the whole animation (Alexa & Mueller 2000): mean shape + k components.

The frames are rows of A [F, 3N]; A - mean = U S V^T; the stream keeps the mean shape
(float32), the first k rows of V^T (float16) and the coefficients of every frame (float16,
scaled per component by a float32 factor so that float16's range is never exceeded), all
zstd-compressed. The coefficients are fitted by least squares to the float16 basis the decoder
will see, and the encoder runs the decoder's own reconstruction, whose SHA-256 the round trip
must reproduce.
"""
from __future__ import annotations

import struct

import numpy as np
import zstandard

from ..measures import Check, digest
from .base import Encoded, Method, pack_header, unpack_header

_K = struct.Struct("<I")


def reconstruct(mean: np.ndarray, basis: np.ndarray, coeff: np.ndarray, scale: np.ndarray,
                n: int) -> np.ndarray:
    """Frames [F, N, 3] float32 from the stored arrays (the one reconstruction both sides run)."""
    c = coeff.astype(np.float64) * scale.astype(np.float64)
    x = mean.astype(np.float64) + c @ basis.astype(np.float64)
    return x.astype(np.float32).reshape(-1, n, 3)


_SVD_CACHE: dict = {}   # one entry: the sweep over k reuses the decomposition of one dataset


def _principal_axes(positions: np.ndarray):
    """(mean float32 [3N], centred float64 [F, 3N], V^T [r, 3N]) of ``positions``; cached."""
    key = (id(positions), positions.shape, positions.ctypes.data)
    hit = _SVD_CACHE.get("last")
    if hit is not None and hit[0] == key and hit[1] is positions:
        return hit[2]
    f = positions.shape[0]
    a = positions.reshape(f, -1).astype(np.float64)
    mean = a.mean(0).astype(np.float32)
    centred = a - mean.astype(np.float64)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    _SVD_CACHE["last"] = (key, positions, (mean, centred, vt))
    return mean, centred, vt


class PCA(Method):
    name = "pca-f16"

    def __init__(self, k: int):
        super().__init__(k=k)
        self.k = int(k)

    def encode(self, positions, faces, **hints):
        f, n, _ = positions.shape
        mean, centred, vt = _principal_axes(positions)
        k = max(0, min(self.k, vt.shape[0]))
        basis = vt[:k].astype(np.float16)
        b64 = basis.astype(np.float64)
        if k:
            coef = np.linalg.lstsq(b64.T, centred.T, rcond=None)[0].T      # [F, k]
        else:
            coef = np.zeros((f, 0))
        scale = np.maximum(np.abs(coef).max(0) if k else np.zeros(0), 1e-30).astype(np.float32)
        coeff = (coef / scale.astype(np.float64)).astype(np.float16)
        body = b"".join([mean.astype("<f4").tobytes(), basis.astype("<f2").tobytes(),
                         scale.astype("<f4").tobytes(), coeff.astype("<f2").tobytes()])
        data = pack_header(b"PCA0", positions.shape) + _K.pack(k) + zstandard.ZstdCompressor(level=19).compress(body)
        expected = reconstruct(mean, basis, coeff, scale, n)
        return Encoded(data, Check("digest", expected=digest(expected)), {"k": k})

    def decode(self, data):
        f, n, body = unpack_header(b"PCA0", data)
        (k,) = _K.unpack_from(body)
        if k > f:
            raise ValueError(f"{k} components for {f} frames")
        d3 = 3 * n
        size = d3 * 4 + k * d3 * 2 + k * 4 + f * k * 2
        raw = zstandard.ZstdDecompressor().decompress(bytes(body[_K.size:]), max_output_size=size)
        if len(raw) != size:
            raise ValueError(f"PCA body holds {len(raw)} bytes, expected {size}")
        o = 0
        mean = np.frombuffer(raw, "<f4", d3, o); o += d3 * 4
        basis = np.frombuffer(raw, "<f2", k * d3, o).reshape(k, d3); o += k * d3 * 2
        scale = np.frombuffer(raw, "<f4", k, o); o += k * 4
        coeff = np.frombuffer(raw, "<f2", f * k, o).reshape(f, k)
        return reconstruct(mean, basis, coeff, scale, n)
