"""Skeleton extraction (encoder stage 2; the paper's Section 4.1).

Takes the rest pose (vertices [N, 3], faces [M, 3]) and, for clusters, a sample of frames; gives
a :class:`Skeleton`: bone pivots, rest orientations (scale axes), parents, a hard label per vertex,
the per-vertex Shape Diameter Function and, for a chain, a sparse map that follows the joints
through any frame (:func:`track_joints`).

* ``chain`` (the paper): the SDF per vertex by casting a cone of rays into the mesh along the
  inward normal (:func:`shape_diameter`, Shapira et al. 2008; the rays are cast by libigl's
  AABB tree, :func:`first_hits`); every vertex moved inward by half
  its SDF lands near the medial axis; a curve through those points is found by ordering them along
  the body (geodesic distance from one tip of the body to the other) and kernel smoothing; it is
  divided into ``B`` segments of equal arc length. A joint is tracked in every frame as the
  kernel-weighted mean of the ring of vertices at its place along the body.
* ``clusters`` (bodies that are not one chain): vertices that move alike, as SSDR/Dem Bones
  start: k-means on vertex trajectories, then alternating rigid fits per cluster and reassignment
  of every vertex to the cluster that reproduces its trajectory best. No hierarchy.
* ``auto``: the chain when the body is a tube (the vertices at each place along the body lie at
  about half their SDF from the medial curve), otherwise clusters.

Rest orientations (the axes the bone's scale acts along): column 0 along the bone, column 1
across it in the floor plane, column 2 along ``up`` (against gravity), right-handed. For a body
lying on a floor these are the paper's length, width and height.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import dijkstra

from ..errors import InputError
from ..geometry import matrix_to_quat, vertex_normals
from ..ingest.winding import orient_faces
from .meshgraph import mesh_graph

CHAIN_TUBE_RATIO = 2.0     # auto: 90th percentile of |v - curve| / (SDF/2) below this -> chain
TUBE_TEST_BONES = 30


@dataclass(frozen=True)
class Skeleton:
    """Bones of the rig. ``kind`` is "chain" or "clusters"; ``pivots`` [B, 3], ``orientations``
    [B, 4] (w, x, y, z), ``parents`` [B]; ``labels`` [N] the bone each vertex belongs to;
    ``sdf`` [N]; ``joints`` [J, 3] rest joints (chain: J = B + 1, bone j runs from joint j to
    joint j + 1); ``joint_map`` sparse [J, N] with ``joints = joint_map @ vertices``;
    ``u`` [N] place of each vertex along the body (chain, 0..1) and ``u_joints`` [J] that of each
    joint; ``up`` [3]; ``tube_ratio`` the auto test's value (chain)."""
    kind: str
    pivots: np.ndarray
    orientations: np.ndarray
    parents: np.ndarray
    labels: np.ndarray
    sdf: np.ndarray
    up: np.ndarray
    joints: np.ndarray | None = None
    joint_map: sparse.csr_matrix | None = None
    u: np.ndarray | None = None
    u_joints: np.ndarray | None = None
    tube_ratio: float | None = None

    @property
    def bone_count(self) -> int:
        return int(len(self.pivots))


# ----------------------------------------------------------------------------- SDF
LIBIGL = "libigl==2.6.3"   # the encoder's one geometry back-end, pinned in codec/pyproject.toml


def _igl():
    """The ``igl`` module (PyPI ``libigl``), or a ModuleNotFoundError that says how to install it. There
    is no other ray caster: the archive's bytes must not depend on which packages happen to be
    installed."""
    try:
        import igl
    except ImportError as exc:
        raise ModuleNotFoundError(
            f"the shape diameter casts its rays with libigl (import name igl), a dependency of "
            f"stretchskin that is not importable here ({exc}): pip install {LIBIGL}", name="igl") from exc
    return igl


