"""Speed of the residual layer against the skin alone, measured in the same process.

    python benchmarks/residual_speed.py [--repeat 5] [--bound 1e-2 1e-3 1e-4 1e-5]

For each shared data set and bound: the encode time of ``stretchskin.encode(...,
max_error_rel=BOUND)`` (residual layer) against ``residual=False`` (the skin alone), and the time
to open the archive and decode all its frames in Python, best of ``--repeat`` runs made
alternately, as ratios (targets: encode at most 2x, decode at most 1.5x). Every timed decode is checked: the residual archive's frames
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


def best_pair(fa, fb, repeat):
    """Best-of-``repeat`` wall times of ``fa`` and ``fb``, run alternately so that a change in
    the machine's load reaches both; and their last results."""
    ta, tb, ra, rb = [], [], None, None
    for _ in range(repeat):
        t = time.perf_counter()
        ra = fa()
        ta.append(time.perf_counter() - t)
        t = time.perf_counter()
        rb = fb()
        tb.append(time.perf_counter() - t)
    return min(ta), min(tb), ra, rb


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--bound", type=float, nargs="+", default=[1e-2, 1e-3, 1e-4, 1e-5],
                    help="max_error_rel of the residual archives")
    args = ap.parse_args(argv)
    print(f"{'data':20} {'bound':>7} {'encode skin':>12} {'encode res':>11} {'ratio':>6}   {'decode skin':>12} {'decode res':>11} {'ratio':>6}")
    for name, path in DATA.items():
        with np.load(path) as d:
            x, faces = d["positions"].astype(np.float32), d["faces"]

        def encode(**opts):
            return encode_source(from_arrays(x, faces), None, EncodeOptions(**opts), measure=False).data

        def decode(data):
            return stretchskin.open(data).frames()
        for bound in args.bound:
            e_skin, e_res, skin, res = best_pair(lambda: encode(residual=False), lambda: encode(max_error_rel=bound),
                                                 max(1, args.repeat // 2))
            d_skin, d_res, frames_skin, frames_res = best_pair(lambda: decode(skin), lambda: decode(res), args.repeat)
            a = stretchskin.open(res)
            assert np.abs(frames_res.astype(np.float64) - x).max() <= a.max_error, "residual archive broke its bound"
            assert np.array_equal(frames_skin, stretchskin.open(skin).frames(residual=False))
            print(f"{name:20} {bound:7g} {e_skin:11.2f}s {e_res:10.2f}s {e_res / e_skin:6.2f}"
                  f"   {d_skin * 1000:10.1f}ms {d_res * 1000:9.1f}ms {d_res / d_skin:6.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
