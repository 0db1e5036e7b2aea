"""Quantized values to bone transforms (spec section 10, steps 1-5).

The decoder runs four phases over a block: local rotations of all bones (vectorised), the
rotation chain (a loop over bones, parents first), the linear parts ``A_j = R_j S_j``
(vectorised), and the pivot chain (a loop over bones). The writer's closed-loop quantizer calls
these same functions on the same values, so what it stores decodes to exactly the float64
motion it returns.
"""
from __future__ import annotations

import numpy as np

from ..errors import CorruptError
from ..geometry import quat_mul_rows, quat_to_matrix, rotvec_to_quat


def local_rotation(qr: np.ndarray, step: float) -> np.ndarray:
    """Step 1: l_j from the integers of planes 0-2, [..., 3] -> [..., 4]."""
    return rotvec_to_quat(step * qr.astype(np.float64))


def chain_rotation(g: np.ndarray, j: int, parent: int, l_j: np.ndarray) -> None:
    """Step 2 for bone j: g[:, j] = g[:, parent] * l_j (l_j for a root). ``g`` is [n, B, 4]."""
    if parent < 0:
        g[:, j] = l_j
    else:
        out = np.empty_like(l_j)
        quat_mul_rows(g[:, parent], l_j, out)
        g[:, j] = out


def scale_factors(qs: np.ndarray, step: float) -> np.ndarray:
    """Step 3: s_j = exp(Scale_Step * qs_j)."""
    return np.exp(step * qs.astype(np.float64))


def linear_parts(g: np.ndarray, s: np.ndarray | None, orient: np.ndarray) -> np.ndarray:
    """Step 4 for all bones: A = R(g) O diag(s) O^T, [n, B, 3, 3] (S = I when s is None)."""
    r = quat_to_matrix(g)
    if s is None:
        return r
    sm = np.einsum("bik,nbk,bjk->nbij", orient, s, orient)
    return np.einsum("nbik,nbkj->nbij", r, sm)


def chain_pivot(t: np.ndarray, a: np.ndarray, j: int, parent: int, pivots: np.ndarray,
                qt_j: np.ndarray, step: float) -> None:
    """Step 5 for bone j: t[:, j] = c_j + Translation_Step * qt_j, c_j from the parent."""
    if parent < 0:
        c = pivots[j][None, :]
    else:
        d = pivots[j] - pivots[parent]
        ap = a[:, parent]
        c = (ap[:, :, 0] * d[0] + ap[:, :, 1] * d[1] + ap[:, :, 2] * d[2]) + t[:, parent]
    t[:, j] = c + step * qt_j.astype(np.float64)


def pivot_prediction(t: np.ndarray, a: np.ndarray, j: int, parent: int, pivots: np.ndarray) -> np.ndarray:
    """c_j alone (what the writer quantizes against); same arithmetic as :func:`chain_pivot`."""
    if parent < 0:
        return np.broadcast_to(pivots[j][None, :], (t.shape[0], 3))
    d = pivots[j] - pivots[parent]
    ap = a[:, parent]
    return (ap[:, :, 0] * d[0] + ap[:, :, 1] * d[1] + ap[:, :, 2] * d[2]) + t[:, parent]


def reconstruct(q: np.ndarray, parents, pivots, orient_matrices, rotation_step, translation_step,
                scale_step, has_scale: bool):
    """Integers [n, B, C] to (g [n,B,4], t [n,B,3], s [n,B,3] or None, A [n,B,3,3]), float64."""
    with np.errstate(over="ignore", invalid="ignore"):    # hostile steps give inf; affine() rejects them
        return _reconstruct(q, parents, pivots, orient_matrices, rotation_step, translation_step, scale_step,
                            has_scale)


def _reconstruct(q, parents, pivots, orient_matrices, rotation_step, translation_step, scale_step, has_scale):
    n, b, _ = q.shape
    l = local_rotation(q[:, :, 0:3], rotation_step)
    g = np.empty((n, b, 4))
    for j in range(b):
        chain_rotation(g, j, int(parents[j]), l[:, j])
    s = scale_factors(q[:, :, 6:9], scale_step) if has_scale else None
    a = linear_parts(g, s, orient_matrices)
    t = np.empty((n, b, 3))
    for j in range(b):
        chain_pivot(t, a, j, int(parents[j]), pivots, q[:, j, 3:6], translation_step)
    return g, t, s, a


MATRIX_BOUND = 2.0 ** 48


def affine(a: np.ndarray, t: np.ndarray, pivots: np.ndarray, first_frame: int = 0) -> np.ndarray:
    """Bone matrices [n, B, 3, 4]: [A_j | t_j - A_j p_j], each entry checked to be at most
    2^48 in magnitude (spec section 10), so that skinning cannot overflow float32."""
    with np.errstate(over="ignore", invalid="ignore"):
        b = t - np.einsum("fbij,bj->fbi", a, pivots)
    m = np.concatenate([a, b[..., None]], axis=-1)
    ok = np.abs(m) <= MATRIX_BOUND                      # False for NaN too
    if not ok.all():
        f, j = np.argwhere(~ok.all(axis=(2, 3)))[0]
        raise CorruptError(f"bone matrix has an entry beyond 2^48 or not finite: {m[f, j].max():g}",
                           frame=first_frame + int(f), bone=int(j))
    return m
