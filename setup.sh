#!/usr/bin/env bash
# Set up everything stretchskin needs on a fresh Debian machine, then run the main job on the
# bundled example: encode examples/worm-slice.npz (real Sibernetic frames), verify it, print sizes.
#   ./setup.sh            set up + demo
#   ./setup.sh --no-demo  set up only
set -euo pipefail
cd "$(dirname "$0")"
export DEBIAN_FRONTEND=noninteractive

# 1. Debian packages for the C decoder and the builds, and Chromium for the browser test
#    (root on CI machines; Chromium with its recommended packages, fonts included)
#    libclang-rt-*-dev is clang's sanitizer and libFuzzer runtime, which --no-install-recommends
#    leaves out; it must match the clang version (Debian 12: clang 14).
CLANG_MAJOR=$( (clang --version 2>/dev/null || true) | sed -nE 's/.*clang version ([0-9]+).*/\1/p' | head -n 1)
CLANG_MAJOR=${CLANG_MAJOR:-14}
BUILD_PACKAGES="build-essential cmake pkg-config clang libclang-rt-$CLANG_MAJOR-dev libdraco-dev libzstd-dev libmsgpack-dev zlib1g-dev"
missing() { for p in "$@"; do dpkg -s "$p" >/dev/null 2>&1 || echo "$p"; done; }
SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
build_missing=$(missing $BUILD_PACKAGES)
browser_missing=$(missing chromium)
if [ -n "$build_missing$browser_missing" ]; then
  echo "setup: installing Debian packages:" $build_missing $browser_missing
  $SUDO apt-get update -qq
  [ -z "$build_missing" ] || $SUDO apt-get install -y -qq --no-install-recommends $build_missing >/dev/null
  [ -z "$browser_missing" ] || $SUDO apt-get install -y -qq $browser_missing >/dev/null
fi

# Node.js 20 or later (the TypeScript package), which this script does not install
node_major=$( (node --version 2>/dev/null || echo v0) | sed -E 's/^v([0-9]+).*/\1/')
if [ "$node_major" -lt 20 ]; then
  echo "setup: Node.js 20 or later is required for bindings/ts (found: $(node --version 2>/dev/null || echo none))" >&2
  exit 1
fi
# check that clang links a libFuzzer + sanitizer program (the runtime package above)
probe=$(mktemp -d)
printf 'int LLVMFuzzerTestOneInput(const unsigned char *d, unsigned long n) { (void)d; (void)n; return 0; }\n' > "$probe/f.c"
if ! clang -fsanitize=fuzzer,address,undefined "$probe/f.c" -o "$probe/f" 2>"$probe/err"; then
  cat "$probe/err" >&2
  echo "setup: clang cannot link a -fsanitize=fuzzer program: install libclang-rt-$CLANG_MAJOR-dev" >&2
  rm -rf "$probe"; exit 1
fi
rm -rf "$probe"

# 2. Python: a virtual environment with the package and its test, glTF, benchmark and scale
#    (dask.distributed, fsspec) extras
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip "setuptools>=77" wheel
.venv/bin/python -m pip install -q -e "codec[test,gltf,bench,scale]"

# 3. Node packages (TypeScript decoder, viewer, glTF validator), from the committed lock files
for d in bindings/ts tests/gltf; do
  if [ -f "$d/package-lock.json" ]; then (cd "$d" && npm ci --silent --no-audit --no-fund); fi
done
if [ -f bindings/ts/package.json ]; then (cd bindings/ts && npm run --silent build); fi

# 4. The C library and its command-line decoder (release build in bindings/c/build)
if [ -f bindings/c/CMakeLists.txt ]; then
  cmake -S bindings/c -B bindings/c/build -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build bindings/c/build -j2 >/dev/null
fi

[ "${1:-}" = "--no-demo" ] && exit 0

# 5. The main job on bundled data
mkdir -p out
.venv/bin/stretchskin encode examples/worm-slice.npz out/worm-slice.ssk -f      # -f: a re-run replaces the last one
.venv/bin/stretchskin verify out/worm-slice.ssk examples/worm-slice.npz
.venv/bin/stretchskin info out/worm-slice.ssk
