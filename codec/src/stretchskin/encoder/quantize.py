"""Quantization: rate control, the error bound, weights, and the closed-loop chain quantizer
(spec sections 7 and 11).

Takes a rig, a motion and a requested maximum error; gives quantization steps, Draco bits for
the bind pose, integer weights and the quantized integers of each frame. :func:`plan` is the one
owner of the rate-control defaults (:data:`DEFAULT_MAX_ERROR_REL`, the split :data:`SPLIT_SCALED`
/ :data:`SPLIT_RIGID`, :data:`DEFAULT_BIND_BITS`); :func:`stretchskin.encode` and
:func:`stretchskin.write` both go through it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import metrics
from ..common.chain import chain_pivot, chain_rotation, linear_parts, local_rotation, pivot_prediction, scale_factors
from ..container import layout
from ..errors import InputError
from ..geometry import quat_conj, quat_mul, quat_to_rotvec
from ..model import Motion, Rig
from .bindpose import bits_for_error

SQRT3_2 = 0.5 * math.sqrt(3.0)
#: Default maximum error: this fraction of the bbox diagonal of the rest pose (first frame).
DEFAULT_MAX_ERROR_REL = 2e-3
#: Share of the maximum error given to each part (spec section 11).
BIND_SHARE = 0.25
SPLIT_SCALED = {"bind": BIND_SHARE, "rotation": 0.35, "translation": 0.20, "scale": 0.20}
SPLIT_RIGID = {"bind": BIND_SHARE, "rotation": 0.45, "translation": 0.30, "scale": 0.0}
#: With a residual layer the skin is only a prediction and every error it has is corrected, yet
#: quantizing it coarser than the bound does not pay: the bones' rounding differs from frame to
#: frame and the bind pose's turns with the bones, and the residual's prediction in time removes
#: neither (tools/measure_residual.py --rate: a floor of 2e-3 of the diagonal on the bones' steps
#: costs 15% on the horse at 1e-4, on the bind pose 8%). Both floors are therefore 0; they stay
#: parameters, as fractions of the bbox diagonal, for that measurement.
SKIN_ERROR_REL_FLOOR = 0.0
BIND_ERROR_REL_FLOOR = 0.0
#: Draco position bits when the steps are given explicitly (no maximum error to split).
DEFAULT_BIND_BITS = 14
#: Draco position bits chosen from an error share are kept in this range.
BIND_BITS_RANGE = (8, 20)


@dataclass(frozen=True)
class Steps:
    """Quantization steps of the frame stream (STRM fields)."""

    rotation: float
    translation: float
    scale: float          # 0 when the archive has no scale

    def __post_init__(self):
        for name in ("rotation", "translation"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{name}_step must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.scale) and self.scale >= 0):
            raise InputError(f"scale_step must be a finite number >= 0, got {self.scale!r}")


def max_error_for(vertices, max_error: float | None = None, max_error_rel: float | None = None) -> float:
    """The maximum error in scene units: ``max_error`` if given, else ``max_error_rel`` (default
    :data:`DEFAULT_MAX_ERROR_REL`) times the bbox diagonal of ``vertices`` (the rest pose)."""
    if max_error is not None:
        return float(max_error)
    rel = DEFAULT_MAX_ERROR_REL if max_error_rel is None else max_error_rel
    diag = metrics.bbox_diagonal(vertices)
    return float(rel * diag) if diag > 0 else float(rel)


#: Frames per block. With a residual layer longer blocks pay: each block's first frame has no
#: prediction in time and zstd finds more of the residual's repetition in a longer block
#: (tools/measure_residual.py --rate, worm at 1e-4 of the diagonal: 5.71 / 5.45 / 5.20 bits per
#: frame and vertex with 32 / 64 / 128 frames per block; horse-gallop, 48 frames, at 1e-5:
#: 12.15 / 8.57 with 32 / 48 or more); random access then decodes up to 128 frames for one.
BLOCK_FRAMES = {False: 32, True: 128}


def block_frames_for(block_frames: int | None, residual: bool) -> int:
    """Frames per block: ``block_frames`` if given, else :data:`BLOCK_FRAMES`."""
    return int(block_frames) if block_frames is not None else BLOCK_FRAMES[bool(residual)]


def _budget(max_error: float, diagonal: float, residual: bool, skin_error: float | None, floor: float) -> float:
    e = float(max_error if skin_error is None else skin_error)
    return max(e, floor * diagonal) if residual and skin_error is None else e


def skin_error_for(max_error: float, diagonal: float, residual: bool, skin_error: float | None = None) -> float:
    """The error budget of the bones' quantization: ``skin_error`` if given, else ``max_error``
    (without a residual layer it is all the file promises), with a residual layer no finer than
    :data:`SKIN_ERROR_REL_FLOOR` of the diagonal."""
    return _budget(max_error, diagonal, residual, skin_error, SKIN_ERROR_REL_FLOOR)


def bind_error_for(max_error: float, diagonal: float, residual: bool, skin_error: float | None = None) -> float:
    """The error budget of the bind pose's quantization: as the bones', but with a residual
    layer no finer than :data:`BIND_ERROR_REL_FLOOR` of the diagonal."""
    return _budget(max_error, diagonal, residual, skin_error, BIND_ERROR_REL_FLOOR)


def bind_bits(vertices, max_error: float, max_scale: float = 1.0) -> int:
    """Draco position bits for the bind pose's share of ``max_error``: its rounding reaches the
    decoded frames times the largest scale (spec section 11)."""
    lo, hi = BIND_BITS_RANGE
    return min(max(bits_for_error(vertices, BIND_SHARE * max_error / max_scale), lo), hi)


def influence_radius(rig: Rig) -> np.ndarray:
    """rho_j: the largest distance from p_j of a vertex with a nonzero weight on bone j."""
    rho = np.zeros(rig.bone_count)
    v = rig.vertices.astype(np.float64)
    for k in range(rig.influences):
        live = rig.weight_values[:, k] > 0
        j = rig.weight_indices[live, k]
        d = np.linalg.norm(v[live] - rig.pivots[j], axis=1)
        np.maximum.at(rho, j, d)
    return rho


def _scale_bound(max_scale: float | None) -> float:
    return 1.0 if max_scale is None else max(1.0, float(max_scale))


def steps_for_error(rig: Rig, max_error: float, max_scale: float | None) -> Steps:
    """Steps whose bound E_q (spec 11), with the bind pose's share set aside, is ``max_error``;
    ``max_scale`` is the largest scale factor of the motion, None without scale."""
    if not (math.isfinite(max_error) and max_error > 0):
        raise InputError(f"max_error must be a finite number > 0, got {max_error!r}")
    split = SPLIT_RIGID if max_scale is None else SPLIT_SCALED
    smax = _scale_bound(max_scale) * (1.0 if max_scale is None else 1.02)
    rho = max(float(influence_radius(rig).max()), 1e-12)
    rot = split["rotation"] * max_error / (SQRT3_2 * smax * rho)
    trans = split["translation"] * max_error / SQRT3_2
    scale = 0.0 if max_scale is None else 2.0 * math.log1p(split["scale"] * max_error / (smax * rho))
    return Steps(rot, trans, scale)


def error_bound(rig: Rig, steps: Steps, max_scale: float | None) -> float:
    """E_q of spec section 11 for these steps (the decoded scales' maximum as ``max_scale``)."""
    rho = influence_radius(rig)
    smax = _scale_bound(max_scale)
    per_bone = (SQRT3_2 * steps.rotation * smax * rho + math.expm1(steps.scale / 2) * smax * rho
                + SQRT3_2 * steps.translation)
    return float(per_bone.max())


def plan(rig: Rig, max_scale: float | None, *, max_error: float | None = None, rotation_step=None,
         translation_step=None, scale_step=None, bind_bits_given: int | None = None,
         bind_pose_given: bool = False) -> tuple[Steps, int]:
    """Rate control: the steps and the bind pose's Draco bits for these options.

    Either ``max_error`` (scene units; default :func:`max_error_for` the rest pose), or
    every step explicitly (``scale_step`` only with scales), with :data:`DEFAULT_BIND_BITS`
    unless ``bind_bits_given``. A step given together with ``max_error`` overrides that step."""
    has_scale = max_scale is not None
    explicit = [rotation_step, translation_step] + ([scale_step] if has_scale else [])
    if max_error is None and all(v is not None for v in explicit):
        steps = Steps(float(rotation_step), float(translation_step), float(scale_step) if has_scale else 0.0)
        return steps, bind_bits_given if bind_bits_given is not None else DEFAULT_BIND_BITS
    if max_error is None and any(v is not None for v in explicit):
        raise InputError("give max_error, or all of rotation_step, translation_step (and scale_step with scales)")
    max_error = max_error_for(rig.vertices, max_error)
    steps = steps_for_error(rig, float(max_error), max_scale)
    steps = Steps(rotation_step or steps.rotation, translation_step or steps.translation,
                  (scale_step or steps.scale) if has_scale else 0.0)
    if bind_bits_given is not None or bind_pose_given:
        return steps, bind_bits_given if bind_bits_given is not None else DEFAULT_BIND_BITS
    return steps, bind_bits(rig.vertices, float(max_error), _scale_bound(max_scale) * (1.02 if has_scale else 1.0))


def quantize_weights(indices: np.ndarray, values: np.ndarray, weight_size: int = 1):
    """Largest-remainder rounding to integers summing to 255 or 65535 exactly; influences sorted
    by decreasing weight, unused slots given the bone of slot 0 (spec section 7).

    >>> idx, q = quantize_weights([[0, 1, 2]], [[0.5, 0.3, 0.2]])
    >>> q.tolist(), int(q.sum())
    ([[128, 76, 51]], 255)
    """
    wmax = layout.WEIGHT_MAX[weight_size]
    w = np.asarray(values, dtype=np.float64)
    w = w / w.sum(1, keepdims=True)
    scaled = w * wmax
    q = np.floor(scaled + 1e-9).astype(np.int64)
    deficit = wmax - q.sum(1)
    frac = scaled - q
    order = np.argsort(-frac, axis=1, kind="stable")
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(w.shape[1])[None, :].repeat(len(w), 0), axis=1)
    q += (rank < deficit[:, None]).astype(np.int64)
    idx = np.asarray(indices, dtype=np.int64)
    order = np.argsort(-q, axis=1, kind="stable")
    q = np.take_along_axis(q, order, 1)
    idx = np.take_along_axis(idx, order, 1)
    idx = np.where(q > 0, idx, idx[:, :1])
    assert (q.sum(1) == wmax).all() and (q >= 0).all()
    return idx, q


