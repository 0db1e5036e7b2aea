"""Bounds-checked chunk reader (spec sections 2 and 3).

Takes bytes, a path or a seekable binary file; scans the signature, header and every chunk
header without reading block payloads, so opening an archive touches only the chunks before
the first FBLK plus 8 bytes per block. Every length is checked against the bytes left and the
limits before anything is allocated.
"""
from __future__ import annotations

import io
import os
from dataclasses import dataclass

from . import layout
from ..errors import (ChecksumError, ChunkOrderError, CorruptError, LimitError, NotAnArchiveError,
                      ReservedValueError, TruncatedError, UnknownCriticalChunkError,
                      UnsupportedVersionError)


@dataclass(frozen=True)
class ChunkRef:
    """Where one chunk lies in the file."""

    type: bytes
    offset: int          # file offset of Chunk_Type
    length: int          # payload length

    @property
    def payload_offset(self) -> int:
        return self.offset + layout.CHUNK_HEAD.size

    @property
    def end(self) -> int:
        return self.offset + layout.CHUNK_OVERHEAD + self.length

    @property
    def name(self) -> str:
        return self.type.decode("ascii")


class Source:
    """Random access to the archive's bytes, counting what it reads (so tests can count the bytes a decode touches)."""

    def __init__(self, source):
        self._owned = None
        if isinstance(source, (bytes, bytearray, memoryview)):
            self._buf = memoryview(source).cast("B")
            self._file = None
            self.size = len(self._buf)
        else:
            if isinstance(source, (str, os.PathLike)):
                self._file = self._owned = open(source, "rb")
            elif hasattr(source, "read") and hasattr(source, "seek"):
                self._file = source
            else:
                raise TypeError(f"expected bytes, a path or a seekable binary file, got {type(source).__name__}")
            self._buf = None
            self._file.seek(0, io.SEEK_END)
            self.size = self._file.tell()
        self.bytes_read = 0

    def read(self, offset: int, length: int) -> memoryview:
        """Exactly ``length`` bytes at ``offset``; the caller has checked they exist."""
        assert 0 <= offset and offset + length <= self.size
        self.bytes_read += length
        if self._buf is not None:
            return self._buf[offset:offset + length]
        self._file.seek(offset)
        data = self._file.read(length)
        if len(data) != length:     # the file shrank under us
            raise TruncatedError(f"expected {length} bytes, the file gave {len(data)}", offset=offset)
        return memoryview(data)

    def close(self):
        if self._owned is not None:
            self._owned.close()
            self._owned = None


def read_header(src: Source) -> tuple[int, int]:
    """Check signature and header; return (major, minor). Spec section 2."""
    n = min(src.size, len(layout.SIGNATURE))
    head = bytes(src.read(0, n))
    if head != layout.SIGNATURE[:n]:
        raise NotAnArchiveError(f"expected the signature {layout.SIGNATURE!r}, found {head!r}", offset=0)
    if src.size < layout.HEADER_SIZE:
        raise TruncatedError(f"expected a {layout.HEADER_SIZE}-byte signature and header, the input has {src.size} bytes",
                             offset=src.size)
    major, minor, flags = layout.HEADER.unpack(src.read(8, layout.HEADER.size))
    if major != layout.VERSION_MAJOR:
        raise UnsupportedVersionError(f"expected format version {layout.VERSION_MAJOR}.x, found {major}.{minor}", offset=8)
    if flags != 0:
        raise ReservedValueError(f"expected Flags = 0, found 0x{flags:04x}", offset=10)
    return major, minor


def read_chunk_head(src: Source, offset: int, limits: layout.Limits) -> ChunkRef:
    """Steps 1-4 of spec section 3 'Reading a chunk'."""
    left = src.size - offset
    if left < layout.CHUNK_HEAD.size:
        raise TruncatedError(f"expected a chunk header of 8 bytes, {left} bytes left (the archive ends before SEND)",
                             offset=offset)
    ctype, length = layout.CHUNK_HEAD.unpack(src.read(offset, layout.CHUNK_HEAD.size))
    if not all(65 <= c <= 90 or 97 <= c <= 122 for c in ctype):
        raise CorruptError(f"expected a chunk type of four ASCII letters, found {ctype!r}", offset=offset)
    if length > limits.max_chunk_length:
        raise LimitError(f"chunk {ctype.decode()} declares {length} payload bytes, the limit is {limits.max_chunk_length}",
                         offset=offset + 4)
    if length + layout.CHUNK_CRC.size > left - layout.CHUNK_HEAD.size:
        raise TruncatedError(f"chunk {ctype.decode()} declares {length} payload bytes + 4 CRC bytes, "
                             f"{left - layout.CHUNK_HEAD.size} bytes left", offset=offset + 4)
    return ChunkRef(ctype, offset, length)


