"""Golden encoder outputs: sha256 and size of the archives the encoder writes for a few settings
on a 16-frame slice of the bundled Sibernetic example, and the bytes of one of them
(tests/golden/none-30.ssk), so that a failing test can show which chunk changed
(tests/test_golden.py checks them).

    python tools/make_golden.py --update     # after an intended change of the encoder's output
    python tools/make_golden.py --check

The hashes hold for the pinned library versions (codec/pyproject.toml) on this kind of machine.
"""
from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden" / "encoder.tsv"
GOLDEN_BYTES = {"none-30": ROOT / "tests" / "golden" / "none-30.ssk"}
SETTINGS = {
    "none-30": dict(stretch="none"),
    "physical-30": dict(stretch="physical"),
    "fitted-12-k4": dict(stretch="fitted", bones=12, influences=4, block_frames=5),
    "clusters-8": dict(stretch="none", skeleton="clusters", bones=8, max_error_rel=1e-2),
    "residual-1e-5": dict(stretch="physical", max_error_rel=1e-5, block_frames=8),
    "skin-only-physical-30": dict(stretch="physical", residual=False),
}


def outputs() -> dict[str, bytes]:
    import stretchskin
    with np.load(ROOT / "examples" / "worm-slice.npz") as d:
        positions, faces = d["positions"][:16], d["faces"]
    return {name: stretchskin.encode(positions, faces, **opts) for name, opts in SETTINGS.items()}


def table(outs) -> str:
    rows = [f"{name}\t{len(data)}\t{hashlib.sha256(data).hexdigest()}" for name, data in outs.items()]
    return "name\tbytes\tsha256\n" + "\n".join(rows) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--update", action="store_true")
    g.add_argument("--check", action="store_true")
    args = ap.parse_args(argv)
    text = table(outputs())
    if args.update:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(text)
        outs = outputs()
        for name, path in GOLDEN_BYTES.items():
            path.write_bytes(outs[name])
        print(text, end="")
        return 0
    same = GOLDEN.exists() and GOLDEN.read_text() == text
    print("golden encoder outputs match" if same else "golden encoder outputs differ:\n" + text)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
