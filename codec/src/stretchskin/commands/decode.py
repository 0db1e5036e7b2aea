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
left untouched unless -f/--force is given.

An archive with particle groups (interior, liquid, boundary: format 1.3) writes every group into
the .npz, under the keys of the Sibernetic npz (all_positions, liquid_positions, particle_ids,
...) and as NAME_positions, NAME_ids, NAME_attribute; --group NAME writes one group's positions
to .f32/.obj/.ply instead of the surface (points only). --sibernetic DIR writes DIR/position_buffer.txt and
DIR/membranes_buffer.txt in Sibernetic's own text layout (OUT is then not given)."""

EXAMPLES = """\
examples:
  stretchskin decode worm.ssk worm.npz
  stretchskin decode run.ssk --sibernetic run-decoded/          (Sibernetic's position_buffer.txt)
  stretchskin decode run.ssk liquid.f32 --group liquid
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
    p.add_argument("output", metavar="OUT", nargs="?", help="file to write: .npz, .f32 or - (standard output), "
                                                             "or an OBJ/PLY name with a %%d frame-number field")
    p.add_argument("--frames", default=None, metavar="A:B", help=FRAMES_HELP)
    p.add_argument("--group", default=None, metavar="NAME", help="decode this particle group instead of the surface "
                   "(.f32, .obj, .ply: the group's particles, in its ids' order, without faces)")
    p.add_argument("--sibernetic", default=None, metavar="DIR", help="write Sibernetic's position_buffer.txt and "
                   "membranes_buffer.txt into DIR (every particle of every group)")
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
    if (args.output is None) == (args.sibernetic is None):
        raise UsageError("give OUT or --sibernetic DIR (one of them)")
    if args.sibernetic is not None:
        return _run_sibernetic(args)
    kind = output_kind(args.output)
    archive = open_archive(args.input)
    with archive:
        start, stop = frame_range(args.frames, archive.frame_count)
        faces = np.asarray(archive.rig.faces, dtype=np.int32)
        n = archive.rig.vertex_count
        group = 0
        if args.group is not None:
            if kind == ".npz":
                raise UsageError("--group: an .npz holds every group already; give .f32, .obj or .ply")
            try:
                group = archive.group(args.group).name
            except KeyError as exc:
                raise UsageError(str(exc.args[0])) from None
            faces = np.zeros((0, 3), dtype=np.int32)
            n = archive.group(group).count
        frames_of = lambda a, b: archive.frames(a, b, group=group)  # noqa: E731
        if args.output == "-":
            out = sys.stdout.buffer
            for s in range(start, stop, BATCH):
                out.write(np.ascontiguousarray(frames_of(s, min(s + BATCH, stop)), dtype="<f4").tobytes())
            out.flush()
            print(f"-: frames {start}:{stop} ({stop - start} x {n} vertices, raw float32)", file=sys.stderr)
            return 0
        if kind in SEQUENCE_FORMATS:
            names = sequence_names(args.output, start, stop)
            if not args.force:
                refuse_existing(names)
            writer = write_obj if kind == ".obj" else write_ply
            for s in range(start, stop, BATCH):
                block = frames_of(s, min(s + BATCH, stop))
                for k, frame in enumerate(block):
                    with atomic_output(names[s + k - start], overwrite=args.force) as fh:
                        writer(fh, frame, faces, f"stretchskin: {args.input} frame {s + k}")
            shown = names[0] if len(names) == 1 else f"{names[0]} .. {names[-1]}"
            print(f"{shown}: frames {start}:{stop} ({stop - start} x {n} vertices, {kind[1:].upper()})")
            return 0
        with atomic_output(args.output, overwrite=args.force) as fh:
            if kind == ".npz":
                times = archive.times[start:stop]
                from ..decode.sibernetic import npz_arrays
                arrays = (npz_arrays(archive, start, stop) if len(archive.groups) > 1
                          else {"positions": archive.frames(start, stop)})
                np.savez(fh, faces=faces, times=times, **arrays)
            else:
                for s in range(start, stop, BATCH):
                    fh.write(np.ascontiguousarray(frames_of(s, min(s + BATCH, stop)), dtype="<f4").tobytes())
    groups = f", {len(archive.groups)} particle groups" if kind == ".npz" and len(archive.groups) > 1 else ""
    print(f"{args.output}: frames {start}:{stop} ({stop - start} x {n} vertices, {kind[1:]}{groups})")
    return 0


def _run_sibernetic(args) -> int:
    from ..errors import InputError
    from ..decode.sibernetic import write_sibernetic
    archive = open_archive(args.input)
    with archive:
        start, stop = frame_range(args.frames, archive.frame_count)
        if not args.force:
            refuse_existing([os.path.join(args.sibernetic, "position_buffer.txt"),
                             os.path.join(args.sibernetic, "membranes_buffer.txt")])
        try:
            write_sibernetic(archive, args.sibernetic, start=start, stop=stop, overwrite=args.force)
        except InputError as exc:
            raise UsageError(f"{args.input}: cannot write Sibernetic's layout: {exc}") from None
        total = sum(g.count for g in archive.groups)
    print(f"{args.sibernetic}: position_buffer.txt and membranes_buffer.txt, frames {start}:{stop}, "
          f"{total} particles in {len(archive.groups)} groups")
    return 0
