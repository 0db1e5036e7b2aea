#!/usr/bin/env bash
# Run every test suite and print one summary line per suite, then "N passed, N failed" over all
# of their tests. Needs ./setup.sh --no-demo first. Exit status: 0 only if every suite passed.
#   python      pytest: codec, vectors, encoder, benchmark measures, glTF, cross-binding, doctests
#   bench       the rate-distortion benchmark's quick mode (every method's round trip checked)
#   c           the C decoder under ASan/UBSan, install test, short fuzz pass
#   typescript  the TypeScript decoder's conformance, unit and browser tests
#   difffuzz    2,000 fixed-seed mutants to the Python, C (ASan build) and TypeScript decoders,
#               which must agree (tools/difffuzz.py)
set -uo pipefail
cd "$(dirname "$0")"
mkdir -p out/test-logs
logs=out/test-logs
summary=()
total_pass=0
total_fail=0

# record NAME STATUS PASSED FAILED: one summary line; a failed suite counts at least one failure
record() {
  local name=$1 status=$2 pass=${3:-0} fail=${4:-0}
  if [ "$status" != 0 ] && [ "$fail" = 0 ]; then fail=1; fi
  total_pass=$((total_pass + pass)); total_fail=$((total_fail + fail))
  summary+=("$(printf '%-11s %-6s %6d passed, %d failed  (log: %s/%s.log)' "$name" \
    "$([ "$status" = 0 ] && echo ok || echo FAILED)" "$pass" "$fail" "$logs" "$name")")
}
# count REGEX FILE: the sum of the first integer of every match of REGEX in FILE
count() { grep -Eo "$1" "$2" | sed -E 's/^[^0-9]*([0-9]+).*/\1/' | awk '{s+=$1} END {print s+0}'; }

suite() {  # suite NAME COMMAND...: run with output to the log and to the terminal
  local name=$1; shift
  echo "== $name: $*"
  "$@" 2>&1 | tee "$logs/$name.log"
  return "${PIPESTATUS[0]}"
}

suite python .venv/bin/python -m pytest -q -p no:cacheprovider --doctest-modules tests codec/src/stretchskin; s=$?
tail -n 1 $logs/python.log > $logs/python.last
record python $s "$(count '[0-9]+ passed' $logs/python.last)" "$(count '[0-9]+ (failed|errors?)' $logs/python.last)"

suite bench .venv/bin/stretchskin bench ../shared/data --quick --out out/bench-quick; s=$?
record bench $s "$(count ' [0-9]+ ok[ ,]' $logs/bench.log)" "$(count ' [0-9]+ failed[,;]' $logs/bench.log)"

if [ -f bindings/c/ci.sh ]; then
  suite c bash bindings/c/ci.sh; s=$?
  record c $s "$(count '^[0-9]+ passed, ' $logs/c.log)" "$(count ' [0-9]+ failed$' $logs/c.log)"
fi
if [ -f bindings/ts/ci.sh ]; then
  suite typescript bash bindings/ts/ci.sh; s=$?
  record typescript $s "$(count '^# pass [0-9]+' $logs/typescript.log)" "$(count '^# fail [0-9]+' $logs/typescript.log)"
fi

# the ASan build of the c suite when it ran, else setup.sh's release build
c_batch=bindings/c/build/asan/ssk-batch; [ -x "$c_batch" ] || c_batch=bindings/c/build/ssk-batch
suite difffuzz .venv/bin/python tools/difffuzz.py --count 2000 --seed 1 --c "$c_batch" --out out/difffuzz; s=$?
record difffuzz $s "$(count '^[0-9]+ passed, ' $logs/difffuzz.log)" "$(count ' [0-9]+ failed$' $logs/difffuzz.log)"

echo
echo "== summary"
printf '%s\n' "${summary[@]}"
echo "$total_pass passed, $total_fail failed"
[ "$total_fail" = 0 ]
