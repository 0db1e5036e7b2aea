#!/usr/bin/env python3
"""Write a large valid archive with many blocks, in seconds: for remote-access tests and benchmarks.

    python tools/make_remote_archive.py OUT.ssk --mb 30 [--residual]

The real Sibernetic worm (``../shared/data/sibernetic/worm-alone-halfres.npz``, 157 frames x
1,421 particles) is ping-ponged to :data:`SEED_FRAMES` frames and encoded once with the
encoder's defaults (``--residual``: with the residual layer at the default bound; without it,
the skin alone), in blocks of :data:`BLOCK_FRAMES` frames. That gives :data:`SEED_FRAMES` /
:data:`BLOCK_FRAMES` distinct blocks. The output repeats them in turn (block ``b`` is seed block
``b mod 8``, so neighbouring blocks differ) until the file reaches about ``--mb`` megabytes
(10^6 bytes): each repeated FBLK and RBLK payload gets its own First_Frame (the only field of a
block payload that depends on its place, spec sections 9 and 15.2), META gets the new
frame count (and loses the per-frame curvature of the stretch model's metadata, which readers
ignore), STRM the new counts and a block index. Blocks are self-contained (spec 9), so every
frame decodes to a frame of the real worm: frame ``f`` is seed frame ``f mod SEED_FRAMES``.

The output is deterministic for a given ``--mb`` and ``--residual``, written atomically and
streamed (memory stays at the seed's size). It prints the block count, the frame count and which
frame sits in the middle, with its block's byte range. About 1 s plus the seed's encode
(3-5 s); 300 MB in under 10 s on this machine.
"""
from __future__ import annotations

import argparse
import math
import struct
import sys
import time
import zlib
from pathlib import Path

import msgpack
import numpy as np

WORM = Path(__file__).resolve().parents[2] / "shared" / "data" / "sibernetic" / "worm-alone-halfres.npz"
SEED_FRAMES = 1024
BLOCK_FRAMES = 128


def seed_archive(residual: bool, worm: Path = WORM) -> bytes:
    """The worm ping-ponged to :data:`SEED_FRAMES` frames, encoded with the defaults."""
    import stretchskin
    z = np.load(worm)
    p = z["positions"]
    period = 2 * len(p) - 2
    idx = np.arange(SEED_FRAMES) % period
    idx = np.where(idx < len(p), idx, period - idx)
    dt = float(z["dt"]) if "dt" in z.files else 1.0
    return stretchskin.encode(p[idx], z["faces"], residual=residual, block_frames=BLOCK_FRAMES,
                              times=dt * np.arange(SEED_FRAMES),
                              scene_unit=float(z["simulation_scale_m"]))


