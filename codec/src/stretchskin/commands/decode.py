"""``stretchskin decode IN.ssk OUT [--frames A:B] [-f]``: reconstruct frames, written in the
format that OUT's extension names (:data:`FORMATS`). Every file is written atomically."""
from __future__ import annotations

import errno
import os
import re
import sys
from pathlib import Path

import numpy as np

from . import FRAMES_HELP, UsageError, add_force, frame_range, open_archive

DESCRIPTION = """\
Reconstruct the frames of an archive. OUT's extension picks the format:

  frames.npz        numpy archive: positions float32 [F, N, 3], faces int32 [M, 3], times [F] (s)
  frames.f32        raw little-endian float32, frame after frame, [F, N, 3] (as the C and
                    TypeScript ssk-decode write it); "-" writes the same to standard output
  out/f_%04d.obj    one Wavefront OBJ per frame; the %d field (here %04d: 4 digits) is the
  out/f_%04d.ply    archive's frame number; .ply writes binary little-endian PLY instead

The vertices keep the order of the encoder's input. A single frame (--frames N) may be written
to a name without a %d field (pose.obj). The output folder must exist. An existing output is
left untouched unless -f/--force is given."""

EXAMPLES = """\
examples:
  stretchskin decode worm.ssk worm.npz
  stretchskin decode worm.ssk frames.f32 --frames 0:100
  stretchskin decode horse.ssk obj/horse_%04d.obj --frames 10:20    (horse_0010.obj .. horse_0019.obj)"""

FORMATS = (".npz", ".f32", ".obj", ".ply")
SEQUENCE_FORMATS = (".obj", ".ply")
_FIELD = re.compile(r"%(0?\d*)d")
BATCH = 64            # frames decoded at a time for the streamed formats


def register(subparsers) -> None:
    p = subparsers.add_parser("decode", help="reconstruct frames into .npz, raw .f32, or OBJ/PLY files",
                              description=DESCRIPTION, epilog=EXAMPLES)
    p.add_argument("input", metavar="IN.ssk", help="the archive")
    p.add_argument("output", metavar="OUT", help="file to write: .npz, .f32 or - (standard output), "
                                                 "or an OBJ/PLY name with a %%d frame-number field")
    p.add_argument("--frames", default=None, metavar="A:B", help=FRAMES_HELP)
    add_force(p)
    p.set_defaults(func=run)


def output_kind(output: str) -> str:
    """The format extension of ``output`` ('-' is .f32 on standard output)."""
    if output == "-":
        return ".f32"
    if os.path.isdir(output):
        raise IsADirectoryError(errno.EISDIR, "cannot write: is a folder; expected a file name (one file a "
                                f"frame: a name with a %d field, e.g. {os.path.join(output, 'frame_%04d.obj')})",
                                output)
    ext = Path(output).suffix.lower()
    if ext not in FORMATS:
        raise UsageError(f"{output}: unknown output format {ext or '(no extension)'!r}; expected a name "
                         "ending in .npz or .f32, '-' (raw float32 to standard output), or an .obj/.ply name "
                         "with a frame-number field such as frames/f_%04d.obj")
    return ext


def sequence_names(output: str, start: int, stop: int) -> list[str]:
    """One file name per frame: the single ``%d`` field of ``output`` replaced by the frame number."""
    name = os.path.basename(output)
    fields = _FIELD.findall(name)
    if len(fields) > 1:
        raise UsageError(f"{output}: expected one %d frame-number field in the file name, found {len(fields)}")
    if not fields:
        if stop - start == 1:
            return [output]
        raise UsageError(f"{output}: {stop - start} frames need a frame-number field in the file name, "
                         f"e.g. {os.path.join(os.path.dirname(output), 'frame_%04d' + Path(output).suffix)}")
    head = os.path.dirname(output)
    return [os.path.join(head, _FIELD.sub(lambda m: m.group(0) % f, name, count=1)) for f in range(start, stop)]


def refuse_existing(paths) -> None:
    """Before writing anything: an existing output is an error (unless --force)."""
    existing = [p for p in paths if os.path.lexists(p) and not os.path.isdir(p)]
    if existing:
        more = f" (and {len(existing) - 1} more of the {len(paths)} outputs)" if len(existing) > 1 else ""
        raise FileExistsError(errno.EEXIST, f"already exists{more}", str(existing[0]))


def write_obj(fh, vertices: np.ndarray, faces: np.ndarray, comment: str) -> None:
    """Wavefront OBJ: ``v x y z`` (9 significant digits: float32 exactly) and 1-based ``f a b c``."""
    fh.write(f"# {comment}\n".encode())
    np.savetxt(fh, np.asarray(vertices, dtype=np.float64), fmt="v %.9g %.9g %.9g")
    np.savetxt(fh, np.asarray(faces, dtype=np.int64) + 1, fmt="f %d %d %d")


def write_ply(fh, vertices: np.ndarray, faces: np.ndarray, comment: str) -> None:
    """Binary little-endian PLY: float32 x, y, z per vertex; uchar-counted int32 triangles."""
    header = (f"ply\nformat binary_little_endian 1.0\ncomment {comment}\nelement vertex {len(vertices)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    fh.write(header.encode("ascii"))
    fh.write(np.ascontiguousarray(vertices, dtype="<f4").tobytes())
    rec = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"] = 3
    rec["i"] = faces
    fh.write(rec.tobytes())


def run(args) -> int:
    from ..container.atomic import atomic_output
    kind = output_kind(args.output)
    archive = open_archive(args.input)
    with archive:
        start, stop = frame_range(args.frames, archive.frame_count)
        faces = np.asarray(archive.rig.faces, dtype=np.int32)
        n = archive.rig.vertex_count
        if args.output == "-":
            out = sys.stdout.buffer
            for s in range(start, stop, BATCH):
                out.write(np.ascontiguousarray(archive.frames(s, min(s + BATCH, stop)), dtype="<f4").tobytes())
            out.flush()
            print(f"-: frames {start}:{stop} ({stop - start} x {n} vertices, raw float32)", file=sys.stderr)
            return 0
        if kind in SEQUENCE_FORMATS:
            names = sequence_names(args.output, start, stop)
            if not args.force:
                refuse_existing(names)
            writer = write_obj if kind == ".obj" else write_ply
            for s in range(start, stop, BATCH):
                block = archive.frames(s, min(s + BATCH, stop))
                for k, frame in enumerate(block):
                    with atomic_output(names[s + k - start], overwrite=args.force) as fh:
                        writer(fh, frame, faces, f"stretchskin: {args.input} frame {s + k}")
            shown = names[0] if len(names) == 1 else f"{names[0]} .. {names[-1]}"
            print(f"{shown}: frames {start}:{stop} ({stop - start} x {n} vertices, {kind[1:].upper()})")
            return 0
        with atomic_output(args.output, overwrite=args.force) as fh:
            if kind == ".npz":
                times = archive.times[start:stop]
                np.savez(fh, positions=archive.frames(start, stop), faces=faces, times=times)
            else:
                for s in range(start, stop, BATCH):
                    fh.write(np.ascontiguousarray(archive.frames(s, min(s + BATCH, stop)), dtype="<f4").tobytes())
    print(f"{args.output}: frames {start}:{stop} ({stop - start} x {n} vertices, {kind[1:]})")
    return 0
