// ssk-decode IN.ssk OUT.f32 [--frames A:B]: raw little-endian float32 [n, N, 3].
import { test, after } from "node:test";
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { existsSync, mkdtempSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { openArchive } from "../dist/src/index.js";
import { VECTORS, manifest, readVector } from "./vectors.mjs";

const CLI = new URL("../dist/src/cli/ssk-decode.js", import.meta.url).pathname;
const dir = mkdtempSync(join(tmpdir(), "ssk-decode-"));
after(() => rmSync(dir, { recursive: true, force: true }));
const run = (...args) => spawnSync(process.execPath, [CLI, ...args], { encoding: "utf8" });

test("ssk-decode writes the frames of a range", async () => {
  const row = manifest().find((r) => r.path === "valid/worm-100.ssk");
  const a = await openArchive(readVector(row));
  const out = join(dir, "w.f32");
  const r = run(join(VECTORS, row.path), out, "--frames", "31:34");
  assert.equal(r.status, 0, r.stderr);
  const b = readFileSync(out);
  assert.equal(b.length, 3 * a.rig.vertexCount * 3 * 4);
  const got = new Float32Array(b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength));
  assert.deepEqual(got, a.frames(31, 34));
  const all = run(join(VECTORS, row.path), out);
  assert.equal(all.status, 0);
  assert.equal(readFileSync(out).length, a.frameCount * a.rig.vertexCount * 12);
});

test("ssk-decode exits with the error code", () => {
  const r = run(join(VECTORS, "invalid/crc-FBLK.ssk"), join(dir, "x.f32"));
  assert.equal(r.status, 5);
  assert.match(r.stderr, /CHECKSUM/);
  assert.ok(!existsSync(join(dir, "x.f32")), "no partial output file");
  assert.equal(run(join(VECTORS, "invalid/empty.ssk"), join(dir, "x.f32")).status, 4);
  assert.equal(run("only-one-arg").status, 64);
  assert.equal(run(join(VECTORS, "valid/minimal.ssk"), join(dir, "x.f32"), "--frames", "0:9").status, 64);
});
