#!/usr/bin/env bash
# Install the Khronos glTF-Validator, three.js and draco3d for tests/test_gltf.py (exact versions from package-lock.json).
# Run from anywhere; .ci/run calls it before pytest. Needs node >= 18 and npm.
set -euo pipefail
cd "$(dirname "$0")"
command -v node >/dev/null || { echo "tests/gltf/ci.sh: node is not installed (apt-get install nodejs npm)" >&2; exit 1; }
command -v npm >/dev/null || { echo "tests/gltf/ci.sh: npm is not installed (apt-get install npm)" >&2; exit 1; }
npm ci --no-audit --no-fund --loglevel=error
for p in gltf-validator three draco3d; do
  node -e 'const p = process.argv[1]; console.log(p, JSON.parse(require("fs").readFileSync(`node_modules/${p}/package.json`)).version)' "$p"
done
