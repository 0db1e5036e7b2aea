"""One zstd frame, checked against the size the structure implies (spec section 1).

:func:`frame_header` reads and checks a frame's header (RFC 8878 section 3.1.1) in the order of
spec section 1, before anything is decompressed; :func:`decompress_exact` then decompresses the
frame and checks that it fills its field. A streaming decoder calls :func:`frame_header` itself.
"""
from __future__ import annotations

from dataclasses import dataclass

import zstandard

from ..container import layout
from ..errors import CorruptError, LimitError

_DCTX = zstandard.ZstdDecompressor()
_MAGIC = b"\x28\xb5\x2f\xfd"
_FCS_BYTES = (0, 2, 4, 8)                       # by Frame_Content_Size_Flag (0: 1 byte if single-segment)
_DICT_ID_BYTES = (0, 1, 2, 4)                   # by Dictionary_ID_Flag


@dataclass(frozen=True)
class FrameHeader:
    """What a decoder needs of one frame header."""

    content_size: int
    window_size: int
    has_checksum: bool
    size: int                                   # bytes of the header, magic included


def _parse(data, offset: int, where: str) -> FrameHeader:
    """The header fields, or CORRUPT when the payload does not start with a header as spec
    section 1 requires (magic, reserved bit, dictionary, Frame_Content_Size present)."""
    def fail(what, at=0):
        raise CorruptError(f"{where}: expected a zstd frame header, {what}", offset=offset + at)
    if len(data) < 5:
        fail(f"the payload has {len(data)} bytes")
    if bytes(data[:4]) != _MAGIC:
        fail(f"found magic {bytes(data[:4]).hex()} (a zstd frame starts 28b52ffd)")
    fhd = data[4]
    fcs_flag, single, reserved, checksum, dict_flag = fhd >> 6, fhd >> 5 & 1, fhd >> 3 & 1, fhd >> 2 & 1, fhd & 3
    if reserved:
        fail("the reserved bit of the Frame_Header_Descriptor is set", 4)
    if fcs_flag == 0 and not single:
        fail("the header has no Frame_Content_Size", 4)
    fcs_bytes = _FCS_BYTES[fcs_flag] or 1
    size = 5 + (not single) + _DICT_ID_BYTES[dict_flag] + fcs_bytes
    if len(data) < size:
        fail(f"the header needs {size} bytes, the payload has {len(data)}")
    at = 5
    window = 0
    if not single:
        exponent, mantissa = data[at] >> 3, data[at] & 7
        base = 1 << (10 + exponent)
        window = base + (base >> 3) * mantissa
        at += 1
    dict_id = int.from_bytes(data[at:at + _DICT_ID_BYTES[dict_flag]], "little")
    if dict_id:
        fail(f"the frame names dictionary {dict_id} (a stretchskin frame uses none)", at)
    at += _DICT_ID_BYTES[dict_flag]
    content_size = int.from_bytes(data[at:at + fcs_bytes], "little") + (256 if fcs_flag == 1 else 0)
    # "for a single-segment frame, its Frame_Content_Size" is its Window_Size
    return FrameHeader(content_size, content_size if single else window, bool(checksum), size)


def frame_header(data, expected: int, offset: int, where: str, limits: layout.Limits, minor: int) -> FrameHeader:
    """Check the header of the zstd frame at the start of ``data`` (the field holding it, at file
    offset ``offset``) that must decompress to ``expected`` bytes, in a file of Version_Minor
    ``minor``: spec section 1, steps 1-5."""
    if expected > limits.max_decompressed:
        raise LimitError(f"{where}: {expected} decompressed bytes exceed the limit {limits.max_decompressed}",
                         offset=offset)
    head = _parse(data, offset, where)
    if head.content_size != expected:
        raise CorruptError(f"{where}: the zstd frame declares {head.content_size} bytes, expected {expected}",
                           offset=offset)
    if head.window_size > layout.MAX_ZSTD_WINDOW:
        raise LimitError(f"{where}: the zstd frame's Window_Size {head.window_size} exceeds "
                         f"{layout.MAX_ZSTD_WINDOW}", offset=offset)
    if minor >= layout.VERSION_MINOR_CHECKSUM and not head.has_checksum:
        raise CorruptError(f"{where}: the zstd frame has no content checksum, which is required from "
                           f"specification 1.{layout.VERSION_MINOR_CHECKSUM} (this file is 1.{minor})",
                           offset=offset + 4)
    return head


def decompress_exact(data, expected: int, offset: int, where: str, limits: layout.Limits, minor: int) -> bytes:
    """Decompress one zstd frame that must declare and hold exactly ``expected`` bytes and fill
    ``data``; its content checksum, when it has one, is verified (libzstd does)."""
    data = bytes(data)
    frame_header(data, expected, offset, where, limits, minor)
    try:
        dobj = _DCTX.decompressobj()
        out = dobj.decompress(data)
    except zstandard.ZstdError as exc:
        raise CorruptError(f"{where}: the zstd frame does not decompress ({exc})", offset=offset) from None
    if len(out) != expected or not dobj.eof or dobj.unused_data:
        raise CorruptError(f"{where}: expected one zstd frame of {expected} bytes filling the payload, got "
                           f"{len(out)} bytes{' and trailing data' if dobj.unused_data else ''}", offset=offset)
    return out
