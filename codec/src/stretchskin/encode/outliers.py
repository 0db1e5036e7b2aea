"""Outliers: particles the skin cannot follow (spec section 15 carries them in the residual).

Takes frames [n, N, 3] and the mesh; gives the frames with every outlier replaced by the median
of its mesh neighbours, and which vertex-frames were replaced. The encoder's fitting stages (the
rig, the stretching model, the bone transforms) see the cleaned frames, so that one particle
thrown far away does not drag its bones after it; the residual layer codes the true positions.

A vertex is an outlier in a frame when its distance from the median of its neighbours exceeds
:data:`FACTOR` times the larger of that distance's median over the frame's vertices and its own
value in the rest pose (a body's local shape changes slowly).

>>> import numpy as np
>>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=np.float64)
>>> cleaner = Cleaner(v, np.array([[0, 1, 2], [1, 3, 2]]))
>>> x = np.stack([v, v + [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 500.0]]])
>>> clean, mask = cleaner(x)
>>> mask.nonzero()[0].tolist(), mask.nonzero()[1].tolist()
([1], [3])
"""
from __future__ import annotations

import numpy as np

from .meshgraph import edges

FACTOR = 10.0
MAX_DEGREE = 32            # neighbours looked at per vertex (the closest in index order beyond)


class Cleaner:
    """Median-of-neighbours outlier replacement for one mesh (rest pose ``vertices``)."""

    def __init__(self, vertices, faces):
        v = np.asarray(vertices, dtype=np.float64)
        n = len(v)
        e = edges(faces)
        pairs = np.concatenate([e, e[:, ::-1]])
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
        start = np.searchsorted(pairs[:, 0], np.arange(n))
        degree = np.diff(np.r_[start, len(pairs)])
        k = int(min(max(degree.max(initial=0), 1), MAX_DEGREE))
        slot = np.arange(len(pairs)) - start[pairs[:, 0]]
        keep = slot < k
        self.neighbours = np.full((n, k), -1, dtype=np.int64)
        self.neighbours[pairs[keep, 0], slot[keep]] = pairs[keep, 1]
        self.degree = (self.neighbours >= 0).sum(1)
        self.rest_distance = self._distance(v[None])[0]

    def _distance(self, x: np.ndarray) -> np.ndarray:
        """|x_i - median of the neighbours of i| [n, N]; vertices without neighbours get 0."""
        nb = self.neighbours
        gathered = np.where((nb >= 0)[None, :, :, None], x[:, np.maximum(nb, 0)], np.inf)     # n, N, k, 3
        gathered.sort(axis=2)                                                  # the padding last
        degree = np.maximum(self.degree, 1)[None, :, None, None]
        lo = np.take_along_axis(gathered, np.broadcast_to((degree - 1) // 2, gathered[:, :, :1].shape), axis=2)
        hi = np.take_along_axis(gathered, np.broadcast_to(degree // 2, gathered[:, :, :1].shape), axis=2)
        self._median = np.where(self.degree[None, :, None] > 0, 0.5 * (lo + hi)[:, :, 0], x)
        return np.linalg.norm(x - self._median, axis=-1)

    def __call__(self, frames) -> tuple[np.ndarray, np.ndarray]:
        """(cleaned float32 [n, N, 3], outlier mask bool [n, N])."""
        x = np.asarray(frames, dtype=np.float64)
        d = self._distance(x)
        limit = FACTOR * np.maximum(np.median(d, axis=1, keepdims=True), self.rest_distance[None])
        mask = d > np.maximum(limit, 1e-300)
        if not mask.any():
            return np.asarray(frames, dtype=np.float32), mask
        out = x.copy()
        out[mask] = self._median[mask]
        return out.astype(np.float32), mask
