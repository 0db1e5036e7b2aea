"""Outliers: particles the skin cannot follow (spec section 15 carries them in the residual).

Takes frames [n, N, 3] and the mesh; gives the frames with every outlier replaced by the median
of its mesh neighbours, and which vertex-frames were replaced. The encoder's fitting stages (the
rig, the stretching model, the bone transforms) see the cleaned frames, so that one particle
thrown far away does not drag its bones after it; the residual layer codes the true positions.

A vertex is an outlier in a frame when its distance from the median of its neighbours exceeds
:data:`FACTOR` times the larger of that distance's median over the frame's vertices and its own
value in the rest pose (a body's local shape changes slowly). The medians are taken only where a
cheap test finds candidates: the distance from the *mean* of the neighbours (one sparse product
per frame) more than half that factor beyond the same two scales.

>>> import numpy as np
>>> g = np.arange(36).reshape(6, 6)                          # a 6 x 6 grid of vertices, two triangles a cell
>>> faces = np.concatenate([np.stack([g[:-1, :-1], g[1:, :-1], g[:-1, 1:]], -1).reshape(-1, 3),
...                         np.stack([g[1:, :-1], g[1:, 1:], g[:-1, 1:]], -1).reshape(-1, 3)])
>>> v = np.stack([g.ravel() % 6, g.ravel() // 6, 0 * g.ravel()], 1).astype(np.float64)
>>> x = np.stack([v, v, v])
>>> x[1, 14, 2] += 500.0                                     # vertex 14 thrown off in frame 1
>>> clean, mask = Cleaner(v, faces)(x)
>>> np.argwhere(mask).tolist(), clean[1, 14].tolist()
([[1, 14]], [2.0, 2.0, 0.0])
"""
from __future__ import annotations

import numpy as np

from scipy.sparse import csr_matrix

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
        rows, cols = pairs[:, 0], pairs[:, 1]
        self.mean = csr_matrix((1.0 / np.maximum(degree[rows], 1), (rows, cols)), shape=(n, n))
        self.rest_distance = self._distance(v[None])[0]
        self.rest_mean_distance = self._mean_distance(v[None])[0]
        self.flagged: set[int] = set()          # every vertex replaced in some frame so far

    def _mean_distance(self, x: np.ndarray) -> np.ndarray:
        """|x_i - mean of the neighbours of i| [n, N] (vertices without neighbours: |x_i|)."""
        n, count, _ = x.shape
        m = (self.mean @ x.transpose(1, 0, 2).reshape(count, n * 3)).reshape(count, n, 3).transpose(1, 0, 2)
        return np.linalg.norm(x - m, axis=-1)

    def _median_of_neighbours(self, x: np.ndarray, frames: np.ndarray, vertices: np.ndarray) -> np.ndarray:
        """The median of the neighbours' positions [S, 3] of ``vertices`` in ``frames`` ([S] each)."""
        nb = self.neighbours[vertices]                                          # S, k
        gathered = np.where((nb >= 0)[..., None], x[frames[:, None], np.maximum(nb, 0)], np.inf)
        gathered.sort(axis=1)                                                   # the padding last
        degree = np.maximum(self.degree[vertices], 1)[:, None, None]
        lo = np.take_along_axis(gathered, np.broadcast_to((degree - 1) // 2, gathered[:, :1].shape), axis=1)
        hi = np.take_along_axis(gathered, np.broadcast_to(degree // 2, gathered[:, :1].shape), axis=1)
        median = 0.5 * (lo + hi)[:, 0]
        return np.where((self.degree[vertices] > 0)[:, None], median, x[frames, vertices])

    def _distance(self, x: np.ndarray) -> np.ndarray:
        """|x_i - median of the neighbours of i| [n, N] for every vertex of every frame."""
        n, count, _ = x.shape
        f, i = np.divmod(np.arange(n * count), count)
        return np.linalg.norm(x[f, i] - self._median_of_neighbours(x, f, i), axis=-1).reshape(n, count)

    def __call__(self, frames) -> tuple[np.ndarray, np.ndarray]:
        """(cleaned float32 [n, N, 3], outlier mask bool [n, N])."""
        x = np.asarray(frames, dtype=np.float64)
        dm = self._mean_distance(x)
        scale = np.median(dm, axis=1, keepdims=True)
        # a particle thrown off is as far from its neighbours' mean as from their median (and a
        # pair thrown together each more than half as far): half the final factor finds it
        loose = 0.5 * FACTOR * np.maximum(scale, self.rest_mean_distance[None])
        f, i = np.nonzero(dm > np.maximum(loose, 1e-300))
        mask = np.zeros(dm.shape, dtype=bool)
        if len(f):
            median = self._median_of_neighbours(x, f, i)
            d = np.linalg.norm(x[f, i] - median, axis=-1)
            bad = d > np.maximum(FACTOR * np.maximum(scale[f, 0], self.rest_distance[i]), 1e-300)
            mask[f[bad], i[bad]] = True
            self.flagged.update(int(v) for v in np.unique(i[bad]))
        if not mask.any():
            return np.asarray(frames, dtype=np.float32), mask
        out = x.copy()
        out[f[bad], i[bad]] = median[bad]
        return out.astype(np.float32), mask
