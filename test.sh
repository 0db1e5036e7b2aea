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
rm -f "$logs"/*.log "$logs"/*.rc "$logs"/*.last      # a suite that does not run leaves no old log behind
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

# The suites run in three phases, two at a time where they share nothing (the machine's cores are
# used twice over; the python suite reads the TypeScript build, which the typescript suite
# rebuilds, so those two never overlap): python | c then bench; then typescript; then difffuzz,
# which needs the c suite's ASan build and the TypeScript build.
quiet() {  # quiet NAME COMMAND...: run with output to the suite's log, the exit status to NAME.rc
  local name=$1; shift
  echo "== $name: $*  (started $(date +%T))"
  "$@" > "$logs/$name.log" 2>&1; echo $? > "$logs/$name.rc"
}
rc() { cat "$logs/$1.rc" 2>/dev/null || echo 1; }

quiet python .venv/bin/python -m pytest -q -p no:cacheprovider --doctest-modules tests codec/src/stretchskin &
{
  [ ! -f bindings/c/ci.sh ] || quiet c bash bindings/c/ci.sh
  quiet bench .venv/bin/stretchskin bench ../shared/data --quick --out out/bench-quick
} &
wait
for name in python c bench; do [ -f "$logs/$name.log" ] && { echo "== $name: log"; cat "$logs/$name.log"; }; done
tail -n 1 $logs/python.log > $logs/python.last
record python "$(rc python)" "$(count '[0-9]+ passed' $logs/python.last)" "$(count '[0-9]+ (failed|errors?)' $logs/python.last)"
record bench "$(rc bench)" "$(count ' [0-9]+ ok[ ,]' $logs/bench.log)" "$(count ' [0-9]+ failed[,;]' $logs/bench.log)"
if [ -f bindings/c/ci.sh ]; then
  record c "$(rc c)" "$(count '^[0-9]+ passed, ' $logs/c.log)" "$(count ' [0-9]+ failed$' $logs/c.log)"
fi

if [ -f bindings/ts/ci.sh ]; then
  echo "== typescript: bash bindings/ts/ci.sh"
  bash bindings/ts/ci.sh 2>&1 | tee "$logs/typescript.log"; s=${PIPESTATUS[0]}
  record typescript $s "$(count '^# pass [0-9]+' $logs/typescript.log)" "$(count '^# fail [0-9]+' $logs/typescript.log)"
fi

# the ASan build of the c suite when it ran, else setup.sh's release build
c_batch=bindings/c/build/asan/ssk-batch; [ -x "$c_batch" ] || c_batch=bindings/c/build/ssk-batch
echo "== difffuzz"
.venv/bin/python tools/difffuzz.py --count 2000 --seed 1 --c "$c_batch" --out out/difffuzz 2>&1 | tee "$logs/difffuzz.log"
s=${PIPESTATUS[0]}
record difffuzz $s "$(count '^[0-9]+ passed, ' $logs/difffuzz.log)" "$(count ' [0-9]+ failed$' $logs/difffuzz.log)"

echo
echo "== summary"
printf '%s\n' "${summary[@]}"
echo "$total_pass passed, $total_fail failed"
[ "$total_fail" = 0 ]
