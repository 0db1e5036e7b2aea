"""``stretchskin decode IN.ssk OUT.npz [--frames A:B]``: reconstruct frames into an ``.npz``
holding ``positions`` float32 [F, N, 3], ``faces`` int32 [M, 3] and ``times`` [F]."""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError


def parse_range(text: str | None, count: int) -> tuple[int, int]:
    """``A:B`` (either side may be empty, negative counts from the end) to a checked [start, stop)."""
    if not text:
        return 0, count
    if ":" not in text:
        i = int(text)
        i = i + count if i < 0 else i
        return i, i + 1
    a, b = text.split(":", 1)
    start = int(a) if a.strip() else 0
    stop = int(b) if b.strip() else count
    start = start + count if start < 0 else start
    stop = stop + count if stop < 0 else stop
    if not 0 <= start < stop <= count:
        raise InputError(f"--frames {text}: expected a non-empty range within 0:{count}")
    return start, stop


def register(subparsers) -> None:
    p = subparsers.add_parser("decode", help="reconstruct frames into an .npz", description=__doc__)
    p.add_argument("input", help="archive (.ssk)")
    p.add_argument("output", help=".npz to write")
    p.add_argument("--frames", default=None, help="frame range A:B (default: all)")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    import stretchskin
    from ..container.atomic import atomic_output
    archive = stretchskin.open(args.input)
    try:
        start, stop = parse_range(args.frames, archive.frame_count)
    except ValueError:
        raise InputError(f"--frames {args.frames}: expected A:B with integers") from None
    positions = archive.frames(start, stop)
    times = np.asarray(archive.times)[start:stop]
    out = Path(args.output)
    if out.suffix != ".npz":
        out = Path(os.fspath(out) + ".npz")        # np.savez would add it anyway
    with atomic_output(out) as fh:
        np.savez(fh, positions=positions, faces=np.asarray(archive.rig.faces, dtype=np.int32), times=times)
    print(f"{out}: frames {start}:{stop} ({stop - start} x {archive.rig.vertex_count} vertices)")
    return 0
