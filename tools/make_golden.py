"""Golden encoder outputs: sha256 and size of the archives the encoder writes for a few settings
on a 16-frame slice of the bundled Sibernetic example, and the bytes of one of them
(tests/golden/none-30.ssk), so that a failing test can show which chunk changed
(tests/test_golden.py checks them).

    python tools/make_golden.py --update     # after an intended change of the encoder's output
    python tools/make_golden.py --check

The hashes hold for the pinned library versions (codec/pyproject.toml) on one kind of machine:
BLAS kernels and numpy's SIMD loops round differently by CPU (AVX2 against AVX-512), and the fits
and the physical model go through them, so each row names the numerics platform it was made on
(:func:`platform_key`). ``--update`` replaces the current platform's rows and keeps the others'.
The test requires the exact bytes on a platform the table has, and on any other the sizes of a
recorded platform within 1% (a gross change still fails; the hashes are then added by
``--update`` on such a machine).
"""
from __future__ import annotations

import argparse
import hashlib
import platform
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


def platform_key() -> str:
    """The CPU's architecture, vendor and the feature level numpy's and OpenBLAS's kernels follow
    (OpenBLAS picks its kernels by CPU model, so two vendors at one level are kept apart)."""
    from numpy._core._multiarray_umath import __cpu_features__ as features
    levels = [k for k in ("X86_V2", "X86_V3", "X86_V4", "AVX512_SPR", "ASIMD", "SVE") if features.get(k)]
    vendor = []
    try:
        with open("/proc/cpuinfo") as fh:
            vendor = [line.split(":", 1)[1].strip() for line in fh if line.startswith("vendor_id")][:1]
    except OSError:
        pass
    return "-".join([platform.machine()] + vendor + levels[-1:])


HEAD = "platform\tname\tbytes\tsha256"


def rows(outs, key: str | None = None) -> list[str]:
    key = key or platform_key()
    return [f"{key}\t{name}\t{len(data)}\t{hashlib.sha256(data).hexdigest()}" for name, data in outs.items()]


def read_table() -> dict[str, list[str]]:
    """{platform: its rows} of the golden table."""
    out: dict[str, list[str]] = {}
    if GOLDEN.exists():
        for line in GOLDEN.read_text().splitlines()[1:]:
            out.setdefault(line.split("\t", 1)[0], []).append(line)
    return out


def table(per_platform: dict[str, list[str]]) -> str:
    return HEAD + "\n" + "".join(line + "\n" for key in sorted(per_platform) for line in per_platform[key])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--update", action="store_true")
    g.add_argument("--check", action="store_true")
    args = ap.parse_args(argv)
    outs = outputs()
    key = platform_key()
    known = read_table()
    if args.update:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        known[key] = rows(outs, key)
        GOLDEN.write_text(table(known))
        for name, path in GOLDEN_BYTES.items():
            path.write_bytes(outs[name])
        print("\n".join(known[key]))
        return 0
    same = known.get(key) == rows(outs, key)
    print(f"golden encoder outputs match on {key}" if same else
          f"golden encoder outputs differ on {key} (recorded: {', '.join(known) or 'none'}):\n" + "\n".join(rows(outs, key)))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
