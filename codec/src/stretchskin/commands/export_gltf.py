"""``stretchskin export-gltf IN.ssk OUT.glb [--frames A:B] [--draco] [--fps F] [--quantize] [-f]``:
the archive as a skinned, animated glTF 2.0 binary (:func:`stretchskin.gltf.export_gltf`)."""
from __future__ import annotations

import errno
import os

from . import FRAMES_HELP, add_force, frame_range, open_archive

DESCRIPTION = """\
Export an archive as a skinned, animated glTF 2.0 binary (.glb) that glTF viewers (Blender,
three.js, the Khronos sample viewer) play: the bind pose, one joint per bone, and one
animation sampled at the archive's frames, with nothing resampled. By default the archive's
up axis becomes glTF's +Y and its unit metres (docs/gltf.md)."""


def register(subparsers) -> None:
    p = subparsers.add_parser("export-gltf", help="export an archive as an animated glTF 2.0 binary (.glb)",
                              description=DESCRIPTION)
    p.add_argument("input", metavar="IN.ssk", help="the archive")
    p.add_argument("output", metavar="OUT.glb", help="the glTF binary to write (atomically)")
    p.add_argument("--frames", default=None, metavar="A:B", help=FRAMES_HELP)
    p.add_argument("--draco", action="store_true",
                   help="compress the mesh with KHR_draco_mesh_compression (the viewer needs a Draco decoder)")
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="play the frames at F per second instead of at the archive's times (no resampling)")
    p.add_argument("--quantize", action="store_true",
                   help="i16 positions, i8 normals (KHR_mesh_quantization) and i16 rotations: smaller; "
                        "adds about 1e-5 of the bounding-box diagonal (docs/gltf.md)")
    p.add_argument("--no-normals", action="store_true", help="leave out vertex normals (viewers shade flat)")
    p.add_argument("--keep-axes", action="store_true",
                   help="keep the archive's axes and unit (default: its up axis becomes +Y, the unit metres)")
    p.add_argument("--draco-bits", type=int, default=None, metavar="BITS",
                   help="Draco position bits (default: lossless for the archive's own bind pose, else 16)")
    add_force(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..gltf import export_gltf
    archive = open_archive(args.input)
    with archive:
        frames = frame_range(args.frames, archive.frame_count)
        if not args.force and os.path.lexists(args.output) and not os.path.isdir(args.output):
            raise FileExistsError(errno.EEXIST, "already exists", str(args.output))     # before the work
        r = export_gltf(archive, args.output, frames=frames, draco=args.draco, fps=args.fps,
                        quantize=args.quantize, normals=not args.no_normals, scene_axes=not args.keep_axes,
                        draco_bits=args.draco_bits, overwrite=args.force)
    ext = ", ".join(r.extensions) or "no extensions"
    print(f"{r.path}: {r.bytes:,} bytes, frames {r.frames[0]}:{r.frames[1]} ({r.duration:.4g} s), "
          f"{r.vertices:,} vertices, {r.joints} joints, {ext}")
    if r.dropped_residual is not None:
        print(f"note: glTF plays the skin alone; the archive's residual layer (bound {archive.max_error:.4g}) is "
              f"left out, which moves a coordinate by up to {r.dropped_residual:.4g}")
    others = archive.groups[1:]
    if others:
        print(f"note: glTF holds the surface mesh alone; the archive's {len(others)} other particle group(s) "
              f"({', '.join(f'{g.name}: {g.count}' for g in others)} particles) are left out")
    frames = r.frames[1] - r.frames[0]
    if args.fps is None and frames > 1:
        step = r.duration / (frames - 1)
        if not 1e-3 <= step <= 0.5:
            print(f"note: the archive's frames are {step:.3g} s apart and viewers play them in real time; "
                  f"--fps 30 plays 30 frames a second")
    return 0
