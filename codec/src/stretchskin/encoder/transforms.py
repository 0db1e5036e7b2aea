"""Per-frame bone transforms: weighted Kabsch/Procrustes, vectorised over frames and bones
(encoder stage 4; spec section 10 defines what the numbers mean).

Takes the rest vertices [N, 3], frames [F, N, 3], skinning weights (a sparse or dense [N, B]
matrix), the bones' rest pivots [B, 3] and orientations [B, 4]; gives a :class:`BoneFit`:
per frame and bone the rotation (quaternion w, x, y, z, twist included), the world position of
the pivot, and optionally scale factors along the bone's rest axes.

For bone ``j`` and frame ``f`` the fit minimises ``sum_i w_ij |R S (v_i - c_j) - (x_fi - d_fj)|^2``
where ``c_j``, ``d_fj`` are the weighted centroids at rest and in the frame, ``S = O diag(s) O^T``.
Everything reduces to 3x3 moments per (frame, bone), computed with one sparse product per chunk:

* ``scale_mode="none"``: ``s = 1`` (rigid skinning);
* ``scale_mode="given"``: ``s`` is supplied (the physical model) and only ``R`` is fitted;
* ``scale_mode="fitted"``: ``R`` and ``s`` alternate: ``s_k = (O^T H R O)_kk / (O^T C O)_kk``
  (least squares along each rest axis), then Kabsch again with the scaled rest points.

The pivot's world position is ``t = R S (p - c) + d``. :func:`refit_translations` then solves,
with the rotations and scales fixed, the linear least-squares problem of the *blended* skin for
all translations at once (one B x B system shared by every frame).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from ..geometry import matrix_to_quat, quat_to_matrix

SCALE_LIMITS = (0.5, 2.0)


@dataclass(frozen=True)
class BoneFit:
    """Transforms of frames ``[first, first + F)``: rotations [F, B, 4], translations [F, B, 3]
    (world position of each pivot), scales [F, B, 3] or None; ``matrices`` [F, B, 3, 3] = R S."""
    rotations: np.ndarray
    translations: np.ndarray
    scales: np.ndarray | None
    linear: np.ndarray


def as_sparse(weights, bone_count: int | None = None) -> sparse.csr_matrix:
    """Weights as a csr [N, B]: accepts a dense array, a scipy sparse matrix, or (indices, values)."""
    if isinstance(weights, tuple):
        idx, val = (np.asarray(a) for a in weights)
        n, k = idx.shape
        b = int(bone_count if bone_count is not None else idx.max() + 1)
        return sparse.csr_matrix((val.reshape(-1), (np.repeat(np.arange(n), k), idx.reshape(-1))), shape=(n, b))
    if sparse.issparse(weights):
        return sparse.csr_matrix(weights, dtype=np.float64)
    return sparse.csr_matrix(np.asarray(weights, dtype=np.float64))


def kabsch(h: np.ndarray) -> np.ndarray:
    """Rotations [..., 3, 3] maximising ``tr(R^T ...)``: for ``H = sum a b^T`` gives ``R`` with
    ``R a ~ b`` (proper rotations, det +1)."""
    u, _, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, -1, -2)
    ut = np.swapaxes(u, -1, -2)
    d = np.sign(np.linalg.det(v @ ut))
    d = np.where(d == 0, 1.0, d)
    v = v.copy()
    v[..., :, 2] *= d[..., None]
    return v @ ut


@dataclass(frozen=True)
class RestMoments:
    """What the fit needs from the rest pose, computed once: weight sums [B], weighted rest
    centroids [B, 3] and covariances [B, 3, 3], the centring offset, and W^T as csr [B, N]."""
    wsum: np.ndarray
    centroid: np.ndarray
    cov: np.ndarray
    origin: np.ndarray
    wt: sparse.csr_matrix
    rest: np.ndarray
    wtv: tuple = ()             # W^T scaled by each centred rest coordinate: 3 csr [B, N]


def rest_moments(rest, weights) -> RestMoments:
    v = np.asarray(rest, dtype=np.float64)
    w = as_sparse(weights)
    origin = v.mean(0)
    vc = v - origin
    wt = w.T.tocsr()
    wsum = np.asarray(wt.sum(1)).reshape(-1)
    safe = np.where(wsum > 1e-12, wsum, 1.0)
    centroid = (wt @ vc) / safe[:, None]
    second = (wt @ (vc[:, :, None] * vc[:, None, :]).reshape(len(v), 9)).reshape(-1, 3, 3) / safe[:, None, None]
    cov = second - centroid[:, :, None] * centroid[:, None, :]
    wtv = tuple((wt @ sparse.diags(vc[:, a])).tocsr() for a in range(3))
    return RestMoments(wsum, centroid + origin, cov * wsum[:, None, None], origin, wt, v, wtv)


def frame_moments(m: RestMoments, frames) -> tuple[np.ndarray, np.ndarray]:
    """Weighted frame centroids d [F, B, 3] and cross moments H0 [F, B, 3, 3] = sum w (v-c)(x-d)^T."""
    x = np.asarray(frames, dtype=np.float64)
    f, n, _ = x.shape
    shift = x.mean(1)                                   # per-frame centring (precision)
    xc = (x - shift[:, None, :]).transpose(1, 0, 2).reshape(n, f * 3)          # N, F*3
    safe = np.where(m.wsum > 1e-12, m.wsum, 1.0)
    sx = (m.wt @ xc).reshape(-1, f, 3)                                          # B, F, 3
    d = sx / safe[:, None, None]
    # sum_i w_ij (v_i)_a (x_fi)_b with one sparse product per rest coordinate a
    svx = np.stack([(m.wtv[a] @ xc).reshape(-1, f, 3) for a in range(3)], axis=2)   # B, F, 3(a), 3(b)
    c = m.centroid - m.origin                                                  # B, 3
    h0 = svx - m.wsum[:, None, None, None] * c[:, None, :, None] * d[:, :, None, :]
    d = d.transpose(1, 0, 2) + shift[:, None, :]
    return d, h0.transpose(1, 0, 2, 3)


def _procrustes(h0, cov, o, *, scale_mode: str, scales=None, iterations: int = 3):
    """Rotations [F, B, 3, 3] and scales [F, B, 3] (or None) from moments: ``h0`` [F, B, 3, 3] =
    sum w (v - c)(x - d)^T, ``cov`` [B, 3, 3] = sum w (v - c)(v - c)^T, ``o`` [B, 3, 3] rest axes."""
    if scale_mode == "none":
        return kabsch(h0), None
    if scale_mode == "given":
        s = np.asarray(scales, dtype=np.float64)
        smat = np.einsum("bij,fbj,bkj->fbik", o, s, o)
        return kabsch(smat @ h0), s
    if scale_mode != "fitted":
        raise ValueError(f"scale_mode: expected none, given or fitted, got {scale_mode!r}")
    r = kabsch(h0)
    diag = np.einsum("bji,bjk,bki->bi", o, cov, o)                             # diag(O^T C O)
    live = (diag > 1e-9 * np.maximum(diag.max(axis=1, keepdims=True), 1e-300))[None]
    denom = np.where(diag > 0, diag, 1.0)
    s = np.ones(h0.shape[:2] + (3,))
    for _ in range(max(1, iterations)):
        num = np.einsum("bji,fbjk,fbkl,bli->fbi", o, h0, r, o)                  # diag(O^T H0 R O)
        s = np.where(live, np.clip(num / denom[None], *SCALE_LIMITS), 1.0)
        smat = np.einsum("bij,fbj,bkj->fbik", o, s, o)
        r = kabsch(smat @ h0)
    return r, s


def _linear(r, s, o):
    return r if s is None else r @ np.einsum("bij,fbj,bkj->fbik", o, s, o)


def fit_transforms(m: RestMoments, frames, pivots, orientations, *, scale_mode: str = "none",
                   scales=None, iterations: int = 3) -> BoneFit:
    """Fit every bone in every frame of ``frames`` (see the module docstring)."""
    d, h0 = frame_moments(m, frames)
    o = quat_to_matrix(np.asarray(orientations, dtype=np.float64))            # B, 3, 3
    r, s = _procrustes(h0, m.cov, o, scale_mode=scale_mode, scales=scales, iterations=iterations)
    empty = m.wsum <= 1e-12
    if empty.any():
        r[:, empty] = np.eye(3)
    a = _linear(r, s, o)
    p = np.asarray(pivots, dtype=np.float64)
    t = np.einsum("fbij,bj->fbi", a, p - m.centroid) + d
    return BoneFit(matrix_to_quat(r), t, s, a)


def _stack(a_j: np.ndarray) -> np.ndarray:
    """[F, 3, 3] -> [3, F*3] so that ``u @ stack`` gives ``A_f u`` for all frames, vertex-major."""
    return a_j.transpose(2, 0, 1).reshape(3, -1)


def _skin_vertex_major(v, w_csc, a, t, p) -> np.ndarray:
    """LBS as [N, F, 3] with one matrix product per bone over the vertices it influences."""
    f = a.shape[0]
    out = np.zeros((len(v), f, 3))
    for j in range(w_csc.shape[1]):                         # bones; vectorised over vertices and frames
        lo, hi = w_csc.indptr[j], w_csc.indptr[j + 1]
        if hi == lo:
            continue
        rows, wj = w_csc.indices[lo:hi], w_csc.data[lo:hi]
        local = ((v[rows] - p[j]) @ _stack(a[:, j])).reshape(len(rows), f, 3) + t[:, j][None]
        out[rows] += wj[:, None, None] * local
    return out


def skin(rest, weights, linear, translations, pivots) -> np.ndarray:
    """Linear blend skinning of ``rest`` with affine parts ``linear`` [F, B, 3, 3] and pivot
    positions ``translations`` [F, B, 3]: ``v' = sum_j w_ij (A_j (v - p_j) + t_j)``; float64 [F, N, 3]."""
    w = as_sparse(weights).tocsc()
    out = _skin_vertex_major(np.asarray(rest, dtype=np.float64), w, np.asarray(linear, dtype=np.float64),
                             np.asarray(translations, dtype=np.float64), np.asarray(pivots, dtype=np.float64))
    return out.transpose(1, 0, 2)


