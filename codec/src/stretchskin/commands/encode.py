"""``stretchskin encode INPUT OUT.ssk [options]``: particle frames to a stretch-skinned archive.

INPUT is an ``.npz`` (``positions`` [F, N, 3], ``faces`` [M, 3]), a Sibernetic output folder
(``position_buffer.txt`` + ``membranes_buffer.txt``), or a folder or glob of OBJ/PLY frames.
The output is written atomically: an interrupted encode (Ctrl-C) leaves no file behind.
"""
from __future__ import annotations

import sys


def _up(text):
    parts = [float(x) for x in text.replace(",", " ").split()]
    if len(parts) != 3:
        raise ValueError("expected 3 numbers")
    return tuple(parts)


def register(subparsers) -> None:
    p = subparsers.add_parser("encode", help="encode particle frames into an archive", description=__doc__)
    p.add_argument("input", help=".npz, Sibernetic output folder, or folder/glob of .obj/.ply frames")
    p.add_argument("output", help="archive to write (.ssk)")
    p.add_argument("--bones", type=int, default=30, help="number of bones (default: %(default)s)")
    p.add_argument("--skeleton", choices=("auto", "chain", "clusters"), default="auto",
                   help="chain along the body (the paper) or clusters of vertices that move alike (default: auto)")
    p.add_argument("--stretch", choices=("none", "physical", "fitted"), default="physical",
                   help="scale model: rigid, the paper's physical model, or least-squares scales (default: %(default)s)")
    p.add_argument("--refine-weights", dest="refine_weights", action="store_true", default=None,
                   help="refit the weights against the frames (default: on for clusters, off for a chain)")
    p.add_argument("--no-refine-weights", dest="refine_weights", action="store_false")
    p.add_argument("--influences", type=int, default=None, help="bones per vertex (default: 2 chain, 4 clusters)")
    p.add_argument("--block-frames", type=int, default=32, help="frames per stream block (default: %(default)s)")
    err = p.add_mutually_exclusive_group()
    err.add_argument("--max-error", type=float, default=None,
                     help="most that quantization may add to any vertex, scene units")
    err.add_argument("--max-error-rel", type=float, default=None,
                     help="the same as a fraction of the first frame's bbox diagonal (default: 0.002)")
    p.add_argument("--bind-bits", type=int, default=None, help="Draco position bits of the bind pose (default: from the error)")
    p.add_argument("--scene-unit", type=float, default=None,
                   help="metres per scene unit (default: from the input, e.g. 7.4e-6 for Sibernetic, else 1)")
    p.add_argument("--up", type=_up, default=None, help="up direction 'x,y,z' (default: from the input, else estimated)")
    p.add_argument("--youngs-modulus", dest="E", type=float, default=None, help="E in Pa for --stretch physical (default: Table 1, 3770)")
    p.add_argument("--no-calibrate", dest="calibrate", action="store_false",
                   help="use E as given instead of calibrating it from the first frames")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    p.add_argument("--json", action="store_true", help="print the encoder's report as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from ..encode.api import EncodeOptions, encode_source
    from ..ingest import open_input
    opts = {k: getattr(args, k) for k in ("bones", "skeleton", "stretch", "refine_weights", "influences",
                                           "block_frames", "max_error", "max_error_rel", "bind_bits",
                                           "scene_unit", "up", "calibrate")}
    if args.E is not None:
        opts["E"] = args.E
    source = open_input(args.input)
    result = encode_source(source, args.output, EncodeOptions(**opts), progress=not args.quiet)
    rep = result.report
    if args.json:
        out = {k: v for k, v in rep.items() if k not in ("measured", "predicted")}
        print(json.dumps(out, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o), indent=2))
    elif not args.quiet:
        print(f"{args.output}: {rep['frames']} frames x {rep['vertices']} vertices, {rep['bones']} bones "
              f"({rep['skeleton']}, stretch {rep['stretch']}): {rep['archive_bytes']} bytes, "
              f"{rep['ratio']:.1f}x smaller than float32 frames, {rep['bits_per_frame_vertex']:.3f} bits/frame/vertex; "
              f"RMSE {rep['rmse']:.4g}, max {rep['max_error']:.4g}, KG {rep['kg']:.3f}; {rep['seconds']:.1f} s",
              file=sys.stdout)
    return 0
