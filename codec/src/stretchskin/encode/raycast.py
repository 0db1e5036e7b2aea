"""Ray casting against a triangle mesh: the distance along each ray to the first triangle it
crosses (the skeleton stage's shape diameter function casts with it).

Takes vertices [N, 3] and faces [M, 3] (:func:`build_bvh`), then origins [R, 3] and unit
directions [R, 3] (:func:`first_hits`); gives distances [R] (``inf`` where a ray misses).

This is the encoder's one geometry back-end. It is written with numpy only, in float64 with
nothing but elementwise +, -, *, / and comparisons, so that the same input gives the same
distances on every machine whatever optional packages are installed (an archive's bytes depend
on them). A bounding-volume hierarchy keeps the work near rays x log(triangles):

* build: the triangles are ordered by recursive median splits of their centroids along the
  longest axis of each node's centroid box; node ``k`` of level ``d`` holds the triangles
  ``[k * M // 2**d, (k + 1) * M // 2**d)`` of that order, so the tree needs no pointers;
* traversal: (ray, node) pairs go down the levels in blocks of at most :data:`PAIR_BLOCK`
  pairs (depth first, so that at most one pending block per level is held), dropping a pair
  when the ray misses the node's box or the box starts beyond the ray's nearest hit so far;
* leaves: Moller-Trumbore ray-triangle tests, both sides, in blocks of at most
  :data:`TEST_BLOCK` tests.

Memory is bounded by the block sizes, not by rays x triangles: a few tens of megabytes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

LEAF_SIZE = 8              # triangles per leaf (at most; at least LEAF_SIZE // 2)
PAIR_BLOCK = 1 << 17       # (ray, node) pairs tested together
TEST_BLOCK = 1 << 17       # ray-triangle tests evaluated together
BOX_PAD = 1e-9             # boxes grow by this fraction of the mesh's size: no miss by rounding


@dataclass(frozen=True)
class TriangleBVH:
    """``lo``/``hi``: per level ``d`` the node boxes [2**d, 3]; ``leaf_bounds`` [2**depth + 1]
    the range of each leaf in the triangle order; ``a``, ``e1``, ``e2`` [M, 3] the first corner
    and the two edges from it of every triangle, in that order."""
    lo: tuple
    hi: tuple
    leaf_bounds: np.ndarray
    a: np.ndarray
    e1: np.ndarray
    e2: np.ndarray

    @property
    def depth(self) -> int:
        return len(self.lo) - 1


def _ranges(m: int, level: int) -> np.ndarray:
    nodes = 1 << level
    return (np.arange(nodes + 1, dtype=np.int64) * m) // nodes


def build_bvh(vertices, faces, *, leaf_size: int = LEAF_SIZE) -> TriangleBVH:
    """The hierarchy of the triangles ``faces`` [M, 3] (M >= 1) over ``vertices`` [N, 3]."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    m = len(f)
    if m == 0:
        raise InputError("ray casting: expected at least one triangle, got none")
    depth = 0
    while (m >> depth) > leaf_size:          # 2**depth <= m / leaf_size * 2: leaves never empty
        depth += 1
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cent = (p0 + p1 + p2) / 3.0
    order = np.arange(m)
    for level in range(depth):
        bounds = _ranges(m, level)
        node_of = np.repeat(np.arange(1 << level), np.diff(bounds))
        c = cent[order]
        ext = np.maximum.reduceat(c, bounds[:-1], axis=0) - np.minimum.reduceat(c, bounds[:-1], axis=0)
        axis = np.argmax(ext, axis=1)                                  # ties: the first axis
        key = c[np.arange(m), axis[node_of]]
        order = order[np.lexsort((key, node_of))]                      # stable: ties keep their order
    p0, p1, p2 = p0[order], p1[order], p2[order]
    tri_lo = np.minimum(np.minimum(p0, p1), p2)
    tri_hi = np.maximum(np.maximum(p0, p1), p2)
    leaf_bounds = _ranges(m, depth)
    pad = BOX_PAD * (float(np.max(tri_hi.max(0) - tri_lo.min(0))) or 1.0)
    lo = [np.minimum.reduceat(tri_lo, leaf_bounds[:-1], axis=0) - pad]
    hi = [np.maximum.reduceat(tri_hi, leaf_bounds[:-1], axis=0) + pad]
    for _ in range(depth):                                             # parents from children
        lo.append(np.minimum(lo[-1][0::2], lo[-1][1::2]))
        hi.append(np.maximum(hi[-1][0::2], hi[-1][1::2]))
    return TriangleBVH(tuple(lo[::-1]), tuple(hi[::-1]), leaf_bounds, p0, p1 - p0, p2 - p0)


