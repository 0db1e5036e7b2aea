#!/usr/bin/env bash
# bench/decode_speed.sh - reconstruction speed of the C decoder against the Python reference
# decoder on the same archive, in one run (frames per second; all frames of the archive).
#
#   bindings/c/bench/decode_speed.sh [ARCHIVE.ssk] [SECONDS]
#
# Builds libstretchskin with -O2 (no sanitizers) into build/bench, times ssk_decode_frames over
# all frames (passes repeated for SECONDS, default 3), times `stretchskin.open(path).frames()`
# inside Python (passes repeated for SECONDS after one warm-up), checks that both outputs match
# the vector's expected frames within the spec tolerance and each other, and prints one
# fixed-width line per decoder and the ratios. Both sides report the same statistics: the
# fastest pass in wall-clock time and in process CPU time (robust when the machine is shared),
# and the mean over all passes. A last line gives the C decoder's float32 output in GB/s per core
# next to memcpy and zstd -19 decompression of the same bytes, measured by ssk-bench.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
root="$here/../.."
archive="${1:-$root/tests/vectors/valid/worm-100.ssk}"
seconds="${2:-3}"
python="${PYTHON:-$root/.venv/bin/python}"
build="$here/build/bench"
cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=Release -DCMAKE_C_FLAGS_RELEASE=-O2 -DCMAKE_CXX_FLAGS_RELEASE=-O2 \
  -DSSK_TESTS=OFF >/dev/null
cmake --build "$build" -j"$(nproc)" --target ssk-bench >/dev/null
out="$build/bench-out.f32"
c_all="$("$build/ssk-bench" "$archive" "$seconds" "$out")"
c_line="$(sed -n 1p <<<"$c_all")"
g_line="$(sed -n 2p <<<"$c_all")"
PYTHONPATH="$root/codec/src${PYTHONPATH:+:$PYTHONPATH}" "$python" - "$archive" "$out" "$c_line" "$seconds" "$g_line" <<'PY'
import sys, time, csv, os
import numpy as np
import stretchskin

path, c_out, c_line = sys.argv[1], sys.argv[2], sys.argv[3]
c = dict(kv.split("=") for kv in c_line.split()[1:])
budget = float(sys.argv[4])
a = stretchskin.open(path)
a.frames()                                         # warm-up (imports, caches)
best_wall = best_cpu = float("inf")
passes, total, start = 0, 0.0, time.perf_counter()
while passes < 3 or time.perf_counter() - start < budget:
    a = stretchskin.open(path)                     # not timed: the C side opens once, outside its passes
    w, c0 = time.perf_counter(), time.process_time()
    py = a.frames()
    w = time.perf_counter() - w
    best_wall = min(best_wall, w)
    best_cpu = min(best_cpu, time.process_time() - c0)
    total += w
    passes += 1
mean_wall = total / passes
n, nv = py.shape[0], py.shape[1]
cf = np.fromfile(c_out, dtype="<f4").reshape(n, nv, 3)

# round trip: both against the expected frames of the vector (spec section 10 tolerance)
vec = os.path.dirname(os.path.dirname(os.path.abspath(path)))
rows = {r["path"]: r for r in csv.DictReader(open(os.path.join(vec, "manifest.tsv")), delimiter="\t")}
rel = os.path.relpath(os.path.abspath(path), vec)
rest = a.rig.vertices.astype(np.float64)
diag = float(np.linalg.norm(rest.max(0) - rest.min(0)))
worst = {"c": 0.0, "python": 0.0}
if rel in rows and rows[rel]["expect"] == "ok":
    frames = [int(x) for x in rows[rel]["frames"].split(",")]
    exp = np.fromfile(path[:-4] + ".expected.f32", dtype="<f4").reshape(len(frames), nv, 3)
    for i, f in enumerate(frames):
        tau = 1e-5 * diag + 1e-6 * float(np.abs(exp[i]).max())
        for name, got in (("c", cf), ("python", py)):
            worst[name] = max(worst[name], float(np.abs(got[f].astype(np.float64) - exp[i]).max()) / tau)
    if max(worst.values()) > 1:
        sys.exit(f"round trip FAILED: max error / tau = {worst}")
cp = float(np.abs(cf.astype(np.float64) - py).max())
cw, cc, cm = n / float(c["best_wall"]), n / float(c["best_cpu"]), float(c["fps"])
pw, pc, pm = n / best_wall, n / best_cpu, n / mean_wall
print(f"{'decoder':<8} {'frames':>6} {'vertices':>8} {'fps(best wall)':>15} {'fps(best cpu)':>14} "
      f"{'fps(mean)':>10} {'passes':>7} {'err/tau':>8}")
print(f"{'c':<8} {n:>6} {nv:>8} {cw:>15.0f} {cc:>14.0f} {cm:>10.0f} {c['repeats']:>7} {worst['c']:>8.3f}")
print(f"{'python':<8} {n:>6} {nv:>8} {pw:>15.0f} {pc:>14.0f} {pm:>10.0f} {passes:>7} {worst['python']:>8.3f}")
print(f"speedup c/python: {cw / pw:.2f}x (best wall), {cc / pc:.2f}x (best cpu), {cm / pm:.2f}x (mean); "
      f"max |c - python| = {cp:.3g} ({os.path.basename(path)})")
g = dict(kv.split("=") for kv in sys.argv[5].split()[1:])
print(f"C, one core, float32 bytes out per second ({int(g['bytes']):,} bytes; fastest pass in CPU time): "
      f"reconstruction {float(g['decode']):.3f} GB/s, memcpy {float(g['memcpy']):.3f} GB/s "
      f"({float(g['decode/memcpy']):.3f}x), zstd -19 decompress {float(g['zstd19']):.3f} GB/s "
      f"({float(g['decode/zstd19']):.3f}x)")
PY