def first_hits(vertices, faces, origins, directions) -> np.ndarray:
    """Distance [R] along each ray (``origins`` [R, 3], ``directions`` [R, 3] of any non-zero
    length) to the first triangle of ``faces`` [M, 3] over ``vertices`` [N, 3] that it crosses,
    from either side; ``inf`` where a ray misses. One libigl AABB tree is built for the mesh and
    all rays are cast through it at once (first hit only). libigl 2.6.3 gives the distance in
    single precision (relative error below 6e-8), ample for the SDF's medians."""
    igl = _igl()
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    o = np.ascontiguousarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"ray casting: expected vertices [N, 3] and faces [M, 3], "
                         f"got {v.shape} and {f.shape}")
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise InputError(f"ray casting: expected origins and directions [R, 3] of one shape, "
                         f"got {o.shape} and {d.shape}")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        bad = int(np.flatnonzero((f < 0).any(1) | (f >= len(v)).any(1))[0])
        raise InputError(f"ray casting: face {bad} is {f[bad].tolist()}, expected vertex indices "
                         f"in 0..{len(v) - 1}")
    length = np.linalg.norm(d, axis=1)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(o)) and np.all(np.isfinite(length))
            and np.all(length > 0)):
        raise InputError("ray casting: expected finite vertices and origins and finite, "
                         "non-zero directions")
    dist = np.full(len(o), np.inf)
    if len(f) == 0 or len(o) == 0:
        return dist
    d = np.ascontiguousarray(d / length[:, None])
    tree = igl.AABB()
    tree.init(v, f)
    fid, t, _ = tree.intersect_ray_first(v, f, o, d)
    hit = np.asarray(fid) >= 0
    dist[hit] = np.asarray(t)[hit]
    return dist


def _cone(n: np.ndarray, rays: int, angle: float) -> np.ndarray:
    """Ray directions [N, rays, 3]: ``n`` itself and ``rays - 1`` around it at ``angle`` radians."""
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    a = np.cross(n, helper)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(n, a)
    dirs = [n]
    for k in range(rays - 1):
        phi = 2 * np.pi * k / (rays - 1)
        dirs.append(np.cos(angle) * n + np.sin(angle) * (np.cos(phi) * a + np.sin(phi) * b))
    return np.stack(dirs, axis=1)


def shape_diameter(vertices, faces, *, rays: int = 7, cone_degrees: float = 25.0) -> np.ndarray:
    """Shape Diameter Function per vertex [N]: the median length of rays cast from the vertex
    into the mesh (a cone around the inward normal) to the first surface they hit. Vertices
    whose rays all miss (open parts) get the median of the others. The rays are cast by
    :func:`first_hits` (libigl, the encoder's one geometry back-end, a base dependency: no other
    caster is ever tried, so the SDF, and with it the archive, does not depend on which optional
    packages are installed); without libigl this raises ModuleNotFoundError naming it."""
    v = np.asarray(vertices, dtype=np.float64)
    f = orient_faces(v, faces)
    n = vertex_normals(v, f)
    zero = np.linalg.norm(n, axis=1) < 0.5                 # vertices no face uses
    n[zero] = [0.0, 0.0, 1.0]
    dirs = -_cone(n, rays, np.radians(cone_degrees))                            # N, R, 3 (inward)
    scale = float(np.linalg.norm(np.ptp(v, axis=0))) or 1.0
    origins = (v[:, None, :] + dirs * (1e-5 * scale)).reshape(-1, 3)
    dist = first_hits(v, f, origins, dirs.reshape(-1, 3))
    dist = np.where(np.isfinite(dist), dist, np.nan).reshape(len(v), rays)
    # rays leaving through an open part travel far: drop hits longer than 3x the vertex median
    import warnings
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(dist, axis=1)
        dist = np.where(dist > 3 * med[:, None], np.nan, dist)
        sdf = np.nanmedian(dist, axis=1)
    good = np.isfinite(sdf) & (sdf > 0)
    fill = float(np.median(sdf[good])) if good.any() else 0.01 * scale
    return np.where(good, sdf, fill)


# ----------------------------------------------------------------------------- helpers
UP_SNAP_DEGREES = 15.0


