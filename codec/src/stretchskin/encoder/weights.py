"""Skinning weights (encoder stage 2; the paper's Section 4.2).

Takes the rest pose, its faces and a :class:`~stretchskin.encoder.skeleton.Skeleton`; gives
:class:`Weights`: for every vertex the ``k`` most influential bones and their weights
(non-negative, summing to one).

:func:`geodesic_weights` is the paper's inverse geodesic distance: the distance from every
vertex to every bone along the mesh graph (``scipy.sparse.csgraph.dijkstra`` from one virtual
source per bone, wired to the bone's seed vertices: for a chain the ring of vertices at the
middle of the segment, for clusters the cluster itself), ``w ~ 1 / (d + eps)^power``, the ``k``
strongest kept and normalised.

:func:`refine_weights` (``--refine-weights``) refits the weights against frames, as Dem Bones
does: per vertex the least-squares weights over a few candidate bones (its current ones and the
geodesically nearest), non-negative and summing to one (a small active-set solver, vectorised
over vertices), then the ``k`` largest kept and solved again.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import dijkstra

from .meshgraph import mesh_graph


@dataclass(frozen=True)
class Weights:
    """``indices`` int32 [N, K] (bones, strongest first), ``values`` float64 [N, K] (rows sum to 1);
    ``distances`` float64 [N, B] geodesic distance from every vertex to every bone, or None."""
    indices: np.ndarray
    values: np.ndarray
    bone_count: int
    distances: np.ndarray | None = None

    def matrix(self) -> sparse.csr_matrix:
        n, k = self.indices.shape
        return sparse.csr_matrix((self.values.reshape(-1), (np.repeat(np.arange(n), k), self.indices.reshape(-1))),
                                 shape=(n, self.bone_count))


def bone_distances(vertices, faces, seeds: list[np.ndarray]) -> np.ndarray:
    """Geodesic distance [N, B] from every vertex to the nearest seed vertex of every bone."""
    v = np.asarray(vertices, dtype=np.float64)
    g = mesh_graph(v, faces).tocoo()
    n, b = len(v), len(seeds)
    tiny = 1e-12 * (float(g.data.mean()) if g.nnz else 1.0)
    src = np.concatenate([np.full(len(s), n + j) for j, s in enumerate(seeds)])
    dst = np.concatenate(seeds)
    graph = sparse.csr_matrix((np.r_[g.data, np.full(len(src), tiny)], (np.r_[g.row, src], np.r_[g.col, dst])),
                              shape=(n + b, n + b))
    d = dijkstra(graph, directed=True, indices=np.arange(n, n + b))[:, :n].T     # N, B
    # vertices in pieces no seed reaches: twice the Euclidean distance to the bone's nearest seed
    # (a k-d tree per bone: memory linear in the vertices, never unreached x seeds)
    unreached = ~np.isfinite(d)
    if unreached.any():
        from scipy.spatial import cKDTree
        for j in np.flatnonzero(unreached.any(0)):         # loop over bones, vectorised over vertices
            rows = np.flatnonzero(unreached[:, j])
            d[rows, j] = cKDTree(v[seeds[j]]).query(v[rows])[0] * 2.0
    return d


def chain_seeds(skeleton) -> list[np.ndarray]:
    """For each chain segment, the quarter of its vertices nearest (along the body) to its middle."""
    u = skeleton.u
    mids = 0.5 * (skeleton.u_joints[:-1] + skeleton.u_joints[1:])
    seeds = []
    for j, c in enumerate(mids):            # loop over bones, vectorised over vertices
        own = np.flatnonzero(skeleton.labels == j)
        if len(own) == 0:
            own = np.array([int(np.argmin(np.abs(u - c)))])
        d = np.abs(u[own] - c)
        seeds.append(own[d <= np.quantile(d, 0.25)])
    return seeds


def top_k(weights: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` largest entries of each row of a dense [N, B] matrix, strongest first, normalised."""
    n, b = weights.shape
    k = min(k, b)
    idx = np.argsort(-weights, axis=1, kind="stable")[:, :k]
    val = np.take_along_axis(weights, idx, axis=1)
    val = np.maximum(val, 0)
    s = val.sum(1, keepdims=True)
    val = np.where(s > 0, val / np.where(s > 0, s, 1), np.eye(1, k).repeat(n, 0))
    return idx.astype(np.int32), val


