"""Speed of the residual layer against the skin alone, measured in the same process.

    python benchmarks/residual_speed.py [--repeat 5] [--bound 1e-3]

For each shared data set: the encode time of ``stretchskin.encode(..., max_error_rel=BOUND)``
(residual layer) against ``residual=False`` (the skin alone), and the time to open the archive
and decode all its frames in Python, best of ``--repeat`` runs, as ratios (issue targets: encode
at most 2x, decode at most 1.5x). Every timed decode is checked: the residual archive's frames
within its bound of the input, the skin-only archive's equal to its own frames(residual=False).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import stretchskin
from stretchskin.encoder.api import EncodeOptions, encode_source
from stretchskin.ingest import from_arrays

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
DATA = {"worm-alone-halfres": SHARED / "sibernetic" / "worm-alone-halfres.npz",
        "horse-gallop": SHARED / "mesh-animations" / "horse-gallop.npz"}


def best(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--bound", type=float, default=1e-3, help="max_error_rel of the residual archive")
    args = ap.parse_args(argv)
    print(f"{'data':20} {'encode skin':>12} {'encode res':>11} {'ratio':>6}   {'decode skin':>12} {'decode res':>11} {'ratio':>6}")
    for name, path in DATA.items():
        with np.load(path) as d:
            x, faces = d["positions"].astype(np.float32), d["faces"]
        enc = {}
        for key, opts in (("skin", dict(residual=False)), ("res", dict(max_error_rel=args.bound))):
            enc[key] = best(lambda: encode_source(from_arrays(x, faces), None, EncodeOptions(**opts),
                                                  measure=False).data, max(1, args.repeat // 2))

        def decode(data):
            return stretchskin.open(data).frames()
        dec = {k: best(lambda: decode(v[1]), args.repeat) for k, v in enc.items()}
        a = stretchskin.open(enc["res"][1])
        assert np.abs(dec["res"][1].astype(np.float64) - x).max() <= a.max_error, "residual archive broke its bound"
        assert np.array_equal(dec["skin"][1], stretchskin.open(enc["skin"][1]).frames(residual=False))
        print(f"{name:20} {enc['skin'][0]:11.2f}s {enc['res'][0]:10.2f}s {enc['res'][0] / enc['skin'][0]:6.2f}"
              f"   {dec['skin'][0] * 1000:10.1f}ms {dec['res'][0] * 1000:9.1f}ms {dec['res'][0] / dec['skin'][0]:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