def estimate_up(frames) -> np.ndarray:
    """Up direction when none is given: the axis along which the vertices spread least over the
    sampled frames (a body moving on a floor), sign chosen so its largest component is positive.
    Simulations put gravity along a coordinate axis: an estimate within 15 degrees of one is
    snapped to it."""
    x = np.asarray(frames, dtype=np.float64).reshape(-1, 3)
    x = x - x.mean(0)
    _, vecs = np.linalg.eigh(x.T @ x)
    up = vecs[:, 0]
    k = int(np.argmax(np.abs(up)))
    up = up * np.sign(up[k])
    if up[k] >= np.cos(np.radians(UP_SNAP_DEGREES)):
        up = np.eye(3)[k]
    return up


def orientations_from_axes(along: np.ndarray, up) -> np.ndarray:
    """Quaternions [B, 4] of the frames (along, across, up'), up' = ``up`` made orthogonal to along."""
    a = np.asarray(along, dtype=np.float64)
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-300)
    u = np.broadcast_to(np.asarray(up, dtype=np.float64), a.shape)
    u = u - np.sum(u * a, axis=1, keepdims=True) * a
    bad = np.linalg.norm(u, axis=1) < 1e-6                 # bone parallel to up: any normal will do
    if bad.any():
        alt = np.cross(a[bad], np.array([1.0, 0, 0]))
        alt2 = np.cross(a[bad], np.array([0, 1.0, 0]))
        u[bad] = np.where(np.linalg.norm(alt, axis=1, keepdims=True) > 1e-6, alt, alt2)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    across = np.cross(u, a)
    m = np.stack([a, across, u], axis=2)                   # columns
    return matrix_to_quat(m)


def _geodesic_tips(graph, vertices):
    """Distances from the two ends of the body (double sweep of Dijkstra)."""
    v = np.asarray(vertices)
    start = int(np.argmax(v @ np.linalg.svd(v - v.mean(0), full_matrices=False)[2][0]))
    d0 = dijkstra(graph, indices=start)
    finite = np.isfinite(d0)
    a = int(np.argmax(np.where(finite, d0, -1)))
    da = dijkstra(graph, indices=a)
    b = int(np.argmax(np.where(np.isfinite(da), da, -1)))
    db = dijkstra(graph, indices=b)
    return a, b, da, db


def _kernel_rows(u, centres, width):
    """Row-normalised sparse Gaussian kernel [len(centres), N] over the parameter ``u``."""
    rows, cols, vals = [], [], []
    for j, c in enumerate(centres):          # loop over joints (B+1), vectorised over vertices
        d = (u - c) / width
        sel = np.flatnonzero(np.abs(d) < 3.0)
        if len(sel) == 0:
            sel = np.array([int(np.argmin(np.abs(u - c)))])
            k = np.ones(1)
        else:
            k = np.exp(-0.5 * d[sel] ** 2)
        rows.append(np.full(len(sel), j))
        cols.append(sel)
        vals.append(k / k.sum())
    return sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(len(centres), len(u)))


