"""STRM and FBLK chunks: stream parameters, block index, quantized values (spec sections 8, 9).

``parse_block`` decodes a whole FBLK payload; ``stream_block`` gives the same values for a range
of frames of a block too large to decompress whole, reading its zstd frame in slices.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..common.predict import unpredict, unzigzag
from ..container import layout
from ..errors import CorruptError, LimitError, ReservedValueError
from .zstd import decompress_exact
from .zstd_stream import FrameReader, check_frame

#: Values a streamed block decodes at a time (whole bones, at least one): int64 temporaries of
#: a few MiB whatever the block's size.
SLICE_VALUES = 1 << 18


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


@dataclass(frozen=True)
class BlockHead:
    """The fields of an FBLK payload before its zstd frame (spec section 9)."""

    first: int
    frames: int
    predictor: int
    widths: tuple[int, ...]

    @property
    def data_at(self) -> int:
        """Where the zstd frame starts in the payload."""
        return layout.FBLK_HEAD.size + len(self.widths)


def _block_head(head, length: int, offset: int, header: StreamHeader, block: int) -> BlockHead:
    """Check the fields before the zstd frame; ``head`` holds at least the payload's first
    ``FBLK_HEAD.size + Plane_Count`` bytes (or all of it), ``length`` is the payload's length."""
    h = layout.FBLK_HEAD
    if length < h.size:
        raise CorruptError(f"FBLK: expected at least {h.size} bytes, found {length}", offset=offset)
    first, n, predictor, planes = h.unpack(head[:h.size])
    if first != header.first_frames[block] or n != header.block_frames[block]:
        raise CorruptError(f"FBLK: block {block} declares frames {first}+{n}, the index says "
                           f"{header.first_frames[block]}+{header.block_frames[block]}", offset=offset, frame=first)
    if predictor not in layout.PREDICTORS:
        raise ReservedValueError(f"FBLK: Predictor {predictor} is not assigned", offset=offset + 8, frame=first)
    if planes != header.plane_count:
        raise CorruptError(f"FBLK: Plane_Count must be {header.plane_count}, found {planes}", offset=offset + 9, frame=first)
    if length < h.size + planes:
        raise CorruptError("FBLK: payload ends inside the Width table", offset=offset + h.size, frame=first)
    widths = tuple(head[h.size:h.size + planes])
    for c, w in enumerate(widths):
        if w not in layout.PLANE_WIDTHS:
            raise CorruptError(f"FBLK: plane {c} has Width {w}, expected 0, 1, 2 or 4", offset=offset + h.size + c, frame=first)
    return BlockHead(first, n, predictor, widths)


def _values(read, rows: int, head: BlockHead, header: StreamHeader, bone_count: int, offset: int,
            lo: int, hi: int) -> np.ndarray:
    """Frames ``lo:hi`` of the block's values, int64 [hi - lo, B, C], from ``read(k)`` giving the
    next ``k`` decompressed bytes. Planes are read ``rows`` bones at a time (a bone's values are
    contiguous, so its prediction needs nothing from the rows before) and every value is checked."""
    n = head.frames
    out = np.zeros((len(head.widths), bone_count, hi - lo), dtype=np.int64)
    for c, w in enumerate(head.widths):
        if not w:
            continue
        for j in range(0, bone_count, rows):
            k = min(rows, bone_count - j)
            u = np.frombuffer(read(w * k * n), dtype=f"<u{w}").reshape(1, k, n)
            q = unpredict(unzigzag(u), head.predictor, offset, head.first, plane=c, element=j)[0]
            if c >= layout.PLANES[layout.SCALE_NONE]:
                # "every value of planes 6-8 MUST satisfy |Scale_Step q| <= 64"
                top = np.abs(q).max(initial=0)
                if top * header.scale_step > layout.MAX_LOG_SCALE:
                    b, f = np.unravel_index(int(np.argmax(np.abs(q))), q.shape)
                    raise CorruptError(f"FBLK: log-scale {top * header.scale_step:g} is beyond +-{layout.MAX_LOG_SCALE:g}",
                                       offset=offset, frame=head.first + int(f), bone=j + int(b))
            out[c, j:j + k] = q[:, lo:hi]
    return np.ascontiguousarray(out.transpose(2, 1, 0))


def _expected(head: BlockHead, bone_count: int) -> int:
    """Spec 9: Data "decompresses to exactly sum_c Width[c] B n bytes"."""
    return sum(head.widths) * bone_count * head.frames


def parse_block(payload, offset: int, header: StreamHeader, block: int, bone_count: int,
                limits: layout.Limits, minor: int) -> np.ndarray:
    """Quantized values of one block as int64 [n, B, C] (after undoing the prediction) of a file
    of Version_Minor ``minor``, from its whole (CRC-checked) payload."""
    head = _block_head(payload, len(payload), offset, header, block)
    at = head.data_at
    data = memoryview(decompress_exact(payload[at:], _expected(head, bone_count), offset + at, f"FBLK {block}",
                                       limits, minor))
    position = 0

    def read(k):
        nonlocal position
        position += k
        return data[position - k:position]

    return _values(read, bone_count, head, header, bone_count, offset, 0, head.frames)


def stream_block(src, offset: int, length: int, header: StreamHeader, block: int, bone_count: int,
                 limits: layout.Limits, minor: int, lo: int, hi: int) -> np.ndarray:
    """Frames ``lo:hi`` of :func:`parse_block`'s result, bit for bit, for the payload of
    ``length`` bytes at file offset ``offset`` of ``src`` (its CRC already checked), its zstd
    frame decompressed in slices of about :data:`SLICE_VALUES` values: every value is checked as
    :func:`parse_block` checks it, only frames ``lo:hi`` are kept."""
    head = _block_head(bytes(src.read(offset, min(length, layout.FBLK_HEAD.size + header.plane_count))), length,
                       offset, header, block)
    at = head.data_at
    expected, where = _expected(head, bone_count), f"FBLK {block}"
    check_frame(src, offset + at, length - at, expected, where, limits, minor)
    reader = FrameReader(src, offset + at, length - at, expected, where)
    q = _values(reader.read, max(1, SLICE_VALUES // head.frames), head, header, bone_count, offset, lo, hi)
    reader.finish()
    return q
