"""Which weights predict interior and liquid particles best (spec section 16, docs/groups.md).

    python tools/measure_group_weights.py [--frames 157] [--bounds 1e-3 1e-4]

Encodes the shared Sibernetic npz (cuticle, 869 interior and 388 liquid particles) with each
weighting of ``EncodeOptions.group_weighting`` and prints the bytes of each group's chunks (its
PGRP and PBLK: rest positions, weights, residual) and of the archive:

- ``surface``: each particle takes the weights of its 8 nearest surface vertices, blended by
  inverse squared distance;
- ``bone``: each particle rigidly on the main bone of its nearest surface vertex;
- ``harmonic``: weights harmonic through the volume, the discrete Laplace equation on the
  16-nearest-neighbour graph of surface and particles with the surface's weights fixed.

``igl-delaunay`` is libigl's ``harmonic`` (the cotangent Laplacian) in place of the graph
Laplacian, on the Delaunay tetrahedra of the surface's rest vertices and the group's particles,
the only tetrahedra the data gives (the cuticle mesh is not closed, so TetGen cannot mesh its
inside); the note counts its weights that are not finite (set to 0): the slivers of a point
cloud's Delaunay tetrahedra make that Laplacian near singular.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from stretchskin.encoder import groups
from stretchskin.encoder.api import EncodeOptions, encode_source
from stretchskin.encoder.groups import WEIGHTINGS
from stretchskin.ingest import open_input

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "sibernetic" / "worm-alone-halfres.npz"


def igl_on_delaunay(points: np.ndarray, rig) -> np.ndarray:
    """Per-bone weights [G, B] by libigl's harmonic on the Delaunay tetrahedra of the surface's
    rest vertices and ``points``; its non-finite weights counted in NON_FINITE and set to 0."""
    import igl
    from scipy.spatial import Delaunay
    rest = np.asarray(rig.vertices, dtype=np.float64)
    nodes = np.concatenate([rest, np.asarray(points, dtype=np.float64)])
    fixed = np.zeros((len(rest), rig.bone_count))
    for j in range(rig.influences):
        np.add.at(fixed, (np.arange(len(rest)), rig.weight_indices[:, j]), rig.weight_values[:, j])
    w = igl.harmonic(nodes, Delaunay(nodes).simplices.astype(np.int64), np.arange(len(rest), dtype=np.int64),
                     fixed, 1)[len(rest):]
    NON_FINITE.append((int((~np.isfinite(w)).sum()), w.size))
    w = np.clip(np.nan_to_num(w, nan=0.0, posinf=0.0, neginf=0.0), 0.0, None)
    w[w.sum(1) == 0, 0] = 1.0
    return w


NON_FINITE: list = []


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=157)
    ap.add_argument("--bounds", type=float, nargs="+", default=[1e-3, 1e-4])
    args = ap.parse_args(argv)
    src = open_input(DATA)
    src = dataclasses.replace(src, frame_count=args.frames, times=src.times[:args.frames])
    print("| bound / diag | weighting | interior | liquid | archive | note |")
    print("|---|---|---|---|---|---|")
    graph = groups.harmonic_weights
    for rel in args.bounds:
        for weighting in WEIGHTINGS + ("igl-delaunay",):
            # the libigl variant stands in for the graph Laplacian of the "harmonic" weighting
            groups.harmonic_weights = igl_on_delaunay if weighting == "igl-delaunay" else graph
            options = EncodeOptions(max_error_rel=rel, group_weighting="harmonic" if weighting == "igl-delaunay"
                                    else weighting)
            NON_FINITE.clear()
            res = encode_source(src, None, options, measure=False)
            size = {g["name"]: g["bytes"] for g in res.report["groups"]}
            note = "; ".join(f"{b:,} of {t:,} weights not finite" for b, t in NON_FINITE)
            print(f"| {rel:g} | {weighting} | {size['interior']:,} | {size['liquid']:,} | {len(res.data):,} | {note} |",
                  flush=True)
    groups.harmonic_weights = graph
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
