"""The chain of bone transforms (spec section 10, steps 1-5), shared by encoder and decoder.

A block is reconstructed in four phases: local rotations of all bones (vectorised), the rotation
chain (a loop over bones, parents first), the linear parts ``A_j = R_j S_j`` (vectorised), and
the pivot chain (a loop over bones). The decoder (:mod:`stretchskin.decode.motion`) and the
encoder's closed-loop quantizer (:mod:`stretchskin.encoder.quantize`) call these same functions on
the same values, so what the encoder stores decodes to exactly the float64 motion it computed.
"""
from __future__ import annotations

import numpy as np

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
