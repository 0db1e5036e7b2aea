#!/usr/bin/env bash
# Run every test: Python (codec, vectors, encoder, benchmark measures, glTF, cross-binding),
# the C decoder's conformance runner under ASan/UBSan with a short fuzz pass, and the
# TypeScript decoder's conformance and browser tests. Needs ./setup.sh --no-demo first.
set -euo pipefail
cd "$(dirname "$0")"
mkdir -p out
status=0
.venv/bin/python -m pytest -q tests || status=1
# the rate-distortion benchmark's quick mode: every method's round trip checked on real data
if .venv/bin/stretchskin bench ../shared/data --quick --out out/bench-quick >out/bench-quick.log 2>&1; then
  tail -n 3 out/bench-quick.log
else
  cat out/bench-quick.log; status=1
fi
if [ -x bindings/c/ci.sh ] || [ -f bindings/c/ci.sh ]; then bash bindings/c/ci.sh || status=1; fi
if [ -f bindings/ts/ci.sh ]; then bash bindings/ts/ci.sh || status=1; fi
exit $status
