"""``stretchskin info FILE [--json]``: header, chunk table with CRC status, counts, sizes."""
from __future__ import annotations

import json

from ..container import layout
from ..container.reader import Source, check_crc, read_chunk_head, read_header
from ..errors import StretchSkinError
from . import check_input_file

DESCRIPTION = """\
Describe an archive: its format version, every chunk with its offset, length and CRC status,
the counts (vertices, faces, bones, frames, blocks), the bytes each section takes and the
compression ratio against raw float32 frames. The chunk table is read without interpreting the
chunks, so it also shows how far a damaged file is intact; the exit status is then the error's
code (1-10, see "stretchskin --help")."""


def chunk_table(path) -> tuple[tuple[int, int], list[dict]]:
    """Every chunk with its CRC status, read without interpreting payloads (works on damaged files
    as far as their chunk structure goes: the walk stops at the first chunk head that cannot be
    read, and the decoder then names the error)."""
    src = Source(path)
    try:
        version = read_header(src)
        rows, offset = [], layout.HEADER_SIZE
        while offset < src.size:
            try:
                ref = read_chunk_head(src, offset, layout.HARD_LIMITS)
            except StretchSkinError:
                break
            try:
                check_crc(src, ref)
                crc = "ok"
            except StretchSkinError:
                crc = "BAD"
            rows.append({"type": ref.name, "offset": ref.offset, "length": ref.length,
                         "critical": layout.is_critical(ref.type), "crc": crc})
            offset = ref.end
            if ref.type == layout.SEND:
                break
        return version, rows
    finally:
        src.close()


def run(args) -> int:
    import stretchskin
    check_input_file(args.file)
    version, rows = chunk_table(args.file)
    report = {"file": str(args.file), "version": f"{version[0]}.{version[1]}", "chunks": rows}
    status = 0
    try:
        a = stretchskin.open(args.file, verify=True)
    except StretchSkinError as exc:
        report["error"] = {"code": exc.code, "name": type(exc).name, "message": str(exc), "offset": exc.offset}
        status = exc.code
    else:
        s = a.section_sizes()
        n, f = a.rig.vertex_count, a.frame_count
        # every particle of every frame as float32 (a static group once: it is logged once)
        raw = sum(12 * g.count * (1 if g.kind == layout.KIND_STATIC else f) for g in a.groups)
        particles = sum(g.count for g in a.groups)
        report.update({
            "vertices": n, "faces": a.rig.face_count, "bones": a.rig.bone_count, "influences": a.rig.influences,
            "frames": f, "blocks": a.header.block_count, "scale": a.header.scale_mode == layout.SCALE_AXIS,
            "duration_s": float(a.times[-1] - a.times[0]) if f > 1 else 0.0,
            "steps": {"rotation_rad": a.header.rotation_step, "translation": a.header.translation_step,
                      "scale_log": a.header.scale_step},
            "bytes": {"total": s.total, "header": s.header, "meta": s.meta, "bind_pose": s.bind, "bones": s.bones,
                      "weights": s.skin, "stream_index": s.stream_index, "frame_blocks": s.blocks,
                      "residual": s.residual, "groups": s.groups, "other": s.other},
            "groups": [{"name": g.name, "kind": g.kind_name, "count": g.count, "max_error": g.max_error,
                        "attribute": g.attribute is not None} for g in a.groups],
            "max_error": a.max_error,
            "bytes_per_frame": (s.blocks + s.residual) / f, "raw_float32_bytes": raw, "ratio": raw / s.total,
            "bits_per_frame_per_vertex": 8 * s.total / (f * particles),
            "metadata": {k: v for k, v in a.metadata.items() if k not in ("source_ids", "source_id_runs", "times")},
        })
        a.close()
    if args.json:
        print(json.dumps(report, indent=2, default=str))
        return status
    print(f"{report['file']}: stretchskin format {report['version']}")
    print(f"  {'chunk':6} {'offset':>10} {'length':>10}  crc  critical")
    for r in rows:
        print(f"  {r['type']:6} {r['offset']:>10} {r['length']:>10}  {r['crc']:4} {'yes' if r['critical'] else 'no'}")
    if "error" in report:
        print(f"  error: {report['error']['message']}")
        return status
    b = report["bytes"]
    print(f"  {report['vertices']} vertices, {report['faces']} faces, {report['bones']} bones x {report['influences']} "
          f"influences, {report['frames']} frames in {report['blocks']} blocks, scale: {'yes' if report['scale'] else 'no'}")
    print(f"  bytes: total {b['total']} = bind pose {b['bind_pose']} + weights {b['weights']} + bones {b['bones']} "
          f"+ meta {b['meta']} + index {b['stream_index']} + blocks {b['frame_blocks']} + residual {b['residual']} "
          + (f"+ groups {b['groups']} " if b["groups"] else "") + f"+ other {b['other'] + b['header']}")
    if len(report["groups"]) > 1:
        for g in report["groups"]:
            print(f"  group {g['name']}: {g['kind']}, {g['count']} particles, bound {g['max_error']:.6g}"
                  + (", with attribute" if g["attribute"] else ""))
    if report["max_error"] is None:
        print("  no residual layer: no bound on the error (what the skin leaves)")
    else:
        print(f"  residual layer: every coordinate within {report['max_error']:.6g} of the original")
    print(f"  {report['bytes_per_frame']:.1f} bytes per frame, ratio {report['ratio']:.1f} against raw float32, "
          f"{report['bits_per_frame_per_vertex']:.3f} bits per frame per "
          + ("particle (every group)" if len(report["groups"]) > 1 else "vertex"))
    return status


def register(sub):
    p = sub.add_parser("info", help="describe an archive: chunks, CRCs, counts, bytes per section",
                       description=DESCRIPTION)
    p.add_argument("file", metavar="FILE.ssk", help="the archive")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.set_defaults(func=run)
