#!/usr/bin/env bash
# CI for the TypeScript decoder, three.js loader and viewer (called by the repository's .ci/run).
# Installs what it needs (Debian's chromium, the npm packages of package-lock.json), builds,
# runs the conformance / unit tests and the browser test. Exits non-zero on any failure. The
# remote-access tests make their archives with tools/make_remote_archive.py, run by the
# repository's .venv/bin/python (./setup.sh; or $PYTHON).
set -euo pipefail
cd "$(dirname "$0")"

if ! command -v node >/dev/null; then
  echo "ci.sh: node is required (Node 20 or later)" >&2
  exit 1
fi
if [ ! -x /usr/bin/chromium ]; then
  echo "ci.sh: installing chromium (Debian package)"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq chromium >/dev/null
fi

npm ci --no-audit --no-fund --loglevel=error     # its prepare script builds dist/
npm test                                          # pretest builds again
npm run --silent test:browser
echo "ci.sh: bindings/ts passed"
