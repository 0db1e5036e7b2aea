"""Measure the residual layer's options (spec section 15): the predictor in time, the spatial
predictor, the plane layout and a float prediction in time, on the shared data.

    python tools/measure_residual.py                 # print the table
    python tools/measure_residual.py --update-spec   # and write it into format-spec/spec.md
    python tools/measure_residual.py --rate          # the encoder's choices (docs/encoder.md)
    python tools/measure_residual.py --packing [--update-spec]   # packed planes (spec 15.2, 1.4)

``--rate`` measures the whole archive (bits per frame and vertex) for the encoder's rate-control
choices with a residual layer: the bones' and the bind pose's quantization at the bound or no
finer than 2e-3 of the diagonal, and blocks of 32, 64 or 128 frames.

``--packing`` measures the packed planes of format 1.4 on the residual integers the encoder
codes (default options, blocks of 128 frames, the four shared data sets at five bounds): the
bytes of all RBLK Data frames at zstd level 19 with byte planes only (1.3), with the encoder's
choice of Packing per plane, and with two layouts the format does not take: each plane's escape
list right after its fields, and a split of each value into its low ``b`` bits (packed) and the
rest (byte planes) with no escapes; each row as the fraction of the archive that the choice
saves.

For each data set the prediction is the default skin (``stretchskin.encode`` with ``residual=False``
skips nothing: the residual is taken against the float64 prediction a decoder computes); the
residual is quantized with Step = 2 E and coded per block of 32 frames with zstd level 19, as
the writer does. Columns give the bytes of all blocks (smaller is better):

  P0/S0 .. P2/S1   Predictor 0, 1, 2 along frames; Spatial 0 (none) or 1 (previous vertex in
                   storage order); vertex-major planes, little-endian values (the format's layout)
  best per block   the smallest of the six for each block (what the encoder does)
  frame-major      P1/S1 with the planes frame-major (element f N + e) instead
  byte planes      P1/S1 with each value's bytes split into byte planes
  input order      P1/S1 with the vertices in input order instead of Draco's storage order
  float transport  the previous frame's decoded residual carried along by its main bone's rotation
                   change as a float prediction in time (closed loop), then Spatial 1
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np
import zstandard

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT / "codec" / "src"))

import stretchskin  # noqa: E402
from stretchskin.common.predict import residuals, spatial_residuals, zigzag  # noqa: E402
from stretchskin.geometry import quat_to_matrix  # noqa: E402

DATA = {"worm": SHARED / "sibernetic" / "worm-alone-halfres.npz",
        "horse-gallop": SHARED / "mesh-animations" / "horse-gallop.npz"}
BOUNDS = (1e-3, 1e-4, 1e-5)
BLOCK = 32
MODES = [(p, s) for p in (0, 1, 2) for s in (0, 1)]


def _width(u) -> int:
    top = int(u.max(initial=0))
    return next(w for w in (0, 1, 2, 4) if top < 1 << (8 * w))


def coded(y3: np.ndarray, *, byte_planes: bool = False, frame_major: bool = False) -> int:
    """zstd-19 bytes of integers [3, N, n] (already predicted), zigzag, per-plane widths."""
    data = []
    for plane in zigzag(y3):
        w = _width(plane)
        if not w:
            continue
        if frame_major:
            plane = plane.T
        a = np.ascontiguousarray(plane).astype(f"<u{w}")
        data.append(a.view(np.uint8).reshape(-1, w).T.tobytes() if byte_planes and w > 1 else a.tobytes())
    return len(zstandard.ZstdCompressor(level=19).compress(b"".join(data)))


def transport(x, p, rot, main, sigma, step):
    """Closed-loop float prediction in time along the main bone's rotation, then Spatial 1."""
    total = 0
    for b0 in range(0, len(x), BLOCK):
        b1 = min(len(x), b0 + BLOCK)
        qs, rhat = [], np.zeros(x.shape[1:])
        for f in range(b0, b1):
            pred = p[f] if f == b0 else p[f] + np.einsum("nij,nj->ni", np.einsum("bij,bkj->bik", rot[f], rot[f - 1])[main], rhat)
            q = np.rint((x[f] - pred) / step)
            rhat = pred + step * q - p[f]
            qs.append(q.astype(np.int64))
        q3 = np.stack(qs)[:, sigma].transpose(2, 1, 0)
        total += coded(spatial_residuals(q3, 1))
    return total


