"""The data model: :class:`Rig` (stored once) and :class:`Motion` (per frame).

Both are frozen dataclasses validated on construction; arrays are copied into read-only
numpy arrays of fixed dtypes. The meaning of every field is normative in format-spec/spec.md:

* a bone ``j`` has a rest pivot ``p_j`` and a rest orientation ``O_j`` (unit quaternion); its
  scale acts along the columns of ``O_j`` about ``p_j``;
* in frame ``f`` bone ``j`` has a rotation ``R_j`` (relative to rest, unit quaternion w,x,y,z),
  a translation ``t_j`` (the world position of its pivot) and scale factors ``s_j`` (3, along
  the axes of ``O_j``);
* a vertex is ``v'_i = sum_k w_ik (R_j S_j (v_i - p_j) + t_j)`` with
  ``S_j = O_j diag(s_j) O_j^T``, i.e. the paper's ``R_j S_j v + T_j`` with
  ``T_j = t_j - R_j S_j p_j``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .container.layout import MAX_INFLUENCES
from .errors import InputError


def _array(name, value, dtype, shape, *, finite=True):
    try:
        arr = np.array(value, dtype=dtype, copy=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected an array of {np.dtype(dtype).name}, got {type(value).__name__}: {exc}") from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "[" + ", ".join("?" if s is None else str(s) for s in shape) + "]"
        raise InputError(f"{name}: expected shape {want}, got {list(arr.shape)}")
    if finite and arr.dtype.kind == "f" and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise InputError(f"{name}: expected finite values, found {arr[tuple(bad)]} at index {bad}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Rig:
    """The rest state of an archive: bind pose, faces, bones and skinning weights.

    Parameters
    ----------
    vertices : float32 [N, 3]
        Rest positions (the decoded Draco bind pose in a decoded archive).
    faces : int32 [M, 3]
        Triangles, 0-based indices into ``vertices``.
    parents : int32 [B]
        Parent of each bone, ``-1`` for a root; a parent index is smaller than its child's.
    pivots : float64 [B, 3]
        Rest pivot of each bone.
    orientations : float64 [B, 4]
        Rest orientation of each bone (unit quaternion w, x, y, z); its columns are the axes
        along which the bone's scale acts.
    weight_indices : int32 [N, K]
        Bone of each influence, ``1 <= K <= 8``.
    weight_values : float64 [N, K]
        Non-negative influence weights; each row sums to 1.

    Examples
    --------
    >>> import numpy as np
    >>> rig = Rig(vertices=np.zeros((3, 3)), faces=[[0, 1, 2]], parents=[-1],
    ...           pivots=[[0, 0, 0]], orientations=[[1, 0, 0, 0]],
    ...           weight_indices=[[0], [0], [0]], weight_values=[[1.0], [1.0], [1.0]])
    >>> rig.vertex_count, rig.bone_count, rig.influences
    (3, 1, 1)
    """

    vertices: np.ndarray
    faces: np.ndarray
    parents: np.ndarray
    pivots: np.ndarray
    orientations: np.ndarray
    weight_indices: np.ndarray
    weight_values: np.ndarray

    def __post_init__(self):
        v = _array("vertices", self.vertices, np.float32, (None, 3))
        n = len(v)
        if n < 1:
            raise InputError("vertices: expected at least 1 vertex, got 0")
        f = _array("faces", self.faces, np.int64, (None, 3))
        if len(f) and (f.min() < 0 or f.max() >= n):
            bad = int(np.argmax((f < 0).any(1) | (f >= n).any(1)))
            raise InputError(f"faces: index out of range [0, {n}) in face {bad}: {f[bad].tolist()}")
        parents = _array("parents", self.parents, np.int64, (None,))
        b = len(parents)
        if b < 1:
            raise InputError("parents: expected at least 1 bone, got 0")
        for j, p in enumerate(parents.tolist()):
            if not (p == -1 or 0 <= p < j):
                raise InputError(f"parents: bone {j} has parent {p}; expected -1 or an index below {j}")
        pivots = _array("pivots", self.pivots, np.float64, (b, 3))
        ori = _array("orientations", self.orientations, np.float64, (b, 4))
        norms = np.linalg.norm(ori, axis=1)
        if np.any(np.abs(norms - 1) > 1e-4):
            j = int(np.argmax(np.abs(norms - 1)))
            raise InputError(f"orientations: bone {j} has quaternion norm {norms[j]:.6g}; expected 1")
        idx = _array("weight_indices", self.weight_indices, np.int64, (n, None))
        k = idx.shape[1]
        if not 1 <= k <= MAX_INFLUENCES:
            raise InputError(f"weight_indices: expected 1 to {MAX_INFLUENCES} influences per vertex, got {k}")
        if idx.min() < 0 or idx.max() >= b:
            i = int(np.argmax((idx < 0).any(1) | (idx >= b).any(1)))
            raise InputError(f"weight_indices: vertex {i} names bone {idx[i].tolist()}; expected indices in [0, {b})")
        w = _array("weight_values", self.weight_values, np.float64, (n, k))
        if w.min() < 0:
            i = int(np.argmax((w < 0).any(1)))
            raise InputError(f"weight_values: vertex {i} has a negative weight {w[i].tolist()}")
        sums = w.sum(1)
        if np.any(np.abs(sums - 1) > 1e-5):
            i = int(np.argmax(np.abs(sums - 1)))
            raise InputError(f"weight_values: vertex {i} weights sum to {sums[i]:.8g}; expected 1")
        for name, arr in (("vertices", v), ("faces", f.astype(np.int32)), ("parents", parents.astype(np.int32)),
                          ("pivots", pivots), ("orientations", ori / norms[:, None]),
                          ("weight_indices", idx.astype(np.int32)), ("weight_values", w)):
            arr = np.ascontiguousarray(arr)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def vertex_count(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def face_count(self) -> int:
        return int(self.faces.shape[0])

    @property
    def bone_count(self) -> int:
        return int(self.parents.shape[0])

    @property
    def influences(self) -> int:
        return int(self.weight_indices.shape[1])

    def dense_weights(self) -> np.ndarray:
        """Weights as a dense float64 [N, B] matrix (duplicate influences are summed)."""
        w = np.zeros((self.vertex_count, self.bone_count))
        np.add.at(w, (np.arange(self.vertex_count)[:, None], self.weight_indices), self.weight_values)
        return w


@dataclass(frozen=True)
class Motion:
    """Per-frame bone transforms.

    Parameters
    ----------
    rotations : float64 [F, B, 4]
        Rotation of each bone relative to rest, unit quaternion (w, x, y, z).
    translations : float64 [F, B, 3]
        World position of each bone's pivot.
    scales : float64 [F, B, 3] or None
        Positive scale factors along the bone's rest axes; ``None`` for rigid skinning.
    times : float64 [F]
        Frame times in seconds, increasing. An archive's times are strictly increasing as the
        numbers stored (spec section 4), which may be equal in float64 (integers beyond 2^53), so
        a decoded motion may repeat a time; the writer requires strictly increasing times.
    """

    rotations: np.ndarray
    translations: np.ndarray
    scales: np.ndarray | None = None
    times: np.ndarray | None = field(default=None)

    def __post_init__(self):
        rot = _array("rotations", self.rotations, np.float64, (None, None, 4))
        fcount, b = rot.shape[:2]
        if fcount < 1 or b < 1:
            raise InputError(f"rotations: expected at least 1 frame and 1 bone, got shape {list(rot.shape)}")
        norms = np.linalg.norm(rot, axis=-1)
        if np.any(np.abs(norms - 1) > 1e-4):
            f, j = np.unravel_index(int(np.argmax(np.abs(norms - 1))), norms.shape)
            raise InputError(f"rotations: quaternion norm {norms[f, j]:.6g}, expected 1 (frame {f}, bone {j})")
        tr = _array("translations", self.translations, np.float64, (fcount, b, 3))
        sc = None
        if self.scales is not None:
            sc = _array("scales", self.scales, np.float64, (fcount, b, 3))
            if sc.min() <= 0:
                f, j, _ = np.unravel_index(int(np.argmin(sc)), sc.shape)
                raise InputError(f"scales: expected positive factors, got {sc[f, j].tolist()} (frame {f}, bone {j})")
        if self.times is None:
            times = np.arange(fcount, dtype=np.float64)
        else:
            times = _array("times", self.times, np.float64, (fcount,))
        if fcount > 1 and not np.all(np.diff(times) >= 0):          # NaN fails too
            f = int(np.argmax(~(np.diff(times) >= 0))) + 1
            raise InputError(f"times: expected increasing times, frame {f} has {times[f]} after {times[f - 1]}")
        rot = rot / norms[..., None]
        for name, arr in (("rotations", rot), ("translations", tr), ("scales", sc), ("times", times)):
            if arr is not None:
                arr = np.ascontiguousarray(arr)
                arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def frame_count(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def bone_count(self) -> int:
        return int(self.rotations.shape[1])

    def slice(self, start: int, stop: int) -> "Motion":
        """The frames ``start:stop`` as a new Motion."""
        return Motion(self.rotations[start:stop], self.translations[start:stop],
                      None if self.scales is None else self.scales[start:stop], self.times[start:stop])


def bone_matrices(rig_pivots: np.ndarray, rig_orientations: np.ndarray, motion: Motion) -> np.ndarray:
    """Affine bone matrices [F, B, 3, 4] (float64): ``v' = A v + b`` with ``A = R S``,
    ``b = t - A p`` (spec section 10)."""
    from .geometry import quat_to_matrix
    r = quat_to_matrix(motion.rotations)                      # F,B,3,3
    if motion.scales is not None:
        o = quat_to_matrix(rig_orientations)                  # B,3,3
        s = np.einsum("bij,fbj,bkj->fbik", o, motion.scales, o)
        a = r @ s
    else:
        a = r
    b = motion.translations - np.einsum("fbij,bj->fbi", a, rig_pivots)
    return np.concatenate([a, b[..., None]], axis=-1)