def tile(seed: bytes, target_bytes: int, out) -> dict:
    """Write to ``out`` (a binary file) the archive of ``seed``'s blocks repeated until the file
    has about ``target_bytes`` bytes; returns a summary."""
    from stretchskin.container import layout
    from stretchskin.container.chunks import chunk, header
    from stretchskin.container.reader import Source, scan

    table = scan(Source(seed), layout.HARD_LIMITS)
    view = memoryview(seed)

    def payload(ref):
        return bytes(view[ref.payload_offset:ref.payload_offset + ref.length])

    blocks = [payload(r) for r in table.blocks]
    residuals = [payload(r) for r in table.residuals]
    if any(layout.FBLK_HEAD.unpack_from(p)[1] != BLOCK_FRAMES for p in blocks):
        raise ValueError(f"seed blocks must hold {BLOCK_FRAMES} frames each")
    seed_count = len(blocks)
    per_block = [layout.CHUNK_OVERHEAD + len(blocks[s]) + (layout.CHUNK_OVERHEAD + len(residuals[s]) if residuals else 0)
                 + layout.STRM_ENTRY.size for s in range(seed_count)]
    static = len(seed) - sum(per_block)
    count = max(1, math.ceil((target_bytes - static) * seed_count / sum(per_block)))
    frames = count * BLOCK_FRAMES
    if frames > layout.HARD_LIMITS.max_frames:
        raise ValueError(f"--mb too large: {frames} frames exceed the format's limit")

    meta = msgpack.unpackb(payload(table.critical[layout.META]), raw=False, strict_map_key=False)
    meta["frame_count"] = frames
    if isinstance(meta.get("stretch"), dict):
        meta["stretch"].pop("kappa_f16le", None)
        meta["stretch"]["note"] = "tools/make_remote_archive.py: frames repeat a 1024-frame seed"
    meta["producer"] = "tools/make_remote_archive.py"
    meta_payload = msgpack.packb({k: meta[k] for k in sorted(meta)}, use_bin_type=True)
    fixed = [chunk(layout.META, meta_payload)] + [chunk(t, payload(table.critical[t]))
                                                  for t in (layout.BIND, layout.BONE, layout.SKIN)]
    strm = bytearray(payload(table.critical[layout.STRM])[:layout.STRM_HEAD.size])
    struct.pack_into("<II", strm, 0, frames, count)
    rsdl = chunk(layout.RSDL, payload(table.critical[layout.RSDL])) if table.has_residual else b""
    head = header()
    offset = len(head) + sum(map(len, fixed)) + layout.CHUNK_OVERHEAD + layout.strm_entry_offset(count) + len(rsdl)
    index, offsets = bytearray(), []
    for b in range(count):
        s = b % seed_count
        offsets.append(offset)
        index += layout.STRM_ENTRY.pack(offset, b * BLOCK_FRAMES, BLOCK_FRAMES)
        offset += per_block[s] - layout.STRM_ENTRY.size
    out.write(head)
    for c in fixed:
        out.write(c)
    out.write(chunk(layout.STRM, bytes(strm) + bytes(index)))
    out.write(rsdl)
    # a repeated payload differs from its seed in its first 4 bytes (First_Frame) only: the CRC of
    # the rest is carried on from the new first bytes (zlib.crc32's running form)
    tails = [[(p[4:]) for p in blocks], [(p[4:]) for p in residuals]]
    for b in range(count):
        s = b % seed_count
        first = struct.pack("<I", b * BLOCK_FRAMES)
        for ctype, seq, tail in ((layout.FBLK, blocks, tails[0]), (layout.RBLK, residuals, tails[1])):
            if not seq:
                continue
            crc = zlib.crc32(tail[s], zlib.crc32(first, zlib.crc32(ctype))) & 0xFFFFFFFF
            out.write(layout.CHUNK_HEAD.pack(ctype, len(seq[s])))
            out.write(first)
            out.write(tail[s])
            out.write(layout.CHUNK_CRC.pack(crc))
    out.write(chunk(layout.SEND, b""))
    middle = frames // 2
    mb = middle // BLOCK_FRAMES
    end = offsets[mb + 1] if mb + 1 < count else offset
    return {"bytes": offset + layout.CHUNK_OVERHEAD, "blocks": count, "frames": frames, "middle_frame": middle,
            "middle_block": mb, "middle_block_range": (offsets[mb], end), "prefix_bytes": offsets[0],
            "seed_frames": SEED_FRAMES, "residual": bool(table.has_residual)}


def make(path, mb: float, residual: bool = False) -> dict:
    """Write the archive of about ``mb`` megabytes to ``path`` atomically; returns the summary."""
    from stretchskin.container.atomic import atomic_output
    seed = seed_archive(residual)
    with atomic_output(path) as fh:
        return tile(seed, int(mb * 1e6), fh)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", metavar="OUT.ssk")
    ap.add_argument("--mb", type=float, required=True, help="about this many megabytes (10^6 bytes)")
    ap.add_argument("--residual", action="store_true", help="with the residual layer (format 1.1)")
    args = ap.parse_args(argv)
    if not args.mb > 0:
        ap.error("--mb must be > 0")
    t = time.perf_counter()
    s = make(args.out, args.mb, args.residual)
    lo, hi = s["middle_block_range"]
    print(f"{args.out}: {s['bytes']} bytes, {s['blocks']} blocks of {BLOCK_FRAMES} frames, {s['frames']} frames "
          f"({'with' if s['residual'] else 'without'} residual); middle frame {s['middle_frame']} is in block "
          f"{s['middle_block']}, bytes {lo}..{hi} ({hi - lo} bytes); everything before block 0: "
          f"{s['prefix_bytes']} bytes; frame f decodes to seed frame f mod {SEED_FRAMES}; "
          f"{time.perf_counter() - t:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
