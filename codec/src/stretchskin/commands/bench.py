"""``stretchskin bench INPUT... [--out DIR] [--quick] [--plot]``: the rate-distortion benchmark.

The benchmark is :mod:`stretchskin.bench`, part of the installed package. stretchskin and the
baselines on the base dependencies run with the plain install; fpzip, zfp, SZ3 and the plots
need the ``bench`` extra (``pip install 'stretchskin[bench]'``), and a missing one is named.

* ``stretchskin bench ../shared/data --out benchmarks/results --plot`` runs every method on every
  dataset, prints one line per run, writes ``results.jsonl``, the plots and ``summary.md``;
* ``--quick``: the first frames of each dataset and a few settings per method (what CI runs);
* ``stretchskin bench --plot --out DIR`` (no INPUT): redraw the plots and tables from
  ``DIR/results.jsonl`` alone (or from the ``.jsonl`` files given as INPUT).
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

QUICK_FRAMES = 24


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="rate-distortion benchmark against other compressors",
                              description="Rate-distortion benchmark: every method encodes, decodes for "
                                          "real, is checked and measured; one line per run, a JSONL "
                                          "file, plots and Pareto tables.")
    p.add_argument("inputs", nargs="*", metavar="INPUT",
                   help=".npz sequences, folders holding them (searched recursively), the "
                        "openworm-reference folder, or (with --plot alone) .jsonl results")
    p.add_argument("--out", default="bench-out", help="output folder (default: %(default)s)")
    p.add_argument("--quick", action="store_true",
                   help=f"first {QUICK_FRAMES} frames of each input, a few settings per method (< 2 min)")
    p.add_argument("--plot", action="store_true", help="draw plots and summary.md from the JSONL")
    p.add_argument("--readme", default=None, help="also write the summary between the result markers of this file")
    p.add_argument("--only", action="append", default=None, metavar="METHOD",
                   help="run only this method or curve (repeatable), e.g. --only sz3 --only stretchskin-fitted")
    p.add_argument("--frames", type=int, default=None, help="use only the first N frames of each input")
    p.add_argument("--keep-going", action="store_true",
                   help="record a broken round trip as a failed run instead of stopping")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..bench import datasets, report, runner

    out = Path(args.out)
    jsonl_inputs = [Path(i) for i in args.inputs if str(i).endswith(".jsonl")]
    data_inputs = [i for i in args.inputs if not str(i).endswith(".jsonl")]
    if not data_inputs:
        if not args.plot:
            print("stretchskin bench: give INPUT datasets, or --plot to redraw from results", file=sys.stderr)
            return 2
        sources = jsonl_inputs or [out / "results.jsonl"]
        for src in sources:
            if not src.is_file():
                print(f"stretchskin bench: no results to plot: {src} not found", file=sys.stderr)
                return 2
            files = report.write_reports(src, out, Path(args.readme) if args.readme else None)
            print(f"plots: {', '.join(str(out / f) for f in files.values())}; table: {out / 'summary.md'}")
        return 0

    paths = datasets.discover(data_inputs)
    if not paths:
        print(f"stretchskin bench: no datasets found in {' '.join(data_inputs)}", file=sys.stderr)
        return 2
    frames = args.frames or (QUICK_FRAMES if args.quick else None)
    loaded = []
    for p in paths:
        ds = datasets.load(p)
        loaded.append(ds.head(frames) if frames else ds)
    out.mkdir(parents=True, exist_ok=True)
    jsonl = out / "results.jsonl"
    writer = report.JsonlWriter(jsonl, report.environment(sys.argv, args.quick))
    from tqdm import tqdm

    print(report.header_line(), flush=True)

    def on_record(rec):
        writer.write(rec)
        tqdm.write(report.format_line(rec))
        sys.stdout.flush()

    pairs = runner.plan(loaded, quick=args.quick, only=args.only)
    t0 = time.perf_counter()
    try:
        records = runner.run(pairs, on_record, progress=not args.no_progress, keep_going=args.keep_going)
        writer.write({"type": "done", "wall_s": time.perf_counter() - t0, "runs": len(records),
                      "load_average_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None})
    finally:
        writer.close()
    failed = [r for r in records if r["status"] == "failed"]
    skipped = sorted({r["error"] for r in records if r["status"] == "skipped"})
    print(f"{len(records)} runs: {len(records) - len(failed) - sum(r['status'] == 'skipped' for r in records)} ok, "
          f"{len(failed)} failed, {sum(r['status'] == 'skipped' for r in records)} skipped; records in {jsonl}")
    for reason in skipped:
        print(f"skipped: {reason}")
    if args.plot:
        files = report.write_reports(jsonl, out, Path(args.readme) if args.readme else None)
        print(f"plots: {', '.join(str(out / f) for f in files.values())}; table: {out / 'summary.md'}")
    return 1 if failed else 0
