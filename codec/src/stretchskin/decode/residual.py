"""RSDL and RBLK chunks: the residual layer (spec section 15).

``parse_rsdl`` gives the bound the file promises; ``parse_rblk`` gives one block's step and its
integers ``q`` [n, 3, N] (frame, coordinate, vertex in storage order: the layout the decoder adds
to its prediction), after undoing the spatial and the temporal prediction with
:mod:`stretchskin.common.predict`; ``stream_rblk`` gives the same integers for a range of frames
of a block too large to decompress whole, reading its zstd frame in slices.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..common.predict import unpredict, unpredict_frames, unspatial_frames, unzigzag
from ..container import layout
from ..errors import CorruptError, ReservedValueError
from . import stream
from .zstd import decompress_exact
from .zstd_stream import FrameReader, check_frame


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


@dataclass(frozen=True)
class ResidualHead:
    """The fields of an RBLK payload before its zstd frame (spec 15.2)."""

    first: int
    frames: int
    step: float
    predictor: int
    spatial: int
    widths: tuple[int, int, int]

    @property
    def dtype(self):
        """int32 holds every partial sum that the checks of steps 2 and 3 can meet when values
        have at most 2 bytes (see common.predict); 4-byte values take int64."""
        return np.int32 if max(self.widths) <= 2 else np.int64


def _rblk_head(head, length: int, offset: int, first_frame: int, frame_count: int, max_error: float) -> ResidualHead:
    """Check the fields before the zstd frame (``head``: at least the payload's first 24 bytes,
    or all of it; ``length``: the payload's length)."""
    h = layout.RBLK_HEAD
    if length < h.size:
        raise CorruptError(f"RBLK: expected at least {h.size} bytes, found {length}", offset=offset)
    first, n, step, predictor, spatial, widths, reserved = h.unpack(head[:h.size])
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
    return ResidualHead(first, n, step, predictor, spatial, tuple(widths))


def parse_rblk(payload, offset: int, first_frame: int, frame_count: int, vertex_count: int, max_error: float,
               limits: layout.Limits, minor: int) -> tuple[float, np.ndarray]:
    """(Step, q int32 or int64 [n, 3, N]) of one RBLK payload (spec 15.2) of a file of
    Version_Minor ``minor``, every constraint checked."""
    head = _rblk_head(payload, len(payload), offset, first_frame, frame_count, max_error)
    n, widths, first = head.frames, head.widths, head.first
    per_plane = vertex_count * n
    at = layout.RBLK_HEAD.size
    data = decompress_exact(payload[at:], sum(widths) * per_plane, offset + at, f"RBLK at frame {first}",
                            limits, minor)
    dtype = head.dtype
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
    predictor = head.predictor
    return head.step, unpredict_frames(unspatial_frames(y, head.spatial, offset, first, predictor), predictor, offset,
                                       first)


def stream_rblk(src, offset: int, length: int, first_frame: int, frame_count: int, vertex_count: int,
                max_error: float, limits: layout.Limits, minor: int, lo: int, hi: int) -> tuple[float, np.ndarray]:
    """(Step, frames ``lo:hi`` of :func:`parse_rblk`'s q, bit for bit) for the payload of ``length``
    bytes at file offset ``offset`` of ``src`` (its CRC already checked), decoded in
    slices of whole vertices, about :data:`stream.SLICE_VALUES` values each: every value is checked as
    :func:`parse_rblk` checks it, only frames ``lo:hi`` are kept. The byte planes of a plane lie
    ``N n`` bytes apart in the frame, so each has its own decompressor, advanced to its start
    and read in lockstep with the others; Spatial 1 carries the previous vertex's row of ``n``
    values from one slice to the next."""
    at = layout.RBLK_HEAD.size
    head = _rblk_head(bytes(src.read(offset, min(length, at))), length, offset, first_frame, frame_count, max_error)
    n, first = head.frames, head.first
    per_plane = vertex_count * n
    expected, where = sum(head.widths) * per_plane, f"RBLK at frame {first}"
    check_frame(src, offset + at, length - at, expected, where, limits, minor)

    def reader(skip):
        r = FrameReader(src, offset + at, length - at, expected, where)
        r.skip(skip)
        return r

    out = np.zeros((hi - lo, 3, vertex_count), dtype=head.dtype)
    rows = max(1, stream.SLICE_VALUES // n)
    done, last = 0, None                       # byte planes before plane c; the reader at the frame's end
    for c, w in enumerate(head.widths):
        if not w:
            continue
        readers = [reader((done + k) * per_plane) for k in range(w)]
        carry = np.zeros(n, dtype=np.int64)        # y of the previous vertex (spatial running sum)
        for e in range(0, vertex_count, rows):
            k = min(rows, vertex_count - e)
            u = np.zeros((k, n), dtype=np.int64)
            for b, r in enumerate(readers):
                u |= np.frombuffer(r.read(k * n), dtype=np.uint8).reshape(k, n).astype(np.int64) << (8 * b)
            y = unzigzag(u)
            if head.spatial == layout.SPATIAL_PREVIOUS:
                y[0] += carry
                np.cumsum(y, axis=0, out=y)
                carry = y[-1].copy()
                # step 2's bound; with Predictor 0 the values are q, whose own check covers it
                if head.predictor != layout.PREDICTOR_NONE and np.abs(y).max() > layout.RESIDUAL_SUM_MAX:
                    v, f = np.unravel_index(int(np.argmax(np.abs(y) > layout.RESIDUAL_SUM_MAX)), y.shape)
                    raise CorruptError(f"RBLK: plane {c}: a running sum over the vertices reaches {int(y[v, f])}, "
                                       "beyond 2^30", offset=offset, frame=first + int(f))
            q = unpredict(y[None], head.predictor, offset, first, "RBLK", plane=c, element=e)[0]
            out[:, c, e:e + k] = q[:, lo:hi].T
        done += w
        last = readers[-1]
    if last is None:                           # no plane has bytes: the frame is read for its checksum
        last = reader(0)
    last.finish()
    return head.step, out
