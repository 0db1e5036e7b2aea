"""The encoder's measured targets, one fixed-width line (or table) each.

    .venv/bin/python benchmarks/encoder_targets.py [--shared ../shared/data] [--only worm,pair,horse,speed]

* ``worm``: ``sibernetic/worm-alone-halfres.npz``, default options: archive bytes, ratio against
  raw float32 frames, KG; the physical model's predicted vs measured body length, mid-body width
  and height, averaged over ranges of 20 frames;
* ``pair``: the OpenWorm pair (bind pose + frame 2616) as a 2-frame archive: RMSE per stretch
  mode and the ratios to ``none``;
* ``horse``: ``mesh-animations/horse-gallop.npz``, default options: KG, bits per frame per
  vertex, encode seconds;
* ``monotonic`` (not in the default run: 64 encodes): archive bytes over eight bounds (1e-5 to
  3e-2 of the diagonal) on each shared data set, with and without the residual layer; a looser
  bound must never give a bigger file;
* ``speed``: the 5,695-vertex OpenWorm worm: rig set-up seconds (SDF, skeleton, weights) and
  the per-frame fit rate on 400 frames skinned from the published rig and rotations (frames
  0..399 of ``worm_quaternions.npz``).

Every archive is decoded with ``stretchskin.open`` and compared with the input (the round trip
of everything measured).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import stretchskin
from stretchskin import metrics
from stretchskin.encoder import api
from stretchskin.ingest import from_arrays, open_input

ROOT = Path(__file__).resolve().parents[1]


def worm(shared: Path) -> None:
    path = shared / "sibernetic" / "worm-alone-halfres.npz"
    src = open_input(path)
    r = api.encode_source(src, None, api.EncodeOptions())
    data = r.data
    arc = stretchskin.open(data)
    x = src.frames(0, src.frame_count)
    kg = metrics.kg_error(x, arc.frames(0, arc.frame_count))
    raw = x.size * 4
    print(f"worm-halfres  frames {src.frame_count:4d}  archive {len(data):7d} B  raw {raw:8d} B  "
          f"ratio {raw / len(data):6.1f}x  KG {kg:.3f}  RMSE {metrics.rmse(x, arc.frames(0, arc.frame_count)):.4f}  "
          f"bpfv {8 * len(data) / x.shape[0] / x.shape[1]:.3f}  {r.report['seconds']:.1f} s")
    sizes = arc.section_sizes()
    print(f"  sections: meta {sizes.meta}  bind {sizes.bind}  bones {sizes.bones}  skin {sizes.skin}  "
          f"stream {sizes.stream_index + sizes.blocks}")
    ph = r.report["physical"]
    print(f"  physical: E calibrated {ph['E']:.4g} Pa (Table 1: 3770), mid-body compression {ph['mid_compression']:.4f}, "
          f"Psi(kappa) = {ph['psi'][0]:.3f} kappa + {ph['psi'][1]:.2f}, R^2 {ph['r2']:.4f}")
    m, p = r.report["measured"], r.report["predicted"]
    print("  frames     length meas/pred     mid width meas/pred   mid height meas/pred")
    for a in range(0, src.frame_count, 20):
        b = min(a + 20, src.frame_count)
        print(f"  {a:3d}-{b - 1:3d}   {m['length'][a:b].mean():7.2f} {p['length'][a:b].mean():7.2f}     "
              f"{m['width'][a:b].mean():7.3f} {p['width'][a:b].mean():7.3f}     "
              f"{m['height'][a:b].mean():7.3f} {p['height'][a:b].mean():7.3f}")


def pair(shared: Path) -> None:
    with np.load(shared / "openworm-reference" / "worm_bindpose.npz") as a, \
            np.load(shared / "openworm-reference" / "worm_extra_frames.npz") as e:
        x = np.stack([a["vertices"], e["frame2616_31S_vertices"]])
        faces = a["faces"]
    rmse, size = {}, {}
    for mode in ("none", "physical", "fitted"):
        data = api.encode(x, faces, stretch=mode)
        rmse[mode] = metrics.rmse(x, stretchskin.open(data).frames(0, 2))
        size[mode] = len(data)
    print(f"openworm-pair RMSE none {rmse['none']:.4f}  physical {rmse['physical']:.4f} "
          f"({rmse['physical'] / rmse['none']:.3f}x, target <= 0.65)  fitted {rmse['fitted']:.4f} "
          f"({rmse['fitted'] / rmse['none']:.3f}x, target <= 0.55)  bytes {size}")


def horse(shared: Path) -> None:
    path = shared / "mesh-animations" / "horse-gallop.npz"
    t0, c0 = time.perf_counter(), time.process_time()
    src = open_input(path)
    r = api.encode_source(src, None, api.EncodeOptions(), measure=False)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    arc = stretchskin.open(r.data)
    x = src.frames(0, src.frame_count)
    kg = metrics.kg_error(x, arc.frames(0, arc.frame_count))
    bpfv = 8 * len(r.data) / (x.shape[0] * x.shape[1])
    s = arc.section_sizes()
    print(f"horse-gallop  KG {kg:.3f} (target <= 1.0)  {len(r.data)} B = {bpfv:.3f} bits/frame/vertex (target <= 1.0)  "
          f"encode {seconds:.1f} s wall, {cpu:.1f} s CPU (target <= 15)  bones {arc.rig.bone_count} {r.report['skeleton']}  "
          f"[bind {s.bind} skin {s.skin} stream {s.blocks + s.stream_index}]")


def synthesize_worm(shared: Path, frames: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Frames of the 5,695-vertex worm skinned from the published rig and per-bone rotations."""
    from stretchskin.geometry import quat_mul, quat_to_matrix
    with np.load(shared / "openworm-reference" / "worm_bindpose.npz") as a:
        v, faces = a["vertices"].astype(np.float64), a["faces"]
        joints = a["joint_positions"].astype(np.float64)
        idx, w = a["skin_joint_indices"], a["skin_weights"].astype(np.float64)
    with np.load(shared / "openworm-reference" / "worm_quaternions.npz") as q:
        quats = q["quaternions_wxyz"][:frames].astype(np.float64)
    chain = np.empty_like(quats)
    chain[:, 0] = quats[:, 0]
    for k in range(1, quats.shape[1]):                    # C_k = q_k * C_(k-1)
        chain[:, k] = quat_mul(quats[:, k], chain[:, k - 1])
    r = quat_to_matrix(chain)                              # F, J, 3, 3
    seg = np.diff(joints, axis=0)                          # segment k-1 -> k is row k-1
    moved = np.zeros((frames, len(joints), 3))
    moved[:, 0] = joints[0]
    for k in range(1, len(joints)):
        moved[:, k] = moved[:, k - 1] + r[:, k] @ seg[k - 1]
    w = w / w.sum(1, keepdims=True)
    out = np.zeros((frames, len(v), 3))
    for c in range(idx.shape[1]):
        k = idx[:, c]
        local = v - joints[k - 1]
        out += w[None, :, c, None] * (np.einsum("fnij,nj->fni", r[:, k], local) + moved[:, k - 1])
    return out.astype(np.float32), faces


