"""Fuzz the Python decoder: ``stretchskin.open`` + decoding every frame must raise only the
library's own typed errors, never another exception, a hang or unbounded memory.

Two modes:

    python tools/fuzz_decoder.py atheris [libFuzzer flags...]      # coverage-guided (atheris)
        e.g.  -runs=1000000 -timeout=5 -rss_limit_mb=2048 -print_final_stats=1
    python tools/fuzz_decoder.py mutate --count 5000 --seed 1      # fixed-seed structured mutations

The mutation mode is what CI runs (tests/test_fuzz.py): bit flips, byte insertions and
deletions, truncations, chunk swaps and duplications, and lying lengths, counts and offsets
**with the CRC recomputed** so that the damage reaches the payload parsers. It reports the count,
time, peak RSS and the error codes seen. Inputs that break the rules are written to
``--crashes DIR`` (default out/fuzz-crashes) for tests/vectors/invalid/.
"""
from __future__ import annotations

import argparse
import collections
import resource
import signal
import struct
import sys
import time
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "tests" / "vectors"

import stretchskin  # noqa: E402
from stretchskin.container import layout  # noqa: E402

# Decoding limits for fuzzing: small enough that no input can ask for much memory.
FUZZ_LIMITS = layout.Limits(max_vertices=1 << 16, max_faces=1 << 17, max_frames=1 << 12,
                            max_block_frames=1 << 10, max_decompressed=1 << 24)


def decode_all(data: bytes):
    """The code under test. Returns the error code (0 when the input decodes)."""
    try:
        a = stretchskin.open(data, limits=FUZZ_LIMITS)
        a.frames()
        a.motion()
        return 0
    except stretchskin.StretchSkinError as exc:
        return exc.code


def seeds() -> list[bytes]:
    return [p.read_bytes() for p in sorted(VECTORS.glob("*/*.ssk"))]


# --------------------------------------------------------------------------------------------
# structured mutations


def _chunks(data: bytes):
    out, off = [], layout.HEADER_SIZE
    while off + 8 <= len(data):
        t, n = struct.unpack_from("<4sI", data, off)
        end = off + 12 + n
        if end > len(data):
            break
        out.append((off, n))
        off = end
    return out


def _recrc(data: bytearray, off: int, n: int):
    crc = zlib.crc32(bytes(data[off + 8:off + 8 + n]), zlib.crc32(bytes(data[off:off + 4]))) & 0xFFFFFFFF
    struct.pack_into("<I", data, off + 8 + n, crc)


