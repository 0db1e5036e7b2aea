"""Differential test: the C decoder and the Python reference decoder give the same code
(spec section 13) for structured mutations of the vectors (tools/fuzz_decoder.py's mutator,
CRCs recomputed so damage reaches the payload parsers), the residual-layer vectors (1.1) among
them whatever their size.

    python bindings/c/tests/differential.py CODES_BINARY [--count N] [--seed S] [--out DIR]

Prints one line per disagreement and a closing "N passed, M failed"; the inputs that disagree
are kept in --out.
"""
import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "codec" / "src"))
import numpy as np  # noqa: E402
import fuzz_decoder  # noqa: E402
import stretchskin  # noqa: E402


def decode_blockwise(data: bytes) -> int:
    """The reference decoder's code for open, every frame and the motion, with the frames asked
    for block by block, as ssk-codes decodes them (frame by frame): each block's FBLK, bone
    matrices and RBLK before the next block's, in file order (spec section 3 step 7). Asked for
    all at once, the reference reads the FBLKs of up to 256 frames before their RBLKs, so an input
    with faults in two blocks would be compared by the order of the reads, not by the format."""
    try:
        a = stretchskin.open(data, limits=fuzz_decoder.FUZZ_LIMITS)
        h = a.header
        for b in range(h.block_count):
            first = int(h.first_frames[b])
            a.frames(first, first + int(h.block_frames[b]))
        a.motion()
        return 0
    except stretchskin.StretchSkinError as exc:
        return exc.code


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("codes")
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None)
    ap.add_argument("--max-size", type=int, default=6000,
                    help="seeds larger than this are skipped (speed), except those with a residual layer")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    # every archive with a residual layer (an RSDL chunk, spec section 15) is a seed whatever its size
    seeds = [s for s in fuzz_decoder.seeds() if len(s) <= args.max_size or b"RSDL" in s]
    out = Path(args.out or tempfile.mkdtemp(prefix="ssk-diff-"))
    out.mkdir(parents=True, exist_ok=True)
    paths, expect = [], {}
    for i in range(args.count):
        data = fuzz_decoder.mutate(seeds[int(rng.integers(len(seeds)))], rng)
        p = out / f"m{i:06d}.ssk"
        p.write_bytes(data)
        paths.append(p)
        expect[str(p)] = decode_blockwise(data)
    got = {}
    for k in range(0, len(paths), 500):
        res = subprocess.run([args.codes] + [str(p) for p in paths[k:k + 500]], capture_output=True, text=True,
                             check=True)
        for line in res.stdout.splitlines():
            code, path = line.split(" ", 1)
            got[path] = int(code)
    passed = failed = 0
    for p in paths:
        if got.get(str(p)) == expect[str(p)]:
            passed += 1
            p.unlink()
        else:
            failed += 1
            print(f"DIFF {p}: python {expect[str(p)]}, c {got.get(str(p))}")
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