def geodesic_weights(vertices, faces, skeleton, *, influences: int = 4, power: float = 2.0) -> Weights:
    """Inverse geodesic distance weights (module docstring)."""
    v = np.asarray(vertices, dtype=np.float64)
    if skeleton.kind == "chain":
        seeds = chain_seeds(skeleton)
    else:
        seeds = [np.flatnonzero(skeleton.labels == j) for j in range(skeleton.bone_count)]
        seeds = [s if len(s) else np.array([int(np.argmin(np.linalg.norm(v - skeleton.pivots[j], axis=1)))])
                 for j, s in enumerate(seeds)]
    d = bone_distances(v, faces, seeds)
    edge = np.median(np.linalg.norm(v[np.asarray(faces)[:, 0]] - v[np.asarray(faces)[:, 1]], axis=1))
    inv = 1.0 / (d + 0.5 * edge) ** power
    idx, val = top_k(inv, influences)
    return Weights(idx, val, skeleton.bone_count, d)


def _simplex_lstsq(g: np.ndarray, h: np.ndarray, active: np.ndarray, iterations: int) -> np.ndarray:
    """min w^T G w - 2 h^T w  s.t. w >= 0, sum w = 1, w = 0 outside ``active``; batched over rows.

    Active-set: solve the equality-constrained problem on the active set (KKT system), drop the
    most negative weight, repeat."""
    n, c = h.shape
    act = active.copy()
    w = np.zeros((n, c))
    for _ in range(iterations):
        kkt = np.zeros((n, c + 1, c + 1))
        gg = np.where(act[:, :, None] & act[:, None, :], g, 0.0)
        gg[:, np.arange(c), np.arange(c)] = np.where(act, g[:, np.arange(c), np.arange(c)], 1.0)
        kkt[:, :c, :c] = gg
        kkt[:, :c, c] = act
        kkt[:, c, :c] = act
        rhs = np.concatenate([np.where(act, h, 0.0), np.ones((n, 1))], axis=1)
        sol = np.linalg.solve(kkt, rhs[..., None])[..., 0]
        w = np.where(act, sol[:, :c], 0.0)
        neg = (w < 0) & act
        if not neg.any():
            break
        worst = np.argmin(np.where(act, w, np.inf), axis=1)
        drop = neg.any(1)
        act[np.flatnonzero(drop), worst[drop]] = False
        one = act.sum(1) == 0
        act[one, worst[one]] = True
    w = np.maximum(w, 0)
    s = w.sum(1, keepdims=True)
    return w / np.where(s > 0, s, 1)


