"""Every combination of the encoder's rig options on one input: no crash, a typed error at most,
and the bound kept by every archive with a residual layer.

    python tools/option_sweep.py [NPZ] [--frames 40]

Default input: the first 40 frames of ``../shared/data/mesh-animations/chickenCrossing.npz``
(41 separate parts, a body that folds back on itself: the one that crashed a chain). Options:
skeleton auto / chain / clusters x stretch none / physical / fitted x bones 1, 2, 16, 30, 100 x
influences default, 1, 2, 8 x residual on / off (360 encodes). Prints one line per failure and a
summary; exit status 1 on any crash or broken bound.
"""
from __future__ import annotations

import argparse
import itertools
import sys
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "codec" / "src"))

import stretchskin  # noqa: E402
from stretchskin import metrics  # noqa: E402

DEFAULT = ROOT.parent / "shared" / "data" / "mesh-animations" / "chickenCrossing.npz"
GRID = {"skeleton": ("auto", "chain", "clusters"), "stretch": ("none", "physical", "fitted"),
        "bones": (1, 2, 16, 30, 100), "influences": (None, 1, 2, 8), "residual": (True, False)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("npz", nargs="?", default=str(DEFAULT))
    ap.add_argument("--frames", type=int, default=40)
    args = ap.parse_args(argv)
    with np.load(args.npz) as d:
        x, faces = d["positions"][:args.frames].astype(np.float32), d["faces"]
    counts = {"ok": 0, "typed": 0, "crash": 0, "bound": 0}
    combos = list(itertools.product(*GRID.values()))
    from tqdm import tqdm
    for values in tqdm(combos, unit="encode"):
        kw = {k: v for k, v in zip(GRID, values) if v is not None}
        try:
            a = stretchskin.open(stretchskin.encode(x, faces, **kw))
            err = metrics.max_abs_error(a.frames(), x)
            if kw["residual"] and not err <= a.max_error:
                counts["bound"] += 1
                print(f"BOUND {kw}: error {err:.6g} > {a.max_error:.6g}", flush=True)
            else:
                counts["ok"] += 1
        except stretchskin.StretchSkinError as exc:
            counts["typed"] += 1
            print(f"TYPED {kw}: {exc}", flush=True)
        except Exception:                     # noqa: BLE001 - what this sweep hunts
            counts["crash"] += 1
            print(f"CRASH {kw}:\n{traceback.format_exc(limit=4)}", flush=True)
    print(f"{len(combos)} encodes: {counts}")
    return 1 if counts["crash"] or counts["bound"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