def read_payload(src: Source, ref: ChunkRef) -> memoryview:
    """The payload of ``ref`` after checking its CRC (step 5)."""
    payload = src.read(ref.payload_offset, ref.length)
    (stored,) = layout.CHUNK_CRC.unpack(src.read(ref.payload_offset + ref.length, 4))
    actual = layout.crc32(ref.type, payload)
    if stored != actual:
        raise ChecksumError(f"chunk {ref.name}: CRC-32 stored 0x{stored:08x}, computed 0x{actual:08x}",
                            offset=ref.payload_offset + ref.length)
    return payload


@dataclass
class ChunkTable:
    """All chunks of a file, in file order, with the critical ones picked out."""

    chunks: list
    critical: dict       # type -> ChunkRef (for the critical types that occur once)
    blocks: list         # FBLK ChunkRefs in file order
    minor: int
    payloads: dict       # type -> CRC-checked payload, for the critical chunks that occur once
    residuals: list      # RBLK ChunkRefs, one per block, when the file has RSDL; else empty

    @property
    def has_residual(self) -> bool:
        return layout.RSDL in self.critical


def _expected(position: int, blocks: list, residual: bool) -> str:
    if position < len(layout.FIXED_ORDER):
        return layout.FIXED_ORDER[position].decode()
    if not blocks:
        return "FBLK" if residual else "RSDL or FBLK"
    return "FBLK or SEND"


def scan(src: Source, limits: layout.Limits, *, on_ancillary=None) -> ChunkTable:
    """Steps 1-6 of spec section 3 for every chunk, in file order. The CRC of every chunk but
    FBLK and RBLK is checked here (those payloads are read only when their block is decoded);
    ancillary payloads are passed to ``on_ancillary(ref, payload)`` when it is given.

    Order: the chunks of ``FIXED_ORDER`` once each, an optional RSDL, then FBLK chunks, each
    immediately followed by its RBLK when RSDL is present, then SEND."""
    _, minor = read_header(src)
    offset = layout.HEADER_SIZE
    chunks, critical, blocks, residuals, payloads = [], {}, [], [], {}
    position = 0                        # how many of FIXED_ORDER have been seen
    need_rblk = False                   # the previous chunk was an FBLK of a file with RSDL
    while True:
        ref = read_chunk_head(src, offset, limits)
        chunks.append(ref)
        payload = None if ref.type in layout.LAZY_TYPES else read_payload(src, ref)
        residual = layout.RSDL in critical
        if not layout.is_critical(ref.type):
            if not chunks[:-1]:
                raise ChunkOrderError(f"expected chunk META first, found ancillary {ref.name}", offset=ref.offset)
            if need_rblk:
                raise ChunkOrderError(f"expected chunk RBLK right after its FBLK, found ancillary {ref.name}",
                                      offset=ref.offset)
            if on_ancillary is not None:
                on_ancillary(ref, payload)
        elif ref.type not in layout.CRITICAL_TYPES:
            raise UnknownCriticalChunkError(f"critical chunk {ref.name} is not defined by format 1.{minor}",
                                            offset=ref.offset)
        elif need_rblk:
            if ref.type != layout.RBLK:
                raise ChunkOrderError(f"expected chunk RBLK right after its FBLK, found {ref.name}", offset=ref.offset)
            residuals.append(ref)
            need_rblk = False
        elif position < len(layout.FIXED_ORDER) and ref.type == layout.FIXED_ORDER[position]:
            critical[ref.type] = ref
            payloads[ref.type] = payload
            position += 1
        elif position == len(layout.FIXED_ORDER) and ref.type == layout.RSDL and not blocks and not residual:
            critical[ref.type] = ref
            payloads[ref.type] = payload
        elif position == len(layout.FIXED_ORDER) and ref.type == layout.FBLK:
            blocks.append(ref)
            need_rblk = residual
        elif ref.type == layout.SEND and blocks:
            critical[ref.type] = ref
        else:
            raise ChunkOrderError(f"expected chunk {_expected(position, blocks, residual)}, found {ref.name}",
                                  offset=ref.offset)
        offset = ref.end
        if ref.type == layout.SEND:
            if ref.length != 0:
                raise CorruptError(f"chunk SEND must be empty, it declares {ref.length} bytes", offset=ref.offset + 4)
            if offset != src.size:
                raise CorruptError(f"expected the end of the file after SEND, found {src.size - offset} more bytes",
                                   offset=offset)
            return ChunkTable(chunks, critical, blocks, minor, payloads, residuals)
