"""``stretchskin upgrade IN.ssk OUT.ssk``: rewrite an archive as format version 1.2.

Version 1.0 and 1.1 writers put no content checksum in their zstd frames, so a deliberately
malformed, CRC-consistent frame can mean different things to different zstd libraries (spec
section 1). :func:`upgrade` first decodes the whole file with the reference decoder, then
decompresses every zstd frame (SKIN, FBLK, RBLK) with the reference library and compresses it
again with the writer's settings (level 19, content size and checksum), recomputes the chunk
CRCs and STRM's Block_Offset fields, and writes Version_Minor 2. Every other chunk, ancillary
ones included, is copied byte for byte. The result is decoded again and must give exactly the
same frames; it is written atomically.
"""
from __future__ import annotations

import numpy as np
import zstandard

from ..container import layout
from ..container.atomic import atomic_output
from ..container.chunks import chunk, header, zstd_compressor
from ..errors import InputError
from . import ARCHIVE, add_force, check_input_file

DESCRIPTION = """\
Rewrite an archive of format version 1.0 or 1.1 as version 1.2: every zstd frame is decompressed
and compressed again with its content checksum, so that every decoder reads the same values. The
input must decode without error; the output decodes to exactly the same frames (checked) and
replaces OUT.ssk only when it is complete."""


def register(subparsers) -> None:
    p = subparsers.add_parser("upgrade", help="rewrite an archive as format version 1.2 (zstd checksums)",
                              description=DESCRIPTION)
    p.add_argument("input", metavar="IN.ssk", help=f"the archive to upgrade: {ARCHIVE}")
    p.add_argument("output", metavar="OUT.ssk", help="the archive to write")
    add_force(p)
    p.set_defaults(func=run)


def _zstd_start(ctype: bytes, payload: bytes) -> int | None:
    """Offset of the zstd frame in a payload of type ``ctype``, None for a chunk without one."""
    if ctype == layout.SKIN:
        return layout.SKIN_HEAD.size
    if ctype == layout.FBLK:
        return layout.FBLK_HEAD.size + payload[9]            # the Width table follows Plane_Count
    if ctype == layout.RBLK:
        return layout.RBLK_HEAD.size
    return None


def _same_frames(a, b) -> None:
    """Every frame of ``b`` equals that of ``a``, bit for bit, a block at a time."""
    h = a.header
    for first, count in zip(h.first_frames.tolist(), h.block_frames.tolist()):
        if not np.array_equal(a.frames(first, first + count), b.frames(first, first + count)):
            raise AssertionError(f"upgrade: frames {first}:{first + count} differ after the rewrite")


def upgrade(data: bytes) -> bytes:
    """The bytes of ``data`` (a valid archive of version 1.0 to 1.4) as a current archive: 1.0 and
    1.1 rewritten as 1.2, 1.2 to 1.4 as they are."""
    import stretchskin
    before = stretchskin.open(data, verify=True)
    newest = layout.VERSION_MINOR_PACKED
    if before.version[1] > newest:
        raise InputError(f"upgrade: the archive is version 1.{before.version[1]}, newer than 1.{newest}: "
                         "it may hold what this version does not know, so it is not rewritten")
    if before.version[1] >= layout.VERSION_MINOR_CHECKSUM:
        return bytes(data)              # 1.2 to 1.4 are current: nothing to rewrite
    dctx, cctx = zstandard.ZstdDecompressor(), zstd_compressor()
    parts = []
    for ref in before.chunks:
        raw = data[ref.offset:ref.end]
        payload = raw[layout.CHUNK_HEAD.size:-layout.CHUNK_CRC.size]
        start = _zstd_start(ref.type, payload)
        if start is not None:
            # the decoder has checked the frame: its content is what every decoder must read
            payload = payload[:start] + cctx.compress(dctx.decompress(payload[start:]))
            raw = chunk(ref.type, payload)
        parts.append((ref.type, raw))
    offset, block_offsets = layout.HEADER_SIZE, []
    for ctype, raw in parts:
        if ctype == layout.FBLK:
            block_offsets.append(offset)
        offset += len(raw)
    at = next(i for i, (ctype, _) in enumerate(parts) if ctype == layout.STRM)
    strm = bytearray(parts[at][1][layout.CHUNK_HEAD.size:-layout.CHUNK_CRC.size])
    for i, block_offset in enumerate(block_offsets):
        layout.STRM_ENTRY.pack_into(strm, layout.strm_entry_offset(i), block_offset,
                                    *layout.STRM_ENTRY.unpack_from(strm, layout.strm_entry_offset(i))[1:])
    parts[at] = (layout.STRM, chunk(layout.STRM, bytes(strm)))
    out = header() + b"".join(raw for _, raw in parts)
    _same_frames(before, stretchskin.open(out, verify=True))
    return out


def run(args) -> int:
    data = check_input_file(args.input).read_bytes()
    out = upgrade(data)
    with atomic_output(args.output, overwrite=args.force) as fh:
        fh.write(out)
    print(f"{args.output}: version 1.{layout.VERSION_MINOR}, {len(out)} bytes (was {len(data)})")
    return 0
