"""``stretchskin bench INPUT... [--out DIR] [--quick] [--plot]``: the rate-distortion benchmark.

The benchmark is :mod:`stretchskin.bench`, part of the installed package. stretchskin and the
baselines on the base dependencies run with the plain install; fpzip, zfp, SZ3 and the plots
need the ``bench`` extra (``pip install 'stretchskin[bench]'``), and a missing one is named.

* ``stretchskin bench ../shared/data --out benchmarks/results --plot`` runs every method on every
  dataset, prints one line per run and, at the end, each dataset's bounds table (the methods
  that bound every coordinate, side by side at each bound), writes ``results.jsonl``, the plots
  and ``summary.md``;
* ``--quick``: the first frames of each dataset and a few settings per method (what CI runs);
* ``stretchskin bench --plot --out DIR`` (no INPUT): redraw the plots and tables from
  ``DIR/results.jsonl`` alone (or from the ``.jsonl`` files given as INPUT).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

QUICK_FRAMES = 24


def _frame_count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 2:
        raise argparse.ArgumentTypeError(f"expected a whole number of frames >= 2, found {text!r}")
    return n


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
    p.add_argument("--frames", type=_frame_count, default=None, metavar="N",
                   help="use only the first N frames of each input (N >= 2)")
    p.add_argument("--keep-going", action="store_true",
                   help="record a broken round trip as a failed run instead of stopping")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _plot_reports(report, jsonl: Path, out: Path, readme) -> None:
    files = report.write_reports(jsonl, out, Path(readme) if readme else None)
    print(f"plots: {', '.join(str(out / f) for f in files.values())}; table: {out / 'summary.md'}")


def run(args) -> int:
    from ..bench import datasets, report, runner

    if args.plot:
        try:
            report.require_plotting()           # before the runs, not after them
        except report.PlottingUnavailable as exc:
            print(f"stretchskin bench: --plot: {exc}", file=sys.stderr)
            return 2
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
            _plot_reports(report, src, out, args.readme)
        return 0

    paths = datasets.discover(data_inputs)
    if not paths:
        print(f"stretchskin bench: no datasets found in {' '.join(data_inputs)}", file=sys.stderr)
        return 2
    frames = args.frames or (QUICK_FRAMES if args.quick else None)
    loaded = [datasets.load(p, frames=frames) for p in paths]
    pairs = runner.plan(loaded, quick=args.quick, only=args.only)
    if args.only:
        known = runner.plan(loaded[:1], quick=args.quick)
        names = {m.name for _, m in known} | {m.curve for _, m in known}
        unknown = [o for o in args.only if o not in names]
        if unknown:
            print(f"stretchskin bench: --only {' '.join(unknown)}: no such method or curve; "
                  f"expected one of {', '.join(sorted(names))}", file=sys.stderr)
            return 2
    out.mkdir(parents=True, exist_ok=True)
    jsonl = out / "results.jsonl"
    writer = report.JsonlWriter(jsonl, report.environment(sys.argv, args.quick))
    from tqdm import tqdm

    print(report.header_line(), flush=True)
    told: set[str] = set()

    def on_record(rec):
        writer.write(rec)
        if rec["status"] == "skipped":          # a missing library: said once per method
            if rec["method"] not in told:
                told.add(rec["method"])
                tqdm.write(f"{rec['method']}: skipped, {rec['error']}")
        else:
            tqdm.write(report.format_line(rec))
        sys.stdout.flush()

    t0 = time.perf_counter()
    try:
        records = runner.run(pairs, on_record, progress=not args.no_progress, keep_going=args.keep_going)
        writer.write({"type": "done", "wall_s": time.perf_counter() - t0, "runs": len(records),
                      "load_average_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None})
    finally:
        writer.close()
    counts = {k: sum(r["status"] == k for r in records) for k in ("ok", "failed", "skipped")}
    checks = sorted({r["check"].split("<=")[0] for r in records if r["status"] == "ok"})
    skipped = f" ({', '.join(sorted(told))})" if told else ""
    print(f"{len(records)} runs: {counts['ok']} ok (round trip checked: {', '.join(checks) or 'none'}), "
          f"{counts['failed']} failed, {counts['skipped']} skipped{skipped}; records in {jsonl}")
    for name in report.datasets_of(records):
        if report.bounds_rows(records, name):
            print(f"\nbounds, {name} (bpfv; every coordinate within bound x diagonal):")
            print(report.bounds_table(records, name))
    if args.plot:
        _plot_reports(report, jsonl, out, args.readme)
    return 1 if counts["failed"] else 0
