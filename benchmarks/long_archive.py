"""Long archives: peak memory of an encode does not grow with the number of frames.

    python benchmarks/long_archive.py [--frames 200 20000] [--workdir /tmp/ssk-long]

Builds synthetic long inputs from the real Sibernetic worm frames (played forwards and backwards,
so the motion stays continuous) as uncompressed .npz files written frame chunk by frame chunk,
encodes each with ``stretchskin encode`` in a fresh process, and reports each process's peak RSS,
its ratio to the shortest run (goal: within 1.5x), and the round trip: the archive is decoded
block by block and its KG error against the input is printed. Also reports, for the longest
archive, the bytes a decoder reads to open it and to decode a 10-frame range.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"

CHILD = textwrap.dedent("""
    import json, resource, sys, time
    from stretchskin.encoder.api import EncodeOptions, encode_source
    from stretchskin.ingest import open_input
    t = time.perf_counter()
    result = encode_source(open_input(sys.argv[1]), sys.argv[2], EncodeOptions(), measure=False)
    print(json.dumps({"seconds": time.perf_counter() - t,
                      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                      "bytes": result.path.stat().st_size}))
""")


def write_long_npz(path: Path, frames: int, chunk: int = 500) -> None:
    """positions [frames, N, 3] (ping-pong over the real frames), faces, times; ZIP_STORED."""
    d = np.load(SHARED / "sibernetic" / "worm-alone-halfres.npz")
    src, faces = d["positions"], d["faces"]
    period = 2 * (len(src) - 1)
    n = src.shape[1]
    header = {"descr": "<f4", "fortran_order": False, "shape": (frames, n, 3)}
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as z:
        with z.open("positions.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_2_0(fh, header)
            for s in range(0, frames, chunk):
                k = np.arange(s, min(s + chunk, frames)) % period
                k = np.where(k < len(src), k, period - k)
                fh.write(np.ascontiguousarray(src[k], dtype="<f4").tobytes())
        for name, arr in (("faces", faces), ("times", np.arange(frames) * 0.016), ("unit_m", np.float64(7.4e-6))):
            with z.open(f"{name}.npy", "w") as fh:
                np.lib.format.write_array(fh, np.asarray(arr))


def roundtrip_kg(archive: Path, npz: Path) -> float:
    """Decode the whole archive chunk by chunk and return its KG error against the input."""
    import stretchskin
    from stretchskin.ingest import open_input
    from stretchskin.metrics import ErrorAccumulator
    a = stretchskin.open(archive)
    acc = ErrorAccumulator()
    for first, block in open_input(npz).chunks(256):
        acc.add(block, a.frames(first, first + len(block)))
    return acc.kg


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, nargs="+", default=[200, 20000])
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/ssk-long"))
    args = ap.parse_args(argv)
    args.workdir.mkdir(parents=True, exist_ok=True)
    rows = []
    for frames in sorted(args.frames):
        npz = args.workdir / f"worm-{frames}.npz"
        if not npz.exists():
            write_long_npz(npz, frames)
        out = args.workdir / f"worm-{frames}.ssk"
        proc = subprocess.run([sys.executable, "-c", CHILD, str(npz), str(out)], capture_output=True, text=True)
        if proc.returncode != 0:
            print(proc.stderr, file=sys.stderr)
            return 1
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        r.update(frames=frames, input_mb=npz.stat().st_size / 2 ** 20)
        import stretchskin
        a = stretchskin.open(out)
        assert a.frame_count == frames
        opened = a.bytes_read
        a.frames(frames // 2, frames // 2 + 10)
        r.update(open_bytes=opened, range10_bytes=a.bytes_read - opened, kg=roundtrip_kg(out, npz))
        rows.append(r)
    base = rows[0]["peak_rss_mb"]
    print(f"{'frames':>8} {'input MB':>9} {'archive B':>10} {'encode s':>9} {'peak RSS MB':>12} {'vs first':>8} "
          f"{'open B':>8} {'10-frame B':>10} {'KG':>6}")
    for r in rows:
        print(f"{r['frames']:>8} {r['input_mb']:>9.1f} {r['bytes']:>10} {r['seconds']:>9.1f} {r['peak_rss_mb']:>12.1f} "
              f"{r['peak_rss_mb'] / base:>8.2f} {r['open_bytes']:>8} {r['range10_bytes']:>10} {r['kg']:>6.3f}")
    ok = rows[-1]["peak_rss_mb"] <= 1.5 * base
    print(f"peak RSS of the longest run is {rows[-1]['peak_rss_mb'] / base:.2f}x the shortest "
          f"({'within' if ok else 'OVER'} the 1.5x goal)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