def measure(name: str) -> list[dict]:
    with np.load(DATA[name]) as d:
        x, faces = d["positions"].astype(np.float64), d["faces"]
    a = stretchskin.open(stretchskin.encode(x.astype(np.float32), faces, residual=False))
    p = a.frames().astype(np.float64)          # the prediction (float32 here: the options compare alike)
    sigma = a.bind_pose.storage_order
    rot = quat_to_matrix(a.motion().rotations)
    main = a.rig.weight_indices[:, 0]
    diag = float(np.linalg.norm(x[0].max(0) - x[0].min(0)))
    rows = []
    for rel in BOUNDS:
        step = 2 * rel * diag
        row = {"data": name, "bound": rel, **{f"P{m[0]}/S{m[1]}": 0 for m in MODES},
               "best per block": 0, "frame-major": 0, "byte planes": 0, "input order": 0}
        for b0 in range(0, len(x), BLOCK):
            q = np.rint((x[b0:b0 + BLOCK] - p[b0:b0 + BLOCK]) / step).astype(np.int64)
            q3 = q[:, sigma].transpose(2, 1, 0)
            sizes = {m: coded(spatial_residuals(residuals(q3, m[0]), m[1])) for m in MODES}
            for m, v in sizes.items():
                row[f"P{m[0]}/S{m[1]}"] += v
            row["best per block"] += min(sizes.values())
            y = spatial_residuals(residuals(q3, 1), 1)
            row["frame-major"] += coded(y, frame_major=True)
            row["byte planes"] += coded(y, byte_planes=True)
            row["input order"] += coded(spatial_residuals(residuals(q.transpose(2, 1, 0), 1), 1))
        row["float transport"] = transport(x, p, rot, main, sigma, step)
        rows.append(row)
        print(row, flush=True)
    return rows


