"""The archive's bone model as glTF joint nodes (docs/gltf.md, "The mapping").

Takes a decoded archive's rig and motion (spec sections 6 and 10); gives, as float64 numpy
arrays, the inverse bind matrices and the per-frame node TRS of every joint, so that glTF's
joint matrix ``globalTransform(joint) * inverseBindMatrix`` equals the archive's bone map
``v -> R_j S_j (v - p_j) + t_j`` with ``S_j = O_j diag(s_j) O_j^T`` (spec section 10, steps 3-6).

Every joint is a child of one common "skeleton" node (the scene conversion, below), not of its
parent bone: the archive's transforms are world-space, and a child's TRS relative to a parent with
non-uniform scale is in general not a TRS (it has shear), so a faithful hierarchy does not exist.

Joint ``j`` gets node translation ``t_j``, rotation ``g_j o_j`` and scale ``s_j``; its inverse bind
matrix is the inverse of the rest frame ``[O_j | p_j]``. Then, because glTF applies a node's scale in
the node's own frame (``T R S``), the joint matrix is
``T(t_j) R(g_j) O_j diag(s_j) O_j^T T(-p_j)``: exactly the archive's map.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import quat_mul, quat_to_matrix


@dataclass(frozen=True)
class JointTracks:
    """Per-frame node TRS of every joint, float64, frames first.

    ``translations`` [n, B, 3], ``rotations`` [n, B, 4] in glTF order (x, y, z, w), sign-continuous
    along the frames (so that slerp between samples takes the short way), ``scales`` [n, B, 3] or
    None (the archive has no scale: the scale channels are left out).
    """

    translations: np.ndarray
    rotations: np.ndarray
    scales: np.ndarray | None


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Quaternions from the archive's (w, x, y, z) order to glTF's (x, y, z, w)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def sign_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternions [n, ..., 4] so that consecutive frames have a non-negative dot product.

    ``q`` and ``-q`` are the same rotation; glTF's linear interpolation of rotations is a slerp of
    the stored values, which would take the long way round between samples of opposite sign.
    """
    q = np.array(q, dtype=np.float64, copy=True)
    if len(q) > 1:
        dots = np.einsum("f...i,f...i->f...", q[1:], q[:-1])
        flips = np.cumsum(dots < 0, axis=0) % 2 == 1          # flip parity propagates along frames
        q[1:][flips] *= -1.0
    return q


def joint_tracks(orientations: np.ndarray, rotations: np.ndarray, translations: np.ndarray,
                 scales: np.ndarray | None) -> JointTracks:
    """Node TRS of each joint for each frame.

    Parameters
    ----------
    orientations : float64 [B, 4]
        Rest orientations ``o_j`` (w, x, y, z), unit (spec section 6).
    rotations : float64 [n, B, 4]
        ``g_j`` per frame (w, x, y, z): rotation relative to rest (spec section 10, step 2).
    translations : float64 [n, B, 3]
        ``t_j`` per frame: world position of the pivot (step 5).
    scales : float64 [n, B, 3] or None
        ``s_j`` per frame: factors along the rest axes (step 3).
    """
    node_rot = quat_mul(rotations, np.broadcast_to(orientations, rotations.shape))   # g_j o_j
    node_rot /= np.linalg.norm(node_rot, axis=-1, keepdims=True)
    return JointTracks(np.asarray(translations, dtype=np.float64),
                       sign_continuous(wxyz_to_xyzw(node_rot)),
                       None if scales is None else np.asarray(scales, dtype=np.float64))


def rest_frames(pivots: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """The rest frame ``[O_j | p_j]`` of every bone as 4x4 matrices [B, 4, 4]."""
    b = len(pivots)
    m = np.zeros((b, 4, 4))
    m[:, :3, :3] = quat_to_matrix(orientations)
    m[:, :3, 3] = pivots
    m[:, 3, 3] = 1.0
    return m


def inverse_bind_matrices(pivots: np.ndarray, orientations: np.ndarray,
                          dequantize: np.ndarray | None = None) -> np.ndarray:
    """Inverse bind matrices [B, 4, 4] (row-major, float64): ``[O_j^T | -O_j^T p_j]``.

    ``dequantize`` (4x4), when positions are stored as integers (KHR_mesh_quantization), maps the
    stored integers to scene units; a skinned mesh's own node transform is ignored by glTF, so the
    dequantization is folded into every inverse bind matrix: ``IBM_j = [O_j | p_j]^-1 Q``.
    """
    o = quat_to_matrix(orientations)
    ot = np.swapaxes(o, -1, -2)
    m = np.zeros((len(pivots), 4, 4))
    m[:, :3, :3] = ot
    m[:, :3, 3] = -np.einsum("bij,bj->bi", ot, pivots)
    m[:, 3, 3] = 1.0
    if dequantize is not None:
        m = m @ dequantize
    return m


def trs_matrices(translations: np.ndarray, rotations_xyzw: np.ndarray,
                 scales: np.ndarray | None) -> np.ndarray:
    """glTF node matrices ``T * R * S`` [..., 4, 4] from TRS (rotation in x, y, z, w order)."""
    q = np.asarray(rotations_xyzw, dtype=np.float64)
    r = quat_to_matrix(np.concatenate([q[..., 3:], q[..., :3]], axis=-1))
    if scales is not None:
        r = r * np.asarray(scales, dtype=np.float64)[..., None, :]
    m = np.zeros(r.shape[:-2] + (4, 4))
    m[..., :3, :3] = r
    m[..., :3, 3] = translations
    m[..., 3, 3] = 1.0
    return m


# ---------------------------------------------------------------------------------------------
# scene conversion: the archive's axes and unit to glTF's (+Y up, metres)


def up_direction(metadata: dict) -> np.ndarray | None:
    """The archive's up vector (spec section 4: ``up``, else minus ``gravity``), unit, or None."""
    for key, sign in (("up", 1.0), ("gravity", -1.0)):
        v = metadata.get(key)
        if v is not None:
            v = sign * np.asarray(v, dtype=np.float64)
            n = np.linalg.norm(v)
            if n > 0 and np.isfinite(n):
                return v / n
    return None


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The shortest-arc unit quaternion (w, x, y, z) that turns unit vector ``a`` into ``b``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c = float(np.dot(a, b))
    if c < -1 + 1e-12:                      # opposite: half a turn about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return np.array([0.0, *axis])
    q = np.array([1.0 + c, *np.cross(a, b)])
    return q / np.linalg.norm(q)


def scene_transform(metadata: dict) -> tuple[np.ndarray, float]:
    """Rotation (w, x, y, z) and uniform scale from archive scene axes to glTF's.

    glTF's up axis is +Y and its unit the metre: the rotation turns the archive's up (if it has
    one) to +Y, the scale is ``unit_m`` (if given; else 1, the scene unit is kept).
    """
    up = up_direction(metadata)
    q = np.array([1.0, 0.0, 0.0, 0.0]) if up is None else rotation_between(up, np.array([0.0, 1.0, 0.0]))
    return q, float(metadata.get("unit_m", 1.0))
