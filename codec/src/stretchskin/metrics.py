"""Error measures shared by ``stretchskin verify``, the tests and the benchmarks.

Takes original frames ``a`` and reconstructed frames ``b`` (float [F, N, 3]); gives scalar
measures, all computed in float64:

* :func:`rmse` - root mean square of the per-vertex Euclidean error over all frames and vertices;
* :func:`max_error` - the largest per-vertex Euclidean error;
* :func:`max_abs_error` - the largest error of any one coordinate (the L-infinity norm: the
  convention of SZ3 and zfp, and what the residual layer's bound is about);
* :func:`kg_error` - Karni-Gotsman error ``100 * ||A - A'||_F / ||A - E(A)||_F`` where ``E(A)``
  holds each frame's centroid;
* :func:`bbox_diagonal` - length of the diagonal of a frame's axis-aligned bounding box (the
  unit of the relative errors; ``verify`` uses the first frame).

:class:`ErrorAccumulator` computes the same measures chunk by chunk, so long archives can be
compared without holding all frames.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _pair(a, b):
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} vs {b.shape}")
    return a, b


def rmse(a, b) -> float:
    """Root mean square Euclidean vertex error, ``sqrt(mean_i ||a_i - b_i||^2)``."""
    a, b = _pair(a, b)
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def max_error(a, b) -> float:
    """Largest Euclidean vertex error."""
    a, b = _pair(a, b)
    return float(np.sqrt(np.max(np.sum((a - b) ** 2, axis=-1))))


def max_abs_error(a, b) -> float:
    """Largest absolute error of one coordinate, ``max |a - b|``.

    >>> max_abs_error([[0.0, 0.0, 0.0]], [[0.3, -0.4, 0.0]])
    0.4
    """
    a, b = _pair(a, b)
    return float(np.abs(a - b).max(initial=0.0))


def kg_error(a, b) -> float:
    """Karni-Gotsman error in percent: ``100 ||A - A'||_F / ||A - per-frame centroid||_F``."""
    a, b = _pair(a, b)
    if a.ndim == 2:
        a, b = a[None], b[None]
    centred = a - a.mean(axis=-2, keepdims=True)
    return float(100.0 * np.linalg.norm(a - b) / np.linalg.norm(centred))


def bbox_diagonal(frame) -> float:
    """Diagonal of the axis-aligned bounding box of one frame [N, 3]."""
    x = np.asarray(frame, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(x.max(0) - x.min(0)))


@dataclass
class ErrorAccumulator:
    """Streaming version of the measures above: call :meth:`add` per chunk, then read the values."""

    count: int = 0          # vertex samples (frames x vertices)
    sq_err: float = 0.0
    max_sq: float = 0.0
    sq_centred: float = 0.0
    max_abs: float = 0.0    # largest error of one coordinate

    def add(self, a, b) -> None:
        a, b = _pair(a, b)
        if a.ndim == 2:
            a, b = a[None], b[None]
        d2 = np.sum((a - b) ** 2, axis=-1)
        self.count += d2.size
        self.sq_err += float(d2.sum())
        self.max_sq = max(self.max_sq, float(d2.max()) if d2.size else 0.0)
        self.sq_centred += float(np.sum((a - a.mean(axis=-2, keepdims=True)) ** 2))
        self.max_abs = max(self.max_abs, float(np.abs(a - b).max(initial=0.0)))

    def merge(self, other: "ErrorAccumulator") -> None:
        """Add what ``other`` accumulated (e.g. over another range of frames)."""
        self.count += other.count
        self.sq_err += other.sq_err
        self.max_sq = max(self.max_sq, other.max_sq)
        self.sq_centred += other.sq_centred
        self.max_abs = max(self.max_abs, other.max_abs)

    @property
    def rmse(self) -> float:
        return float(np.sqrt(self.sq_err / max(self.count, 1)))

    @property
    def max_error(self) -> float:
        return float(np.sqrt(self.max_sq))

    @property
    def kg(self) -> float:
        return float(100.0 * np.sqrt(self.sq_err / self.sq_centred)) if self.sq_centred > 0 else 0.0
