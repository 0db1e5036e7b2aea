"""The whole simulation: every elastic and liquid particle of the shared Sibernetic run against
SZ3, zfp and quantization + delta at the same bounds (spec section 16; issue "The whole
simulation in one archive").

    python benchmarks/whole_simulation.py [--bounds 1e-3 1e-4] [--frames 157] [--out benchmarks/results]

``../shared/data/sibernetic/worm-alone-halfres.npz``: 1,421 cuticle particles (the surface),
869 interior elastic particles and 388 liquid particles, 157 frames. For each bound (a fraction
of the cuticle's first-frame bounding-box diagonal) stretchskin encodes all three as one archive
(the surface skinned, the interior and the liquid as particle groups), decodes every group and
checks every particle of every frame within the bound, in Sibernetic's particle order. Each
baseline compresses the same 2,678 particles, as one array [F, 2678, 3] and group by group, and
its decode is checked within the same bound. The table gives bytes, the ratio of stretchskin to
the best baseline (goal: at most 0.5), and bits per particle per frame of each group (the
weightings of the interior and liquid particles are measured by tools/measure_group_weights.py).
Written to OUT/whole_simulation.md.
"""
from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path

import numpy as np

import stretchskin
from stretchskin.bench.methods.base import MethodUnavailable, missing_requirement
from stretchskin.bench.methods.quant_delta import QuantDeltaBound
from stretchskin.bench.methods.sz3 import SZ3
from stretchskin.bench.methods.zfp import Zfp
from stretchskin.bench.measures import check_round_trip
from stretchskin.encoder.api import EncodeOptions, encode_source
from stretchskin.ingest import open_input
from stretchskin.metrics import bbox_diagonal

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
DATA = SHARED / "sibernetic" / "worm-alone-halfres.npz"
BASELINES = (SZ3, Zfp, QuantDeltaBound)
GROUPS = ("cuticle", "interior", "liquid")


def load(frames: int):
    import dataclasses
    src = open_input(DATA)
    src = dataclasses.replace(src, frame_count=frames, times=None if src.times is None else src.times[:frames])
    z = np.load(DATA)
    ids = z["particle_ids"]
    interior = np.setdiff1d(np.arange(z["all_positions"].shape[1]), ids)
    parts = {"cuticle": z["positions"][:frames], "interior": z["all_positions"][:frames][:, interior],
             "liquid": z["liquid_positions"][:frames]}
    return src, parts


def stretchskin_run(src, parts, bound: float):
    t = time.perf_counter()
    res = encode_source(src, None, EncodeOptions(max_error=bound), measure=False)
    seconds = time.perf_counter() - t
    a = stretchskin.open(res.data, verify=True)
    worst = 0.0
    for name in GROUPS:
        got = a.frames(group=name).astype(np.float64)
        err = float(np.abs(got - parts[name]).max())
        if not err <= bound:
            raise AssertionError(f"stretchskin: group {name} decodes {err} from the input, beyond {bound}")
        worst = max(worst, err)
    sizes = {g["name"]: g["bytes"] for g in res.report["groups"]}
    return len(res.data), sizes, worst, seconds


def baseline_run(method, x: np.ndarray, bound: float) -> int:
    """Bytes of ``method`` on ``x``; its decode checked against its promise (the bound; SZ3's
    allows one float32 step more, see its module)."""
    enc = method.encode(x, np.zeros((0, 3), np.int32))
    check_round_trip(x, method.decode(enc.data), enc.check, method.name)
    return len(enc.data)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bounds", type=float, nargs="+", default=[1e-3, 1e-4])
    ap.add_argument("--frames", type=int, default=157)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = ap.parse_args(argv)
    src, parts = load(args.frames)
    everything = np.concatenate([parts[g] for g in GROUPS], axis=1)
    diag = bbox_diagonal(parts["cuticle"][0])
    f = args.frames
    lines = ["# Whole simulation: every elastic and liquid particle", "",
             f"`python benchmarks/whole_simulation.py --frames {f}`: the shared Sibernetic run, {f} frames, "
             f"{everything.shape[1]:,} particles (1,421 cuticle, 869 interior, 388 liquid); bounds as fractions of "
             f"the cuticle's diagonal {diag:.2f}. Bytes; every decode checked within the bound.", "",
             "| bound / diag | stretchskin | " + " | ".join(m.name for m in BASELINES)
             + " | best baseline | ratio (goal <= 0.5) |", "|---|---|" + "---|" * (len(BASELINES) + 2)]
    per_group = ["", "Bits per particle per frame, group by group (each baseline on that group alone):", "",
                 "| bound / diag | group | stretchskin | " + " | ".join(m.name for m in BASELINES) + " |",
                 "|---|---|---|" + "---|" * len(BASELINES)]
    failures = []
    for rel in args.bounds:
        bound = rel * diag
        total, sizes, worst, seconds = stretchskin_run(src, parts, bound)
        base = {}
        for cls in BASELINES:
            m = cls(bound, bound_rel=rel)
            if missing_requirement(m):
                base[cls.name] = None
                continue
            try:
                base[cls.name] = baseline_run(m, everything, bound)
            except MethodUnavailable:
                base[cls.name] = None
        best = min(v for v in base.values() if v is not None)
        ratio = total / best
        if ratio > 0.5:
            failures.append(f"{rel:g}: {ratio:.3f}")
        lines.append(f"| {rel:g} | **{total:,}** | " + " | ".join("-" if v is None else f"{v:,}" for v in base.values())
                     + f" | {best:,} | {ratio:.3f} |")
        print(f"bound {rel:g}: stretchskin {total:,} B ({seconds:.1f} s, max error {worst / bound:.4f} of the "
              f"bound), best baseline {best:,} B: ratio {ratio:.3f}", flush=True)
        for name in GROUPS:
            x = parts[name]
            row = [f"{8 * sizes[name] / (x.shape[0] * x.shape[1]):.3f}"]
            for cls in BASELINES:
                m = cls(bound, bound_rel=rel)
                row.append("-" if missing_requirement(m) else
                           f"{8 * baseline_run(m, x, bound) / (x.shape[0] * x.shape[1]):.3f}")
            per_group.append(f"| {rel:g} | {name} | " + " | ".join(row) + " |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "whole_simulation.md").write_text("\n".join(lines + per_group) + "\n")
    print("\n".join(lines + per_group))
    print(f"peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    if failures:
        print(f"ratio above 0.5 at: {', '.join(failures)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
