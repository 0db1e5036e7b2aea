"""Time and peak memory of the encoder's geometry stages, and of a whole encode, on real inputs.

    python tools/measure_geometry.py                       # the stretchskin beside this python
    python tools/measure_geometry.py --stretchskin /tmp/plain/bin/stretchskin

Inputs: ``horse-gallop`` (48 frames x 8,431 vertices, 16,843 triangles) from
``../shared/data/mesh-animations``, and a 10k-vertex x 200-frame input made from ``pcow``: its
first 200 frames with every triangle split in four at its edge midpoints (11,610 vertices,
23,216 triangles; the midpoints follow the animation), written as npz (``positions`` [F, N, 3]
float32, ``faces`` [M, 3] int32). For each it prints one fixed-width line for the shape-diameter
step alone (in this process: time and the peak of numpy's traced allocations) and one for the
whole ``stretchskin encode`` under ``/usr/bin/time -v`` (wall time, maximum resident set size,
the archive's size and errors). It exits 1 when an encode takes more than 30 s or 1.5 GB.

The shape diameter casts 7 rays per vertex with libigl's AABB tree (``libigl==2.6.3``, a base
dependency and the encoder's one geometry back-end, see ``stretchskin.encoder.skeleton.first_hits``),
built once per mesh; time and memory grow like rays x log(triangles), never rays x triangles.

Measured on this project's 2-core x86_64 machine, in a fresh venv of the plain install (no
extras), with format 1.1's default residual layer (bound 2e-3 of the diagonal)::

    python3 -m venv /tmp/plain2 && /tmp/plain2/bin/pip install ./codec
    /usr/bin/time -v /tmp/plain2/bin/stretchskin encode ../shared/data/mesh-animations/horse-gallop.npz /tmp/h.ssk --quiet
    /tmp/plain2/bin/python tools/measure_geometry.py --stretchskin /tmp/plain2/bin/stretchskin

giving::

    /usr/bin/time -v .../stretchskin encode horse-gallop.npz /tmp/h.ssk: 4.4 s, max RSS 236 MB
    horse-gallop   sdf     vertices   8431 triangles  16843 rays  59017    0.15 s  traced peak     11 MB
    horse-gallop   encode    48 x   8431     4.4 s  max RSS    242 MB  clusters    65305 B  ratio   74.4
    pcow-sub-200   sdf     vertices  11610 triangles  23216 rays  81270    0.18 s  traced peak     15 MB
    pcow-sub-200   encode   200 x  11610    14.5 s  max RSS    520 MB  clusters   644256 B  ratio   43.2

(the sdf lines include the first import of igl). The rays alone, libigl against the hand-written
numpy BVH it replaced (same process, same rays)::

    horse-gallop  59,017 rays   libigl 0.13 s   numpy BVH 1.36 s   hits 58,969 both
    pcow-sub-200  81,270 rays   libigl 0.27 s   numpy BVH 1.50 s   hits 81,136 both

libigl 2.6.3 returns the ray parameter in single precision: its distances differ from the float64
ones by 2e-8 (median, relative); 3 of the horse's rays graze an edge and take another triangle.
In whole encodes the horse gives the same archive byte for byte, the worm slice (a chain, where the
SDF places the joints) an archive of the same size with RMSE, fit RMSE and fit KG equal to 5 digits.
Before either, the plain install failed at once (no module named rtree), and with rtree added
trimesh's numpy ray test (rays x triangles) took the horse to about 20 GB before the kernel
killed it.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mesh-animations"
LIMIT_SECONDS = 30.0
LIMIT_RSS_BYTES = 1.5e9


def subdivide(positions, faces):
    """Every triangle split in four at its edge midpoints, in every frame: [F, N + E, 3], [4M, 3]."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    n = positions.shape[1]
    mid = n + inv.reshape(3, -1).T                                # per face: edges 01, 12, 20
    x = np.concatenate([positions, 0.5 * (positions[:, uniq[:, 0]] + positions[:, uniq[:, 1]])], axis=1)
    a, b, c = f.T
    m01, m12, m20 = mid.T
    out = np.concatenate([np.stack([a, m01, m20], 1), np.stack([m01, b, m12], 1),
                          np.stack([m20, m12, c], 1), np.stack([m01, m12, m20], 1)])
    return x.astype(np.float32), out.astype(np.int32)


def make_inputs(work: Path, data: Path) -> dict[str, Path]:
    horse = data / "horse-gallop.npz"
    with np.load(data / "pcow.npz") as d:
        x, f = subdivide(d["positions"][:200], d["faces"])
    cow = work / "pcow-subdivided-200.npz"
    np.savez(cow, positions=x, faces=f)
    return {"horse-gallop": horse, "pcow-sub-200": cow}


def sdf_line(name: str, path: Path) -> str:
    from stretchskin.encoder.skeleton import shape_diameter
    with np.load(path) as d:
        v, f = d["positions"][0].astype(np.float64), d["faces"]
    tracemalloc.start()
    t0 = time.perf_counter()
    sdf = shape_diameter(v, f)
    dt = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    from importlib.metadata import version
    return (f"{name:<14} sdf     vertices {len(v):>6} triangles {len(f):>6} rays {7 * len(v):>6}"
            f"  {dt:6.2f} s  traced peak {peak / 1e6:6.0f} MB  median sdf {np.median(sdf):.4g}"
            f"  libigl {version('libigl')}")


def encode_line(name: str, path: Path, exe: str, work: Path) -> tuple[str, bool]:
    out = work / f"{name}.ssk"
    out.unlink(missing_ok=True)
    run = subprocess.run(["/usr/bin/time", "-v", exe, "encode", str(path), str(out), "--json", "--quiet"],
                         capture_output=True, text=True)
    if run.returncode != 0:
        return f"{name:<14} encode  FAILED (exit {run.returncode}): {run.stderr.strip()[-600:]}", False
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", run.stderr).group(1)
    seconds = sum(float(p) * 60 ** i for i, p in enumerate(reversed(wall.split(":"))))
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", run.stderr).group(1)) * 1024
    rep = json.loads(run.stdout[run.stdout.index("{"):])
    ok = seconds <= LIMIT_SECONDS and rss <= LIMIT_RSS_BYTES
    line = (f"{name:<14} encode  {rep['frames']:>4} x {rep['vertices']:>6}  {seconds:6.1f} s  "
            f"max RSS {rss / 1e6:6.0f} MB  {rep['skeleton']:<8} {rep['archive_bytes']:>8} B  "
            f"ratio {rep['ratio']:6.1f}  rmse_rel {rep['rmse_rel']:.2e}  fit_rmse {rep['fit_rmse']:.3e}  "
            f"fit_kg {rep['fit_kg']:.4f}  {'ok' if ok else 'OVER THE LIMIT'}")
    return line, ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stretchskin", default=str(Path(sys.executable).with_name("stretchskin")),
                    help="the stretchskin command to time (default: the one beside this python)")
    ap.add_argument("--data", type=Path, default=DATA, help="folder holding horse-gallop.npz and pcow.npz")
    args = ap.parse_args(argv)
    missing = [n for n in ("horse-gallop.npz", "pcow.npz") if not (args.data / n).is_file()]
    if missing:
        print(f"measure_geometry: expected {', '.join(missing)} in {args.data} (give --data)", file=sys.stderr)
        return 2
    good = True
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name, path in make_inputs(work, args.data).items():
            print(sdf_line(name, path), flush=True)
            line, ok = encode_line(name, path, args.stretchskin, work)
            print(line, flush=True)
            good &= ok
    return 0 if good else 1


if __name__ == "__main__":
    sys.exit(main())
