"""The paper's Figure 6 and Section 5 measures, on the real Sibernetic worm.

Encodes the worm (``shared/data/sibernetic/worm-alone-halfres.npz``) three times with the same
skeleton and weights options: ``--stretch none`` (rigid bones; the encoder still fits each
bone's pivot position per frame, so the chain may lengthen and shorten), ``physical`` (the
paper's stretching model) and ``fitted`` (per-bone least-squares scales, beyond the paper).
The paper's own baseline, plain rotation-based linear blend skinning in which every bone keeps
its rest length, is made from the ``none`` archive's rotations (:func:`chain_rigid`). Each is
decoded for real, measured like every benchmark run (bytes, RMSE, max, KG, STED) and drawn,
ground truth (red) against skinning (green), for several frames side by side, one row per
model, seen from above (the worm lies on the floor, gravity along -y). The same models are
measured on the OpenWorm reference pair (bind pose and simulation frame 2616), where the paper
reports MSE 24 -> 10.

Run: ``python benchmarks/figure6.py [--out benchmarks/results]``; writes ``figure6-worm.png``,
``figure6-openworm-pair.png`` and ``figure6.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]   # the checkout: its data and test vectors

DATA = ROOT.parent / "shared" / "data"
WORM = DATA / "sibernetic" / "worm-alone-halfres.npz"
REFERENCE = DATA / "openworm-reference"
MODELS = (("none", "(b) rigid bones, pivots free (stretchskin --stretch none)"),
          ("physical", "(c) stretched: the paper's physically inspired model"),
          ("fitted", "(d) stretched: per-bone fitted scales"))
# the paper's baseline: rotations only, every bone keeps its rest length (see chain_rigid)
PAPER_RIGID = ("paper-rigid", "(a) rigid: rotation-based LBS, rest bone lengths (the paper's baseline)")


def measure_models(ds, bones: int, models=MODELS, **options) -> dict:
    """Encode ``ds`` with each stretch model, decode, check, measure; {model: (record, frames)}."""
    from stretchskin.bench import measures
    from stretchskin.bench.methods import StretchSkin
    from stretchskin.bench.runner import DatasetContext, run_one

    ctx = DatasetContext(ds)
    out = {}
    for stretch, _ in models:
        method = StretchSkin(stretch, bones, **options)
        sink: list = []
        rec = run_one(ctx, method, decoded_sink=sink)
        if rec["status"] != "ok":
            raise RuntimeError(f"{ds.name} stretch={stretch}: {rec['status']}: {rec.get('error')}")
        out[stretch] = (rec, sink[0][0])
        if stretch == "none":
            frames = chain_rigid(sink[0][1])
            paper = {"bytes": rec["bytes"], "ratio": rec["ratio"], "bpfv": rec["bpfv"], "encode_s": rec["encode_s"],
                     "decode_fps": float("nan")}
            paper.update(measures.error_measures(ds.positions, frames, ds.faces, ctx.diag, ctx.scale))
            out[PAPER_RIGID[0]] = (paper, frames)
    return out


def chain_rigid(data: bytes) -> np.ndarray:
    """The paper's rigid baseline from a ``--stretch none`` archive: its decoded rotations only.

    Every bone keeps its rest length: a root keeps its decoded pivot position, a child's pivot
    is its parent's moved by the parent's rotation, ``t_j = t_p + R_p (p_j - p_p)``; then the
    rig is skinned as usual. This is plain rotation-based linear blend skinning of the bind
    pose, the paper's (a), made from the same skeleton, weights and rotations as (b).
    """
    import stretchskin

    from stretchskin.bench.methods.stretchskin_codec import quat_matrix, reskin

    with stretchskin.open(data) as arc:
        rig, motion = arc.rig, arc.motion(0, arc.frame_count)
    rot = quat_matrix(motion.rotations)                               # [F, B, 3, 3]
    piv = np.asarray(rig.pivots, dtype=np.float64)
    t = np.array(motion.translations, dtype=np.float64)
    for j, p in enumerate(np.asarray(rig.parents)):
        if p >= 0:
            t[:, j] = t[:, p] + np.einsum("fij,j->fi", rot[:, p], piv[j] - piv[p])
    rigid = type(motion)(motion.rotations, t, None, motion.times)
    return reskin(rig, rigid).astype(np.float32)


def draw(ds, results, columns, path: Path, title: str, models=(PAPER_RIGID,) + MODELS) -> None:
    """One row per model, one column per ``(frame, (horizontal axis, vertical axis), label)``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    gt = ds.positions
    fig, axes = plt.subplots(len(models), len(columns), figsize=(max(10.0, 2.6 * len(columns) + 0.6), 2.5 * len(models) + 0.8),
                             squeeze=False)
    for col, (f, view, label) in enumerate(columns):
        view = list(view)
        pts = np.concatenate([gt[f]] + [results[m][1][f] for m, _ in models])[:, view]
        lo, hi = pts.min(0), pts.max(0)
        pad = 0.04 * (hi - lo).max()
        for row, (model, text) in enumerate(models):
            ax = axes[row, col]
            for frame, colour in ((gt[f], "#d62728"), (results[model][1][f], "#2ca02c")):
                ax.add_collection(PolyCollection(frame[:, view][ds.faces], facecolors=colour, alpha=0.35,
                                                 edgecolors="none"))
            ax.set_xlim(lo[0] - pad, hi[0] + pad)
            ax.set_ylim(lo[1] - pad, hi[1] + pad)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            err = np.sqrt(np.mean(np.sum((results[model][1][f].astype(np.float64) - gt[f]) ** 2, -1)))
            ax.text(0.02, 0.02, f"RMSE {err:.2f}", transform=ax.transAxes, fontsize=7)
            if row == 0:
                ax.set_title(label, fontsize=8)
            if col == 0:
                ax.set_ylabel(f"{text.split(' ')[0]} {model}", fontsize=8)
    lines = []
    for model, text in models:
        r = results[model][0]
        lines.append(f"{text}: RMSE {r['rmse']:.3f} ({r['rmse_rel']:.2e} of the diagonal), "
                     f"KG {r['kg']:.3g}, STED {r['sted']:.3g}")
    fig.suptitle(title + ": simulation (red) vs skinning (green)\n" + "\n".join(lines), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


ALL = (PAPER_RIGID,) + MODELS


def main(argv=None) -> int:
    from stretchskin.bench import datasets

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--input", default=str(WORM))
    ap.add_argument("--reference", default=str(REFERENCE))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--bones", type=int, default=30)
    ap.add_argument("--frames", default=None, help="comma-separated frame indices (default: 6 evenly spaced)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ds = datasets.load(args.input)
    frames = ([int(f) for f in args.frames.split(",")] if args.frames
              else [int(round(x)) for x in np.linspace(0, ds.frame_count - 1, 6)])
    t0 = time.perf_counter()
    results = measure_models(ds, args.bones)
    times = ds.extra.get("times")
    draw(ds, results, [(f, (2, 0), f"frame {f}" + (f", t = {times[f]:.2f} s" if times is not None else ""))
                       for f in frames], out / "figure6-worm.png", f"Sibernetic worm from above, {args.bones} bones")
    keep = ("bytes", "ratio", "bpfv", "rmse", "rmse_rel", "max_err", "max_rel", "kg", "sted", "sted_s", "sted_t",
            "encode_s", "decode_fps")
    summary = {"worm": {"dataset": ds.name, "frames": ds.frame_count, "vertices": ds.vertex_count,
                        "bones": args.bones, "figure_frames": frames,
                        "models": {m: {k: results[m][0][k] for k in keep} for m, _ in ALL}}}
    print(f"{ds.name}: {ds.frame_count} frames x {ds.vertex_count} vertices, {args.bones} bones")
    print(f"{'model':<12} {'bytes':>8} {'RMSE':>8} {'MSE':>8} {'max':>8} {'KG':>7} {'STED':>9}")
    for m, _ in ALL:
        r = results[m][0]
        print(f"{m:<12} {r['bytes']:>8} {r['rmse']:>8.3f} {r['rmse'] ** 2:>8.3f} {r['max_err']:>8.3f} "
              f"{r['kg']:>7.3f} {r['sted']:>9.3g}")
    ref_path = Path(args.reference)
    if ref_path.is_dir():
        ref = datasets.load(ref_path)
        rr = measure_models(ref, args.bones)
        summary["openworm_pair"] = {"dataset": ref.name, "models": {m: {k: rr[m][0][k] for k in keep}
                                                                   for m, _ in ALL}}
        base = rr[PAPER_RIGID[0]][0]["rmse"]
        # reference axes: body along +Y, gravity along +Z: from above is (Y, X), from the side (Y, Z)
        draw(ref, rr, [(1, (1, 0), "frame 2616 from above"), (1, (1, 2), "frame 2616 from the side")],
             out / "figure6-openworm-pair.png", f"OpenWorm reference, frame 2616, {args.bones} bones")
        print(f"{ref.name} (bind pose + frame 2616):")
        for m, _ in ALL:
            r = rr[m][0]
            print(f"{m:<12} {r['bytes']:>8} {r['rmse']:>8.3f} {r['rmse'] ** 2:>8.3f} {r['max_err']:>8.3f} "
                  f"{r['kg']:>7.3f}   RMSE {r['rmse'] / base:.2f}x the paper's rigid, "
                  f"{r['rmse'] / rr['none'][0]['rmse']:.2f}x stretchskin's")
    (out / "figure6.json").write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")
    print(f"wrote figure6-worm.png, figure6-openworm-pair.png and figure6.json in {out} "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
