// ssk-decode IN.ssk OUT.f32 [--frames A:B]: raw little-endian float32 [n, N, 3]; exit status 0,
// the spec's error code, 64 for usage, 74 for input/output (as the C ssk-decode).
import { test, after } from "node:test";
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { existsSync, mkdirSync, mkdtempSync, readFileSync, readdirSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { openArchive } from "../dist/src/index.js";
import { VECTORS, manifest, readVector } from "./vectors.mjs";

const CLI = new URL("../dist/src/cli/ssk-decode.js", import.meta.url).pathname;
const dir = mkdtempSync(join(tmpdir(), "ssk-decode-"));
after(() => rmSync(dir, { recursive: true, force: true }));
const run = (...args) => spawnSync(process.execPath, [CLI, ...args], { encoding: "utf8" });
const vector = (p) => join(VECTORS, p);

/** One line on stderr, the command's name first, and no stack trace. */
function assertOneLine(stderr, pattern) {
  assert.match(stderr, /^ssk-decode: [^\n]+\n$/, `one line, got ${JSON.stringify(stderr)}`);
  assert.match(stderr, pattern);
  assert.doesNotMatch(stderr, /\n\s+at |node:internal|Error:/);
}

test("ssk-decode writes the frames of a range", async () => {
  const row = manifest().find((r) => r.path === "valid/worm-100.ssk");
  const a = await openArchive(readVector(row));
  const out = join(dir, "w.f32");
  const r = run(vector(row.path), out, "--frames", "31:34");
  assert.equal(r.status, 0, r.stderr);
  const b = readFileSync(out);
  assert.equal(b.length, 3 * a.rig.vertexCount * 3 * 4);
  const got = new Float32Array(b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength));
  assert.deepEqual(got, a.frames(31, 34));
  const all = run(vector(row.path), out);
  assert.equal(all.status, 0);
  assert.equal(readFileSync(out).length, a.frameCount * a.rig.vertexCount * 12);
});

test("ssk-decode writes the corrected frames of a residual archive (skin + Step q)", async () => {
  const row = manifest().find((r) => r.path === "valid/residual-outlier.ssk");
  const a = await openArchive(readVector(row));
  const out = join(dir, "r.f32");
  const r = run(vector(row.path), out, "--frames", "2:4");
  assert.equal(r.status, 0, r.stderr);
  const b = readFileSync(out);
  const got = new Float32Array(b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength));
  assert.deepEqual(got, a.frames(2, 4));
  assert.notDeepEqual(got, a.skinFrames(2, 4), "not the skin alone");
  const e = readFileSync(vector(row.path.replace(/\.ssk$/, ".expected.f32")));
  const per = a.rig.vertexCount * 3, k = row.frames.indexOf(2);
  assert.deepEqual(got.subarray(0, per), new Float32Array(e.buffer.slice(e.byteOffset + 4 * k * per, e.byteOffset + 4 * (k + 1) * per)));
});

test("ssk-decode writes to standard output for '-'", async () => {
  const a = await openArchive(readFileSync(vector("valid/minimal.ssk")));
  const r = spawnSync(process.execPath, [CLI, vector("valid/minimal.ssk"), "-"]);
  assert.equal(r.status, 0, String(r.stderr));
  assert.deepEqual(new Float32Array(r.stdout.buffer.slice(r.stdout.byteOffset, r.stdout.byteOffset + r.stdout.length)),
    a.frames());
});

test("ssk-decode exits with the error code", () => {
  const r = run(vector("invalid/crc-FBLK.ssk"), join(dir, "x.f32"));
  assert.equal(r.status, 5);
  assertOneLine(r.stderr, /crc-FBLK\.ssk: \[CHECKSUM\]/);
  assert.ok(!existsSync(join(dir, "x.f32")), "no partial output file");
  assert.equal(run(vector("invalid/empty.ssk"), join(dir, "x.f32")).status, 4);
});

test("ssk-decode: bad usage exits 64 with the usage line", () => {
  for (const args of [["only-one-arg"], ["a", "b", "c"], ["--bogus", "a", "b"],
    [vector("valid/minimal.ssk"), join(dir, "x.f32"), "--frames"],
    [vector("valid/minimal.ssk"), join(dir, "x.f32"), "--frames", "0:9"],
    [vector("valid/minimal.ssk"), join(dir, "x.f32"), "--frames=1-2"],
    [vector("valid/minimal.ssk"), join(dir, "x.f32"), "--group"],
    [vector("valid/groups.ssk"), join(dir, "x.f32"), "--group", "vapour"]]) {
    const r = run(...args);
    assert.equal(r.status, 64, `${args.join(" ")}: ${r.stderr}`);
    assert.match(r.stderr, /^ssk-decode: [^\n]+\nusage: ssk-decode IN\.ssk OUT\.f32 \[--frames A:B\] \[--group NAME\]\n$/);
  }
  assert.ok(!existsSync(join(dir, "x.f32")));
  const help = run("--help");
  assert.equal(help.status, 0);
  assert.match(help.stdout, /^usage: ssk-decode/);
  for (const code of ["64 for a usage error", "74 when IN cannot be read or OUT", "1-10, the stretchskin error code"]) {
    assert.ok(help.stdout.replace(/\s+/g, " ").includes(code), `--help says '${code}'`);
  }
});

test("ssk-decode: an input that cannot be read is one line and exit 74", () => {
  const missing = join(dir, "no-such-file.ssk");
  let r = run(missing, join(dir, "x.f32"));
  assert.equal(r.status, 74);
  assertOneLine(r.stderr, /^ssk-decode: cannot read .*no-such-file\.ssk: no such file or directory\n$/);
  r = run(dir, join(dir, "x.f32"));
  assert.equal(r.status, 74);
  assertOneLine(r.stderr, /cannot read .*: is a directory/);
  assert.ok(!existsSync(join(dir, "x.f32")));
});

test("ssk-decode: an output that cannot be written is one line and exit 74", () => {
  let r = run(vector("valid/minimal.ssk"), join(dir, "no-such-dir", "x.f32"));
  assert.equal(r.status, 74);
  assertOneLine(r.stderr, /cannot write .*no-such-dir\/x\.f32: no such file or directory/);
  const sub = join(dir, "a-directory");
  mkdirSync(sub);
  r = run(vector("valid/minimal.ssk"), sub);
  assert.equal(r.status, 74);
  assertOneLine(r.stderr, /cannot write .*a-directory: is a directory/);
  assert.deepEqual(readdirSync(sub), []);
  assert.deepEqual(readdirSync(dir).filter((f) => f.endsWith(".tmp")), [], "no temporary file is left");
});

test("ssk-decode leaves an existing output untouched when decoding fails part-way", () => {
  // fblk-first-frame.ssk: frames 0 and 1 decode, block 1 (frame 2) is CORRUPT
  const out = join(dir, "existing.f32");
  writeFileSync(out, "the previous contents");
  const r = run(vector("invalid/fblk-first-frame.ssk"), out);
  assert.equal(r.status, 6);
  assertOneLine(r.stderr, /\[CORRUPT\] FBLK: block 1/);
  assert.equal(readFileSync(out, "utf8"), "the previous contents");
  assert.deepEqual(readdirSync(dir).filter((f) => f.includes("existing.f32") && f !== "existing.f32"), [],
    "no temporary file is left");
  // and a successful decode replaces it
  assert.equal(run(vector("valid/minimal.ssk"), out).status, 0);
  assert.equal(readFileSync(out).length, 36);
});
