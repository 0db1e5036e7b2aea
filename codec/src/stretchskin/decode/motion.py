"""Quantized values to bone transforms and bone matrices (spec section 10, steps 1-5).

The phases themselves are in :mod:`stretchskin.common.chain`, shared with the encoder.
"""
from __future__ import annotations

import numpy as np

from ..common.chain import chain_pivot, chain_rotation, linear_parts, local_rotation, scale_factors
from ..container import layout
from ..errors import CorruptError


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


def affine(a: np.ndarray, t: np.ndarray, pivots: np.ndarray, first_frame: int = 0) -> np.ndarray:
    """Bone matrices [n, B, 3, 4]: [A_j | t_j - A_j p_j].

    Spec section 10: "Every entry of every bone matrix [A_j | t_j - A_j p_j], computed in
    float64, MUST be finite and at most 2^48 in magnitude"; otherwise CORRUPT."""
    with np.errstate(over="ignore", invalid="ignore"):
        b = t - np.einsum("fbij,bj->fbi", a, pivots)
    m = np.concatenate([a, b[..., None]], axis=-1)
    ok = np.abs(m) <= layout.MAX_MAGNITUDE                      # False for NaN too
    if not ok.all():
        f, j = np.argwhere(~ok.all(axis=(2, 3)))[0]
        raise CorruptError(f"bone matrix has an entry beyond 2^48 or not finite: {m[f, j].max():g}",
                           frame=first_frame + int(f), bone=int(j))
    return m