# ----------------------------------------------------------------------------- chain
def chain_skeleton(vertices, faces, *, bones: int = 30, up=None, sdf=None) -> Skeleton:
    """A linear chain of ``bones`` bones along a tube-like body (see the module docstring)."""
    v = np.asarray(vertices, dtype=np.float64)
    if sdf is None:
        sdf = shape_diameter(v, faces)
    f = orient_faces(v, faces)
    normals = vertex_normals(v, f)
    medial = v - normals * (0.5 * sdf)[:, None]
    graph = mesh_graph(v, f)
    _, _, da, db = _geodesic_tips(graph, v)
    total = da[np.argmax(np.where(np.isfinite(da), da, -1))]
    ok = np.isfinite(da) & np.isfinite(db)
    u = np.full(len(v), 0.5)
    u[ok] = np.clip((da[ok] - db[ok] + total) / (2 * total), 0, 1)
    if not ok.all():                       # pieces not connected to the body: nearest body vertex
        from scipy.spatial import cKDTree
        _, nn = cKDTree(v[ok]).query(v[~ok])
        u[~ok] = u[ok][nn]
    # medial curve: kernel-smoothed medial points on a fine grid of u, then equal arc length
    grid = np.linspace(0, 1, 8 * bones + 1)
    kmap = _kernel_rows(u, grid, 0.5 / bones)
    curve = kmap @ medial
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    arc = np.r_[0, np.cumsum(seg)]
    u_joint = np.interp(np.linspace(0, arc[-1], bones + 1), arc, grid)
    joint_map = _kernel_rows(u, u_joint, 0.35 / bones)
    joints = joint_map @ v
    along = np.diff(joints, axis=0)
    if up is None:
        up = estimate_up(v[None])
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    labels = np.clip(np.searchsorted(u_joint, u, side="right") - 1, 0, bones - 1).astype(np.int32)
    # tube test: a vertex lies about SDF/2 from the curve point at its place along the body
    # (on a curve at least as fine as 30 segments, so that the test does not depend on B)
    if bones < TUBE_TEST_BONES:
        grid = np.linspace(0, 1, 8 * TUBE_TEST_BONES + 1)
        curve = _kernel_rows(u, grid, 0.5 / TUBE_TEST_BONES) @ medial
    at = np.stack([np.interp(u, grid, curve[:, k]) for k in range(3)], axis=1)
    ratio = float(np.percentile(np.linalg.norm(v - at, axis=1) / np.maximum(0.5 * sdf, 1e-12), 90))
    return Skeleton(kind="chain", pivots=joints[:-1].copy(), orientations=orientations_from_axes(along, up),
                    parents=np.arange(-1, bones - 1, dtype=np.int32), labels=labels, sdf=np.asarray(sdf),
                    up=up, joints=joints, joint_map=joint_map, u=u, u_joints=u_joint,
                    tube_ratio=ratio)


def track_joints(skeleton: Skeleton, frames) -> np.ndarray:
    """Joint positions [F, J, 3] of a chain skeleton in every frame of ``frames`` [F, N, 3]."""
    x = np.asarray(frames, dtype=np.float64)
    f, n, _ = x.shape
    j = skeleton.joint_map @ x.transpose(1, 0, 2).reshape(n, f * 3)
    return j.reshape(-1, f, 3).transpose(1, 0, 2)


def chain_measures(joints) -> tuple[np.ndarray, np.ndarray]:
    """Per frame the skeleton length and the total curvature (paper Eq. 7: the sum of the
    angles between consecutive segments) of joints [F, J, 3]."""
    seg = np.diff(np.asarray(joints, dtype=np.float64), axis=1)
    length = np.linalg.norm(seg, axis=2)
    d = seg / np.maximum(length[..., None], 1e-300)
    cos = np.clip(np.sum(d[:, 1:] * d[:, :-1], axis=2), -1, 1)
    return length.sum(1), np.arccos(cos).sum(1)


# ----------------------------------------------------------------------------- clusters
def _rigid_errors(rest, frames, labels, bones):
    """Per vertex and cluster the squared error of that cluster's rigid motion summed over the
    frames [N, B]; expanded so that the heavy terms are matrix products over all frames at once."""
    from .transforms import fit_transforms, rest_moments
    n = len(rest)
    f = len(frames)
    w = sparse.csr_matrix((np.ones(n), (np.arange(n), labels)), shape=(n, bones))
    m = rest_moments(rest, w)
    fit = fit_transforms(m, frames, m.centroid, np.tile([1.0, 0, 0, 0], (bones, 1)))
    r, t = fit.linear, fit.translations                                     # F,B,3,3 ; F,B,3
    x = frames.transpose(1, 0, 2).reshape(n, 3 * f)                         # N, 3F
    # sum_f R_fb^T x_fi  -> N, B, 3
    rx = (x @ r.transpose(0, 2, 1, 3).reshape(3 * f, bones * 3)).reshape(n, bones, 3)
    tx = x @ t.transpose(0, 2, 1).reshape(3 * f, bones)                      # sum_f t_fb . x_fi
    rt = np.einsum("fbji,fbj->bi", r, t)                                     # sum_f R^T t
    dv = rest[:, None, :] - m.centroid[None]                                 # N, B, 3
    err = (f * np.sum(dv ** 2, axis=2) + np.sum(t ** 2, axis=(0, 2))[None] + np.sum(x ** 2, axis=1)[:, None]
           + 2 * np.sum(dv * rt[None], axis=2) - 2 * np.sum(dv * rx, axis=2) - 2 * tx)
    return np.maximum(err, 0.0)


