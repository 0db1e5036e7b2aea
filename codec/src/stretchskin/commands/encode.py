"""``stretchskin encode INPUT OUT.ssk [options]``: particle frames to a stretch-skinned archive.

The input is opened (:func:`stretchskin.ingest.open_input`), its up direction and frame times
settled (:func:`stretchskin.ingest.with_conventions`), then the output's temporary file is
created, so that an existing output (without ``-f``) or an unwritable folder is reported before
the encode starts, and the archive is written into it (:mod:`stretchskin.container.atomic`).
With ``--workers N`` or ``--scheduler ADDRESS`` the blocks are coded on dask.distributed
workers (the same bytes). ``stretchskin encode INPUT... --out-dir DIR`` encodes many inputs, one
task each (:func:`stretchskin.encoder.parallel.encode_many`).
"""
from __future__ import annotations

import argparse
import math
import sys

from ..ingest import DEFAULT_FPS
from . import FRAMES_INPUT, UsageError, add_force, check_frames_input

DESCRIPTION = """\
Encode particle frames (or any animated triangle mesh with fixed connectivity) into a
stretch-skinned archive: a rig of bones fitted to the motion, skinning weights, per frame the
quantized bone transforms (a rotation, a pivot position and, with stretching, per-axis scales),
and the residual: what the skin gets wrong, coded so that every coordinate of every particle in
every frame is within the bound (--max-error, --max-error-rel; default 0.002 of the first frame's
bounding-box diagonal), like SZ3 and zfp. With --residual none the archive holds the skin alone:
smaller, played by any glTF viewer, but with no bound on its error.

INPUT is
  an .npz with positions [F, N, 3] and faces [M, 3] (optional: times [F] in seconds, up [3],
    gravity [3], unit_m or simulation_scale_m, particle_ids);
  a Sibernetic output folder (position_buffer.txt + membranes_buffer.txt);
  a folder of .obj/.ply frames, or a glob of them ("frames/*.obj"), taken in natural order.

Axes: the archive records which way is up, and export-gltf turns it to glTF's +Y. By default
that is the input's up (its up, else the opposite of its gravity), else +Y, the OBJ and glTF
convention. Time: the input's frame times, else {fps:g} frames a second (--fps, --dt).

The output is written atomically: an interrupted encode (Ctrl-C, SIGTERM) leaves no file behind,
and an existing output is kept unless -f/--force is given.""".format(fps=DEFAULT_FPS)

EXAMPLES = """\
examples:
  stretchskin encode worm.npz worm.ssk --max-error-rel 1e-3
  stretchskin encode sibernetic-run/ worm.ssk --bones 20
  stretchskin encode "horse/*.obj" horse.ssk --fps 24 --up y
  stretchskin encode runs/*.npz --out-dir archives/ --workers 4     # one task per input
  stretchskin encode long.npz long.ssk --workers 4                  # one input, blocks in parallel
  stretchskin encode runs/*.npz --out-dir archives/ --scheduler tcp://10.0.0.5:8786

exit status with --out-dir: 0 if every input was encoded, else the status of the first failed
input (one line per failure on standard error; the other outputs are written)."""