def mutate(data: bytes, rng) -> bytes:
    d = bytearray(data)
    chunks = _chunks(data)
    kind = rng.integers(0, 10)
    if kind == 0 and d:                                           # bit flips
        for _ in range(int(rng.integers(1, 8))):
            i = int(rng.integers(0, len(d)))
            d[i] ^= 1 << int(rng.integers(0, 8))
    elif kind == 1:                                               # insert bytes
        i = int(rng.integers(0, len(d) + 1))
        d[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 16)), dtype=np.uint8))
    elif kind == 2 and d:                                         # delete bytes
        i = int(rng.integers(0, len(d)))
        del d[i:i + int(rng.integers(1, 16))]
    elif kind == 3:                                               # truncate
        d = d[:int(rng.integers(0, len(d) + 1))]
    elif kind == 4 and len(chunks) >= 2:                          # swap two chunks
        a, b = sorted(rng.choice(len(chunks), 2, replace=False))
        (oa, na), (ob, nb) = chunks[a], chunks[b]
        ca, cb = bytes(d[oa:oa + 12 + na]), bytes(d[ob:ob + 12 + nb])
        d = d[:oa] + cb + d[oa + 12 + na:ob] + ca + d[ob + 12 + nb:]
    elif kind == 5 and chunks:                                    # duplicate a chunk
        o, n = chunks[int(rng.integers(0, len(chunks)))]
        c = bytes(d[o:o + 12 + n])
        at = chunks[int(rng.integers(0, len(chunks)))][0]
        d[at:at] = c
    elif kind == 6 and chunks:                                    # lying chunk length
        o, n = chunks[int(rng.integers(0, len(chunks)))]
        choice = [0, max(0, n - 1), n + 1, n * 2 + 7, 0xFFFFFFFF, 1 << 30, int(rng.integers(0, 1 << 32))]
        struct.pack_into("<I", d, o + 4, int(choice[int(rng.integers(0, len(choice)))]) & 0xFFFFFFFF)
    elif chunks:                                                  # payload damage, CRC fixed
        o, n = chunks[int(rng.integers(0, len(chunks)))]
        if n:
            for _ in range(int(rng.integers(1, 4))):
                i = o + 8 + int(rng.integers(0, n))
                if kind == 7:
                    d[i] ^= 1 << int(rng.integers(0, 8))
                elif kind == 8:                                   # lying 32-bit field
                    i = o + 8 + 4 * int(rng.integers(0, max(1, n // 4)))
                    if i + 4 <= o + 8 + n:
                        v = [0, 1, 0xFFFFFFFF, 1 << 31, 1 << 28, int(rng.integers(0, 1 << 32))]
                        struct.pack_into("<I", d, i, v[int(rng.integers(0, len(v)))])
                else:
                    d[i] = int(rng.integers(0, 256))
            _recrc(d, o, n)
    return bytes(d)


class Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise Timeout()


def run_mutations(count: int, seed: int, per_input_s: float = 5.0, crashes: Path | None = None,
                  progress: bool = False) -> dict:
    """Run ``count`` mutated inputs; return a report. Raises nothing: failures are in the report."""
    rng = np.random.default_rng(seed)
    base = seeds()
    codes = collections.Counter()
    failures = []
    slowest = 0.0
    signal.signal(signal.SIGALRM, _alarm)
    start = time.perf_counter()
    it = range(count)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, unit="input")
    for n in it:
        data = base[int(rng.integers(0, len(base)))]
        for _ in range(int(rng.integers(1, 4))):
            data = mutate(data, rng)
        t0 = time.perf_counter()
        signal.setitimer(signal.ITIMER_REAL, per_input_s)
        try:
            code = decode_all(data)
            codes[code] += 1
            if code == stretchskin.InputError.code:
                failures.append((n, "BAD_INPUT is an encoder error; a decoder must never raise it", data))
        except Timeout:
            failures.append((n, "timeout", data))
        except Exception as exc:    # noqa: BLE001 - any other exception is the bug we hunt
            failures.append((n, f"{type(exc).__name__}: {exc}", data))
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        slowest = max(slowest, time.perf_counter() - t0)
    elapsed = time.perf_counter() - start
    if crashes is not None and failures:
        crashes.mkdir(parents=True, exist_ok=True)
        for n, why, data in failures:
            (crashes / f"mutate-{seed}-{n}.ssk").write_bytes(data)
    return {"inputs": count, "seconds": elapsed, "slowest_s": slowest, "codes": dict(sorted(codes.items())),
            "failures": [(n, why) for n, why, _ in failures],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def run_atheris(argv):
    import atheris

    def one(data: bytes):
        if decode_all(data) == stretchskin.InputError.code:
            raise AssertionError("the decoder raised BAD_INPUT")

    corpus = ROOT / "out" / "fuzz-corpus"
    corpus.mkdir(parents=True, exist_ok=True)
    for i, s in enumerate(seeds()):
        (corpus / f"seed-{i:03d}").write_bytes(s)
    def fix_crcs(data: bytes, max_size: int, seed: int) -> bytes:
        """libFuzzer's mutation, then (half the time) every chunk's CRC made right again, so that
        coverage guidance reaches the payload parsers behind the checksums."""
        out = atheris.Mutate(data, max_size)
        if seed % 2:
            d = bytearray(out)
            for off, n in _chunks(out):
                _recrc(d, off, n)
            out = bytes(d)
        return out

    atheris.instrument_all()
    atheris.Setup([sys.argv[0]] + argv + [str(corpus)], one, custom_mutator=fix_crcs)
    atheris.Fuzz()


import numpy as np  # noqa: E402  (after the docstring-level imports, used by the mutators)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "atheris":
        run_atheris(argv[1:])
        return 0
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=["mutate"])
    ap.add_argument("--count", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--crashes", type=Path, default=ROOT / "out" / "fuzz-crashes")
    args = ap.parse_args(argv)
    report = run_mutations(args.count, args.seed, crashes=args.crashes, progress=sys.stderr.isatty())
    print(f"{report['inputs']} inputs in {report['seconds']:.1f} s, slowest {report['slowest_s'] * 1e3:.1f} ms, "
          f"peak RSS {report['peak_rss_mb']:.0f} MB, codes {report['codes']}, failures {len(report['failures'])}")
    for n, why in report["failures"][:20]:
        print(f"  input {n}: {why}")
    return 1 if report["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
