// Bytes that random access costs: a ~300 MB archive (tools/make_remote_archive.py, the real worm's
// blocks repeated; written to a temporary folder) served over a local Range server on 127.0.0.1
// (tools/range-server.mjs), opened with openArchiveUrl and one frame in its middle decoded. Prints
// the body bytes the server sent, the bytes on the wire (HTTP headers included) and the requests,
// against the sizes of the parts (from the local decoder's chunk table), and checks the round
// trip: the frame equals the local whole-buffer decode, bit for bit.
//
//   node bench/remote_bytes.mjs [--mb 300] [FILE.ssk ...]    (default: with and without residual)
//
// Measured (this machine, Node 20, 2026-12): see bindings/ts/README.md, "Remote archives".
import { spawnSync } from "node:child_process";
import { mkdtempSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { openArchive, openArchiveUrl } from "../dist/src/index.js";
import { CHUNK_HEAD_SIZE, CHUNK_OVERHEAD, HEADER_SIZE } from "../dist/src/layout.js";
import { rangeServer } from "../tools/range-server.mjs";

const ROOT = resolve(dirname(fileURLToPath(import.meta.url)), "..", "..", "..");
const PYTHON = process.env.PYTHON ?? join(ROOT, ".venv", "bin", "python");
const args = process.argv.slice(2);
const mbAt = args.indexOf("--mb");
const mb = mbAt >= 0 ? Number(args.splice(mbAt, 2)[1]) : 300;

/** [label, path, temporary folder or null] of each archive to measure. */
function archives() {
  if (args.length) return args.map((p) => [p, resolve(p), null]);
  return [false, true].map((residual) => {
    const dir = mkdtempSync(join(tmpdir(), "ssk-remote-bench-"));
    const path = join(dir, "big.ssk");
    const r = spawnSync(PYTHON, [join(ROOT, "tools", "make_remote_archive.py"), path, "--mb", String(mb),
      ...(residual ? ["--residual"] : [])], { encoding: "utf8" });
    if (r.status !== 0) throw new Error(`make_remote_archive.py: ${r.stderr}`);
    return [`${mb} MB${residual ? ", residual" : ""}`, path, dir];
  });
}

/** openArchiveUrl's default firstRequestBytes. */
const FIRST_REQUEST = 64 << 10;
const row = (name, bytes, note = "") => `  ${name.padEnd(34)} ${String(bytes).padStart(11)}  ${note}`;
const same = (a, b) => a.length === b.length && a.every((v, i) => Object.is(v, b[i]));

for (const [label, path, dir] of archives()) {
  const srv = await rangeServer({ "/a.ssk": path });
  try {
    let t = performance.now();
    const r = await openArchiveUrl(srv.url("/a.ssk"));
    const openMs = performance.now() - t;
    const openBytes = srv.stats.bytes, openRequests = srv.stats.requests;
    const mid = r.frameCount >> 1, b = r.blockOf(mid), [start, end] = r.blockRange(b);
    t = performance.now();
    await r.load(mid);
    const frame = r.positions(mid);
    const frameMs = performance.now() - t;
    const wire = srv.wireBytes();

    const bytes = new Uint8Array(readFileSync(path));
    t = performance.now();
    const local = await openArchive(bytes);
    const want = local.positions(mid);
    const localMs = performance.now() - t;
    if (!same(frame, want)) throw new Error(`${label}: frame ${mid} differs from the local decode`);

    const part = (...types) => local.chunks.filter((c) => types.includes(c.type) && c.offset < local.stream.blockOffsets[0])
      .reduce((a, c) => a + c.length + CHUNK_OVERHEAD, 0);
    const parts = [
      ["signature + header", HEADER_SIZE], ["META", part("META")], ["rig (BIND, BONE, SKIN)", part("BIND", "BONE", "SKIN")],
      ["STRM (block index)", part("STRM")], ["RSDL", part("RSDL")],
      ["ancillary before block 0", local.stream.blockOffsets[0] - HEADER_SIZE - part("META", "BIND", "BONE", "SKIN", "STRM", "RSDL")],
      ["first FBLK's chunk header (peek)", CHUNK_HEAD_SIZE],
      ["first request beyond that", Math.max(0, Math.min(bytes.length, FIRST_REQUEST) - local.stream.blockOffsets[0] - CHUNK_HEAD_SIZE)],
      ["SEND (last 12 bytes)", CHUNK_OVERHEAD],
      [`block ${b} of ${r.stream.blockCount} (frame ${mid})`, end - start],
    ];
    const sum = parts.reduce((a, [, n]) => a + n, 0);
    console.log(`${label}: ${path}, ${bytes.length} bytes, ${r.frameCount} frames in ${r.stream.blockCount} blocks`);
    for (const [name, n] of parts) console.log(row(name, n));
    console.log(row("sum of the parts", sum));
    console.log(row("body bytes sent", srv.stats.bytes,
      `${(srv.stats.bytes / bytes.length * 100).toFixed(4)}% of the file; open ${openBytes} in ${openRequests} requests`));
    console.log(row("bytes on the wire (headers too)", wire, `${srv.stats.requests} requests, ` +
      `${((wire - srv.stats.bytes) / srv.stats.requests).toFixed(0)} header bytes each`));
    console.log(row("open + middle frame", "", `${openMs.toFixed(0)} ms + ${frameMs.toFixed(0)} ms over 127.0.0.1; ` +
      `local open of the whole buffer + the frame: ${localMs.toFixed(0)} ms`));
    console.log(row("round trip", "", `frame ${mid} equals the local decode`));
    if (srv.stats.bytes !== sum) throw new Error(`${label}: ${srv.stats.bytes} bytes sent, the parts sum to ${sum}`);
  } finally {
    await srv.close();
    if (dir) rmSync(dir, { recursive: true, force: true });
  }
}
