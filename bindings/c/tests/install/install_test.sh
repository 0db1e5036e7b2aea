#!/usr/bin/env bash
# install_test.sh - build libstretchskin static and shared, `cmake --install` each into a fresh
# prefix, then build decode_minimal.c against the installed copy twice, through
# `pkg-config --cflags --libs stretchskin` and through a CMake project with
# find_package(stretchskin), and run both on tests/vectors/valid/minimal.ssk.
#
#   bindings/c/tests/install/install_test.sh [WORK_DIR]     (default: bindings/c/build/install-test)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
src="$here/../.."
vectors="$src/../../tests/vectors"
work="${1:-$src/build/install-test}"
jobs="$(nproc 2>/dev/null || echo 2)"
want="frames 1 vertices 3"
fail() { echo "install_test: $*"; exit 1; }
prefix=""
trap '[ -z "$prefix" ] || rm -rf "$prefix"' EXIT

for kind in static shared; do
  shared=OFF; [ "$kind" = shared ] && shared=ON
  build="$work/$kind"
  prefix="$(mktemp -d "${TMPDIR:-/tmp}/ssk-prefix.XXXXXX")"
  cmake -S "$src" -B "$build/lib" -DCMAKE_BUILD_TYPE=Release -DSSK_TESTS=OFF -DBUILD_SHARED_LIBS=$shared >/dev/null
  cmake --build "$build/lib" -j"$jobs" --target stretchskin ssk-decode >/dev/null
  cmake --install "$build/lib" --prefix "$prefix" >/dev/null

  # pkg-config
  pc_dir="$(dirname "$(find "$prefix" -name stretchskin.pc | head -1)")"
  [ -d "$pc_dir" ] || fail "$kind: no stretchskin.pc installed under $prefix"
  export PKG_CONFIG_PATH="$pc_dir"
  inc="$(realpath -m "$(pkg-config --variable=includedir stretchskin)")"
  [ "$inc" = "$(realpath "$prefix")/include" ] \
    || fail "$kind: stretchskin.pc gives includedir $inc, expected $prefix/include"
  mkdir -p "$build/pkgconfig"
  # shellcheck disable=SC2046
  cc -std=c11 -o "$build/pkgconfig/decode_minimal" "$here/decode_minimal.c" \
    $(pkg-config --cflags --libs stretchskin) -lm || fail "$kind: cannot build against pkg-config --libs stretchskin"
  got="$(LD_LIBRARY_PATH="$(pkg-config --variable=libdir stretchskin)" \
    "$build/pkgconfig/decode_minimal" "$vectors/valid/minimal.ssk" "$vectors/valid/minimal.expected.f32")" \
    || fail "$kind: the pkg-config build failed on minimal.ssk"
  [ "$got" = "$want" ] || fail "$kind: the pkg-config build printed '$got', expected '$want'"
  unset PKG_CONFIG_PATH

  # find_package
  rm -rf "$build/cmake"
  cmake -S "$here" -B "$build/cmake" -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_BUILD_TYPE=Release >/dev/null \
    || fail "$kind: find_package(stretchskin) failed for prefix $prefix"
  cmake --build "$build/cmake" >/dev/null || fail "$kind: cannot build against stretchskin::stretchskin"
  got="$("$build/cmake/decode_minimal" "$vectors/valid/minimal.ssk" "$vectors/valid/minimal.expected.f32")" \
    || fail "$kind: the find_package build failed on minimal.ssk"
  [ "$got" = "$want" ] || fail "$kind: the find_package build printed '$got', expected '$want'"
  echo "install_test: $kind: pkg-config and find_package builds decode minimal.ssk ($got)"
  rm -rf "$prefix"
  prefix=""
done
echo "install_test passed"
