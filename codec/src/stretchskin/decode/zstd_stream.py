"""One zstd frame read in bounded slices, for blocks too large to decompress whole (spec section 1).

:func:`check_frame` makes the checks of spec section 1 that come before decompression: the
header's (:func:`stretchskin.decode.zstd.frame_header`, shared with the whole-frame path), then
that the frame ends exactly where its field ends, found by walking the block headers (RFC 8878
section 3.1.1.2) without decompressing. :class:`FrameReader` then decompresses the frame in
slices, its compressed bytes read from the :class:`~stretchskin.container.reader.Source` in slices
too; :meth:`FrameReader.finish` reads to the frame's end, where libzstd verifies the content
checksum. Several readers may run over one frame (the byte planes of an RBLK are read in lockstep).
"""
from __future__ import annotations

import zstandard

from ..container import layout
from ..errors import CorruptError
from .zstd import FrameHeader, frame_header

#: Compressed bytes read from the source at a time.
READ_BYTES = 1 << 20
#: Longest frame header (RFC 8878: 4 magic + 1 descriptor + 1 window + 4 dictionary + 8 size).
MAX_HEADER = 18
_BLOCK_HEAD = 3
_RAW, _RLE, _COMPRESSED, _RESERVED = 0, 1, 2, 3
_CHECKSUM = 4


class _Compressed:
    """``src[start:start + length]`` as a file that a streaming decompressor reads."""

    def __init__(self, src, start: int, length: int):
        self._src, self._at, self._end = src, start, start + length

    def read(self, size: int = -1) -> bytes:
        n = self._end - self._at if size < 0 else min(size, self._end - self._at)
        data = bytes(self._src.read(self._at, n)) if n else b""
        self._at += n
        return data


def check_frame(src, offset: int, length: int, expected: int, where: str, limits: layout.Limits,
                minor: int) -> FrameHeader:
    """Spec section 1 up to decompression for the frame that must fill the ``length`` bytes at
    file offset ``offset`` and decompress to ``expected`` bytes: the header's checks, then
    "frame end != payload end" (``CORRUPT``)."""
    head = frame_header(src.read(offset, min(length, MAX_HEADER)), expected, offset, where, limits, minor)
    at, end = offset + head.size, offset + length
    while True:
        if end - at < _BLOCK_HEAD:
            raise CorruptError(f"{where}: the payload ends inside the zstd frame", offset=at)
        word = int.from_bytes(src.read(at, _BLOCK_HEAD), "little")
        last, kind, size = word & 1, word >> 1 & 3, word >> 3
        if kind == _RESERVED:
            raise CorruptError(f"{where}: a zstd block has the reserved Block_Type 3", offset=at)
        at += _BLOCK_HEAD + (1 if kind == _RLE else size)
        if last:
            break
    at += _CHECKSUM if head.has_checksum else 0
    if at != end:
        raise CorruptError(f"{where}: expected one zstd frame filling the payload of {length} bytes, the frame "
                           f"{'ends after' if at > end else f'takes {at - offset} bytes of'} it", offset=offset)
    return head


class FrameReader:
    """The decompressed bytes of a frame that :func:`check_frame` accepted, in order, in slices."""

    def __init__(self, src, offset: int, length: int, expected: int, where: str):
        # one decompressor each: readers over one ZstdDecompressor would share its context
        dctx = zstandard.ZstdDecompressor(max_window_size=layout.MAX_ZSTD_WINDOW)
        self._reader = dctx.stream_reader(_Compressed(src, offset, length), read_size=READ_BYTES,
                                           read_across_frames=False)
        self.left = expected
        self._offset, self._where = offset, where

    def _fail(self, exc) -> CorruptError:
        return CorruptError(f"{self._where}: the zstd frame does not decompress ({exc})", offset=self._offset)

    def read(self, n: int) -> bytes:
        """The next ``n`` bytes (``n`` at most :attr:`left`)."""
        parts, got = [], 0
        try:
            while got < n:
                part = self._reader.read(n - got)
                if not part:
                    raise CorruptError(f"{self._where}: the zstd frame ends {self.left - got} bytes early",
                                       offset=self._offset)
                parts.append(part)
                got += len(part)
        except zstandard.ZstdError as exc:
            raise self._fail(exc) from None
        self.left -= n
        return parts[0] if len(parts) == 1 else b"".join(parts)

    def skip(self, n: int) -> None:
        """Decompress and drop the next ``n`` bytes, a slice at a time."""
        while n:
            step = min(n, READ_BYTES)
            self.read(step)
            n -= step

    def finish(self) -> None:
        """Read to the end of the frame (all :attr:`left` bytes read): its content checksum, when it
        has one, is verified there."""
        try:
            extra = self._reader.read(1)
        except zstandard.ZstdError as exc:
            raise self._fail(exc) from None
        if extra:
            raise CorruptError(f"{self._where}: the zstd frame holds more than its declared content",
                               offset=self._offset)
