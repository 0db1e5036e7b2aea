"""Skin weights and vertex normals for a glTF primitive (docs/gltf.md, "Weights").

Takes the archive's quantized influences (spec section 7: ``K`` bone indices and integer weights
per vertex that sum exactly to ``W_max`` = 255 or 65535); gives the ``JOINTS_n`` / ``WEIGHTS_n``
sets of glTF 2.0 (section 3.7.3.3: four influences a set, normalized unsigned integer weights
whose sum is exactly the type's maximum, no joint twice with a non-zero weight).
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..geometry import vertex_normals


def joint_weight_sets(indices: np.ndarray, weights: np.ndarray, weight_max: int,
                      bone_count: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Split ``K`` influences into sets of four, merging duplicate bones.

    Parameters
    ----------
    indices : int [N, K]
        Bone of each influence.
    weights : int [N, K]
        Integer weights, each row summing to ``weight_max`` exactly.
    weight_max : 255 or 65535
        Selects u8 or u16 weights (the same integers; no requantization, so the sums stay exact).
    bone_count : int
        Selects u8 (``<= 256``) or u16 joint indices.

    Returns
    -------
    (joints, weights) : lists of ``ceil(K / 4)`` arrays [N, 4]
        u8 or u16 each. A bone that appears in two slots of one vertex gets the sum in its first
        slot and 0 in the other (glTF forbids a repeated joint with non-zero weight); padding and
        zero-weight slots name joint 0, as glTF recommends for unused influences.
    """
    idx = np.asarray(indices, dtype=np.int64).copy()
    w = np.asarray(weights, dtype=np.int64).copy()
    n, k = idx.shape
    if weight_max not in (255, 65535):
        raise InputError(f"weight_max must be 255 or 65535, got {weight_max}")
    sums = w.sum(1)
    if np.any(sums != weight_max):
        i = int(np.argmax(sums != weight_max))
        raise InputError(f"vertex {i}: weights sum to {sums[i]}, expected {weight_max}")
    for a in range(k):                       # K <= 8: a loop over slots, vectorised over vertices
        for b in range(a + 1, k):
            dup = (idx[:, b] == idx[:, a]) & (w[:, b] > 0)
            w[dup, a] += w[dup, b]
            w[dup, b] = 0
    idx[w == 0] = 0
    sets = -(-k // 4)
    pad = sets * 4 - k
    idx = np.pad(idx, ((0, 0), (0, pad)))
    w = np.pad(w, ((0, 0), (0, pad)))
    jtype = np.uint8 if bone_count <= 256 else np.uint16
    wtype = np.uint8 if weight_max == 255 else np.uint16
    joints = [np.ascontiguousarray(idx[:, 4 * s:4 * s + 4], dtype=jtype) for s in range(sets)]
    wsets = [np.ascontiguousarray(w[:, 4 * s:4 * s + 4], dtype=wtype) for s in range(sets)]
    return joints, wsets


def rest_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit vertex normals float32 [N, 3] of the rest pose; (0, 1, 0) where a vertex has none."""
    return vertex_normals(vertices, faces, fill=(0.0, 1.0, 0.0)).astype(np.float32)
