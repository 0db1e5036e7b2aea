#!/usr/bin/env bash
# bindings/c/ci.sh - build libstretchskin under AddressSanitizer + UBSan, run the conformance
# vectors (1.4 and the archived releases, residual layer, packed residual planes and particle groups included), the META, residual, CLI and
# batch tests, again with every block streamed, and a short fixed-seed libFuzzer pass. Exits
# non-zero on any failure.
# Installs its Debian packages itself (apt-get, as root or through sudo) when some are missing.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
vectors="$here/../../tests/vectors"
build="${SSK_BUILD_DIR:-$here/build}"
fuzz_runs="${SSK_FUZZ_RUNS:-20000}"
jobs="$(nproc 2>/dev/null || echo 2)"

# install_missing PKG...: apt-get install those of PKG that dpkg does not list as installed.
install_missing() {
  local missing=() p sudo=""
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
  done
  ((${#missing[@]})) || return 0
  echo "ci.sh: installing ${missing[*]}"
  [ "$(id -u)" = 0 ] || sudo="sudo -n"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -qq >/dev/null
  $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}
install_missing build-essential cmake pkg-config libdraco-dev libzstd-dev libmsgpack-dev zlib1g-dev clang

# The libFuzzer target needs clang's sanitizer runtime (libclang_rt.fuzzer, .asan, .ubsan_standalone),
# which Debian ships apart from clang, in libclang-rt-<clang major>-dev (a recommendation that
# --no-install-recommends leaves out).
clang_major="$(clang --version 2>/dev/null | sed -n 's/.*clang version \([0-9][0-9]*\).*/\1/p' | head -1)"
clang_rt="libclang-rt-${clang_major:-14}-dev"
install_missing "$clang_rt" || echo "ci.sh: could not install $clang_rt"
probe="$(mktemp -d)"
printf '#include <stddef.h>\n#include <stdint.h>\nint LLVMFuzzerTestOneInput(const uint8_t *d, size_t n) { (void)d; (void)n; return 0; }\n' \
  > "$probe/probe.c"
if ! clang -fsanitize=fuzzer,address,undefined "$probe/probe.c" -o "$probe/probe" 2> "$probe/log"; then
  rm -rf "$probe"
  echo "ci.sh: clang cannot link a -fsanitize=fuzzer,address,undefined program: install the sanitizer runtime, Debian package $clang_rt"
  exit 1
fi
rm -rf "$probe"

export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:strict_string_checks=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"

echo "ci.sh: building with gcc, -fsanitize=address,undefined"
cmake -S "$here" -B "$build/asan" -DSSK_SANITIZE=ON -DCMAKE_BUILD_TYPE=Debug >/dev/null
cmake --build "$build/asan" -j"$jobs" >/dev/null

echo "ci.sh: conformance vectors (ASan + UBSan)"
"$build/asan/ssk-conformance" "$vectors" > "$build/conformance.log" || { cat "$build/conformance.log"; echo "ci.sh: conformance FAILED"; exit 1; }
grep -v '^PASS' "$build/conformance.log" || true

echo "ci.sh: META map keys at every depth (ASan + UBSan)"
"$build/asan/ssk-meta-keys" "$vectors" > "$build/meta-keys.log" \
  || { grep -v '^PASS' "$build/meta-keys.log"; echo "ci.sh: META keys FAILED"; exit 1; }
tail -1 "$build/meta-keys.log"

echo "ci.sh: residual layer on archives the test writes (values, API, prefixes, one fault each; ASan + UBSan)"
mkdir -p "$build/residual"
"$build/asan/ssk-residual-test" "$vectors" "$build/residual" > "$build/residual.log" \
  || { grep -v '^PASS' "$build/residual.log"; echo "ci.sh: residual test FAILED"; exit 1; }
tail -1 "$build/residual.log"

echo "ci.sh: conformance again with every vertex on the grouped skinning path (no runs)"
cmake -S "$here" -B "$build/asan-groups" -DSSK_SANITIZE=ON -DCMAKE_BUILD_TYPE=Debug \
  -DCMAKE_C_FLAGS="-DSSK_RUN_MIN=1000000000" >/dev/null
cmake --build "$build/asan-groups" -j"$jobs" --target ssk-conformance >/dev/null
"$build/asan-groups/ssk-conformance" "$vectors" > "$build/conformance-groups.log" \
  || { grep -v '^PASS' "$build/conformance-groups.log"; echo "ci.sh: conformance (groups) FAILED"; exit 1; }
tail -1 "$build/conformance-groups.log"

echo "ci.sh: every block streamed (threshold 0, a window of one frame): conformance, residual test, and output bit-identical to the whole-block path"
cmake -S "$here" -B "$build/asan-stream" -DSSK_SANITIZE=ON -DCMAKE_BUILD_TYPE=Debug \
  -DCMAKE_C_FLAGS="-DSSK_STREAM_THRESHOLD=0 -DSSK_STREAM_KEEP=1" >/dev/null
cmake --build "$build/asan-stream" -j"$jobs" --target ssk-conformance ssk-residual-test ssk-decode >/dev/null
"$build/asan-stream/ssk-conformance" "$vectors" > "$build/conformance-stream.log" \
  || { grep -v '^PASS' "$build/conformance-stream.log"; echo "ci.sh: conformance (streamed) FAILED"; exit 1; }
tail -1 "$build/conformance-stream.log"
mkdir -p "$build/residual-stream"
"$build/asan-stream/ssk-residual-test" "$vectors" "$build/residual-stream" > "$build/residual-stream.log" \
  || { grep -v '^PASS' "$build/residual-stream.log"; echo "ci.sh: residual test (streamed) FAILED"; exit 1; }
tail -1 "$build/residual-stream.log"
same=0
for v in "$vectors"/valid/*.ssk "$vectors"/archive/*/*.ssk "$build"/residual/residual-*.ssk; do
  whole_rc=0 stream_rc=0
  "$build/asan/ssk-decode" "$v" "$build/whole.f32" 2>/dev/null || whole_rc=$?
  "$build/asan-stream/ssk-decode" "$v" "$build/stream.f32" 2>/dev/null || stream_rc=$?
  if [ "$whole_rc" != "$stream_rc" ] || { [ "$whole_rc" = 0 ] && ! cmp -s "$build/whole.f32" "$build/stream.f32"; }; then
    echo "ci.sh: $v: streamed blocks give exit $stream_rc, whole blocks $whole_rc (or other bytes)"; exit 1
  fi
  same=$((same + 1))
done
# every particle group of the vectors that have them (its names from the sidecar)
for v in "$vectors"/valid/*.ssk; do
  [ -f "${v%.ssk}.groups.json" ] || continue
  for g in $(grep -o '"name": "[^"]*"' "${v%.ssk}.groups.json" | cut -d'"' -f4); do
    whole_rc=0 stream_rc=0
    "$build/asan/ssk-decode" "$v" "$build/whole.f32" --group "$g" 2>/dev/null || whole_rc=$?
    "$build/asan-stream/ssk-decode" "$v" "$build/stream.f32" --group "$g" 2>/dev/null || stream_rc=$?
    if [ "$whole_rc" != 0 ] || [ "$stream_rc" != 0 ] || ! cmp -s "$build/whole.f32" "$build/stream.f32"; then
      echo "ci.sh: $v group $g: streamed blocks give exit $stream_rc, whole blocks $whole_rc (or other bytes)"; exit 1
    fi
    same=$((same + 1))
  done
done
echo "$same files and groups: the same exit status and bytes streamed and whole"

echo "ci.sh: ssk-decode CLI (output, exit codes, an existing output kept on failure)"
"$here/tests/cli_test.sh" "$build/asan/ssk-decode" > "$build/cli.log" 2>&1 \
  || { cat "$build/cli.log"; echo "ci.sh: CLI test FAILED"; exit 1; }
tail -1 "$build/cli.log"

echo "ci.sh: ssk-batch (the batch protocol of tools/difffuzz.py)"
"$here/tests/batch_test.sh" "$build/asan/ssk-batch" "$build/asan/ssk-decode" > "$build/batch.log" 2>&1 \
  || { cat "$build/batch.log"; echo "ci.sh: batch test FAILED"; exit 1; }
tail -1 "$build/batch.log"

echo "ci.sh: install test (static and shared: cmake --install, then pkg-config and find_package consumers)"
"$here/tests/install/install_test.sh" "$build/install-test" > "$build/install-test.log" 2>&1 \
  || { tail -20 "$build/install-test.log"; echo "ci.sh: install test FAILED"; exit 1; }
tail -1 "$build/install-test.log"

# The differential test against the Python and TypeScript decoders is test.sh's difffuzz suite
# (tools/difffuzz.py), which runs this ASan build's ssk-batch after this script.

echo "ci.sh: building the libFuzzer target with clang"
CC=clang CXX=clang++ cmake -S "$here" -B "$build/fuzz" -DSSK_FUZZ=ON -DSSK_TESTS=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_C_FLAGS="-fsanitize=fuzzer-no-link" -DCMAKE_CXX_FLAGS="-fsanitize=fuzzer-no-link" >/dev/null
cmake --build "$build/fuzz" -j"$jobs" --target ssk-fuzz >/dev/null
corpus="$build/fuzz-corpus"
rm -rf "$corpus" && mkdir -p "$corpus"
cp "$vectors"/valid/*.ssk "$vectors"/invalid/*.ssk "$corpus"/
[ -d "$here/fuzz/crashers" ] && cp "$here"/fuzz/crashers/* "$corpus"/ 2>/dev/null || true
# the residual archives of ssk-residual-test that fit -max_len (the larger ones would be cut)
find "$build/residual" -name 'residual-*.ssk' -size -32k -exec cp {} "$corpus"/ \;
echo "ci.sh: fuzzing, -runs=$fuzz_runs -seed=1"
"$build/fuzz/ssk-fuzz" -runs="$fuzz_runs" -seed=1 -max_len=32768 -timeout=10 -rss_limit_mb=2048 \
  -malloc_limit_mb=1024 -artifact_prefix="$build/" "$corpus" > "$build/fuzz.log" 2>&1 \
  || { tail -40 "$build/fuzz.log"; echo "ci.sh: fuzzer FAILED"; exit 1; }
grep -E '^Done|DONE' "$build/fuzz.log" | tail -2
tail -1 "$build/conformance.log"
