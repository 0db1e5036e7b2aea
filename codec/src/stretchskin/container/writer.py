"""Writing archives: quantization (spec section 11) and the chunk layout (sections 2-9).

``encode_archive(rig, motion, ...)`` returns the bytes, ``write_archive(path, ...)`` writes them
atomically (a temporary file beside the target, fsync, rename; removed on any failure,
Ctrl-C and SIGTERM included). ``ArchiveWriter`` takes the motion in chunks of frames so that
memory does not grow with the archive's length (only compressed blocks are kept).

Closed-loop quantization uses the decoder's own per-bone primitives, so that what ``write``
stores decodes to exactly the float64 motion returned by :func:`quantize_motion`.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

import msgpack
import numpy as np
import zstandard

from ..decode.bones import parse_bones
from ..decode.motion import (chain_pivot, chain_rotation, linear_parts, local_rotation,
                             pivot_prediction, scale_factors)
from ..errors import InputError
from ..geometry import quat_conj, quat_mul, quat_to_matrix, quat_to_rotvec
from ..model import Motion, Rig
from . import layout
from .atomic import atomic_output
from .bindpose import EncodedBindPose, bits_for_error, encode_bind_pose

ZSTD_LEVEL = 19
DEFAULT_BLOCK_FRAMES = 32
PRODUCER = "stretchskin 0.1.0"
SQRT3_2 = 0.5 * math.sqrt(3.0)
# Share of the maximum error given to each part (spec section 11).
SPLIT_SCALED = {"bind": 0.25, "rotation": 0.35, "translation": 0.20, "scale": 0.20}
SPLIT_RIGID = {"bind": 0.25, "rotation": 0.45, "translation": 0.30, "scale": 0.0}


def _zstd():
    # Level 19 never uses a window beyond 2^23 bytes (and single-segment frames only up to that),
    # inside the 2^27 bound of spec section 1.
    return zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_content_size=True, write_checksum=False,
                                    write_dict_id=False, threads=0)


def chunk(ctype: bytes, payload: bytes) -> bytes:
    """One chunk: type, length, payload, CRC (spec section 3)."""
    return layout.CHUNK_HEAD.pack(ctype, len(payload)) + payload + layout.CHUNK_CRC.pack(layout.crc32(ctype, payload))


# ---------------------------------------------------------------------------------------------
# quantization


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


def steps_for_error(rig: Rig, max_error: float, max_scale: float | None) -> tuple[Steps, float]:
    """Steps and the bind-pose error share whose sum bound (spec 11) is ``max_error``."""
    if not (math.isfinite(max_error) and max_error > 0):
        raise InputError(f"max_error must be a finite number > 0, got {max_error!r}")
    split = SPLIT_RIGID if max_scale is None else SPLIT_SCALED
    smax = 1.0 if max_scale is None else max(1.0, float(max_scale)) * 1.02
    rho = max(float(influence_radius(rig).max()), 1e-12)
    rot = split["rotation"] * max_error / (SQRT3_2 * smax * rho)
    trans = split["translation"] * max_error / SQRT3_2
    scale = 0.0 if max_scale is None else 2.0 * math.log1p(split["scale"] * max_error / (smax * rho))
    return Steps(rot, trans, scale), split["bind"] * max_error / smax


def error_bound(rig: Rig, steps: Steps, max_scale: float | None) -> float:
    """E_q of spec section 11 for these steps (the decoded scales' maximum as ``max_scale``)."""
    rho = influence_radius(rig)
    smax = 1.0 if max_scale is None else max(1.0, float(max_scale))
    per_bone = (SQRT3_2 * steps.rotation * smax * rho + math.expm1(steps.scale / 2) * smax * rho
                + SQRT3_2 * steps.translation)
    return float(per_bone.max())


def quantize_weights(indices: np.ndarray, values: np.ndarray, weight_size: int = 1):
    """Largest-remainder rounding to integers summing to 255 or 65535 exactly; influences sorted
    by decreasing weight, unused slots given the bone of slot 0 (spec section 7)."""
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


class _ChainQuantizer:
    """Closed-loop quantization of motion chunks against decoded parents (spec 11).

    Mirrors :func:`stretchskin.decode.motion.reconstruct` phase by phase with the same functions,
    so the returned motion is bit for bit what a decoder computes."""

    def __init__(self, parents, pivots, orient_matrices, steps: Steps, has_scale: bool):
        self.parents, self.pivots, self.orient = parents, pivots, orient_matrices
        self.steps, self.has_scale = steps, has_scale

    def __call__(self, motion: Motion, first_frame: int):
        st = self.steps
        n, b = motion.frame_count, motion.bone_count
        q = np.zeros((n, b, 9 if self.has_scale else 6), dtype=np.int64)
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


# ---------------------------------------------------------------------------------------------
# payloads


def _plain(obj):
    """Metadata made msgpack-able and deterministic (numpy scalars and arrays to Python)."""
    if isinstance(obj, dict):
        return {str(k): _plain(obj[k]) for k in sorted(obj, key=str)}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_plain(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, (bool, int, float, str, bytes)):
        return obj
    raise InputError(f"metadata: value {obj!r} of type {type(obj).__name__} cannot be stored")


def meta_payload(rig: Rig, frame_count: int, times: np.ndarray, metadata: dict | None) -> bytes:
    meta = dict(_plain(metadata or {}))
    for key in ("vertex_count", "face_count", "bone_count", "frame_count", "dt", "t0", "times"):
        meta.pop(key, None)
    meta.setdefault("producer", PRODUCER)
    meta.update(vertex_count=rig.vertex_count, face_count=rig.face_count, bone_count=rig.bone_count,
                frame_count=int(frame_count))
    times = np.asarray(times, dtype=np.float64)
    dt = float(times[-1] - times[0]) / (len(times) - 1) if len(times) > 1 else 1.0
    uniform = len(times) == 1 or (dt > 0 and np.allclose(times, times[0] + dt * np.arange(len(times)),
                                                         rtol=0, atol=1e-9 * max(1.0, abs(dt))))
    if uniform:
        meta.update(dt=dt, t0=float(times[0]))
    else:
        meta["times"] = [float(x) for x in times]
    return msgpack.packb({k: meta[k] for k in sorted(meta)}, use_bin_type=True)


def bone_payload(rig: Rig) -> bytes:
    rec = np.zeros(rig.bone_count, dtype=np.dtype([("parent", "<i4"), ("pivot", "<f4", 3), ("ori", "<f4", 4)]))
    rec["parent"] = rig.parents
    rec["pivot"] = rig.pivots
    rec["ori"] = rig.orientations
    return struct.pack("<I", rig.bone_count) + rec.tobytes()


def skin_payload(rig: Rig, storage_order: np.ndarray, weight_size: int) -> bytes:
    idx, q = quantize_weights(rig.weight_indices, rig.weight_values, weight_size)
    isz = 1 if rig.bone_count <= 256 else 2
    k = rig.influences
    head = layout.SKIN_HEAD.pack(k, isz, weight_size, 0)
    planes = (np.ascontiguousarray(idx[storage_order].T).astype(f"<u{isz}").tobytes()
              + np.ascontiguousarray(q[storage_order].T).astype(f"<u{weight_size}").tobytes())
    return head + _zstd().compress(planes)


def _zigzag(x: np.ndarray) -> np.ndarray:
    return ((x << 1) ^ (x >> 63)).astype(np.uint64)


def _residuals(q: np.ndarray, predictor: int) -> np.ndarray:
    """Prediction residuals along the last (frame) axis (spec section 9)."""
    x = q.copy()
    if predictor >= 1 and q.shape[-1] > 1:
        x[..., 1:] = q[..., 1:] - q[..., :-1]
    if predictor == 2 and q.shape[-1] > 2:
        x[..., 2:] = q[..., 2:] - 2 * q[..., 1:-1] + q[..., :-2]
    return x


def block_payload(q: np.ndarray, first_frame: int) -> bytes:
    """FBLK payload for the integers [n, B, C] of one block; the smallest of the predictors."""
    n, b, c = q.shape
    planes_q = q.transpose(2, 1, 0)                           # C, B, n
    best = None
    for predictor in layout.PREDICTORS:
        u = _zigzag(_residuals(planes_q, predictor))
        widths, data = [], []
        for plane in u:
            top = int(plane.max(initial=0))
            w = 0 if top == 0 else 1 if top < 1 << 8 else 2 if top < 1 << 16 else 4
            widths.append(w)
            if w:
                data.append(np.ascontiguousarray(plane).astype(f"<u{w}").tobytes())
        payload = (layout.FBLK_HEAD.pack(first_frame, n, predictor, c) + bytes(widths)
                   + _zstd().compress(b"".join(data)))
        if best is None or len(payload) < len(best):
            best = payload
    return best


# ---------------------------------------------------------------------------------------------
# writer


class ArchiveWriter:
    """Incremental writer: ``add(motion_chunk)`` as many times as needed, then ``finish()``.

    Only the compressed blocks are kept in memory. ``decoded`` motions are returned by ``add``
    so a caller can measure the quantized result without decoding the file.
    """

    def __init__(self, rig: Rig, steps: Steps, *, has_scale: bool, metadata: dict | None = None,
                 block_frames: int = DEFAULT_BLOCK_FRAMES, weight_bits: int = 8,
                 bind_pose: EncodedBindPose | None = None, bind_bits: int = 14):
        if not isinstance(block_frames, int) or not 1 <= block_frames <= layout.HARD_LIMITS.max_block_frames:
            raise InputError(f"block_frames must be an integer in 1..65536, got {block_frames!r}")
        if weight_bits not in (8, 16):
            raise InputError(f"weight_bits must be 8 or 16, got {weight_bits!r}")
        if has_scale and steps.scale <= 0:
            raise InputError("scale_step must be > 0 for a motion with scales")
        if bind_pose is None:
            bind_pose = encode_bind_pose(rig.vertices, rig.faces, bind_bits)
        if not np.array_equal(bind_pose.vertices, rig.vertices):
            rig = Rig(bind_pose.vertices, bind_pose.faces, rig.parents, rig.pivots, rig.orientations,
                      rig.weight_indices, rig.weight_values)
        else:
            rig = Rig(rig.vertices, bind_pose.faces, rig.parents, rig.pivots, rig.orientations,
                      rig.weight_indices, rig.weight_values)
        self.rig, self.steps, self.has_scale = rig, steps, has_scale
        self.metadata, self.block_frames = metadata, block_frames
        self._bind = bind_pose
        self._bone = bone_payload(rig)
        self._skin = skin_payload(rig, bind_pose.storage_order, weight_bits // 8)
        parents, pivots, ori = parse_bones(memoryview(self._bone), 0, rig.bone_count)   # as a decoder sees them
        self._quantize = _ChainQuantizer(parents, pivots, quat_to_matrix(ori), steps, has_scale)
        self._blocks, self._firsts, self._counts = [], [], []
        self._pending = None
        self._times = []
        self.frame_count = 0

    def add(self, motion: Motion) -> Motion:
        """Quantize and store frames; returns their decoded motion."""
        if motion.bone_count != self.rig.bone_count:
            raise InputError(f"motion has {motion.bone_count} bones, the rig {self.rig.bone_count}")
        if (motion.scales is not None) != self.has_scale:
            raise InputError("every motion chunk must have scales, or none may")
        if self._times and motion.times[0] <= self._times[-1][-1]:
            raise InputError(f"times must increase across chunks: {motion.times[0]} after {self._times[-1][-1]}",
                             frame=self.frame_count)
        q, decoded = self._quantize(motion, self.frame_count)
        self._times.append(np.asarray(motion.times))
        if self._pending is not None:
            q = np.concatenate([self._pending, q])
        start = 0
        while len(q) - start >= self.block_frames:
            self._emit(q[start:start + self.block_frames])
            start += self.block_frames
        self._pending = q[start:] if start < len(q) else None
        self.frame_count += motion.frame_count
        if self.frame_count > layout.HARD_LIMITS.max_frames:
            raise InputError(f"more than {layout.HARD_LIMITS.max_frames} frames")
        return decoded

    def _emit(self, q):
        first = sum(self._counts)
        self._blocks.append(block_payload(q, first))
        self._firsts.append(first)
        self._counts.append(len(q))

    def finish(self) -> bytes:
        """The whole archive."""
        if self._pending is not None:
            self._emit(self._pending)
            self._pending = None
        if not self._blocks:
            raise InputError("an archive needs at least 1 frame")
        times = np.concatenate(self._times)
        head = layout.SIGNATURE + layout.HEADER.pack(layout.VERSION_MAJOR, layout.VERSION_MINOR, 0)
        fixed = (chunk(layout.META, meta_payload(self.rig, self.frame_count, times, self.metadata))
                 + chunk(layout.BIND, self._bind.payload) + chunk(layout.BONE, self._bone)
                 + chunk(layout.SKIN, self._skin))
        strm_size = layout.CHUNK_OVERHEAD + layout.STRM_HEAD.size + layout.STRM_ENTRY.size * len(self._blocks)
        offset = len(head) + len(fixed) + strm_size
        entries = []
        for payload, first, count in zip(self._blocks, self._firsts, self._counts):
            entries.append(layout.STRM_ENTRY.pack(offset, first, count))
            offset += layout.CHUNK_OVERHEAD + len(payload)
        mode = layout.SCALE_AXIS if self.has_scale else layout.SCALE_NONE
        strm = layout.STRM_HEAD.pack(self.frame_count, len(self._blocks), mode, b"\0\0\0", self.steps.rotation,
                                     self.steps.translation, self.steps.scale if self.has_scale else 0.0)
        parts = [head, fixed, chunk(layout.STRM, strm + b"".join(entries))]
        parts += [chunk(layout.FBLK, p) for p in self._blocks]
        parts.append(chunk(layout.SEND, b""))
        return b"".join(parts)


def _resolve_steps(rig, motion_scale_max, has_scale, max_error, rotation_step, translation_step, scale_step,
                   bind_bits, bind_pose):
    explicit = [rotation_step, translation_step] + ([scale_step] if has_scale else [])
    if all(v is not None for v in explicit) and max_error is None:
        steps = Steps(float(rotation_step), float(translation_step), float(scale_step) if has_scale else 0.0)
        return steps, (bind_bits if bind_bits is not None else 14)
    if any(v is not None for v in explicit) and max_error is None:
        raise InputError("give max_error, or all of rotation_step, translation_step (and scale_step with scales)")
    if max_error is None:
        v = rig.vertices.astype(np.float64)
        max_error = 1e-3 * float(np.linalg.norm(v.max(0) - v.min(0)))
    steps, bind_error = steps_for_error(rig, float(max_error), motion_scale_max if has_scale else None)
    steps = Steps(rotation_step or steps.rotation, translation_step or steps.translation,
                  (scale_step or steps.scale) if has_scale else 0.0)
    if bind_bits is None and bind_pose is None:
        bind_bits = bits_for_error(rig.vertices, bind_error)
    return steps, bind_bits


def encode_archive(rig: Rig, motion: Motion, metadata: dict | None = None, *, max_error: float | None = None,
                   rotation_step: float | None = None, translation_step: float | None = None,
                   scale_step: float | None = None, block_frames: int = DEFAULT_BLOCK_FRAMES,
                   weight_bits: int = 8, bind_pose: EncodedBindPose | None = None,
                   bind_bits: int | None = None) -> bytes:
    """Quantize ``motion`` for ``rig`` and return the archive's bytes.

    Quantization: either ``max_error`` (scene units; the most that quantization may add to any
    vertex, split as in spec section 11; default 1e-3 of the rest pose's bbox diagonal), or
    explicit ``rotation_step`` (rad), ``translation_step`` (scene units) and ``scale_step`` (log).
    """
    if not isinstance(rig, Rig) or not isinstance(motion, Motion):
        raise InputError("expected a Rig and a Motion")
    if motion.bone_count != rig.bone_count:
        raise InputError(f"motion has {motion.bone_count} bones, the rig {rig.bone_count}")
    has_scale = motion.scales is not None
    smax = float(motion.scales.max()) if has_scale else None
    steps, bits = _resolve_steps(rig, smax, has_scale, max_error, rotation_step, translation_step, scale_step,
                                 bind_bits, bind_pose)
    w = ArchiveWriter(rig, steps, has_scale=has_scale, metadata=metadata, block_frames=block_frames,
                      weight_bits=weight_bits, bind_pose=bind_pose, bind_bits=bits or 14)
    w.add(motion)
    return w.finish()


def quantize_motion(rig: Rig, motion: Motion, **quantization) -> Motion:
    """The motion exactly as an archive written with these options decodes it."""
    has_scale = motion.scales is not None
    smax = float(motion.scales.max()) if has_scale else None
    steps, bits = _resolve_steps(rig, smax, has_scale, quantization.get("max_error"),
                                 quantization.get("rotation_step"), quantization.get("translation_step"),
                                 quantization.get("scale_step"), quantization.get("bind_bits"),
                                 quantization.get("bind_pose"))
    bone = bone_payload(rig)
    parents, pivots, ori = parse_bones(memoryview(bone), 0, rig.bone_count)
    return _ChainQuantizer(parents, pivots, quat_to_matrix(ori), steps, has_scale)(motion, 0)[1]


def write_archive(path, rig: Rig, motion: Motion, metadata: dict | None = None, **quantization) -> Path:
    """Encode and write atomically; returns the path. Options as :func:`encode_archive`.

    The temporary file exists from the start of the encode, so that an interruption at any point
    (an exception in a stage, a full disk, Ctrl-C, SIGTERM) is cleaned up the same way."""
    with atomic_output(path) as f:
        f.write(encode_archive(rig, motion, metadata, **quantization))
    return Path(path)
