"""Writing the container: the file header, chunks with their CRCs, and the archive's assembly
from payloads (spec sections 2, 3 and 8). Framing only: what the payloads hold is the
encoder's business (:mod:`stretchskin.encoder.payloads`).
"""
from __future__ import annotations

import zstandard

from . import layout

ZSTD_LEVEL = 19


def zstd_compressor() -> zstandard.ZstdCompressor:
    """The writer's zstd settings: the content size and the content checksum in every frame, no
    dictionary (spec section 1). Level 19 never uses a window beyond 2^23 bytes, the bound of
    spec section 1 (tests/test_container.py holds it to that)."""
    return zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_content_size=True, write_checksum=True,
                                    write_dict_id=False, threads=0)


def header(minor: int = layout.VERSION_MINOR) -> bytes:
    """Signature, version and flags (spec section 2)."""
    return layout.SIGNATURE + layout.HEADER.pack(layout.VERSION_MAJOR, minor, 0)


def is_packed(rblk_payload, at: int = 0) -> bool:
    """Whether the RBLK payload starting at byte ``at`` has a packed plane (spec 15.2, 1.4)."""
    return any(rblk_payload[at + 21:at + 24])


def chunk(ctype: bytes, payload: bytes) -> bytes:
    """One chunk: type, length, payload, CRC (spec section 3)."""
    return layout.CHUNK_HEAD.pack(ctype, len(payload)) + payload + layout.CHUNK_CRC.pack(layout.crc32(ctype, payload))


def assemble(fixed: list[tuple[bytes, bytes]], strm_head: bytes, blocks: list[tuple[int, int, bytes]],
             residual: tuple[bytes, list[bytes]] | None = None,
             groups: tuple[list[bytes], list[list[bytes]]] | None = None, packed_groups: bool = False) -> bytes:
    """The whole archive from the payloads before STRM (``[(type, payload)]`` in order), the STRM
    payload's fixed part and the blocks ``[(first_frame, frame_count, FBLK payload)]``: the
    block index gets each FBLK chunk's file offset (spec section 8). With ``residual`` =
    (RSDL payload, [RBLK payload per block]) the file has a residual layer: RSDL after STRM and
    each RBLK right after its FBLK (spec sections 3 and 15). With ``groups`` = ([PGRP payload],
    [[PBLK payload] per block]) it has particle groups: the PGRP chunks after RSDL, each block's
    PBLK chunks right after its RBLK (spec section 16). Version_Minor (spec section 2): 4 when an
    RBLK or PBLK payload, or a PGRP's Positions (``packed_groups``), has a packed plane, else 3
    with particle groups, else 2."""
    packed = residual is not None and (any(is_packed(p) for p in residual[1]) or (
        bool(groups) and any(is_packed(p, layout.PBLK_HEAD.size) for per in groups[1] for p in per)))
    head = header(layout.VERSION_MINOR_PACKED if packed or packed_groups else
                  layout.VERSION_MINOR_GROUPS if groups else layout.VERSION_MINOR)
    before = b"".join(chunk(t, p) for t, p in fixed)
    rsdl = b"" if residual is None else chunk(layout.RSDL, residual[0])
    if groups and residual is None:
        raise ValueError("particle groups need a residual layer")
    rsdl += b"" if not groups else b"".join(chunk(layout.PGRP, p) for p in groups[0])
    rblks = [b""] * len(blocks) if residual is None else [chunk(layout.RBLK, p) for p in residual[1]]
    if groups:
        if len(groups[1]) != len(blocks):
            raise ValueError(f"{len(blocks)} blocks but {len(groups[1])} lists of PBLK payloads")
        rblks = [r + b"".join(chunk(layout.PBLK, p) for p in per) for r, per in zip(rblks, groups[1])]
    if len(rblks) != len(blocks):
        raise ValueError(f"{len(blocks)} blocks but {len(rblks)} residual blocks")
    offset = len(head) + len(before) + layout.CHUNK_OVERHEAD + layout.strm_entry_offset(len(blocks)) + len(rsdl)
    entries = []
    for (first, count, payload), rblk in zip(blocks, rblks):
        entries.append(layout.STRM_ENTRY.pack(offset, first, count))
        offset += layout.CHUNK_OVERHEAD + len(payload) + len(rblk)
    parts = [head, before, chunk(layout.STRM, strm_head + b"".join(entries)), rsdl]
    for (_, _, payload), rblk in zip(blocks, rblks):
        parts += [chunk(layout.FBLK, payload), rblk]
    parts.append(chunk(layout.SEND, b""))
    return b"".join(parts)