def table(rows) -> str:
    cols = [k for k in rows[0] if k not in ("data", "bound")]
    out = ["| data | bound / diag | " + " | ".join(cols) + " |", "|---" * (len(cols) + 2) + "|"]
    for r in rows:
        best = min(r[c] for c in cols if c != "best per block")
        cells = [(f"**{r[c]:,}**" if r[c] == best else f"{r[c]:,}") for c in cols]
        out.append(f"| {r['data']} | {r['bound']:g} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def rate() -> None:
    """Whole-archive bits per frame and vertex for the rate-control choices (docs/encoder.md)."""
    from stretchskin.encoder import quantize as qz
    from stretchskin.encoder.api import EncodeOptions, encode_source
    from stretchskin.ingest import from_arrays
    floor = 2e-3
    variants = {
        "chosen (bones and bind pose at the bound, 128-frame blocks)": ({}, {}),
        f"bones no finer than {floor:g} of the diagonal": ({"skin": floor}, {}),
        f"bind pose no finer than {floor:g} of the diagonal": ({"bind": floor}, {}),
        "32-frame blocks": ({}, {"block_frames": 32}),
        "64-frame blocks": ({}, {"block_frames": 64}),
    }
    for name in DATA:
        with np.load(DATA[name]) as d:
            x, faces = d["positions"].astype(np.float32), d["faces"]
        for rel in (1e-4, 1e-5):
            for label, (floors, options) in variants.items():
                qz.SKIN_ERROR_REL_FLOOR = floors.get("skin", 0.0)
                qz.BIND_ERROR_REL_FLOOR = floors.get("bind", 0.0)
                try:
                    r = encode_source(from_arrays(x, faces), None, EncodeOptions(max_error_rel=rel, **options),
                                      measure=False)
                finally:
                    qz.SKIN_ERROR_REL_FLOOR = qz.BIND_ERROR_REL_FLOOR = 0.0
                bpfv = 8 * len(r.data) / (x.shape[0] * x.shape[1])
                print(f"{name:13} {rel:7g}  {bpfv:6.2f}  {label}", flush=True)


PACKING_DATA = {"worm": SHARED / "sibernetic" / "worm-alone-halfres.npz",
                "horse-gallop": SHARED / "mesh-animations" / "horse-gallop.npz",
                "pcow": SHARED / "mesh-animations" / "pcow.npz",
                "chickenCrossing": SHARED / "mesh-animations" / "chickenCrossing.npz"}
PACKING_BOUNDS = (1e-2, 3e-3, 1e-3, 1e-4, 1e-5)


def packing() -> str:
    """The table of ``--packing`` (markdown)."""
    from stretchskin.common.packing import byte_planes, pack_fields
    from stretchskin.encoder import residual as res
    from stretchskin.encoder.api import encode
    cctx = zstandard.ZstdCompressor(level=19)

    def size(parts) -> int:
        return len(cctx.compress(b"".join(parts)))

    blocks = []
    choose = res.ResidualCoder._choose

    def spy(q3):                                # the integers of every block the encoder codes
        mode = choose(q3)
        blocks.append((q3.copy(), mode))
        return mode

    res.ResidualCoder._choose = staticmethod(spy)
    lines = ["| data | bound / diag | archive | byte planes (1.3) | packed (1.4) | escapes after each plane | "
             "low bits + rest | saved of the archive |", "|---|---|---|---|---|---|---|---|"]
    try:
        for name, path in PACKING_DATA.items():
            d = np.load(path)
            for rel in PACKING_BOUNDS:
                blocks.clear()
                total = len(encode(d["positions"], d["faces"], max_error_rel=rel))
                n_blocks = -(-len(d["positions"]) // 128)
                kept = blocks[len(blocks) - n_blocks:]               # the archive's blocks, not the trials
                plain = packed = interleaved = split = 0
                for q3, (p, sp, pk) in kept:
                    z = res.zigzagged(q3, p, sp)
                    plain += min(size([res._planes(q3, *m)[2]]) for m in res.MODES)   # the best mode, 1.3
                    parts = [res.plane_bytes(plane, b) for plane, b in zip(z, pk)]
                    packed += size([res.planes_data(parts)[2]])
                    interleaved += size([x[2] + x[3] for x in parts])
                    low, high = [], []
                    for plane, b in zip(z, pk):
                        v = plane.reshape(-1)
                        if b:
                            low.append(pack_fields(v & ((1 << b) - 1), b))
                            high.append(byte_planes(v >> b, _width(v >> b)))
                        else:
                            low.append(byte_planes(v, _width(v)))
                    split += size(low + high)
                lines.append(f"| {name} | {rel:g} | {total:,} | {plain:,} | {packed:,} | {interleaved:,} | {split:,} | "
                             f"{(plain - packed) / total:.1%} |")
                print(lines[-1], flush=True)
    finally:
        res.ResidualCoder._choose = staticmethod(choose)
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--update-spec", action="store_true", help="write the table into format-spec/spec.md")
    ap.add_argument("--rate", action="store_true", help="measure the encoder's rate-control choices instead")
    ap.add_argument("--packing", action="store_true", help="measure the packed planes of 1.4 instead")
    args = ap.parse_args(argv)
    if args.rate:
        rate()
        return 0
    if args.packing:
        text = packing()
        if args.update_spec:
            spec = ROOT / "format-spec" / "spec.md"
            spec.write_text(re.sub(r"(<!-- packing-table:begin -->\n).*?(<!-- packing-table:end -->)",
                                   lambda m: m.group(1) + text + "\n" + m.group(2), spec.read_text(), flags=re.S))
        return 0
    rows = [r for name in DATA for r in measure(name)]
    text = table(rows)
    print(text)
    if args.update_spec:
        spec = ROOT / "format-spec" / "spec.md"
        s = spec.read_text()
        s = re.sub(r"(<!-- residual-table:begin -->\n).*?(\n<!-- residual-table:end -->)",
                   lambda m: m.group(1) + text + m.group(2), s, flags=re.S)
        spec.write_text(s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
