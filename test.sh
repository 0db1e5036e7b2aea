#!/usr/bin/env bash
# Run every test: Python (codec, vectors, encoder, benchmark measures, glTF, cross-binding),
# the C decoder's conformance runner under ASan/UBSan with a short fuzz pass, and the
# TypeScript decoder's conformance and browser tests. Needs ./setup.sh --no-demo first.
set -euo pipefail
cd "$(dirname "$0")"
status=0
.venv/bin/python -m pytest -q tests || status=1
if [ -x bindings/c/ci.sh ] || [ -f bindings/c/ci.sh ]; then bash bindings/c/ci.sh || status=1; fi
if [ -f bindings/ts/ci.sh ]; then bash bindings/ts/ci.sh || status=1; fi
exit $status
