"""Chunk payloads of the encoder: META, BONE, SKIN, the STRM head and FBLK (spec sections 4, 6-9).

Takes the rig, the metadata and the quantized integers; gives the payload bytes. The block coder
tries every predictor of :mod:`stretchskin.common.predict` and keeps the smallest payload.
"""
from __future__ import annotations

import struct
from pathlib import Path

import msgpack
import numpy as np

from .._version import __version__
from ..common.predict import residuals, zigzag
from ..container import layout
from ..container.chunks import zstd_compressor
from ..errors import InputError
from ..model import Rig
from .quantize import Steps, quantize_weights

PRODUCER = f"stretchskin {__version__}"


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
    """META (spec 4): the caller's metadata, the counts, and ``dt``/``t0`` when the times are
    uniform, else ``times``."""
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
    """BONE (spec 6): the count, then parent, pivot and orientation per bone."""
    rec = np.zeros(rig.bone_count, dtype=np.dtype([("parent", "<i4"), ("pivot", "<f4", 3), ("ori", "<f4", 4)]))
    rec["parent"] = rig.parents
    rec["pivot"] = rig.pivots
    rec["ori"] = rig.orientations
    return struct.pack("<I", rig.bone_count) + rec.tobytes()


def skin_payload(rig: Rig, storage_order: np.ndarray, weight_size: int) -> bytes:
    """SKIN (spec 7): K index planes then K weight planes, in storage order, zstd-coded."""
    return weights_payload(rig.weight_indices, rig.weight_values, rig.bone_count, weight_size, storage_order)


def weights_payload(indices, values, bone_count: int, weight_size: int, storage_order=None) -> bytes:
    """A SKIN payload (spec 7) of the weights [P, K] of P points, in ``storage_order`` (default:
    their own order, as a particle group's Weights field holds them, spec 16.1)."""
    idx, q = quantize_weights(indices, values, weight_size)
    order = np.arange(len(idx)) if storage_order is None else storage_order
    isz = 1 if bone_count <= layout.MAX_U8_BONES else 2
    head = layout.SKIN_HEAD.pack(idx.shape[1], isz, weight_size, 0)
    planes = (np.ascontiguousarray(idx[order].T).astype(f"<u{isz}").tobytes()
              + np.ascontiguousarray(q[order].T).astype(f"<u{weight_size}").tobytes())
    return head + zstd_compressor().compress(planes)


def strm_head(frame_count: int, block_count: int, steps: Steps, has_scale: bool) -> bytes:
    """The fixed part of STRM (spec 8); the block index follows it."""
    mode = layout.SCALE_AXIS if has_scale else layout.SCALE_NONE
    return layout.STRM_HEAD.pack(frame_count, block_count, mode, b"\0\0\0", steps.rotation, steps.translation,
                                 steps.scale if has_scale else 0.0)


def rsdl_payload(max_error: float) -> bytes:
    """RSDL (spec 15.1): the bound the residual layer promises."""
    return layout.RSDL_PAYLOAD.pack(float(max_error), bytes(8))


def plane_width(top: int) -> int:
    """The narrowest of :data:`layout.PLANE_WIDTHS` that holds ``top``."""
    return next(w for w in layout.PLANE_WIDTHS if top < 1 << (8 * w))


def block_payload(q: np.ndarray, first_frame: int) -> bytes:
    """FBLK payload for the integers [n, B, C] of one block; the smallest of the predictors."""
    n, b, c = q.shape
    planes_q = q.transpose(2, 1, 0)                           # C, B, n
    best = None
    for predictor in layout.PREDICTORS:
        u = zigzag(residuals(planes_q, predictor))
        widths, data = [], []
        for plane in u:
            w = plane_width(int(plane.max(initial=0)))
            widths.append(w)
            if w:
                data.append(np.ascontiguousarray(plane).astype(f"<u{w}").tobytes())
        payload = (layout.FBLK_HEAD.pack(first_frame, n, predictor, c) + bytes(widths)
                   + zstd_compressor().compress(b"".join(data)))
        if best is None or len(payload) < len(best):
            best = payload
    return best