class ChainQuantizer:
    """Closed-loop quantization of motion chunks against decoded parents (spec 11).

    Runs the phases of :mod:`stretchskin.common.chain` in the decoder's order with the decoder's
    functions, so the returned motion is bit for bit what a decoder computes."""

    def __init__(self, parents, pivots, orient_matrices, steps: Steps, has_scale: bool):
        self.parents, self.pivots, self.orient = parents, pivots, orient_matrices
        self.steps, self.has_scale = steps, has_scale

    def __call__(self, motion: Motion, first_frame: int):
        """Integers [n, B, C] and the decoded :class:`Motion` of ``motion``'s frames."""
        st = self.steps
        n, b = motion.frame_count, motion.bone_count
        q = np.zeros((n, b, layout.PLANES[layout.SCALE_AXIS if self.has_scale else layout.SCALE_NONE]),
                     dtype=np.int64)
        g = np.empty((n, b, 4))
        for j in range(b):                                    # rotations, against decoded parents
            p = int(self.parents[j])
            rel = motion.rotations[:, j] if p < 0 else quat_mul(quat_conj(g[:, p]), motion.rotations[:, j])
            q[:, j, 0:3] = self._round(quat_to_rotvec(rel) / st.rotation, "rotation", first_frame, j)
            chain_rotation(g, j, p, local_rotation(q[:, j, 0:3], st.rotation))
        s = None
        if self.has_scale:
            q[:, :, 6:9] = self._round(np.log(motion.scales) / st.scale, "scale", first_frame, None)
            s = scale_factors(q[:, :, 6:9], st.scale)
        a = linear_parts(g, s, self.orient)
        t = np.empty((n, b, 3))
        for j in range(b):                                    # pivots, against decoded parents
            p = int(self.parents[j])
            c = pivot_prediction(t, a, j, p, self.pivots)
            q[:, j, 3:6] = self._round((motion.translations[:, j] - c) / st.translation, "translation", first_frame, j)
            chain_pivot(t, a, j, p, self.pivots, q[:, j, 3:6], st.translation)
        return q, Motion(g, t, s, motion.times)

    @staticmethod
    def _round(x, what, first_frame, bone):
        r = np.rint(x)
        if np.abs(r).max(initial=0) > layout.QMAX:
            bad = np.argwhere(np.abs(r) > layout.QMAX)[0]
            raise InputError(f"{what}: the {what} step is too small for this motion (a quantized value exceeds 2^28)",
                             frame=first_frame + int(bad[0]), bone=bone if bone is not None else int(bad[1]))
        return r.astype(np.int64)
