"""Linear blend skinning (spec section 10, step 6), vectorised over a block of frames.

``v'_i = sum_j w_ij M_j [v_i; 1]``. Vertices are grouped by the set of bones that move them
(a chain rig has about one group per bone); for a group with bones ``S`` the positions of all
frames are one float32 product ``M[(f, r), (S, c)] @ Z[(S, c), i]`` with the fixed
``Z[(j, c), i] = w_ij [v_i; 1]_c``. That costs ``12 K`` multiply-adds per vertex and frame.
Rigs with many distinct bone sets use one dense product over all bones, or, when even that
would not fit, a gather over the K influences.

The products are float32 (what spec section 10 allows for step 6) unless the skinner is made
with ``dtype=np.float64``: the prediction of an archive with a residual layer, which the spec
requires in float64 and which the encoder computes with this same code.
"""
from __future__ import annotations

import numpy as np

MAX_GROUPS = 256
FRAME_BATCH = 16
DENSE_MAX_ELEMENTS = 1 << 25


class Skinner:
    """Precomputed weights of a rig; ``positions(M)`` skins bone matrices [n, B, 3, 4]."""

    def __init__(self, rest: np.ndarray, indices: np.ndarray, weights: np.ndarray, bone_count: int,
                 dtype=np.float32):
        self.dtype = np.dtype(dtype)
        self.rest = np.asarray(rest, dtype=np.float32)
        n = len(self.rest)
        self.bone_count = bone_count
        self.indices = np.asarray(indices, dtype=np.int64)
        self.weights = np.asarray(weights, dtype=np.float64)
        vh = np.concatenate([self.rest.astype(np.float64), np.ones((n, 1))], axis=1)
        dense_rows = np.zeros((n, bone_count))
        np.add.at(dense_rows, (np.arange(n)[:, None], self.indices), self.weights)
        # bone set of each vertex: sorted bones with a nonzero weight, padded with -1
        sets = np.where(self.weights > 0, self.indices, bone_count)
        sets = np.sort(sets, axis=1)
        sets[:, 1:][sets[:, 1:] == sets[:, :-1]] = bone_count           # drop repeats
        sets = np.sort(sets, axis=1)
        if sets.shape[1] <= 5:        # one int64 key per row: bones < 4097, 5 digits of base 4097
            code = (sets * (4097 ** np.arange(sets.shape[1], dtype=np.int64))[None, :]).sum(1)
            _, first, inverse = np.unique(code, return_index=True, return_inverse=True)
            keys = sets[first]
        else:
            keys, inverse = np.unique(sets, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        self.groups = None
        self.z_t = None
        if len(keys) <= MAX_GROUPS:
            order = np.argsort(inverse, kind="stable")
            position_of = np.empty(n, dtype=np.int64)                  # vertex -> column in group order
            position_of[order] = np.arange(n)
            # out[f, 3 i + r] = res[f, r N + position_of[i]]: one gather for all frames
            self.gather = (np.arange(3)[None, :] * n + position_of[:, None]).reshape(-1)
            self.groups = []
            start = 0
            counts = np.bincount(inverse, minlength=len(keys))
            for g, key in enumerate(keys):
                bones = key[key < bone_count]
                members = order[start:start + counts[g]]
                z = (dense_rows[members][:, bones][:, :, None] * vh[members][:, None, :]).reshape(len(members), -1)
                cols = (bones[:, None] * 4 + np.arange(4)[None, :]).reshape(-1)
                self.groups.append((start, start + counts[g], cols, np.ascontiguousarray(z.T.astype(self.dtype))))
                start += counts[g]
        elif n * bone_count * 4 <= DENSE_MAX_ELEMENTS:
            z = (dense_rows[:, :, None] * vh[:, None, :]).reshape(n, bone_count * 4)
            self.z_t = np.ascontiguousarray(z.T.astype(self.dtype))      # [4B, N]

    def positions(self, m: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """[n, N, 3] in the skinner's dtype from bone matrices float64 [n, B, 3, 4] (written into
        ``out``, which may be float32 for a float64 skinner: the sums are rounded once).

        Frames go through in batches of ``FRAME_BATCH`` so that the intermediate products stay in
        cache (measured: 2.3x faster than one batch of 100 frames on the 5,695-vertex worm)."""
        nf = m.shape[0]
        if out is None:
            out = np.empty((nf, len(self.rest), 3), dtype=self.dtype)
        for s in range(0, nf, FRAME_BATCH):
            self._positions(m[s:s + FRAME_BATCH], out[s:s + FRAME_BATCH])
        return out

    def _positions(self, m: np.ndarray, out: np.ndarray) -> None:
        nf = m.shape[0]
        n = len(self.rest)
        mm = np.ascontiguousarray(m.astype(self.dtype).transpose(0, 2, 1, 3)).reshape(nf * 3, self.bone_count * 4)
        if self.groups is not None:
            res = np.empty((nf * 3, n), dtype=self.dtype)
            for lo, hi, cols, z_t in self.groups:
                np.matmul(mm[:, cols], z_t, out=res[:, lo:hi])
            np.take(res.reshape(nf, 3 * n), self.gather, axis=1, out=out.reshape(nf, 3 * n))
        elif self.z_t is not None:
            out[...] = (mm @ self.z_t).reshape(nf, 3, n).transpose(0, 2, 1)
        else:
            mt = m.astype(self.dtype)
            acc = np.zeros(out.shape, dtype=self.dtype)
            w = self.weights.astype(self.dtype)
            rest = self.rest.astype(self.dtype)
            for k in range(self.indices.shape[1]):
                mk = mt[:, self.indices[:, k]]                              # n, N, 3, 4
                acc += w[None, :, k, None] * (np.einsum("fnij,nj->fni", mk[..., :3], rest) + mk[..., 3])
            out[...] = acc


def positions_exact(rest, indices, weights, m) -> np.ndarray:
    """float64 reference skinning (used to make test vectors): [n, N, 3]."""
    rest = np.asarray(rest, dtype=np.float64)
    out = np.zeros((m.shape[0], len(rest), 3))
    for k in range(indices.shape[1]):
        mk = m[:, indices[:, k]]                              # n, N, 3, 4
        out += weights[None, :, k, None] * (np.einsum("fnij,nj->fni", mk[..., :3], rest) + mk[..., 3])
    return out
