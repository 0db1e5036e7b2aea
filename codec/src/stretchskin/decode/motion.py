"""Quantized values to bone transforms (spec section 10, steps 1-5).

The per-bone primitives below are also what the writer uses for closed-loop quantization, so a
written motion and its decoded motion are the same float64 numbers.
"""
from __future__ import annotations

import numpy as np

from ..geometry import quat_mul, quat_to_matrix, rotvec_to_quat


def local_rotation(qr: np.ndarray, step: float) -> np.ndarray:
    """Step 1: l_j from the integers of planes 0-2, [..., 3] -> [..., 4]."""
    return rotvec_to_quat(step * qr.astype(np.float64))


def absolute_rotation(g_parent, l_j):
    """Step 2: g_j = g_parent * l_j (g_parent None for a root)."""
    return l_j if g_parent is None else quat_mul(g_parent, l_j)


def scale_factors(qs: np.ndarray, step: float) -> np.ndarray:
    """Step 3: s_j = exp(Scale_Step * qs_j)."""
    return np.exp(step * qs.astype(np.float64))


def linear_part(g_j, s_j, o_j):
    """Step 4: A_j = R(g_j) O_j diag(s_j) O_j^T (S_j = I when s_j is None)."""
    r = quat_to_matrix(g_j)
    if s_j is None:
        return r
    sm = (o_j * s_j[..., None, :]) @ o_j.T
    return r @ sm


def pivot_prediction(j, parent, pivots, a_parent, t_parent, n):
    """Step 5: c_j = p_j for a root, A_parent (p_j - p_parent) + t_parent otherwise ([n, 3])."""
    if parent < 0:
        return np.broadcast_to(pivots[j], (n, 3))
    return np.einsum("fik,k->fi", a_parent, pivots[j] - pivots[parent]) + t_parent


def reconstruct(q: np.ndarray, parents, pivots, orient_matrices, rotation_step, translation_step,
                scale_step, has_scale: bool):
    """Integers [n, B, C] to (g [n,B,4], t [n,B,3], s [n,B,3] or None, A [n,B,3,3]), float64."""
    n, b, _ = q.shape
    g = np.empty((n, b, 4))
    t = np.empty((n, b, 3))
    a = np.empty((n, b, 3, 3))
    s = np.empty((n, b, 3)) if has_scale else None
    for j in range(b):
        p = int(parents[j])
        g[:, j] = absolute_rotation(None if p < 0 else g[:, p], local_rotation(q[:, j, 0:3], rotation_step))
        sj = scale_factors(q[:, j, 6:9], scale_step) if has_scale else None
        if has_scale:
            s[:, j] = sj
        a[:, j] = linear_part(g[:, j], sj, orient_matrices[j])
        c = pivot_prediction(j, p, pivots, a[:, p], t[:, p], n)
        t[:, j] = c + translation_step * q[:, j, 3:6].astype(np.float64)
    return g, t, s, a


def affine(a: np.ndarray, t: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """Bone matrices [n, B, 3, 4]: [A_j | t_j - A_j p_j]."""
    b = t - np.einsum("fbij,bj->fbi", a, pivots)
    return np.concatenate([a, b[..., None]], axis=-1)
