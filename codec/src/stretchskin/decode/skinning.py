"""Linear blend skinning (spec section 10, step 6), vectorised over a block of frames."""
from __future__ import annotations

import numpy as np

DENSE_MAX_BONES = 512


class Skinner:
    """Precomputed weights of a rig; ``positions(M)`` skins bone matrices [n, B, 3, 4]."""

    def __init__(self, rest: np.ndarray, indices: np.ndarray, weights: np.ndarray, bone_count: int):
        self.rest = np.asarray(rest, dtype=np.float32)
        n = len(rest)
        self.bone_count = bone_count
        if bone_count <= DENSE_MAX_BONES:
            dense = np.zeros((n, bone_count), dtype=np.float64)
            np.add.at(dense, (np.arange(n)[:, None], indices), weights)
            self.dense = dense.astype(np.float32)          # [N, B]
        else:
            self.dense = None
            self.indices = indices
            self.weights = weights.astype(np.float32)

    def positions(self, m: np.ndarray) -> np.ndarray:
        """float32 [n, N, 3] from bone matrices float64 [n, B, 3, 4]."""
        nf = m.shape[0]
        n = len(self.rest)
        m32 = np.ascontiguousarray(m.astype(np.float32).transpose(1, 0, 2, 3)).reshape(self.bone_count, nf * 12)
        if self.dense is not None:
            blended = self.dense @ m32                       # [N, n*12]
        else:
            blended = np.zeros((n, nf * 12), dtype=np.float32)
            for k in range(self.indices.shape[1]):
                blended += self.weights[:, k, None] * m32[self.indices[:, k]]
        blended = blended.reshape(n, nf, 3, 4)
        x, y, z = self.rest[:, None, None, 0], self.rest[:, None, None, 1], self.rest[:, None, None, 2]
        out = blended[..., 0] * x
        out += blended[..., 1] * y
        out += blended[..., 2] * z
        out += blended[..., 3]                               # [N, n, 3]
        return np.ascontiguousarray(out.transpose(1, 0, 2))


def positions_exact(rest, indices, weights, m) -> np.ndarray:
    """float64 reference skinning (used to make test vectors): [n, N, 3]."""
    rest = np.asarray(rest, dtype=np.float64)
    out = np.zeros((m.shape[0], len(rest), 3))
    for k in range(indices.shape[1]):
        mk = m[:, indices[:, k]]                              # n, N, 3, 4
        out += weights[None, :, k, None] * (np.einsum("fnij,nj->fni", mk[..., :3], rest) + mk[..., 3])
    return out
