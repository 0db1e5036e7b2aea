"""Measure the bind-pose layouts of spec section 5 on the shared meshes (bytes, exactness).

    python tools/measure_bindpose.py [--bits 14]

Options measured, all at Draco compression level 10:
  edgebreaker        Draco mesh coder alone (reorders and may split vertices: not exact)
  eb+perm            edgebreaker + the decoded-point -> input-vertex map, u16/u32 + zstd 19
  pc+perm+faces      Draco point cloud (kd-tree, reorders) + its map + faces u16/u32 + zstd 19
  sequential         Draco mesh with preserve_order (exact, order kept)
  eb+source (chosen) edgebreaker with a GENERIC uint32 attribute holding each point's source index
"""
from __future__ import annotations

import argparse
from pathlib import Path

import DracoPy
import numpy as np
import zstandard

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
Z = zstandard.ZstdCompressor(level=19)


def meshes():
    d = np.load(SHARED / "sibernetic" / "worm-alone-halfres.npz")
    yield "Sibernetic cuticle", d["positions"][0], d["faces"]
    d = np.load(SHARED / "openworm-reference" / "worm_bindpose.npz")
    yield "OpenWorm worm", d["vertices"], d["faces"]
    for name in ("horse-gallop", "pcow", "chickenCrossing"):
        d = np.load(SHARED / "mesh-animations" / f"{name}.npz")
        yield name, d["positions"][0], d["faces"]


def packed(a, n):
    return len(Z.compress(np.ascontiguousarray(a).astype(np.uint16 if n < 65536 else np.uint32).tobytes()))


def source_map(v, f, bits, faces=True):
    """Map decoded points to input vertices via a GENERIC attribute (measurement only)."""
    n = len(v)
    b = DracoPy.encode(v, f if faces else None, quantization_bits=bits, compression_level=10,
                       generic_attributes={1: np.arange(n, dtype=np.uint32)[:, None]})
    m = DracoPy.decode(b)
    src = np.asarray(m.get_attribute_by_unique_id(1)["data"]).ravel()
    return b, m, src


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bits", type=int, default=14)
    bits = ap.parse_args().bits
    print("| mesh (vertices) | edgebreaker alone | eb + perm | pc + perm + faces | sequential | eb + source (chosen) |")
    print("|---|---|---|---|---|---|")
    for name, v, f in meshes():
        v = np.ascontiguousarray(v, dtype=np.float32)
        f = np.asarray(f, dtype=np.uint32)
        n = len(v)
        eb = DracoPy.encode(v, f, quantization_bits=bits, compression_level=10)
        eb_points = len(DracoPy.decode(eb).points)
        chosen, m, src = source_map(v, f, bits)
        exact = len(np.unique(src)) == n
        pc = DracoPy.encode(v, None, quantization_bits=bits, compression_level=10)
        _, mp, psrc = source_map(v, f, bits, faces=False)
        seq = DracoPy.encode(v, f, quantization_bits=bits, compression_level=10, preserve_order=True)
        print(f"| {name} ({n:,}) | {len(eb):,} ({eb_points:,} points) | {len(eb) + packed(src, n):,} | "
              f"{len(pc) + packed(psrc, n) + packed(f, n):,} | {len(seq):,} | **{len(chosen):,}**"
              f"{'' if exact else ' (not exact!)'} |")


if __name__ == "__main__":
    main()
