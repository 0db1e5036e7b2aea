// ssk-batch, the batch decoder of the differential fuzz harness: one line `CODE PATH` per input
// line (the manifest's code for every vector, 99 for a file that cannot be read), PATH.TAG.f32
// with every frame for the valid ones (then every frame of each particle group after the
// surface) and nothing for the others, through openArchive and
// through the streaming reader (--stream).
import { test, after } from "node:test";
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { copyFileSync, existsSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { basename, join } from "node:path";
import { openArchive } from "../dist/src/index.js";
import { assemble, chunksOf, concat } from "./residual-writer.mjs";
import { VECTORS, manifest } from "./vectors.mjs";

const CLI = new URL("../dist/src/cli/ssk-batch.js", import.meta.url).pathname;
const dir = mkdtempSync(join(tmpdir(), "ssk-batch-"));
after(() => rmSync(dir, { recursive: true, force: true }));
const rows = manifest();
const paths = rows.map((r) => {
  const p = join(dir, basename(r.path));
  copyFileSync(join(VECTORS, r.path), p);
  return p;
});

for (const [args, tag] of [[[], "ts"], [["--stream"], "ts-stream"], [["--tag", "x"], "x"]]) {
  test(`ssk-batch ${args.join(" ")}: the manifest's codes, the frames of the valid vectors as .${tag}.f32`, async () => {
    const missing = join(dir, "no-such-file.ssk");
    const stale = `${paths[rows.findIndex((r) => r.expect === "error")]}.${tag}.f32`;
    writeFileSync(stale, "an earlier run's output");
    const r = spawnSync(process.execPath, [CLI, ...args], { input: [...paths, missing].join("\n") + "\n", encoding: "utf8" });
    assert.equal(r.status, 0, r.stderr);
    const lines = r.stdout.split("\n").filter(Boolean);
    assert.deepEqual(lines, [...rows.map((row, i) => `${row.code} ${paths[i]}`), `99 ${missing}`]);
    for (const [i, row] of rows.entries()) {
      const out = `${paths[i]}.${tag}.f32`;
      assert.equal(existsSync(out), row.expect === "ok", out);
      if (row.expect !== "ok") continue;
      const a = await openArchive(readFileSync(paths[i]));
      const b = readFileSync(out);
      // the surface's frames [F][N][3], then each group's after it [F][G][3]
      const want = concat(a.groups.map((_, g) => new Uint8Array(a.groupFrames(g).buffer)));
      assert.deepEqual(new Uint8Array(b), want, out);
    }
  });
}

test("ssk-batch opens with the fuzz limits: N = 2^16 + 1 is LIMIT there, not with the hard limits", async () => {
  // minimal.ssk whose META says vertex_count 65537 (uint32 0xce): META is checked first
  const { header, chunks } = chunksOf(new Uint8Array(readFileSync(join(VECTORS, "valid/minimal.ssk"))));
  const meta = chunks.find((c) => c.type === "META");
  const key = new TextEncoder().encode("vertex_count");
  const at = meta.payload.findIndex((_, i) => key.every((k, j) => meta.payload[i + j] === k)) + key.length;
  assert.equal(meta.payload[at], 3, "vertex_count 3 as a positive fixint");
  meta.payload = concat([meta.payload.subarray(0, at), Uint8Array.of(0xce, 0, 1, 0, 1), meta.payload.subarray(at + 1)]);
  const path = join(dir, "many-vertices.ssk");
  writeFileSync(path, assemble(header, chunks));
  const r = spawnSync(process.execPath, [CLI], { input: `${path}\n`, encoding: "utf8" });
  assert.equal(r.stdout, `7 ${path}\n`);
  await assert.rejects(openArchive(readFileSync(path)), (e) => e.codeName !== "LIMIT" && e.code > 0);
});