def cluster_skeleton(vertices, faces, frames, *, bones: int = 30, up=None, sdf=None,
                     iterations: int = 4) -> Skeleton:
    """``bones`` clusters of vertices that move alike (see the module docstring)."""
    v = np.asarray(vertices, dtype=np.float64)
    x = np.asarray(frames, dtype=np.float64)
    n = len(v)
    bones = int(min(bones, n))
    feat = np.concatenate([v[None], x], axis=0).transpose(1, 0, 2).reshape(n, -1)
    feat = feat - feat.mean(0)
    # deterministic farthest-point seeding, then Lloyd iterations
    centres = [int(np.argmin(np.sum(feat ** 2, axis=1)))]
    dmin = np.sum((feat - feat[centres[0]]) ** 2, axis=1)
    for _ in range(bones - 1):
        c = int(np.argmax(dmin))
        centres.append(c)
        dmin = np.minimum(dmin, np.sum((feat - feat[c]) ** 2, axis=1))
    cent = feat[centres]
    fsq = np.sum(feat ** 2, axis=1)
    for _ in range(6):
        d = fsq[:, None] - 2 * feat @ cent.T + np.sum(cent ** 2, axis=1)[None]
        labels = np.argmin(d, axis=1)
        counts = np.bincount(labels, minlength=bones)
        sums = np.zeros_like(cent)
        np.add.at(sums, labels, feat)
        cent = np.where(counts[:, None] > 0, sums / np.maximum(counts, 1)[:, None], cent)
    # alternate rigid fits and reassignment (SSDR / Dem Bones initialisation)
    for _ in range(iterations):
        err = _rigid_errors(v, x, labels, bones)
        new = np.argmin(err, axis=1)
        counts = np.bincount(new, minlength=bones)
        for j in np.flatnonzero(counts < 3):          # empty or tiny clusters: re-seed at the worst vertex
            worst = int(np.argmax(err[np.arange(n), new]))
            new[worst] = j
        if np.array_equal(new, labels):
            break
        labels = new
    labels = labels.astype(np.int32)
    counts = np.bincount(labels, minlength=bones)
    pivots = np.zeros((bones, 3))
    np.add.at(pivots, labels, v)
    pivots /= np.maximum(counts, 1)[:, None]
    if up is None:
        up = estimate_up(x)
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    along = np.zeros((bones, 3))
    for j in range(bones):                            # principal axis of each cluster (B small)
        pts = v[labels == j] - pivots[j]
        if len(pts) >= 2:
            along[j] = np.linalg.svd(pts, full_matrices=False)[2][0]
        else:
            along[j] = [1.0, 0, 0]
    if sdf is None:
        sdf = np.zeros(n)
    return Skeleton(kind="clusters", pivots=pivots, orientations=orientations_from_axes(along, up),
                    parents=np.full(bones, -1, dtype=np.int32), labels=labels, sdf=np.asarray(sdf), up=up)


def build_skeleton(vertices, faces, frames=None, *, bones: int = 30, kind: str = "auto", up=None,
                   sdf=None) -> Skeleton:
    """Pick and build the skeleton: ``kind`` is "chain", "clusters" or "auto" (module docstring)."""
    if kind not in ("auto", "chain", "clusters"):
        raise ValueError(f"skeleton: expected auto, chain or clusters, got {kind!r}")
    if sdf is None:
        sdf = shape_diameter(vertices, faces)
    if kind in ("auto", "chain"):
        chain = chain_skeleton(vertices, faces, bones=bones, up=up, sdf=sdf)
        if kind == "chain" or chain.tube_ratio <= CHAIN_TUBE_RATIO:
            return chain
    if frames is None:
        raise ValueError("skeleton: clusters need a sample of frames")
    return cluster_skeleton(vertices, faces, frames, bones=bones, up=up, sdf=sdf)
