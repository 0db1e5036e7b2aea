#!/usr/bin/env bash
# batch_test.sh - ssk-batch follows the batch protocol of tools/difffuzz.py: one "CODE PATH"
# line per input path (0, the spec's code, 99 for a file that cannot be read), PATH.TAG.f32 with
# every frame (the bytes ssk-decode writes) only on success, exit status 0 at EOF.
#
#   bindings/c/tests/batch_test.sh PATH/TO/ssk-batch PATH/TO/ssk-decode
set -euo pipefail
batch="$1" decode="$2"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
vectors="$here/../../../tests/vectors"
work="$(mktemp -d "${TMPDIR:-/tmp}/ssk-batch.XXXXXX")"
trap 'rm -rf "$work"' EXIT
fail() { echo "batch_test: $*"; exit 1; }

cp "$vectors/valid/worm-scaled.ssk" "$vectors/valid/residual-split.ssk" "$vectors/invalid/crc-FBLK.ssk" \
  "$vectors/invalid/fblk-qmax.ssk" "$vectors/valid/groups.ssk" "$vectors/invalid/pblk-step.ssk" "$work/"
printf '%s\n' "$work/worm-scaled.ssk" "$work/crc-FBLK.ssk" "$work/missing.ssk" "$work/residual-split.ssk" \
  "$work/fblk-qmax.ssk" "$work/groups.ssk" "$work/pblk-step.ssk" > "$work/paths"
"$batch" --tag t < "$work/paths" > "$work/out" || fail "ssk-batch exited $?"
printf '%s\n' "0 $work/worm-scaled.ssk" "5 $work/crc-FBLK.ssk" "99 $work/missing.ssk" \
  "0 $work/residual-split.ssk" "6 $work/fblk-qmax.ssk" "0 $work/groups.ssk" "6 $work/pblk-step.ssk" > "$work/want"
cmp -s "$work/out" "$work/want" || { diff "$work/want" "$work/out"; fail "unexpected lines"; }
for v in worm-scaled residual-split; do
  "$decode" "$work/$v.ssk" "$work/$v.decode.f32"
  cmp -s "$work/$v.ssk.t.f32" "$work/$v.decode.f32" || fail "$v.ssk.t.f32 differs from what ssk-decode writes"
done
# with particle groups: the surface's frames, then each group's after it in list order
"$decode" "$work/groups.ssk" "$work/groups.decode.f32"
for g in interior liquid boundary; do
  "$decode" "$work/groups.ssk" "$work/groups.$g.f32" --group "$g"
done
cat "$work/groups.decode.f32" "$work/groups.interior.f32" "$work/groups.liquid.f32" "$work/groups.boundary.f32" \
  > "$work/groups.want.f32"
cmp -s "$work/groups.ssk.t.f32" "$work/groups.want.f32" || fail "groups.ssk.t.f32 is not the surface's then each group's frames"
got="$(cd "$work" && ls -A | grep -c '\.t\.f32' || true)"
[ "$got" = 3 ] || fail "$got outputs written, expected 3 (none for a failed input, no .part left)"
"$batch" --tag < /dev/null > /dev/null 2>&1 && fail "--tag without a value was accepted"
echo "batch_test: 7 inputs, lines and outputs as the protocol says"
