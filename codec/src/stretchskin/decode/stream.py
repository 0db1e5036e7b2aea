"""STRM and FBLK chunks: stream parameters, block index, quantized values (spec sections 8, 9)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..common.predict import unpredict, unzigzag
from ..container import layout
from ..errors import CorruptError, LimitError, ReservedValueError
from .zstd import decompress_exact


@dataclass(frozen=True)
class StreamHeader:
    frame_count: int
    scale_mode: int
    rotation_step: float
    translation_step: float
    scale_step: float
    block_offsets: np.ndarray   # int64 [K]
    first_frames: np.ndarray    # int64 [K]
    block_frames: np.ndarray    # int64 [K]

    @property
    def plane_count(self) -> int:
        return layout.PLANES[self.scale_mode]

    @property
    def block_count(self) -> int:
        return len(self.block_offsets)

    def block_of(self, frame: int) -> int:
        return int(np.searchsorted(self.first_frames, frame, side="right") - 1)


def parse_strm(payload, offset: int, frame_count: int, limits: layout.Limits) -> StreamHeader:
    n = len(payload)
    head = layout.STRM_HEAD
    if n < head.size:
        raise CorruptError(f"STRM: expected at least {head.size} bytes, found {n}", offset=offset)
    fcount, bcount, mode, reserved, rstep, tstep, sstep = head.unpack(payload[:head.size])
    if fcount != frame_count:
        raise CorruptError(f"STRM: Frame_Count {fcount} differs from META frame_count {frame_count}", offset=offset)
    if not 1 <= bcount <= fcount:
        raise CorruptError(f"STRM: Block_Count must be 1..{fcount}, found {bcount}", offset=offset + 4)
    if n != layout.strm_entry_offset(bcount):
        raise CorruptError(f"STRM: expected {layout.strm_entry_offset(bcount)} bytes for {bcount} blocks, found {n}",
                           offset=offset)
    if mode not in (layout.SCALE_NONE, layout.SCALE_AXIS):
        raise ReservedValueError(f"STRM: Scale_Mode {mode} is not assigned", offset=offset + 8)
    if reserved != b"\0\0\0":
        raise ReservedValueError(f"STRM: Reserved bytes must be 0, found {reserved.hex()}", offset=offset + 9)
    for name, v, at in (("Rotation_Step", rstep, 12), ("Translation_Step", tstep, 20)):
        if not (math.isfinite(v) and v > 0):
            raise CorruptError(f"STRM: {name} must be finite and > 0, found {v}", offset=offset + at)
    if mode == layout.SCALE_AXIS and not (math.isfinite(sstep) and sstep > 0):
        raise CorruptError(f"STRM: Scale_Step must be finite and > 0 with Scale_Mode 1, found {sstep}", offset=offset + 28)
    if mode == layout.SCALE_NONE and sstep != 0:
        raise CorruptError(f"STRM: Scale_Step must be 0 with Scale_Mode 0, found {sstep}", offset=offset + 28)
    ent = np.frombuffer(payload, dtype=np.dtype([("off", "<u8"), ("first", "<u4"), ("n", "<u4")]),
                        count=bcount, offset=head.size)
    offs = ent["off"].astype(np.int64) if ent["off"].max() < (1 << 62) else None
    if offs is None:
        raise CorruptError("STRM: a Block_Offset is beyond any file", offset=offset + head.size)
    first = ent["first"].astype(np.int64)
    count = ent["n"].astype(np.int64)
    hard = layout.HARD_LIMITS.max_block_frames
    if (count < 1).any() or (count > hard).any():
        b = int(np.argmax((count < 1) | (count > hard)))
        raise CorruptError(f"STRM: block {b} has {count[b]} frames, expected 1..{hard}",
                           offset=offset + layout.strm_entry_offset(b) + 12)
    if (count > limits.max_block_frames).any():
        b = int(np.argmax(count > limits.max_block_frames))
        raise LimitError(f"STRM: block {b} has {count[b]} frames, the limit is {limits.max_block_frames}",
                         offset=offset + layout.strm_entry_offset(b) + 12)
    expect_first = np.concatenate([[0], np.cumsum(count)[:-1]])
    if (first != expect_first).any() or int(count.sum()) != fcount:
        b = int(np.argmax(first != expect_first)) if (first != expect_first).any() else bcount - 1
        raise CorruptError(f"STRM: blocks must tile frames 0..{fcount - 1} in order; block {b} starts at {first[b]}",
                           offset=offset + layout.strm_entry_offset(b) + 8)
    if bcount > 1 and (np.diff(offs) <= 0).any():
        raise CorruptError("STRM: Block_Offset values must strictly increase", offset=offset + head.size)
    return StreamHeader(fcount, mode, rstep, tstep, sstep, offs, first, count)


def parse_block(payload, offset: int, header: StreamHeader, block: int, bone_count: int,
                limits: layout.Limits, minor: int) -> np.ndarray:
    """Quantized values of one block as int64 [n, B, C] (after undoing the prediction) of a file
    of Version_Minor ``minor``."""
    h = layout.FBLK_HEAD
    n_bytes = len(payload)
    if n_bytes < h.size:
        raise CorruptError(f"FBLK: expected at least {h.size} bytes, found {n_bytes}", offset=offset)
    first, n, predictor, planes = h.unpack(payload[:h.size])
    if first != header.first_frames[block] or n != header.block_frames[block]:
        raise CorruptError(f"FBLK: block {block} declares frames {first}+{n}, the index says "
                           f"{header.first_frames[block]}+{header.block_frames[block]}", offset=offset, frame=first)
    if predictor not in layout.PREDICTORS:
        raise ReservedValueError(f"FBLK: Predictor {predictor} is not assigned", offset=offset + 8, frame=first)
    if planes != header.plane_count:
        raise CorruptError(f"FBLK: Plane_Count must be {header.plane_count}, found {planes}", offset=offset + 9, frame=first)
    if n_bytes < h.size + planes:
        raise CorruptError("FBLK: payload ends inside the Width table", offset=offset + h.size, frame=first)
    widths = list(payload[h.size:h.size + planes])
    for c, w in enumerate(widths):
        if w not in layout.PLANE_WIDTHS:
            raise CorruptError(f"FBLK: plane {c} has Width {w}, expected 0, 1, 2 or 4", offset=offset + h.size + c, frame=first)
    per_plane = bone_count * n
    data = decompress_exact(payload[h.size + planes:], sum(widths) * per_plane, offset + h.size + planes,
                            f"FBLK {block}", limits, minor)
    q = np.zeros((planes, bone_count, n), dtype=np.int64)
    at = 0
    for c, w in enumerate(widths):
        if w:
            u = np.frombuffer(data, dtype=f"<u{w}", count=per_plane, offset=at).reshape(bone_count, n)
            q[c] = unzigzag(u)
            at += w * per_plane
    q = unpredict(q, predictor, offset, first)
    if header.scale_mode == layout.SCALE_AXIS:
        # "every value of planes 6-8 MUST satisfy |Scale_Step q| <= 64"
        top = np.abs(q[6:9]).max(initial=0)
        if top * header.scale_step > layout.MAX_LOG_SCALE:
            c, j, f = np.unravel_index(int(np.argmax(np.abs(q[6:9]))), q[6:9].shape)
            raise CorruptError(f"FBLK: log-scale {top * header.scale_step:g} is beyond +-{layout.MAX_LOG_SCALE:g}",
                               offset=offset, frame=first + int(f), bone=int(j))
    return np.ascontiguousarray(q.transpose(2, 1, 0))
