"""stretchskin itself, behind the same interface as the baselines, in two kinds of run.

``encode`` calls :func:`stretchskin.encode` and keeps the archive bytes (everything included:
header, bind pose, faces, weights, bones, motion, residual); ``decode`` is ``stretchskin.open(data)
.frames(0, n)``.

* :class:`StretchSkinBound` (curve ``stretchskin-bound``): the archive with its residual layer
  (spec section 15) at a bound ``E`` in scene units, every other option the encoder's default.
  The archive must state ``Max_Error == E`` (checked at encode) and every decoded coordinate
  must be within it of the original (``Check("max_abs", archive.max_error)``, measured by the
  benchmark against the original frames, with no code of the codec).
* :class:`StretchSkin` (curves ``stretchskin-<stretch>[+refine]``): the skin alone
  (``residual=False``), which states no bound; these curves measure the skinning model.

The skin-only round trip is checked against a reconstruction made here, independently of the decoder's
skinning code: the archive's decoded rig (rest positions, weights, pivots, orientations) and
motion (rotations, pivot positions, scales) skinned in float64 by the data model's formula
``v'_i = sum_k w_ik (R_j S_j (v_i - p_j) + t_j)``, ``S_j = O_j diag(s_j) O_j^T``; every decoded
coordinate must be within the spec's ``tau_f = 1e-5 D + 1e-6 X_f`` of it (spec section 10).
Corrupted bytes are the archive's own business (its checksums raise ``ChecksumError``).
"""
from __future__ import annotations

import numpy as np

from ..measures import Check, RoundTripError
from .base import BoundedMethod, Encoded, Method


def _stretchskin():
    import stretchskin
    return stretchskin


def _encode_fn():
    """``stretchskin.encoder.api.encode``, which ``stretchskin.encode(...)`` forwards to.

    Taken from its module, so that an import error names the encoder. The encoder is part of
    the plain install: an import error here is a failed run, never a skipped one.
    """
    from stretchskin.encoder.api import encode
    return encode


def _encode_bytes(positions, faces, hints: dict, options: dict) -> bytes:
    """``stretchskin.encode`` with the dataset's times and metadata, checked to give bytes."""
    kw = {k: hints[k] for k in ("times", "metadata") if hints.get(k) is not None}
    data = _encode_fn()(positions, faces, None, **kw, **options)
    if not isinstance(data, (bytes, bytearray)):
        raise TypeError(f"stretchskin.encode returned {type(data).__name__}, expected bytes")
    return bytes(data)


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] from unit quaternions [..., 4] (w, x, y, z)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def reskin(rig, motion) -> np.ndarray:
    """float64 [F, N, 3]: the archive's rig and motion skinned by the data model's formula."""
    rest = np.asarray(rig.vertices, dtype=np.float64)
    piv = np.asarray(rig.pivots, dtype=np.float64)
    r = quat_matrix(motion.rotations)                                    # [F, B, 3, 3]
    if motion.scales is not None:
        o = quat_matrix(rig.orientations)                                # [B, 3, 3]
        s = np.einsum("bij,fbj,bkj->fbik", o, np.asarray(motion.scales, np.float64), o)
        r = r @ s
    t = np.asarray(motion.translations, dtype=np.float64)                # [F, B, 3]
    out = np.zeros((r.shape[0], len(rest), 3))
    idx = np.asarray(rig.weight_indices)
    wts = np.asarray(rig.weight_values, dtype=np.float64)
    for k in range(idx.shape[1]):
        j = idx[:, k]
        local = rest - piv[j]                                            # [N, 3]
        out += wts[None, :, k, None] * (np.einsum("fnij,nj->fni", r[:, j], local) + t[:, j])
    return out


class StretchSkin(Method):
    name = "stretchskin"

    def __init__(self, stretch: str = "none", bones: int = 30, refine_weights: bool = False,
                 max_error_rel: float | None = None, label: str | None = None, **options):
        params = {"stretch": stretch, "bones": bones}
        if refine_weights:
            params["refine"] = 1
        if max_error_rel is not None:
            params["q"] = label if label is not None else f"{max_error_rel:g}"
        super().__init__(**params)
        # the skin alone: these curves measure the skinning model (the residual layer has its own)
        self.options = dict(stretch=stretch, bones=bones, refine_weights=refine_weights, residual=False, **options)
        if max_error_rel is not None:
            self.options["max_error_rel"] = max_error_rel

    @property
    def setting(self) -> str:
        """Bones and quantization; the stretch model and refinement name the curve."""
        return ",".join(f"{k}={v}" for k, v in self.params.items() if k not in ("stretch", "refine"))

    @property
    def curve(self) -> str:
        return f"stretchskin-{self.options['stretch']}" + ("+refine" if self.options["refine_weights"] else "")

    def encode(self, positions, faces, **hints):
        ss = _stretchskin()
        data = _encode_bytes(positions, faces, hints, self.options)
        with ss.open(data) as archive:
            reference = reskin(archive.rig, archive.motion(0, archive.frame_count))
            rest = np.asarray(archive.rig.vertices, dtype=np.float64)
            diag = float(np.linalg.norm(rest.max(0) - rest.min(0)))
            tau = 1e-5 * diag + 1e-6 * np.abs(reference).reshape(len(reference), -1).max(axis=1)
            info = {"bones_used": int(archive.rig.bone_count)}
            try:
                sizes = archive.section_sizes()
                info["sections"] = {k: int(v) for k, v in vars(sizes).items()}
            except Exception:  # noqa: BLE001 - sizes are informative only
                pass
        return Encoded(data, Check("reference", reference=reference, frame_tolerance=tau), info)

    def decode(self, data):
        ss = _stretchskin()
        with ss.open(data) as archive:
            return archive.frames(0, archive.frame_count)


class StretchSkinBound(BoundedMethod):
    """The archive with a residual at ``tolerance`` (scene units): every coordinate within it."""

    name = "stretchskin"
    param = "bound"

    def __init__(self, tolerance: float, label: str | None = None, bound_rel: float | None = None, **options):
        super().__init__(tolerance, label, bound_rel)
        self.options = dict(options, residual=True, max_error=self.tolerance)

    @property
    def curve(self) -> str:
        return "stretchskin-bound"

    def encode(self, positions, faces, **hints):
        ss = _stretchskin()
        data = _encode_bytes(positions, faces, hints, self.options)
        with ss.open(data) as archive:
            stated = archive.max_error
            info = {"bones_used": int(archive.rig.bone_count), "max_error": stated}
            try:
                sizes = archive.section_sizes()
                info["sections"] = {k: int(v) for k, v in vars(sizes).items()}
            except Exception:  # noqa: BLE001 - sizes are informative only
                pass
        if stated is None or stated != self.tolerance:
            raise RoundTripError(f"archive states Max_Error {stated!r}, expected the requested bound "
                                 f"{self.tolerance!r}")
        return Encoded(data, Check("max_abs", float(stated)), info)

    def decode(self, data):
        ss = _stretchskin()
        with ss.open(data) as archive:
            return archive.frames(0, archive.frame_count)
