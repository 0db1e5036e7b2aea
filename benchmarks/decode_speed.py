"""Decode speed: stretchskin's reconstruction against zstd decompression of the same frames.

Reconstructs the 100-frame worm test vector (``tests/vectors/valid/worm-100.ssk``) with
``stretchskin.open(data).frames(0, n)`` and, in the same process, times zstd decompression of
those frames stored raw as float32 (levels 3 and 19). Prints both, as seconds, frames per second
and the ratio. Every timed result is checked: the stretchskin frames against an independent
float64 skinning of the archive's rig and motion (spec tolerance) and against the expected
positions the vector ships (``manifest.tsv`` + ``.expected.f32``); the zstd output byte for byte against the frames.

Run: ``python benchmarks/decode_speed.py [ARCHIVE.ssk] [--repeat N]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]   # the checkout: its data and test vectors

DEFAULT = ROOT / "tests" / "vectors" / "valid" / "worm-100.ssk"


def best_time(fn, repeat: int):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _expected_positions(path: Path, vertex_count: int):
    """(frame indices, float32 [k, N, 3]) from the vectors' manifest and ``.expected.f32``, or None."""
    manifest = path.parent.parent / "manifest.tsv"
    expected = path.with_name(path.stem + ".expected.f32")
    if not (manifest.is_file() and expected.is_file()):
        return None, None
    rel = f"{path.parent.name}/{path.name}"
    for line in manifest.read_text().splitlines()[1:]:
        cols = line.split("\t")
        if cols[0] == rel and cols[1] == "ok":
            frames = [int(f) for f in cols[4].split(",")]
            arr = np.fromfile(expected, dtype="<f4")
            if arr.size != len(frames) * vertex_count * 3:
                raise ValueError(f"{expected}: {arr.size} floats, expected {len(frames)} x {vertex_count} x 3")
            return frames, arr.reshape(len(frames), vertex_count, 3)
    return None, None


def main(argv=None) -> int:
    import stretchskin
    import zstandard

    from stretchskin.bench.measures import Check, check_round_trip
    from stretchskin.bench.methods.stretchskin_codec import reskin

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("archive", nargs="?", default=str(DEFAULT))
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    path = Path(args.archive)
    if not path.is_file():
        print(f"decode_speed: {path} not found (the worm test vector is written by tools/make_vectors.py)",
              file=sys.stderr)
        return 2
    data = path.read_bytes()

    def decode():
        with stretchskin.open(data) as arc:
            return arc.frames(0, arc.frame_count)

    t_ss, frames = best_time(decode, args.repeat)
    n, nv = frames.shape[:2]
    opened = stretchskin.open(data)           # a player opens once, then reconstructs frames

    def reconstruct():
        opened._cache = (None, None)
        return opened.frames(0, opened.frame_count)

    t_frames, again = best_time(reconstruct, args.repeat)
    if not np.array_equal(again, frames):
        print("decode_speed: frames of the open archive differ from a fresh decode", file=sys.stderr)
        return 1
    with stretchskin.open(data) as arc:
        ref = reskin(arc.rig, arc.motion(0, arc.frame_count))
        rest = np.asarray(arc.rig.vertices, np.float64)
    tau = 1e-5 * np.linalg.norm(rest.max(0) - rest.min(0)) + 1e-6 * np.abs(ref).reshape(n, -1).max(1)
    check_round_trip(frames, frames, Check("exact"))
    check_round_trip(ref.astype(np.float32), frames, Check("reference", reference=ref, frame_tolerance=tau),
                     "stretchskin decode vs independent skinning")
    picked, expected = _expected_positions(path, nv)
    if expected is not None:
        err = float(np.abs(expected.astype(np.float64) - frames[picked]).max())
        ok = err <= float(tau.max())
        print(f"checked frames {picked} against {path.stem}.expected.f32: max |diff| {err:.3g} "
              f"(tolerance {tau.max():.3g}) {'ok' if ok else 'FAIL'}")
        if not ok:
            return 1
    raw = np.ascontiguousarray(frames, "<f4").tobytes()
    print(f"{path.name}: {n} frames x {nv} vertices, archive {len(data)} bytes, raw float32 {len(raw)} bytes "
          f"(ratio {len(raw) / len(data):.1f})")
    print(f"{'decoder':<28} {'bytes':>10} {'best s':>10} {'frames/s':>12} {'time / stretchskin':>20}")
    print(f"{'stretchskin open+frames':<28} {len(data):>10} {t_ss:>10.5f} {n / t_ss:>12.0f} {1.0:>20.2f}")
    print(f"{'stretchskin frames (opened)':<28} {len(data):>10} {t_frames:>10.5f} {n / t_frames:>12.0f} "
          f"{t_frames / t_ss:>20.2f}")
    for level in (3, 19):
        blob = zstandard.ZstdCompressor(level=level).compress(raw)
        dctx = zstandard.ZstdDecompressor()
        t_z, out = best_time(lambda: dctx.decompress(blob, max_output_size=len(raw)), args.repeat)
        if out != raw:
            print(f"zstd {level}: decompressed bytes differ from the frames", file=sys.stderr)
            return 1
        print(f"{f'zstd -{level} decompress (raw f32)':<28} {len(blob):>10} {t_z:>10.5f} {n / t_z:>12.0f} "
              f"{t_z / t_ss:>20.2f}")
    print(f"stretchskin open+frames takes {t_ss / t_z:.2f}x, frames of an opened archive {t_frames / t_z:.2f}x the "
          f"time of zstd -19 decompression of the raw frames ({len(blob) / len(data):.0f}x more bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