def update_bones(rest, frames, weights, fit: BoneFit, pivots, orientations, *, scale_mode: str = "none",
                 scales=None, sweeps: int = 1, iterations: int = 2) -> BoneFit:
    """Least-squares bone update of the *blended* skin, one bone at a time (Dem Bones' update).

    With every other bone fixed, bone ``j`` minimises ``sum_i |w_ij T_j v_i - q_ij|^2`` where
    ``q_ij`` is what the other bones leave unexplained at vertex ``i``: a weighted Procrustes
    problem with weights ``w_ij^2`` and targets ``q_ij / w_ij``. Vectorised over frames and the
    bone's vertices (vertex-major arrays, one matrix product per bone)."""
    v = np.asarray(rest, dtype=np.float64)
    x = np.asarray(frames, dtype=np.float64)
    f = x.shape[0]
    w = as_sparse(weights).tocsc()
    w.sort_indices()
    p = np.asarray(pivots, dtype=np.float64)
    o = quat_to_matrix(np.asarray(orientations, dtype=np.float64))
    a = np.array(fit.linear, dtype=np.float64)
    t = np.array(fit.translations, dtype=np.float64)
    s_all = None if fit.scales is None else np.array(fit.scales, dtype=np.float64)
    xv = np.ascontiguousarray(x.transpose(1, 0, 2))                            # N, F, 3
    pred = _skin_vertex_major(v, w, a, t, p)                                   # N, F, 3
    for _ in range(sweeps):
        for j in range(w.shape[1]):                                            # bones
            lo, hi = w.indptr[j], w.indptr[j + 1]
            rows, wj = w.indices[lo:hi], w.data[lo:hi]
            live = wj > 1e-6
            rows, wj = rows[live], wj[live]
            if len(rows) < 3:
                continue
            local = v[rows] - p[j]
            old = (local @ _stack(a[:, j])).reshape(len(rows), f, 3) + t[:, j][None]
            y = (xv[rows] - pred[rows]) / wj[:, None, None] + old                    # n, F, 3
            om = wj ** 2
            osum = om.sum()
            c = om @ v[rows] / osum
            dv = v[rows] - c
            yf = y.reshape(len(rows), f * 3)
            dfr = (om @ yf).reshape(f, 3) / osum                                         # F, 3
            h0 = ((om[:, None] * dv).T @ yf).reshape(3, f, 3).transpose(1, 0, 2)[:, None]   # F, 1, 3, 3
            cov = ((om[:, None] * dv).T @ dv)[None]
            sj = None if scales is None else np.asarray(scales)[:, j:j + 1]
            r, s = _procrustes(h0, cov, o[j:j + 1], scale_mode=scale_mode, scales=sj, iterations=iterations)
            aj = _linear(r, s, o[j:j + 1])[:, 0]
            tj = np.einsum("fik,k->fi", aj, p[j] - c) + dfr
            new = (local @ _stack(aj)).reshape(len(rows), f, 3) + tj[None]
            pred[rows] += wj[:, None, None] * (new - old)
            a[:, j], t[:, j] = aj, tj
            if s is not None:
                s_all[:, j] = s[:, 0]
    r = a if s_all is None else a @ np.linalg.inv(np.einsum("bij,fbj,bkj->fbik", o, s_all, o))
    return BoneFit(matrix_to_quat(r), t, s_all, a)


def refit_translations(m: RestMoments, frames, weights, linear, pivots, *, ridge: float = 1e-6) -> np.ndarray:
    """Least-squares pivot positions [F, B, 3] of the blended skin for fixed ``linear`` [F, B, 3, 3]."""
    x = np.asarray(frames, dtype=np.float64)
    w = as_sparse(weights)
    p = np.asarray(pivots, dtype=np.float64)
    base = skin(m.rest, w, linear, np.einsum("fbij,bj->fbi", linear, p), p)   # sum_j w A_j v (b = 0)
    wtw = (w.T @ w).toarray()
    wtw += ridge * np.trace(wtw) / len(wtw) * np.eye(len(wtw))
    resid = (x - base).transpose(1, 0, 2).reshape(len(m.rest), -1)                # N, F*3
    rhs = (w.T @ resid).reshape(w.shape[1], len(x), 3).transpose(1, 0, 2)       # F, B, 3
    b = np.linalg.solve(wtw, rhs.transpose(1, 0, 2).reshape(len(wtw), -1))     # B, F*3
    b = b.reshape(len(wtw), len(x), 3).transpose(1, 0, 2)
    return b + np.einsum("fbij,bj->fbi", linear, p)