def refine_weights(vertices, frames, linear, translations, pivots, weights: Weights, *,
                   influences: int | None = None, candidates: int = 6, ridge: float = 1e-3,
                   chunk: int = 2048) -> Weights:
    """Least-squares weights for fixed bone transforms (module docstring).

    ``linear`` [F, B, 3, 3] and ``translations`` [F, B, 3] are the bones' transforms in ``frames``
    [F, N, 3] (translations are pivot positions). ``ridge`` pulls weights towards the current
    ones, in units of the mean diagonal of the Gram matrix."""
    v = np.asarray(vertices, dtype=np.float64)
    x = np.asarray(frames, dtype=np.float64)
    k = influences or weights.indices.shape[1]
    n = len(v)
    b = weights.bone_count
    c = min(candidates, b)
    if weights.distances is not None:
        near = np.argsort(weights.distances, axis=1, kind="stable")
    else:
        near = np.tile(np.arange(b), (n, 1))
    # candidates: current bones first, then the nearest others
    cand = np.empty((n, c), dtype=np.int64)
    cur = weights.indices
    for i0 in range(0, n, chunk):
        sl = slice(i0, i0 + chunk)
        order = np.concatenate([cur[sl], near[sl, :c]], axis=1)      # holds at least c distinct bones
        # stable unique per row keeping first occurrences
        seen = np.zeros((len(order), b), dtype=bool)
        keep = np.zeros(order.shape, dtype=bool)
        for col in range(order.shape[1]):          # loop over columns (K + C), vectorised over vertices
            o = order[:, col]
            new = ~seen[np.arange(len(o)), o]
            keep[:, col] = new
            seen[np.arange(len(o)), o] = True
        cnt = np.cumsum(keep, axis=1)
        sel = keep & (cnt <= c)
        cand[sl] = order[sel].reshape(-1, c)
    p = np.asarray(pivots, dtype=np.float64)
    lin = np.asarray(linear, dtype=np.float64)                                  # F, B, 3, 3
    f = len(x)
    b_off = np.asarray(translations, dtype=np.float64) - np.einsum("fbij,bj->fbi", lin, p)   # F, B, 3
    # Gram terms of the per-bone predictions A_fc v + b_fc, summed over frames, for every bone pair:
    # G_cd(v) = v^T M_cd v + v . (u_cd + u_dc) + beta_cd ;  h_c(v) = v . ax_c + bx_c
    mm = np.einsum("fcki,fdkj->cdij", lin, lin)                                 # B, B, 3, 3
    uu = np.einsum("fcki,fdk->cdi", lin, b_off)                                 # B, B, 3
    beta = np.einsum("fci,fdi->cd", b_off, b_off)                               # B, B
    xs = x.transpose(1, 0, 2).reshape(n, 3 * f)                                 # N, 3F
    ax = (xs @ lin.transpose(0, 2, 1, 3).reshape(3 * f, b * 3)).reshape(n, b, 3)   # sum_f A^T x
    bx = xs @ b_off.transpose(0, 2, 1).reshape(3 * f, b)                        # sum_f b . x
    match = cand[:, :, None] == weights.indices[:, None, :]
    prev = np.sum(np.where(match, weights.values[:, None, :], 0.0), axis=2)
    out_w = np.zeros((n, c))
    for i0 in range(0, n, chunk):
        sl = slice(i0, min(i0 + chunk, n))
        cb = cand[sl]                                                           # n_, C
        vv = v[sl]
        m_g = mm[cb[:, :, None], cb[:, None, :]]                                # n_, C, C, 3, 3
        u_g = uu[cb[:, :, None], cb[:, None, :]]                                # n_, C, C, 3
        g = (np.einsum("ni,ncdij,nj->ncd", vv, m_g, vv) + np.einsum("ni,ncdi->ncd", vv, u_g)
             + np.einsum("ni,ndci->ncd", vv, u_g) + beta[cb[:, :, None], cb[:, None, :]])
        rows = np.arange(sl.start, sl.stop)[:, None]
        h = np.einsum("ni,nci->nc", vv, ax[rows, cb]) + bx[rows, cb]
        lam = ridge * np.trace(g, axis1=1, axis2=2)[:, None] / c
        g = g + lam[:, :, None] * np.eye(c)[None]
        h = h + lam * prev[sl]
        act = np.ones((len(cb), c), dtype=bool)
        w = _simplex_lstsq(g, h, act, iterations=c)
        # keep the k largest, solve again on them
        order = np.argsort(-w, axis=1, kind="stable")
        act = np.zeros_like(act)
        np.put_along_axis(act, order[:, :k], True, axis=1)
        out_w[sl] = _simplex_lstsq(g, h, act, iterations=k)
    order = np.argsort(-out_w, axis=1, kind="stable")[:, :k]
    idx = np.take_along_axis(cand, order, axis=1).astype(np.int32)
    val = np.take_along_axis(out_w, order, axis=1)
    s = val.sum(1, keepdims=True)
    val = val / np.where(s > 0, s, 1)
    return Weights(idx, val, b, weights.distances)
