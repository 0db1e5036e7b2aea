"""Bounds-checked chunk reader (spec sections 2 and 3).

Takes bytes, a path or a seekable binary file (:class:`Source`); :func:`scan` reads the
signature, header and every chunk header without reading block payloads, so opening an archive
touches only the chunks before the first FBLK plus 8 bytes per block. Every length is checked
against the bytes left and the limits before anything is allocated.

A URL (``https://``, ``s3://``, ``gs://``, ... through fsspec and the user's back-ends) is a
:class:`RangeSource`: :func:`scan_indexed` reads only what lies before block 0 and the SEND
chunk, and locates block ``b`` through the STRM block index, fetching and checking its bytes
(Block_Offset[b] to Block_Offset[b+1], or to SEND) when it is first used: the random-access
reader of spec section 3. A file whose chunks disagree with its index is scanned in full, so
that it is reported with the code that :func:`scan` gives.
"""
from __future__ import annotations

import errno
import io
import os
import re
import zlib
from collections import OrderedDict
from dataclasses import dataclass, field

from . import layout
from ..errors import (ChecksumError, ChunkOrderError, CorruptError, LimitError, NotAnArchiveError,
                      ReservedValueError, StretchSkinError, TruncatedError, UnknownCriticalChunkError,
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


#: Bytes read at a time when a payload's CRC is computed without holding the payload.
CRC_SLICE = 1 << 20


def _compare_crc(src: Source, ref: ChunkRef, actual: int) -> None:
    (stored,) = layout.CHUNK_CRC.unpack(src.read(ref.payload_offset + ref.length, 4))
    if stored != actual:
        raise ChecksumError(f"chunk {ref.name}: CRC-32 stored 0x{stored:08x}, computed 0x{actual:08x}",
                            offset=ref.payload_offset + ref.length)


def read_payload(src: Source, ref: ChunkRef) -> memoryview:
    """The payload of ``ref`` after checking its CRC (step 5)."""
    payload = src.read(ref.payload_offset, ref.length)
    _compare_crc(src, ref, layout.crc32(ref.type, payload))
    return payload


def check_crc(src: Source, ref: ChunkRef) -> None:
    """Step 5 for a payload that is not kept (an ancillary chunk, a block decoded in slices):
    the CRC is computed over slices of :data:`CRC_SLICE` bytes, never the whole payload at once."""
    crc = zlib.crc32(ref.type)
    for at in range(ref.payload_offset, ref.payload_offset + ref.length, CRC_SLICE):
        crc = zlib.crc32(src.read(at, min(CRC_SLICE, ref.payload_offset + ref.length - at)), crc)
    _compare_crc(src, ref, crc & 0xFFFFFFFF)


@dataclass
class ChunkTable:
    """All chunks of a file, in file order, with the critical ones picked out."""

    chunks: list
    critical: dict       # type -> ChunkRef (for the critical types that occur once)
    blocks: list         # FBLK ChunkRefs in file order
    minor: int
    payloads: dict       # type -> CRC-checked payload, for the critical chunks that occur once
    residuals: list      # RBLK ChunkRefs, one per block, when the file has RSDL; else empty
    groups: list = field(default_factory=list)        # PGRP (ChunkRef, payload) in file order
    group_blocks: list = field(default_factory=list)  # per block, its PBLK ChunkRefs (spec 16.2)

    @property
    def has_residual(self) -> bool:
        return layout.RSDL in self.critical

    @property
    def block_offsets(self) -> list[int]:
        """File offset of each FBLK chunk, in file order (what STRM's Block_Offset must say)."""
        return [ref.offset for ref in self.blocks]


def _expected(position: int, blocks: list, residual: bool) -> str:
    if position < len(layout.FIXED_ORDER):
        return layout.FIXED_ORDER[position].decode()
    if not blocks:
        return "PGRP or FBLK" if residual else "RSDL or FBLK"
    return "FBLK or SEND"


class _Order:
    """Step 6 of spec section 3, one chunk at a time in file order: the chunks of
    ``FIXED_ORDER`` once each, an optional RSDL, with it PGRP chunks (at most 255), then FBLK
    chunks, each immediately followed by its RBLK when RSDL is present and then by a PBLK for
    each PGRP of Kind 1 or 2, then SEND; ancillary chunks anywhere after META except inside a
    block's FBLK, RBLK and PBLK run."""

    def __init__(self, minor: int):
        self.minor = minor
        self.chunks, self.critical, self.blocks, self.residuals, self.payloads = [], {}, [], [], {}
        self.groups, self.group_blocks = [], []
        self.position = 0                   # how many of FIXED_ORDER have been seen
        self.need = []                      # the chunk types the current block still needs, in order
        self.moving = 0                     # PGRP chunks of Kind 1 or 2 (spec section 3)

    def accept(self, ref: ChunkRef, payload) -> None:
        self.chunks.append(ref)
        critical = self.critical
        residual = layout.RSDL in critical
        fixed = len(layout.FIXED_ORDER)
        need = self.need[0].decode() if self.need else None
        where = "right after its FBLK" if need == "RBLK" else "after the block's RBLK"
        if not layout.is_critical(ref.type):
            if not self.chunks[:-1]:
                raise ChunkOrderError(f"expected chunk META first, found ancillary {ref.name}", offset=ref.offset)
            if need:
                raise ChunkOrderError(f"expected chunk {need} {where}, found ancillary {ref.name}", offset=ref.offset)
        elif ref.type not in layout.CRITICAL_TYPES:
            raise UnknownCriticalChunkError(f"critical chunk {ref.name} is not defined by format 1.{self.minor}",
                                            offset=ref.offset)
        elif need:
            if ref.type.decode() != need:
                raise ChunkOrderError(f"expected chunk {need} {where}, found {ref.name}", offset=ref.offset)
            (self.residuals if ref.type == layout.RBLK else self.group_blocks[-1]).append(ref)
            self.need.pop(0)
        elif self.position < fixed and ref.type == layout.FIXED_ORDER[self.position]:
            critical[ref.type] = ref
            self.payloads[ref.type] = payload
            self.position += 1
        elif self.position == fixed and ref.type == layout.RSDL and not self.blocks and not residual:
            critical[ref.type] = ref
            self.payloads[ref.type] = payload
        elif self.position == fixed and ref.type == layout.PGRP and residual and not self.blocks:
            if len(self.groups) == layout.MAX_GROUPS:
                raise LimitError(f"more than {layout.MAX_GROUPS} PGRP chunks", offset=ref.offset)
            self.groups.append((ref, payload))
            self.moving += layout.pgrp_moving(payload)
        elif self.position == fixed and ref.type == layout.FBLK:
            self.blocks.append(ref)
            self.group_blocks.append([])
            self.need = ([layout.RBLK] + [layout.PBLK] * self.moving) if residual else []
        elif ref.type == layout.SEND and self.blocks:
            critical[ref.type] = ref
        else:
            hint = " (PGRP needs a file with RSDL, before the first FBLK)" if ref.type == layout.PGRP else ""
            raise ChunkOrderError(f"expected chunk {_expected(self.position, self.blocks, residual)}, found "
                                  f"{ref.name}{hint}", offset=ref.offset)

    def table(self) -> ChunkTable:
        return ChunkTable(self.chunks, self.critical, self.blocks, self.minor, self.payloads, self.residuals,
                          self.groups, self.group_blocks)


def _check_send(src: Source, ref: ChunkRef) -> None:
    if ref.length != 0:
        raise CorruptError(f"chunk SEND must be empty, it declares {ref.length} bytes", offset=ref.offset + 4)
    if ref.end != src.size:
        raise CorruptError(f"expected the end of the file after SEND, found {src.size - ref.end} more bytes",
                           offset=ref.end)


def _scanned_payload(src: Source, ref: ChunkRef):
    """What a scan keeps of a chunk: the CRC-checked payload of a critical chunk before the
    blocks; nothing of an FBLK or RBLK (read when its block is decoded) or of an ancillary chunk
    (its CRC checked in slices)."""
    if ref.type in layout.LAZY_TYPES:
        return None
    if not layout.is_critical(ref.type):
        check_crc(src, ref)
        return None
    return read_payload(src, ref)


def scan(src: Source, limits: layout.Limits) -> ChunkTable:
    """Steps 1-6 of spec section 3 for every chunk, in file order. The CRC of every chunk but
    FBLK and RBLK is checked here (those payloads are read only when their block is decoded);
    only the payloads of the critical chunks before the blocks are kept."""
    _, minor = read_header(src)
    order = _Order(minor)
    offset = layout.HEADER_SIZE
    while True:
        ref = read_chunk_head(src, offset, limits)
        order.accept(ref, _scanned_payload(src, ref))
        offset = ref.end
        if ref.type == layout.SEND:
            _check_send(src, ref)
            return order.table()


# --------------------------------------------------------------------------------------------- remote
#: Bytes of fetched blocks a :class:`RangeSource` keeps (least recently used first out; at least
#: the block in use is always kept).
DEFAULT_CACHE_BYTES = 64 << 20
#: Bytes fetched per request while a remote file is scanned in full (only for a file whose
#: chunks disagree with its block index).
FALLBACK_READ_BYTES = 1 << 20
_URL = re.compile(r"[A-Za-z][A-Za-z0-9+.\-]+://")


def is_url(source) -> bool:
    """A string that starts with a URL scheme (``https://``, ``s3://``, ``file://``, ...)."""
    return isinstance(source, str) and _URL.match(source) is not None


class RangeSource(Source):
    """The bytes of a remote file, fetched by range: ``fetch(start, end)`` returns bytes
    ``start:end``. Fetched ranges are kept in a least-recently-used cache of ``cache_bytes``;
    :attr:`bytes_read` counts the bytes fetched and :attr:`requests` the range requests."""

    def __init__(self, fetch, size: int, name: str, cache_bytes: int = DEFAULT_CACHE_BYTES):
        self._fetch = fetch
        self._owned = None
        self._buf = self._file = None
        self.size = int(size)
        self.name = name
        self.cache_bytes = int(cache_bytes)
        self.readahead = 0
        self.bytes_read = 0
        self.requests = 0
        self._windows: OrderedDict[int, bytes] = OrderedDict()
        self._cached = 0

    def fetch(self, offset: int, length: int) -> None:
        """Fetch ``length`` bytes at ``offset`` (fewer at the end of the file) in one request
        and keep them."""
        n = max(0, min(length, self.size - offset))
        if n == 0 or self.holds(offset, n):
            return
        data = bytes(self._fetch(offset, offset + n))
        self.requests += 1
        self.bytes_read += len(data)
        if len(data) != n:
            if len(data) == self.size and n < self.size:
                raise OSError(f"{self.name}: the server sent the whole file for a request of bytes "
                              f"{offset}..{offset + n}: random access needs HTTP range requests")
            raise TruncatedError(f"expected {n} bytes at {offset} of {self.name}, the server gave {len(data)}",
                                 offset=offset)
        old = self._windows.pop(offset, None)
        self._cached += len(data) - (0 if old is None else len(old))
        self._windows[offset] = data
        while self._cached > self.cache_bytes and len(self._windows) > 1:
            _, dropped = self._windows.popitem(last=False)
            self._cached -= len(dropped)

    def _find(self, offset: int, length: int):
        for start in reversed(self._windows):
            data = self._windows[start]
            if start <= offset and offset + length <= start + len(data):
                self._windows.move_to_end(start)
                return memoryview(data)[offset - start:offset - start + length]
        return None

    def holds(self, offset: int, length: int) -> bool:
        return self._find(offset, length) is not None

    def read(self, offset: int, length: int) -> memoryview:
        assert 0 <= offset and offset + length <= self.size
        if length == 0:
            return memoryview(b"")
        view = self._find(offset, length)
        if view is None:
            self.fetch(offset, max(length, self.readahead))
            view = self._find(offset, length)
        return view

    def close(self):
        self._windows.clear()
        self._cached = 0


def open_url(url: str, *, storage_options: dict | None = None, cache_bytes: int = DEFAULT_CACHE_BYTES) -> RangeSource:
    """A :class:`RangeSource` over ``url`` through fsspec (``http(s)://`` needs aiohttp,
    ``s3://`` s3fs, ``gs://`` gcsfs; ``storage_options`` go to the file system). A missing file
    raises ``FileNotFoundError``, as a local one does."""
    try:
        import fsspec
        fs, path = fsspec.core.url_to_fs(url, **(storage_options or {}))
    except ImportError as exc:
        name = getattr(exc, "name", None) or "fsspec"
        err = ModuleNotFoundError(f"opening {url} needs fsspec and its back-end for this scheme ({exc}); "
                                  "install them: pip install 'stretchskin[scale]' (s3:// also s3fs, gs:// gcsfs)",
                                  name=name)
        err.install = "pip install 'stretchskin[scale]'"
        raise err from None
    try:
        size = fs.size(path)
    except FileNotFoundError:
        raise FileNotFoundError(errno.ENOENT, "cannot read: no such file at this URL", url) from None
    if size is None:
        raise OSError(f"{url}: the server does not say how large the file is (no Content-Length); random access "
                      "needs it")

    def fetch(start: int, end: int) -> bytes:
        return fs.cat_file(path, start=start, end=end)
    return RangeSource(fetch, size, url, cache_bytes)


@dataclass
class IndexedTable(ChunkTable):
    """The chunk table of a random-access reader (:func:`scan_indexed`): ``chunks`` lists the
    chunks before block 0 and SEND; ``blocks`` and ``residuals`` locate block ``b``'s chunks
    when indexed, fetching and checking its bytes then."""

    index: "_BlockIndex" = field(default=None)

    @property
    def block_offsets(self) -> list[int]:
        return list(self.index.offsets)


class _BlockIndex:
    """Block ``b``'s bytes, Block_Offset[b] to Block_Offset[b+1] (or to SEND), fetched in one
    request on first use and checked: an FBLK chunk at Block_Offset[b], its RBLK right after
    when the file has RSDL, then only ancillary chunks (CRC checked) up to the next block."""

    def __init__(self, src: RangeSource, limits: layout.Limits, offsets: list[int], residual: bool, moving: int):
        self.src, self.limits, self.offsets, self.residual, self.moving = src, limits, offsets, residual, moving
        self.end = src.size - layout.CHUNK_OVERHEAD                # where SEND starts
        self.refs: dict[int, tuple] = {}

    def range(self, b: int) -> tuple[int, int]:
        return self.offsets[b], self.offsets[b + 1] if b + 1 < len(self.offsets) else self.end

    def locate(self, b: int) -> tuple:
        """(FBLK ref, RBLK ref or None, [PBLK refs]) of block ``b``, its bytes in the source's cache."""
        lo, hi = self.range(b)
        self.src.fetch(lo, hi - lo)
        if b not in self.refs:
            try:
                refs = self._walk(lo, hi)
            except StretchSkinError:
                refs = None
            if refs is None:
                self._disagree()
            self.refs[b] = refs
        return self.refs[b]

    def _walk(self, lo: int, hi: int):
        src, limits = self.src, self.limits
        fblk = read_chunk_head(src, lo, limits)
        if fblk.type != layout.FBLK or fblk.end > hi:
            return None
        at, rblk, pblks = fblk.end, None, []
        if self.residual:
            rblk = read_chunk_head(src, at, limits)
            if rblk.type != layout.RBLK or rblk.end > hi:
                return None
            at = rblk.end
        for _ in range(self.moving):
            ref = read_chunk_head(src, at, limits)
            if ref.type != layout.PBLK or ref.end > hi:
                return None
            pblks.append(ref)
            at = ref.end
        while at < hi:
            ref = read_chunk_head(src, at, limits)
            if layout.is_critical(ref.type) or ref.end > hi:
                return None
            check_crc(src, ref)
            at = ref.end
        return fblk, rblk, pblks

    def _disagree(self):
        """The chunks and the index disagree: the whole file is scanned, as a local file is,
        so that the error is the one :func:`scan` and the index check give."""
        table = scan_in_full(self.src, self.limits)
        found = table.block_offsets
        if len(found) != len(self.offsets):
            raise CorruptError(f"STRM lists {len(self.offsets)} blocks, the file has {len(found)} FBLK chunks")
        for i, (listed, actual) in enumerate(zip(self.offsets, found)):
            if listed != actual:
                raise CorruptError(f"STRM: Block_Offset of block {i} is {listed}, the FBLK chunk is at {actual}")
        raise CorruptError("the block index and the chunks disagree")


class _IndexedRefs:
    """``table.blocks`` (``which`` 0), ``table.residuals`` (1) or ``table.group_blocks`` (2) of an
    :class:`IndexedTable`."""

    def __init__(self, index: _BlockIndex, which: int):
        self.index, self.which = index, which

    def __len__(self) -> int:
        return len(self.index.offsets)

    def __getitem__(self, b: int) -> ChunkRef:
        if not 0 <= b < len(self):
            raise IndexError(b)
        return self.index.locate(b)[self.which]


def scan_in_full(src: RangeSource, limits: layout.Limits) -> ChunkTable:
    """:func:`scan` of a remote file, read in large requests."""
    src.readahead = FALLBACK_READ_BYTES
    try:
        return scan(src, limits)
    finally:
        src.readahead = 0


def _block_offsets(strm, strm_end: int, size: int) -> list[int] | None:
    """Block_Offset of every block from the STRM payload (spec 8), or None unless they tile the
    file plausibly: Block_Count >= 1, the payload exactly 36 + 16 Block_Count bytes, offsets
    strictly increasing from the end of the chunks before block 0 and each leaving room for an
    FBLK chunk before SEND. (The payload's other constraints are the decoder's.)"""
    if len(strm) < layout.STRM_HEAD.size:
        return None
    _, count = layout.STRM_HEAD.unpack_from(strm)[:2]
    if count < 1 or len(strm) != layout.strm_entry_offset(count):
        return None
    offsets = [layout.STRM_ENTRY.unpack_from(strm, layout.strm_entry_offset(b))[0] for b in range(count)]
    if offsets[0] < strm_end or offsets[-1] + layout.CHUNK_OVERHEAD > size - layout.CHUNK_OVERHEAD:
        return None
    if any(b <= a for a, b in zip(offsets, offsets[1:])):
        return None
    return offsets


SEND_CHUNK = layout.CHUNK_HEAD.pack(layout.SEND, 0) + layout.CHUNK_CRC.pack(layout.crc32(layout.SEND, b""))


def scan_indexed(src: RangeSource, limits: layout.Limits) -> ChunkTable:
    """The random-access reader's open (spec section 3): steps 1-6 for every chunk before block
    0 (each payload fetched with its CRC and the next chunk head, one request a chunk, up to
    STRM; then the rest up to Block_Offset[0] in one request), and the SEND chunk (the file's
    last 12 bytes, one request). Block ``b`` is fetched and checked when ``table.blocks[b]`` is
    first asked for. A file whose index is implausible, whose chunks before block 0 do not end
    at Block_Offset[0], or that does not end with SEND is scanned in full (:func:`scan`)."""
    src.fetch(0, layout.HEADER_SIZE + layout.CHUNK_HEAD.size)
    _, minor = read_header(src)
    order = _Order(minor)
    offset = layout.HEADER_SIZE
    while True:
        ref = read_chunk_head(src, offset, limits)
        if ref.type not in layout.LAZY_TYPES:
            look = 0 if ref.type == layout.STRM else layout.CHUNK_HEAD.size
            src.fetch(ref.payload_offset, ref.length + layout.CHUNK_CRC.size + look)
        payload = _scanned_payload(src, ref)
        order.accept(ref, payload)                      # (it refuses FBLK, RBLK and SEND before STRM)
        offset = ref.end
        if ref.type == layout.STRM:
            break
    offsets = _block_offsets(payload, offset, src.size)
    if offsets is None:
        return scan_in_full(src, limits)
    src.fetch(offset, offsets[0] - offset)
    while offset < offsets[0]:
        ref = read_chunk_head(src, offset, limits)
        if ref.type in layout.LAZY_TYPES or ref.type == layout.SEND or ref.end > offsets[0]:
            return scan_in_full(src, limits)
        order.accept(ref, _scanned_payload(src, ref))
        offset = ref.end
    if offset != offsets[0]:
        return scan_in_full(src, limits)
    send = src.size - layout.CHUNK_OVERHEAD
    src.fetch(send, layout.CHUNK_OVERHEAD)
    if bytes(src.read(send, layout.CHUNK_OVERHEAD)) != SEND_CHUNK:
        return scan_in_full(src, limits)
    index = _BlockIndex(src, limits, offsets, layout.RSDL in order.critical, order.moving)
    send_ref = ChunkRef(layout.SEND, send, 0)
    order.critical[layout.SEND] = send_ref
    return IndexedTable(order.chunks + [send_ref], order.critical, _IndexedRefs(index, 0), minor, order.payloads,
                        _IndexedRefs(index, 1) if index.residual else [], order.groups, _IndexedRefs(index, 2),
                        index)
