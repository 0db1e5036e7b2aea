"""Does a symmetric stretch (6 numbers per bone) beat three factors along fixed rest axes?
(the design question of spec section 8). Per segment of the OpenWorm reference (hard segments
from its published skinning), bind pose -> a real deformed frame, and per segment of the
Sibernetic worm (nearest of 30 equal slices along the body), frame 0 -> every frame:

  rigid      best rotation + translation (Kabsch)
  axis       rotation, translation and 3 scales along the bone's rest axes (alternating LSQ)
  symmetric  rotation, translation and a symmetric stretch: the polar factor of the affine LSQ fit
  affine     the unconstrained affine fit (9 + 3 numbers), for reference

    python tools/measure_stretch_modes.py
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def kabsch(x, y):
    h = x.T @ y
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1, 1, d]) @ u.T


def fits(x, y):
    """x, y: [n, 3] centred rest / deformed points of one segment; residual sums of squares."""
    out = {}
    r = kabsch(x, y)
    out["rigid"] = np.sum((x @ r.T - y) ** 2)
    s = np.ones(3)
    for _ in range(30):                               # y ~ R diag(s) x, axes = rest axes (identity)
        r = kabsch(x * s, y)
        yr = y @ r                                    # in rest axes
        s = np.clip(np.sum(yr * x, 0) / np.maximum(np.sum(x * x, 0), 1e-12), 0.2, 5)
    out["axis"] = np.sum(((x * s) @ r.T - y) ** 2)
    a, *_ = np.linalg.lstsq(x, y, rcond=None)
    a = a.T
    u, sv, vt = np.linalg.svd(a)
    rr = u @ vt
    if np.linalg.det(rr) < 0:
        u[:, -1] *= -1
        rr = u @ vt
    p = rr.T @ a                                      # polar: a = rr p, p symmetric
    p = 0.5 * (p + p.T)
    out["symmetric"] = np.sum((x @ (rr @ p).T - y) ** 2)
    out["affine"] = np.sum((x @ a.T - y) ** 2)
    return out


def report(name, pairs):
    tot = {k: 0.0 for k in ("rigid", "axis", "symmetric", "affine")}
    count = 0
    for x, y in pairs:
        for k, v in fits(x, y).items():
            tot[k] += v
        count += len(x)
    rm = {k: np.sqrt(v / count) for k, v in tot.items()}
    print(f"{name}: RMSE " + ", ".join(f"{k} {v:.4f}" for k, v in rm.items())
          + f"  (axis/rigid {rm['axis'] / rm['rigid']:.3f}, symmetric/axis {rm['symmetric'] / rm['axis']:.3f})")


def main():
    d = np.load(SHARED / "openworm-reference" / "worm_bindpose.npz")
    e = np.load(SHARED / "openworm-reference" / "worm_extra_frames.npz")
    v0, v1 = d["vertices"].astype(np.float64), e["frame2616_31S_vertices"].astype(np.float64)
    seg = d["skin_joint_indices"][np.arange(len(v0)), np.argmax(d["skin_weights"], 1)]
    pairs = []
    for k in np.unique(seg):
        m = seg == k
        if m.sum() >= 6:
            pairs.append((v0[m] - v0[m].mean(0), v1[m] - v1[m].mean(0)))
    report("OpenWorm bind pose -> frame 2616", pairs)
    s = np.load(SHARED / "sibernetic" / "worm-alone-halfres.npz")
    pos = s["positions"].astype(np.float64)
    z = pos[0, :, 2]
    seg = np.minimum(((z - z.min()) / (np.ptp(z) + 1e-9) * 30).astype(int), 29)
    # rest axes of a slice: x across, y up (gravity), z along the body at frame 0
    pairs = []
    for f in range(1, len(pos), 4):
        for k in range(30):
            m = seg == k
            pairs.append((pos[0, m] - pos[0, m].mean(0), pos[f, m] - pos[f, m].mean(0)))
    report("Sibernetic frame 0 -> frames 1..156", pairs)


if __name__ == "__main__":
    main()