def _up(text):
    from ..ingest import parse_up
    try:
        return parse_up(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def register(subparsers) -> None:
    from ..encoder.stretch import TABLE1
    p = subparsers.add_parser("encode", help="encode particle frames or a mesh animation into an archive",
                              description=DESCRIPTION, epilog=EXAMPLES)
    p.add_argument("paths", nargs="+", metavar="INPUT OUT.ssk | INPUT...",
                   help=f"the input ({FRAMES_INPUT}) and the archive to write; with --out-dir, any "
                        "number of inputs")
    p.add_argument("--out-dir", metavar="DIR", default=None,
                   help="encode every INPUT to DIR/STEM.ssk, one task per input")
    cluster = p.add_mutually_exclusive_group()
    cluster.add_argument("--workers", type=int, default=None, metavar="N",
                         help="start a local dask cluster of N processes (one thread each): with --out-dir "
                              "the inputs are spread over them, with one input its blocks are (needs the scale "
                              "extra: pip install 'stretchskin[scale]')")
    cluster.add_argument("--scheduler", default=None, metavar="ADDRESS",
                         help="use the dask cluster whose scheduler is at ADDRESS (e.g. tcp://host:8786) instead")
    add_force(p)
    p.add_argument("--bones", type=int, default=30, help="number of bones (default: %(default)s)")
    p.add_argument("--skeleton", choices=("auto", "chain", "clusters"), default="auto",
                   help="a chain along the body (the paper's, for worm-like bodies), or clusters of vertices "
                        "that move alike (any mesh); auto picks one from the shape (default: auto)")
    p.add_argument("--stretch", choices=("none", "physical", "fitted"), default="physical",
                   help="how bones scale: none (rigid), physical (the paper's model of a soft body under "
                        "gravity; a chain only) or fitted (least-squares scales per frame) (default: %(default)s)")
    p.add_argument("--refine-weights", dest="refine_weights", action="store_true", default=None,
                   help="refit the skinning weights against the frames (default: on for clusters, off for a chain)")
    p.add_argument("--no-refine-weights", dest="refine_weights", action="store_false",
                   help="keep the weights computed from the rest pose")
    p.add_argument("--influences", type=int, default=None,
                   help="bones per vertex, 1 to 8 (default: 2 for a chain, 4 for clusters)")
    p.add_argument("--block-frames", type=int, default=None,
                   help="frames per stream block, the unit of random access (default: 128 with the residual, "
                        "32 without)")
    p.add_argument("--max-error", type=_bound, action="append", default=None, metavar="E | GROUP=E",
                   help="the bound on every coordinate of every particle, in scene units (with --residual "
                        "none: the most that quantization may add); GROUP=E sets one particle group's own bound "
                        "(e.g. liquid=0.5; repeat for more groups)")
    p.add_argument("--max-error-rel", type=_bound, action="append", default=None, metavar="R | GROUP=R",
                   help="the same as a fraction of the first frame's bounding-box diagonal (default: 0.002)")
    p.add_argument("--no-groups", dest="groups", action="store_false",
                   help="keep only the surface of an input with particle groups (interior, liquid, boundary)")
    p.add_argument("--residual", choices=("bound", "none"), default="bound",
                   help="bound: code the residual, so the archive keeps the bound (default); none: the skin "
                        "alone, no bound on the result")
    p.add_argument("--bind-bits", type=int, default=None, metavar="BITS",
                   help="Draco position bits of the rest pose (default: from the error bound)")
    p.add_argument("--scene-unit", type=float, default=None, metavar="M",
                   help="metres per scene unit (default: the input's, e.g. 7.4e-6 for Sibernetic, else 1)")
    p.add_argument("--up", type=_up, default=None, metavar="DIR",
                   help="which way is up: x, y, z, -x, -y, -z (write --up=-z), three numbers ('0,0,1'), or "
                        "auto (the input's, else estimated from the motion) (default: the input's, else +y)")
    time = p.add_mutually_exclusive_group()
    time.add_argument("--fps", type=_positive, default=None, metavar="F",
                      help="frames per second, replacing the input's frame times "
                           f"(default: the input's times, else {DEFAULT_FPS:g})")
    time.add_argument("--dt", type=_positive, default=None, metavar="S",
                      help="seconds between frames, replacing the input's frame times")
    p.add_argument("--youngs-modulus", dest="E", type=float, default=None, metavar="PA",
                   help=f"Young's modulus, Pa, for --stretch physical; default {TABLE1['E_pa']:g}, Table 1 of "
                        "the paper (Piovarci, Madaras and Durikovic); calibrated from the first frames "
                        "unless --no-calibrate")
    p.add_argument("--no-calibrate", dest="calibrate", action="store_false",
                   help="use the Young's modulus as given instead of calibrating it from the first frames")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    p.add_argument("--json", action="store_true", help="print the encoder's report as JSON")
    p.set_defaults(func=run)


def _bound(text: str):
    """``E`` (a number) or ``GROUP=E``: (None or the group's name, E)."""
    name, _, value = text.rpartition("=")
    try:
        e = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or GROUP=NUMBER, got {text!r}") from None
    return (name or None), e


def _bounds(args) -> dict:
    """The encoder options of --max-error and --max-error-rel: the archive's bound (one of them,
    at most once) and the groups' own (``group_max_error``, ``group_max_error_rel``)."""
    out = {}
    for flag, key in (("max_error", "max_error"), ("max_error_rel", "max_error_rel")):
        values = getattr(args, flag) or []
        whole = [e for name, e in values if name is None]
        if len(whole) > 1:
            raise UsageError(f"--{flag.replace('_', '-')} given {len(whole)} times without a group name")
        out[key] = whole[0] if whole else None
        groups = {name: e for name, e in values if name is not None}
        if groups:
            out[f"group_{key}"] = groups
    if out["max_error"] is not None and out["max_error_rel"] is not None:
        raise UsageError("give --max-error or --max-error-rel for the archive's bound, not both")
    return out


def run(args) -> int:
    import json

    from ..container.atomic import atomic_output
    from ..encoder.api import EncodeOptions, encode_source
    from ..encoder.parallel import cluster_client
    from ..ingest import open_input, with_conventions
    opts = {k: getattr(args, k) for k in ("bones", "skeleton", "stretch", "refine_weights", "influences",
                                           "block_frames", "bind_bits", "scene_unit", "calibrate", "groups")}
    opts.update(_bounds(args))
    opts["residual"] = args.residual == "bound"
    if args.E is not None:
        opts["E"] = args.E
    options = EncodeOptions(**opts).check()               # bad options before any work
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: expected a number of processes >= 1, got {args.workers}")
    if args.out_dir is not None:
        return _run_many(args, opts)
    if len(args.paths) != 2:
        raise UsageError(f"expected INPUT OUT.ssk (or inputs with --out-dir DIR), got {len(args.paths)} path(s)")
    args.input, args.output = args.paths
    check_frames_input(args.input)
    source = with_conventions(open_input(args.input), up=args.up, fps=args.fps, dt=args.dt)
    with atomic_output(args.output, overwrite=args.force) as fh, \
            cluster_client(workers=args.workers, scheduler=args.scheduler) as client:
        result = encode_source(source, None, options, progress=not args.quiet, client=client)
        fh.write(result.data)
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
        if rep.get("residual"):
            outliers = rep["outlier_vertices"]
            print(f"  bound {rep['bound']:.4g} per coordinate ({rep['bound_rel']:.3g} of the diagonal): largest error "
                  f"{rep['max_abs_error']:.4g}; the skin alone left up to {rep['skin_max_abs_error']:.4g}, the residual "
                  f"takes {rep['residual_bytes']} bytes"
                  + (f"; {len(outliers)} particle(s) the skin does not follow, carried by the residual: "
                     f"{outliers[:10]}{' ...' if len(outliers) > 10 else ''}" if outliers else ""),
                  file=sys.stdout)
        else:
            print("  no residual layer (--residual none): the error above is what the skin leaves, with no bound",
                  file=sys.stdout)
        if rep.get("groups"):
            print(f"  every particle of every group: {sum(g['count'] for g in rep['groups'])} particles, "
                  f"{rep['ratio_all_particles']:.1f}x smaller than float32 (static groups once)", file=sys.stdout)
        for g in rep.get("groups", []):
            measured = f", largest error {g['max_abs_error']:.4g}" if "max_abs_error" in g else ""
            print(f"  group {g['name']} ({g['kind']}, {g['count']} particles): bound {g['bound']:.4g}{measured}, "
                  f"{g['bytes']} bytes, {g['bits_per_particle_frame']:.3f} bits/particle/frame", file=sys.stdout)
    return 0


def _run_many(args, opts: dict) -> int:
    """``--out-dir``: every input to DIR/STEM.ssk; one line per input (unless --quiet), one line
    per failure on standard error; the status of the first failure."""
    from pathlib import Path

    from ..encoder.parallel import encode_many
    if not Path(args.out_dir).is_dir():
        raise FileNotFoundError(2, "cannot write: no such folder (--out-dir)", args.out_dir)
    outcomes = encode_many(args.paths, args.out_dir, workers=args.workers, scheduler=args.scheduler,
                           overwrite=args.force, progress=not args.quiet,
                           conventions={"up": args.up, "fps": args.fps, "dt": args.dt}, **opts)
    status = 0
    if args.json:
        import json
        print(json.dumps([{"input": o.input, "output": o.output, "ok": o.ok, "error": o.error, "code": o.code,
                           "report": o.report} for o in outcomes],
                         default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v), indent=2))
    for o in outcomes:
        if o.ok and not args.quiet and not args.json:
            r = o.report
            print(f"{o.output}: {r['frames']} frames x {r['vertices']} vertices, {r['archive_bytes']} bytes, "
                  f"{r['bits_per_frame_vertex']:.3f} bits/frame/vertex, {r['seconds']:.1f} s")
        elif not o.ok:
            print(f"stretchskin encode: error: {o.input}: {o.error}", file=sys.stderr)
            status = status or o.code
    if not args.quiet and not args.json:
        print(f"{sum(o.ok for o in outcomes)} of {len(outcomes)} inputs encoded to {args.out_dir}")
    return status
