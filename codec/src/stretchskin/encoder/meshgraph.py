"""The mesh as a graph: vertices are nodes, triangle edges are edges weighted by their rest length.

Takes vertices [N, 3] and faces [M, 3]; gives a symmetric ``scipy.sparse.csr_matrix`` [N, N].
Used for geodesic distances (skeleton tips, skinning weights).
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix


def edges(faces) -> np.ndarray:
    """Unique undirected edges [E, 2] (low, high) of a triangle list."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def mesh_graph(vertices, faces) -> csr_matrix:
    """Edge-length weighted adjacency matrix (zero-length edges get a tiny positive length)."""
    v = np.asarray(vertices, dtype=np.float64)
    e = edges(faces)
    length = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    scale = float(np.median(length)) if len(length) else 1.0
    length = np.maximum(length, 1e-9 * max(scale, 1e-30))
    n = len(v)
    g = coo_matrix((np.r_[length, length], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
    return g.tocsr()


