#!/usr/bin/env bash
# cli_test.sh - the behaviour of the ssk-decode CLI: output bytes, exit codes, and that a
# failing decode leaves an existing output file untouched and no temporary file behind.
#
#   bindings/c/tests/cli_test.sh PATH/TO/ssk-decode
set -euo pipefail
decode="$1"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
vectors="$here/../../../tests/vectors"
work="$(mktemp -d "${TMPDIR:-/tmp}/ssk-cli.XXXXXX")"
trap 'rm -rf "$work"' EXIT
fail() { echo "cli_test: $*"; exit 1; }
# run EXPECTED_RC ARGS...: runs ssk-decode, stderr to $work/err, checks the exit status
run() {
  local want="$1" rc=0
  shift
  "$decode" "$@" 2> "$work/err" || rc=$?
  [ "$rc" = "$want" ] || { cat "$work/err"; fail "ssk-decode $* exited $rc, expected $want"; }
}
# only OUT_DIR FILE...: OUT_DIR holds exactly FILE... (no temporary left behind)
only() {
  local dir="$1" got
  shift
  got="$(cd "$dir" && ls -A | tr '\n' ' ')"
  [ "$got" = "$* " ] || fail "$dir holds '$got', expected '$* '"
}

out="$work/new"
mkdir "$out"
# a new output: the frames, with the mode fopen would give (0666 less the umask)
( umask 027; run 0 "$vectors/valid/minimal.ssk" "$out/minimal.f32" --frames 0:1 )
[ "$(stat -c %s "$out/minimal.f32")" = "$(stat -c %s "$vectors/valid/minimal.expected.f32")" ] \
  || fail "ssk-decode wrote $(stat -c %s "$out/minimal.f32") bytes for minimal.ssk"
[ "$(stat -c %a "$out/minimal.f32")" = 640 ] || fail "a new output has mode $(stat -c %a "$out/minimal.f32"), expected 640"
only "$out" minimal.f32

# a decode error at open: the spec's code, no output created
run 5 "$vectors/invalid/crc-META.ssk" "$out/bad.f32"
only "$out" minimal.f32

# a decode error in a later block: an existing output keeps its bytes and mode
keep="$work/keep"
mkdir "$keep"
printf 'known content\n' > "$keep/out.f32"
chmod 600 "$keep/out.f32"
run 5 "$vectors/invalid/crc-FBLK.ssk" "$keep/out.f32"
[ "$(cat "$keep/out.f32")" = "known content" ] || fail "a failing decode changed the existing output file"
[ "$(stat -c %a "$keep/out.f32")" = 600 ] || fail "a failing decode changed the existing output's mode"
only "$keep" out.f32
grep -q CHECKSUM "$work/err" || fail "no CHECKSUM message for crc-FBLK.ssk: $(cat "$work/err")"

# success over an existing output: replaced, its mode kept
run 0 "$vectors/valid/minimal.ssk" "$keep/out.f32"
[ "$(stat -c %s "$keep/out.f32")" = "$(stat -c %s "$out/minimal.f32")" ] || fail "the existing output was not replaced"
[ "$(stat -c %a "$keep/out.f32")" = 600 ] || fail "replacing the output changed its mode"
only "$keep" out.f32

# standard output
"$decode" "$vectors/valid/minimal.ssk" - > "$work/stdout.f32"
cmp -s "$work/stdout.f32" "$out/minimal.f32" || fail "ssk-decode IN - wrote other bytes than ssk-decode IN OUT"

# a missing input, a directory as input, a directory as output: 74 and one clear line
run 74 "$work/missing.ssk" "$out/x.f32"
grep -q "missing.ssk: No such file or directory" "$work/err" || fail "missing input: message '$(cat "$work/err")'"
[ "$(wc -l < "$work/err")" = 1 ] || fail "missing input: more than one line on stderr: $(cat "$work/err")"
run 74 "$work" "$out/x.f32"
grep -q "not a regular file" "$work/err" || fail "directory input: message '$(cat "$work/err")'"
run 74 "$vectors/valid/minimal.ssk" "$out"
grep -q "is a directory" "$work/err" || fail "directory output: message '$(cat "$work/err")'"
run 74 "$vectors/valid/minimal.ssk" "$work/no/such/dir/x.f32"
grep -q "No such file or directory" "$work/err" || fail "output in a missing folder: message '$(cat "$work/err")'"
only "$out" minimal.f32

# a residual archive (spec section 15): all its frames equal the expected output bit for bit;
# --skin-only writes the prediction alone (as many bytes, other values), and is the plain output
# for a file without a residual layer
run 0 "$vectors/valid/residual-split.ssk" "$out/res.f32"
cmp -s "$out/res.f32" "$vectors/valid/residual-split.expected.f32" || fail "residual-split.ssk: output differs from its expected frames"
run 0 "$vectors/valid/residual-split.ssk" "$out/skin.f32" --skin-only
[ "$(stat -c %s "$out/skin.f32")" = "$(stat -c %s "$out/res.f32")" ] || fail "--skin-only wrote $(stat -c %s "$out/skin.f32") bytes"
! cmp -s "$out/skin.f32" "$out/res.f32" || fail "--skin-only wrote the residual-corrected frames"
run 0 "$vectors/valid/minimal.ssk" "$out/skin.f32" --skin-only
cmp -s "$out/skin.f32" "$out/minimal.f32" || fail "--skin-only changed the frames of a file without a residual layer"
rm "$out/res.f32" "$out/skin.f32"
run 6 "$vectors/invalid/rblk-qmax.ssk" "$out/bad.f32"
grep -q "RBLK" "$work/err" || fail "no RBLK in the message for rblk-qmax.ssk: $(cat "$work/err")"
only "$out" minimal.f32

# a particle group (spec section 16): --group NAME writes its frames [F][G][3]; the surface's name
# gives the default output; an unknown name is a usage error that lists the groups
run 0 "$vectors/valid/groups.ssk" "$out/liquid.f32" --group liquid
[ "$(stat -c %s "$out/liquid.f32")" = $((3 * 30 * 12)) ] || fail "--group liquid wrote $(stat -c %s "$out/liquid.f32") bytes, expected 3 frames of 30 particles"
run 0 "$vectors/valid/groups.ssk" "$out/cuticle.f32" --group cuticle
cmp -s "$out/cuticle.f32" "$vectors/valid/groups.expected.f32" || fail "--group cuticle (the surface) differs from the expected frames"
rm "$out/liquid.f32" "$out/cuticle.f32"
run 64 "$vectors/valid/groups.ssk" "$out/x.f32" --group nope
grep -q "'liquid'" "$work/err" || fail "unknown group: the message does not list the groups: $(cat "$work/err")"
run 64 "$vectors/valid/groups.ssk" "$out/x.f32" --group liquid --skin-only
only "$out" minimal.f32

# usage errors
run 64
run 64 "$vectors/valid/minimal.ssk" "$out/x.f32" --frames 3:2
only "$out" minimal.f32
echo "cli_test passed"