def speed(shared: Path) -> None:
    x, faces = synthesize_worm(shared)
    src = from_arrays(x, faces, metadata={"up": [0.0, 0.0, -1.0]})
    opts = api.EncodeOptions()
    r = api.encode_source(src, None, opts, measure=False)
    rig_s = r.report["rig_seconds"]
    fps = r.report["fit_fps"]
    kg = metrics.kg_error(x, stretchskin.open(r.data).frames(0, len(x)))
    print(f"worm-5695     rig set-up (SDF, skeleton, weights) {rig_s:.2f} s (target <= 10)  per-frame fit "
          f"{fps:.0f} frames/s over {len(x)} frames (target >= 200)  KG {kg:.3f}  total {r.report['seconds']:.1f} s")


MONOTONIC_BOUNDS = (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2)
MONOTONIC_DATA = {"worm-alone-halfres": ("sibernetic", "worm-alone-halfres.npz"),
                  "horse-gallop": ("mesh-animations", "horse-gallop.npz"),
                  "pcow": ("mesh-animations", "pcow.npz"),
                  "chickenCrossing": ("mesh-animations", "chickenCrossing.npz")}


def monotonic(shared: Path) -> None:
    """Archive bytes over eight bounds on every shared data set, with the residual layer and
    skin only (default options otherwise): a looser bound must never give a bigger file. Each
    residual archive is checked against its bound on every coordinate."""
    failed = []
    for name, parts in MONOTONIC_DATA.items():
        src = open_input(shared.joinpath(*parts))
        x = src.frames(0, src.frame_count)
        diag = metrics.bbox_diagonal(x[0])
        for residual in (True, False):
            sizes = []
            for rel in MONOTONIC_BOUNDS:
                data = api.encode_source(src, None, api.EncodeOptions(max_error_rel=rel, residual=residual)).data
                sizes.append(len(data))
                if residual:
                    err = metrics.max_abs_error(stretchskin.open(data).frames(0, src.frame_count), x)
                    if err > rel * diag * (1 + 1e-9):
                        raise SystemExit(f"{name} at {rel:g}: error {err:.6g} beyond the bound {rel * diag:.6g}")
            ok = all(b <= a for a, b in zip(sizes, sizes[1:]))
            if not ok:
                failed.append(f"{name} {'residual' if residual else 'skin only'}")
            print(f"{name:18s} {'residual ' if residual else 'skin only'}  " + "  ".join(
                f"{rel:g}:{n}" for rel, n in zip(MONOTONIC_BOUNDS, sizes)) + f"  {'monotonic' if ok else 'NOT MONOTONIC'}",
                flush=True)
    print("rate control monotonic on every data set" if not failed else "not monotonic: " + ", ".join(failed))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shared", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--only", default="worm,pair,horse,speed",
                    help="comma-separated targets: worm, pair, horse, speed, monotonic")
    args = ap.parse_args(argv)
    for name in args.only.split(","):
        {"worm": worm, "pair": pair, "horse": horse, "speed": speed, "monotonic": monotonic}[name](args.shared)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
