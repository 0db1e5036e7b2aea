"""The OpenWorm reference rig and its published rotation stream as a stretchskin Rig + Motion.

``../shared/data/openworm-reference/``: 31 joints along +Y, skin index k = segment from joint
k-1 to joint k (joint 0 unused), rotations chained C_k = q_k * C_(k-1). Segment k becomes bone
k-1 with pivot at joint k-1; its rotation is C_k and its pivot follows forward kinematics.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from stretchskin import Motion, Rig
from stretchskin.geometry import quat_mul, quat_to_matrix

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "openworm-reference"


def load_rig(shared: Path = SHARED) -> Rig:
    d = np.load(shared / "worm_bindpose.npz")
    joints = d["joint_positions"].astype(np.float64)
    b = len(joints) - 1
    idx = d["skin_joint_indices"].astype(np.int64) - 1
    w = d["skin_weights"].astype(np.float64)
    idx = np.clip(idx, 0, b - 1)
    w = w / w.sum(1, keepdims=True)
    return Rig(vertices=d["vertices"], faces=d["faces"], parents=np.arange(b) - 1, pivots=joints[:-1],
               orientations=np.tile([1.0, 0, 0, 0], (b, 1)), weight_indices=idx, weight_values=w)


def load_motion(frames: slice, shared: Path = SHARED, scales: bool = False) -> Motion:
    d = np.load(shared / "worm_bindpose.npz")
    joints = d["joint_positions"].astype(np.float64)
    q = np.load(shared / "worm_quaternions.npz")["quaternions_wxyz"][frames].astype(np.float64)
    f, nj = q.shape[:2]
    c = np.empty_like(q)
    c[:, 0] = [1, 0, 0, 0]
    for k in range(1, nj):
        c[:, k] = quat_mul(q[:, k], c[:, k - 1])
    c /= np.linalg.norm(c, axis=-1, keepdims=True)
    pos = np.empty((f, nj, 3))
    pos[:, 0] = joints[0]
    for k in range(1, nj):
        pos[:, k] = pos[:, k - 1] + np.einsum("fij,j->fi", quat_to_matrix(c[:, k]), joints[k] - joints[k - 1])
    rot, trans = c[:, 1:], pos[:, :-1]
    sc = None
    if scales:   # a gentle, smooth length and width change to exercise the scale planes
        phase = np.linspace(0, 2 * np.pi, f)[:, None] + np.linspace(0, np.pi, nj - 1)[None, :]
        sc = np.stack([1 + 0.05 * np.sin(phase), 1 - 0.08 * np.sin(phase), 1 + 0.04 * np.cos(phase)], -1)
    return Motion(rot, trans, sc, times=np.arange(f) * (1 / 30))
