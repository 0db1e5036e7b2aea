"""``stretchskin verify IN.ssk ORIGINAL [--json]``: compare an archive with the frames it came from.

Prints the raw size (float32 frames), the archive size, their ratio, bits per frame per vertex,
the largest error of one coordinate, the largest vertex (Euclidean) error, the RMSE (all also
relative to the bbox diagonal of the first original frame) and the KG error
``100 ||A - A'||_F / ||A - per-frame centroid||_F``. For an archive with a residual layer it
checks the bound the archive states and exits 1 if any coordinate breaks it. ORIGINAL is anything
``stretchskin encode`` reads; frames are compared chunk by chunk.
"""
from __future__ import annotations

import json
import sys

from ..errors import InputError
from . import FRAMES_INPUT, check_frames_input, open_archive

DESCRIPTION = """\
Compare an archive with the frames it was made from. Prints the raw size (float32 frames), the
archive's size, their ratio, bits per frame per vertex, the largest error of one coordinate
(max |x - x'|, the convention of SZ3 and zfp), the largest vertex error (Euclidean), the RMSE
(all also relative to the bounding-box diagonal of the first original frame) and the KG error,
100 ||A - A'|| / ||A - per-frame centroid|| (Frobenius norms over all frames). An archive with a
residual layer states a bound on every coordinate: verify checks it and exits 1 if it is broken.
An archive without one (encoded with --residual none) promises no bound. An archive with
particle groups (interior, liquid, boundary) has every group checked against the original's group
of that name, within that group's bound. ORIGINAL is anything "stretchskin encode" reads; it is
read a chunk of frames at a time."""


def register(subparsers) -> None:
    p = subparsers.add_parser("verify", help="measure an archive against the original frames",
                              description=DESCRIPTION)
    p.add_argument("archive", metavar="ARCHIVE.ssk", help="the archive")
    p.add_argument("original", metavar="ORIGINAL", help=f"the original frames: {FRAMES_INPUT}")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def verify(archive_path, original_path, chunk: int = 64) -> dict:
    """The measures ``verify`` prints, as a dict."""
    from .. import metrics
    from ..ingest import open_input
    archive = open_archive(archive_path)
    check_frames_input(original_path)
    source = open_input(original_path)
    if archive.frame_count != source.frame_count or archive.rig.vertex_count != source.vertex_count:
        raise InputError(f"{original_path}: {source.frame_count} frames x {source.vertex_count} vertices; "
                         f"the archive has {archive.frame_count} x {archive.rig.vertex_count}")
    acc = metrics.ErrorAccumulator()
    diag = None
    for first, block in source.chunks(chunk):
        if diag is None:
            diag = metrics.bbox_diagonal(block[0])
        acc.add(block, archive.frames(first, first + len(block)))
    size = archive.file_size
    raw = source.frame_count * source.vertex_count * 3 * 4
    groups = _verify_groups(archive, source, chunk)
    return {"groups": groups, "archive": str(archive_path), "original": str(original_path), "frames": source.frame_count,
            "vertices": source.vertex_count, "raw_bytes": raw, "archive_bytes": size, "ratio": raw / size,
            "bits_per_frame_vertex": 8.0 * size / (source.frame_count * source.vertex_count),
            "rmse": acc.rmse, "max_error": acc.max_error, "bbox_diagonal": diag,
            "rmse_rel": acc.rmse / diag if diag else float("nan"),
            "max_error_rel": acc.max_error / diag if diag else float("nan"), "kg": acc.kg,
            "max_abs_error": acc.max_abs, "max_abs_error_rel": acc.max_abs / diag if diag else float("nan"),
            "bound": archive.max_error,
            "bound_kept": None if archive.max_error is None else (acc.max_abs <= archive.max_error
                                                                  and all(g["bound_kept"] for g in groups))}


def _verify_groups(archive, source, chunk: int) -> list[dict]:
    """Each particle group of the archive other than the surface (spec 16) against the input's
    group of that name: kind, ids, the largest coordinate error against the group's bound."""
    from .. import metrics
    theirs = {g.name: g for g in source.groups}
    out = []
    for g in archive.groups[1:]:
        mine = theirs.get(g.name)
        if mine is None:
            raise InputError(f"the archive has a group {g.name!r}, the original has "
                             f"{', '.join(theirs) or 'no groups'}")
        if mine.count != g.count or not (mine.ids == g.ids).all():
            raise InputError(f"group {g.name!r}: the original's particle ids differ from the archive's")
        acc = metrics.ErrorAccumulator()
        frames = 1 if g.kind_name == "static" else archive.frame_count
        for first in range(0, frames, chunk):
            stop = min(first + chunk, frames)
            acc.add(mine.frames(first, stop), archive.frames(first, stop, group=g.name))
        out.append({"name": g.name, "kind": g.kind_name, "count": g.count, "bound": g.max_error,
                    "max_abs_error": acc.max_abs, "rmse": acc.rmse, "bound_kept": acc.max_abs <= g.max_error})
    return out


def run(args) -> int:
    r = verify(args.archive, args.original)
    broken = r["bound_kept"] is False
    if args.json:
        print(json.dumps(r, indent=2))
        return 1 if broken else 0
    print(f"archive        {r['archive']}")
    print(f"original       {r['original']} ({r['frames']} frames x {r['vertices']} vertices)")
    print(f"raw bytes      {r['raw_bytes']}")
    print(f"archive bytes  {r['archive_bytes']}")
    print(f"ratio          {r['ratio']:.2f}")
    print(f"bits/frame/vtx {r['bits_per_frame_vertex']:.4f}")
    print(f"max coordinate {r['max_abs_error']:.6g} ({r['max_abs_error_rel']:.3e} of the bbox diagonal "
          f"{r['bbox_diagonal']:.6g})")
    print(f"max vertex     {r['max_error']:.6g} ({r['max_error_rel']:.3e} of the bbox diagonal)")
    print(f"RMSE           {r['rmse']:.6g} ({r['rmse_rel']:.3e} of the bbox diagonal)")
    print(f"KG error       {r['kg']:.4f}")
    if r["bound"] is None:
        print("bound          none (the archive has no residual layer: its error is what the skin leaves)")
    else:
        verdict = "kept" if r["bound_kept"] else "BROKEN"
        print(f"bound          {r['bound']:.6g} per coordinate: {verdict}")
    for g in r["groups"]:
        print(f"group {g['name']:<8} {g['kind']}, {g['count']} particles: max coordinate {g['max_abs_error']:.6g}, "
              f"RMSE {g['rmse']:.6g}; bound {g['bound']:.6g}: {'kept' if g['bound_kept'] else 'BROKEN'}")
    if broken:
        worst = max([r] + r["groups"], key=lambda x: x["max_abs_error"] - x["bound"])
        whose = f"group {worst['name']}'s" if "name" in worst else "the archive's"
        print(f"stretchskin verify: a coordinate is {worst['max_abs_error']:.6g} from the original, beyond "
              f"{whose} bound {worst['bound']:.6g}", file=sys.stderr)
    return 1 if broken else 0