def _box_entry(lo, hi, o, inv):
    """Where each ray enters its box, or inf where it misses it (slab test, rows of pairs)."""
    t1 = (lo - o) * inv
    t2 = (hi - o) * inv
    near = np.minimum(t1, t2)
    far = np.maximum(t1, t2)
    t_in = np.maximum(np.maximum(near[:, 0], near[:, 1]), near[:, 2])
    t_out = np.minimum(np.minimum(far[:, 0], far[:, 1]), far[:, 2])
    return np.where((t_in <= t_out) & (t_out >= 0), np.maximum(t_in, 0.0), np.inf)


def _triangle_hits(bvh, tri, o, d, t_min):
    """Distance along each ray to its triangle ``tri``, or inf (Moller-Trumbore, both sides)."""
    a, e1, e2 = bvh.a[tri], bvh.e1[tri], bvh.e2[tri]
    px = d[:, 1] * e2[:, 2] - d[:, 2] * e2[:, 1]                      # p = d x e2
    py = d[:, 2] * e2[:, 0] - d[:, 0] * e2[:, 2]
    pz = d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]
    det = e1[:, 0] * px + e1[:, 1] * py + e1[:, 2] * pz
    ok = det != 0
    inv = 1.0 / np.where(ok, det, 1.0)
    s = o - a
    u = (s[:, 0] * px + s[:, 1] * py + s[:, 2] * pz) * inv
    qx = s[:, 1] * e1[:, 2] - s[:, 2] * e1[:, 1]                      # q = s x e1
    qy = s[:, 2] * e1[:, 0] - s[:, 0] * e1[:, 2]
    qz = s[:, 0] * e1[:, 1] - s[:, 1] * e1[:, 0]
    w = (d[:, 0] * qx + d[:, 1] * qy + d[:, 2] * qz) * inv
    t = (e2[:, 0] * qx + e2[:, 1] * qy + e2[:, 2] * qz) * inv
    hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > t_min)
    return np.where(hit, t, np.inf)


def first_hits(bvh: TriangleBVH, origins, directions, *, t_min: float = 0.0) -> np.ndarray:
    """Distance [R] along every ray ``origins + t * directions`` (unit directions) to the first
    triangle it crosses at ``t > t_min``; ``inf`` where it crosses none."""
    o_all = np.asarray(origins, dtype=np.float64)
    d_all = np.asarray(directions, dtype=np.float64)
    if o_all.shape != d_all.shape or o_all.ndim != 2 or o_all.shape[1] != 3:
        raise InputError(f"ray casting: expected origins and directions [R, 3], got "
                         f"{o_all.shape} and {d_all.shape}")
    r = len(o_all)
    # 1 / d with zero components made tiny: the slab products stay finite or +-inf, never nan
    safe = np.where(d_all == 0, 1e-300, d_all)
    inv_all = 1.0 / safe
    best = np.full(r, np.inf)
    leaves = bvh.leaf_bounds
    rays = np.arange(r, dtype=np.int64)
    stack = [(0, rays[i:i + PAIR_BLOCK], np.zeros(len(rays[i:i + PAIR_BLOCK]), dtype=np.int64))
             for i in range(0, r, PAIR_BLOCK)][::-1]
    while stack:
        level, ray, node = stack.pop()
        t_in = _box_entry(bvh.lo[level][node], bvh.hi[level][node], o_all[ray], inv_all[ray])
        keep = t_in < best[ray]          # misses are inf; a box entered past the best hit has none nearer
        ray, node = ray[keep], node[keep]
        if not len(ray):
            continue
        if level < bvh.depth:
            ray = np.repeat(ray, 2)
            node = (2 * node[:, None] + np.array([0, 1])).reshape(-1)
            for i in range(((len(ray) - 1) // PAIR_BLOCK) * PAIR_BLOCK, -1, -PAIR_BLOCK):
                stack.append((level + 1, ray[i:i + PAIR_BLOCK], node[i:i + PAIR_BLOCK]))
            continue
        count = leaves[node + 1] - leaves[node]
        for i0 in range(0, len(ray), max(1, TEST_BLOCK // LEAF_SIZE)):
            sl = slice(i0, i0 + max(1, TEST_BLOCK // LEAF_SIZE))
            cnt = count[sl]
            tr = np.repeat(ray[sl], cnt)
            first = np.repeat(leaves[node[sl]], cnt)
            offset = np.arange(len(tr)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            t = _triangle_hits(bvh, first + offset, o_all[tr], d_all[tr], t_min)
            np.minimum.at(best, tr, t)
    return best
