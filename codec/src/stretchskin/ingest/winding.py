"""Consistent triangle winding: :func:`orient_faces` flips triangles so that every pair sharing
an edge traverses it in opposite directions, then turns the whole of each connected piece so that
its normals point outward (positive signed volume).

Takes vertices [N, 3] and faces [M, 3]; gives faces [M, 3] (same triangles, some reversed).
Edges shared by more than two triangles (non-manifold) are followed for the first pair only.
Used by the Sibernetic reader (its membranes are wound inconsistently) and by the skeleton stage
(ray casting needs inward normals).
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components


def orient_faces(vertices, faces) -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)
    f = np.array(faces, dtype=np.int64)
    m = len(f)
    if m == 0:
        return f.astype(np.int32)
    # directed half-edges (a -> b) of every face, keyed by the undirected edge
    a = f[:, [0, 1, 2]].reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    face_of = np.repeat(np.arange(m), 3)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * (int(v.shape[0]) + 1) + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.r_[True, ks[1:] != ks[:-1]]
    group = np.cumsum(first) - 1
    start = np.flatnonzero(first)
    # pair the first two half-edges of every undirected edge
    pos_in_group = np.arange(len(ks)) - start[group]
    e0 = order[pos_in_group == 0]
    g0 = group[pos_in_group == 0]
    second = np.full(len(start), -1)
    sel = pos_in_group == 1
    second[group[sel]] = order[sel]
    has = second[g0] >= 0
    h1, h2 = e0[has], second[g0[has]]
    f1, f2 = face_of[h1], face_of[h2]
    same_dir = a[h1] == a[h2]            # both traverse the edge the same way: inconsistent pair
    keep = f1 != f2
    f1, f2, same_dir = f1[keep], f2[keep], same_dir[keep]
    graph = coo_matrix((np.ones(len(f1) * 2), (np.r_[f1, f2], np.r_[f2, f1])), shape=(m, m)).tocsr()
    # parity of each adjacency (1 = must flip relative to neighbour), looked up by (min, max) face pair
    pair_key = np.minimum(f1, f2) * m + np.maximum(f1, f2)
    pk_order = np.argsort(pair_key)
    pk_sorted = pair_key[pk_order]
    ncomp, labels = connected_components(graph, directed=False)
    # a BFS tree per piece; a face's flip is the XOR of the parities on its path to the root,
    # found by pointer jumping (log(depth) vectorised steps)
    pred = np.full(m, -1, dtype=np.int64)
    roots = np.unique(labels, return_index=True)[1]
    for root in roots:                                   # one per connected piece
        nodes, pr = breadth_first_order(graph, int(root), directed=False, return_predecessors=True)
        pred[nodes[1:]] = pr[nodes[1:]]
    child = np.flatnonzero(pred >= 0)
    key = np.minimum(pred[child], child) * m + np.maximum(pred[child], child)
    j = pk_order[np.searchsorted(pk_sorted, key)]
    acc = np.zeros(m, dtype=bool)
    acc[child] = same_dir[j]
    anc = pred.copy()
    while True:
        live = anc >= 0
        if not live.any():
            break
        acc[live] ^= acc[anc[live]]
        anc[live] = anc[anc[live]]
    flip = acc
    out = f.copy()
    out[flip] = out[flip][:, ::-1]
    # outward: the signed volume of each component must be positive
    tri = v[out]
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    comp_vol = np.bincount(labels, weights=vol, minlength=ncomp)
    inward = comp_vol[labels] < 0
    out[inward] = out[inward][:, ::-1]
    return out.astype(np.int32)
