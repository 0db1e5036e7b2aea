"""RSDL and RBLK chunks: the residual layer (spec section 15).

``parse_rsdl`` gives the bound the file promises; ``parse_rblk`` gives one block's step and its
integers ``q`` [n, 3, N] (frame, coordinate, vertex in storage order: the layout the decoder adds
to its prediction), after undoing the spatial and the temporal prediction with
:mod:`stretchskin.common.predict`.
"""
from __future__ import annotations

import math

import numpy as np

from ..common.predict import unpredict_frames, unspatial_frames, unzigzag
from ..container import layout
from ..errors import CorruptError, ReservedValueError
from .zstd import decompress_exact


def parse_rsdl(payload, offset: int) -> float:
    """Max_Error of spec 15.1, checked."""
    if len(payload) != layout.RSDL_PAYLOAD.size:
        raise CorruptError(f"RSDL: expected {layout.RSDL_PAYLOAD.size} bytes, found {len(payload)}", offset=offset)
    max_error, reserved = layout.RSDL_PAYLOAD.unpack(payload)
    # "Max_Error: finite, > 0 and at most 2^48"
    if not (math.isfinite(max_error) and 0 < max_error <= layout.MAX_MAGNITUDE):
        raise CorruptError(f"RSDL: Max_Error must be finite, > 0 and at most 2^48, found {max_error!r}", offset=offset)
    if reserved != bytes(len(reserved)):
        raise ReservedValueError(f"RSDL: Reserved bytes must be 0, found {reserved.hex()}", offset=offset + 8)
    return max_error


def parse_rblk(payload, offset: int, first_frame: int, frame_count: int, vertex_count: int, max_error: float,
               limits: layout.Limits, minor: int) -> tuple[float, np.ndarray]:
    """(Step, q int32 or int64 [n, 3, N]) of one RBLK payload (spec 15.2) of a file of
    Version_Minor ``minor``, every constraint checked."""
    h = layout.RBLK_HEAD
    if len(payload) < h.size:
        raise CorruptError(f"RBLK: expected at least {h.size} bytes, found {len(payload)}", offset=offset)
    first, n, step, predictor, spatial, widths, reserved = h.unpack(payload[:h.size])
    # "First_Frame MUST equal that of the FBLK it follows", "Block_Frames ... MUST equal"
    if first != first_frame or n != frame_count:
        raise CorruptError(f"RBLK: declares frames {first}+{n}, its FBLK {first_frame}+{frame_count}",
                           offset=offset, frame=first_frame)
    # "Step: finite, > 0, and Step / 2 <= Max_Error"
    if not (math.isfinite(step) and step > 0 and step / 2 <= max_error):
        raise CorruptError(f"RBLK: Step must be finite, > 0 and at most 2 Max_Error = {2 * max_error!r}, "
                           f"found {step!r}", offset=offset + 8, frame=first)
    if predictor not in layout.PREDICTORS:
        raise ReservedValueError(f"RBLK: Predictor {predictor} is not assigned", offset=offset + 16, frame=first)
    if spatial not in layout.SPATIALS:
        raise ReservedValueError(f"RBLK: Spatial {spatial} is not assigned", offset=offset + 17, frame=first)
    for c, w in enumerate(widths):
        if w not in layout.PLANE_WIDTHS:
            raise CorruptError(f"RBLK: plane {c} has Width {w}, expected 0, 1, 2 or 4", offset=offset + 18 + c,
                               frame=first)
    if reserved != bytes(len(reserved)):
        raise ReservedValueError(f"RBLK: Reserved bytes must be 0, found {reserved.hex()}", offset=offset + 21,
                                 frame=first)
    per_plane = vertex_count * n
    data = decompress_exact(payload[h.size:], sum(widths) * per_plane, offset + h.size, f"RBLK at frame {first}",
                            limits, minor)
    # int32 holds every partial sum that the checks of steps 2 and 3 can meet when values have
    # at most 2 bytes (see common.predict); 4-byte values take int64
    dtype = np.int32 if max(widths) <= 2 else np.int64
    y = (np.empty if all(widths) else np.zeros)((n, 3, vertex_count), dtype=dtype)   # frame-major, storage order
    at = 0
    for c, w in enumerate(widths):
        if w:
            # "Width[c] byte planes of N n bytes each: byte plane k holds byte k of every element",
            # element e n + f; a plane is decoded vertex-major and written frame-major into y
            planes = np.frombuffer(data, dtype=np.uint8, count=w * per_plane, offset=at).reshape(w, vertex_count, n)
            if w <= 2:
                # zigzag^-1 in the values' own width: (u >> 1) XOR -(u AND 1) wraps to the signed value
                utype = np.uint8 if w == 1 else np.uint16
                u = planes[0] if w == 1 else planes[0].astype(utype) | (planes[1].astype(utype) << 8)
                y[:, c, :] = ((u >> 1) ^ (0 - (u & 1)).astype(utype)).view(f"i{w}").T
            else:
                u = planes[0].T.astype(dtype)
                for k in range(1, w):
                    u |= planes[k].T.astype(dtype) << (8 * k)
                y[:, c, :] = unzigzag(u, dtype)
            at += w * per_plane
    return step, unpredict_frames(unspatial_frames(y, spatial, offset, first, predictor), predictor, offset, first)

