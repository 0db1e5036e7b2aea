// The viewer in a real browser: Debian's headless Chromium through playwright-core, software
// WebGL (SwiftShader). Opens the viewer on tests/vectors/valid/worm-100.ssk, checks that frames
// advance with no console error, that the skinned positions match the expected (Python
// decoder) positions within tau_f, and saves test-results/viewer.png. Archives with a residual
// layer (tests/vectors/valid/residual-*.ssk): the GPU read-back, with the residual attribute
// added after skinning, matches the Python decoder's positions within tau_f, the skin alone does
// not, and test-results/viewer-residual.png shows the residual magnitude as a colour map. A
// 5 MB archive (tools/make_remote_archive.py, in a temporary folder) opened with `?src=` is read
// by range requests: the viewer shows a middle frame after fetching its block alone, with a
// loading state meanwhile, and the frame is the local decoder's. An archive with particle groups
// (tests/vectors/valid/groups.ssk) shows each group but the surface as points with a checkbox,
// the decoder's group positions, and test-results/viewer-groups.png.
//
// Which positions are checked, each against the expected (Python decoder) positions:
// (a) read back from the GPU: three/readback.ts draws the vertices as points with three.js's
//     own skinning shader chunks and the mesh's bone texture into a float render target;
// (b) three.js's skinning formula on the CPU with the bone matrices the page uploads
//     (SkinnedMesh.applyBoneTransform over skeleton.boneMatrices, bindMatrix, bindMatrixInverse);
// (c) the decoder's CPU path (archive.positions).
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { mkdirSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { zipSync } from "fflate";
import { join, dirname, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { launch, webglRenderer } from "./chromium.mjs";
import { build, serve } from "../../viewer/serve.mjs";
import { bboxDiagonal, frameError, largestTranslation, manifest, readExpected } from "../vectors.mjs";
import { openArchive } from "../../dist/src/index.js";

const here = dirname(fileURLToPath(import.meta.url));
const results = join(here, "..", "..", "test-results");
const row = manifest().find((r) => r.path === "valid/worm-100.ssk");

let server, browser, page, base, bigDir;
let consoleErrors = [];
const ROOT = resolve(here, "..", "..", "..", "..");

before(async () => {
  bigDir = mkdtempSync(join(tmpdir(), "ssk-viewer-remote-"));
  const made = spawnSync(process.env.PYTHON ?? join(ROOT, ".venv", "bin", "python"),
    [join(ROOT, "tools", "make_remote_archive.py"), join(bigDir, "big.ssk"), "--mb", "5", "--residual"], { encoding: "utf8" });
  assert.equal(made.status, 0, `make_remote_archive.py: ${made.stderr}`);
  await build();
  server = await serve(0, { "/big/big.ssk": join(bigDir, "big.ssk") });
  base = `http://127.0.0.1:${server.address().port}/`;
  browser = await launch();
  page = browser.page;
  consoleErrors = browser.errors;
});

after(async () => {
  await browser?.close();
  server?.close();
  if (bigDir) rmSync(bigDir, { recursive: true, force: true });
});

test("the viewer plays worm-100 with GPU skinning", async () => {
  await page.goto(`${base}?src=/vectors/${row.path}`);
  await page.waitForFunction(() => window.__ssk.state === "ready" || window.__ssk.state === "error", null, { timeout: 60000 });
  assert.equal(await page.evaluate(() => window.__ssk.state), "ready", consoleErrors.join("\n"));
  const webgl = await webglRenderer(page);
  console.log(`# WebGL renderer: ${webgl}`);
  // frames advance while playing
  const a = await page.evaluate(() => ({ frame: window.__ssk.frame, shown: window.__ssk.framesShown }));
  await page.waitForFunction((n) => window.__ssk.framesShown >= n + 10, a.shown, { timeout: 30000 });
  const b = await page.evaluate(() => ({ frame: window.__ssk.frame, shown: window.__ssk.framesShown }));
  assert.notEqual(b.frame, a.frame, "the frame number changes");
  // measured playback rate of the page (requestAnimationFrame, vsync-bound)
  await page.waitForTimeout(3000);
  const rafFps = await page.evaluate(() => window.__ssk.fps);
  await page.evaluate(() => window.__ssk.setPlaying(false));
  await page.waitForTimeout(100);
  // back-to-back rendering, each frame synchronised by a 1-pixel read-back
  const bench = await page.evaluate(() => window.__ssk.bench(120));
  console.log(`# viewer fps: rAF ${rafFps.toFixed(1)}, back-to-back ${bench.fps.toFixed(1)} (${bench.frames} frames in ${bench.ms.toFixed(0)} ms), ${webgl}`);
  mkdirSync(results, { recursive: true });
  writeFileSync(join(results, "fps.json"), JSON.stringify({ webgl, rafFps, bench }, null, 1) + "\n");

  // skinned positions vs the Python decoder's expected ones
  const expected = readExpected(row);
  const { n, rest } = await page.evaluate(() => ({
    n: window.__ssk.archive.rig.vertexCount,
    rest: Array.from(window.__ssk.archive.rig.vertices),
  }));
  const D = bboxDiagonal(rest);
  const per = 3 * n;
  let worst = 0, moved = 0;
  for (const [k, f] of row.frames.entries()) {
    const { gpu, cpu, readback } = await page.evaluate((f) => {
      window.__ssk.showFrame(f);
      const p = window.__ssk.player;
      return {
        gpu: Array.from(p.gpuPositions()), cpu: Array.from(window.__ssk.archive.positions(f)),
        readback: Array.from(window.__ssk.gpuReadback()),
      };
    }, f);
    const want = expected.subarray(k * per, (k + 1) * per);
    const g = frameError(gpu, want, D), c = frameError(cpu, want, D), r = frameError(readback, want, D);
    worst = Math.max(worst, r.err / r.tau);
    moved = Math.max(moved, frameError(readback, rest, D).err / r.tau);
    assert.ok(r.err <= r.tau, `frame ${f}: GPU read-back error ${r.err} > tau ${r.tau}`);
    assert.ok(g.err <= g.tau, `frame ${f}: three.js skinning error ${g.err} > tau ${g.tau}`);
    assert.ok(c.err <= c.tau, `frame ${f}: CPU path error ${c.err} > tau ${c.tau}`);
  }
  assert.ok(moved > 100, "the read-back positions are skinned, not the rest pose");
  console.log(`# GPU read-back vs expected: worst max error / tau = ${worst.toExponential(2)} over frames ${row.frames}`);

  assert.deepEqual(consoleErrors, [], "no console error");
});

test("GPU skinning with per-bone scale (worm-scaled) reads back the expected positions", async () => {
  const scaled = manifest().find((r) => r.path === "valid/worm-scaled.ssk");
  const expected = readExpected(scaled);
  await page.goto(`${base}?src=/vectors/${scaled.path}&autoplay=0`);
  await page.waitForFunction(() => window.__ssk.state === "ready" || window.__ssk.state === "error", null, { timeout: 60000 });
  const rest = await page.evaluate(() => Array.from(window.__ssk.archive.rig.vertices));
  const D = bboxDiagonal(rest), per = rest.length;
  let worst = 0;
  for (const [k, f] of scaled.frames.entries()) {
    const got = await page.evaluate((f) => { window.__ssk.showFrame(f); return Array.from(window.__ssk.gpuReadback()); }, f);
    const { err, tau } = frameError(got, expected.subarray(k * per, (k + 1) * per), D);
    worst = Math.max(worst, err / tau);
    assert.ok(err <= tau, `frame ${f}: GPU read-back error ${err} > tau ${tau}`);
  }
  console.log(`# worm-scaled GPU read-back: worst max error / tau = ${worst.toExponential(2)}`);
  assert.deepEqual(consoleErrors, [], "no console error");
});

/** Open `row` in the viewer, paused, and wait until it is ready. */
async function openPaused(row) {
  await page.goto(`${base}?src=/vectors/${row.path}&autoplay=0`);
  await page.waitForFunction(() => window.__ssk.state === "ready" || window.__ssk.state === "error", null, { timeout: 60000 });
  assert.equal(await page.evaluate(() => window.__ssk.state), "ready", consoleErrors.join("\n"));
}

const residualRows = manifest().filter((r) => r.expect === "ok" && r.path.startsWith("valid/residual-"));

test("residual archives: the GPU shows skin + residual, as the Python decoder decodes them", async () => {
  assert.ok(residualRows.length >= 3, `${residualRows.length} residual vectors`);
  for (const row of residualRows) {
    await openPaused(row);
    const expected = readExpected(row);
    const { rest, maxError } = await page.evaluate(() => ({
      rest: Array.from(window.__ssk.archive.rig.vertices), maxError: window.__ssk.archive.maxError,
    }));
    const D = bboxDiagonal(rest), per = rest.length;
    let worst = 0, skinWorst = 0;
    for (const [k, f] of row.frames.entries()) {
      const got = await page.evaluate((f) => {
        window.__ssk.showFrame(f);
        window.__ssk.setResidualApplied(true);
        const full = Array.from(window.__ssk.gpuReadback());
        window.__ssk.setResidualApplied(false);
        const skin = Array.from(window.__ssk.gpuReadback());
        window.__ssk.setResidualApplied(true);
        return { full, skin, m: Array.from(window.__ssk.archive.boneMatrices(f)) };
      }, f);
      const want = expected.subarray(k * per, (k + 1) * per), T = largestTranslation(got.m);
      const r = frameError(got.full, want, D, T), s = frameError(got.skin, want, D, T);
      worst = Math.max(worst, r.err / r.tau);
      skinWorst = Math.max(skinWorst, s.err);
      assert.ok(r.err <= r.tau, `${row.path} frame ${f}: GPU read-back with the residual ${r.err} > tau_f ${r.tau}`);
    }
    // the skin alone misses the Python decoder's positions by more than the file's bound
    assert.ok(skinWorst > maxError, `${row.path}: skin-only read-back error ${skinWorst}, Max_Error ${maxError}`);
    console.log(`# ${row.path}: GPU read-back with residual, worst max error / tau_f = ${worst.toExponential(2)}; ` +
      `skin alone ${skinWorst.toExponential(2)} (Max_Error ${maxError})`);
  }
  assert.deepEqual(consoleErrors, [], "no console error");
});

test("the residual colour map (screenshot)", async () => {
  const row = residualRows.find((r) => r.path === "valid/residual-scaled.ssk");
  await openPaused(row);
  const f = row.frames[row.frames.length - 1];
  const state = await page.evaluate((f) => {
    window.__ssk.showFrame(f);
    window.__ssk.setResidualMap(true);
    const col = window.__ssk.player.mesh.geometry.getAttribute("color").array;
    const r = window.__ssk.archive.residual(f);
    let max = 0;
    for (let i = 0; i < r.length; i += 3) max = Math.max(max, Math.hypot(r[i], r[i + 1], r[i + 2]));
    const distinct = new Set(Array.from(col, (v) => v.toFixed(2))).size;
    return { map: window.__ssk.colourMap, shownMax: window.__ssk.residualMax, max, distinct,
      text: document.getElementById("s-res").textContent };
  }, f);
  assert.equal(state.map, "residual");
  assert.ok(state.max > 0 && Math.abs(state.shownMax - state.max) <= 1e-6 * state.max, JSON.stringify(state));
  assert.ok(state.distinct > 20, `${state.distinct} distinct colour values`);
  assert.match(state.text, /^\d\.\d{3}e[-+]\d+ /);
  await page.evaluate(() => document.getElementById("s-res").scrollIntoView({ block: "center" }));   // the panel's residual rows
  await page.waitForTimeout(300);
  mkdirSync(results, { recursive: true });
  await page.screenshot({ path: join(results, "viewer-residual.png") });
  // unticked, the plain colour comes back
  assert.equal(await page.evaluate(() => { window.__ssk.setResidualMap(false); return window.__ssk.colourMap; }), "none");
  assert.deepEqual(consoleErrors, [], "no console error");
});

test("an archive with particle groups: the surface translucent, each other group as points with a toggle (screenshot)", async () => {
  const row = manifest().find((r) => r.path === "valid/groups.ssk");
  await openPaused(row);
  const f = row.frames[row.frames.length - 1];
  const state = await page.evaluate((f) => {
    window.__ssk.showFrame(f);
    const a = window.__ssk.archive;
    const points = a.groups.slice(1).map((_, k) => {
      const shown = window.__ssk.groupPoints(k + 1), want = a.groupPositions(k + 1, f);
      return { n: shown.length, same: shown.every((v, i) => v === want[i]) };
    });
    const pts = [];
    window.__ssk.player.mesh.parent.traverse((o) => { if (o.isPoints && o.name.startsWith("group:")) pts.push([o.name, o.visible]); });
    return { groups: window.__ssk.groups, points, pts, opacity: window.__ssk.player.mesh.material.opacity,
      boxes: document.querySelectorAll("#groups input[type=checkbox]").length };
  }, f);
  assert.deepEqual(state.groups.map((g) => g.name), ["interior", "liquid", "boundary"]);
  assert.equal(new Set(state.groups.map((g) => g.colour)).size, 3, "one colour a group");
  assert.deepEqual(state.pts, [["group:interior", true], ["group:liquid", true], ["group:boundary", true]]);
  assert.ok(state.points.every((p, k) => p.n === 3 * state.groups[k].count && p.same), JSON.stringify(state.points));
  assert.ok(state.opacity < 1, "the surface is translucent");
  assert.equal(state.boxes, 3);
  await page.waitForTimeout(300);
  mkdirSync(results, { recursive: true });
  await page.screenshot({ path: join(results, "viewer-groups.png") });
  // unticked, a group's points are hidden
  const hidden = await page.evaluate(() => {
    window.__ssk.setGroupVisible(2, false);
    const out = [];
    window.__ssk.player.mesh.parent.traverse((o) => { if (o.isPoints && o.name.startsWith("group:")) out.push(o.visible); });
    return { out, hook: window.__ssk.groups[1].visible };
  });
  assert.deepEqual(hidden, { out: [true, false, true], hook: false });
  // an archive without groups has no points and an opaque surface
  await openPaused(manifest().find((r) => r.path === "valid/residual-split.ssk"));
  const plain = await page.evaluate(() => ({ groups: window.__ssk.groups.length, opacity: window.__ssk.player.mesh.material.opacity }));
  assert.deepEqual(plain, { groups: 0, opacity: 1 });
  assert.deepEqual(consoleErrors, [], "no console error");
});

test("the viewer starts playing before the archive has fully arrived", async () => {
  await page.goto(`${base}?src=/slow/vectors/${row.path}`);
  await page.waitForFunction(() => window.__ssk.state === "ready" || window.__ssk.state === "error", null, { timeout: 60000 });
  const early = await page.evaluate(() => ({
    available: window.__ssk.archive.framesAvailable, count: window.__ssk.archive.frameCount,
    received: window.__ssk.archive.received,
  }));
  assert.ok(early.available < early.count, `opened with ${early.available} of ${early.count} frames in`);
  // a frame is shown before the download ends
  await page.waitForFunction(() => window.__ssk.archive.framesAvailable > 0 && window.__ssk.frame >= 0);
  const mid = await page.evaluate(() => ({ available: window.__ssk.archive.framesAvailable, frame: window.__ssk.frame }));
  await page.waitForFunction(() => window.__ssk.archive.framesAvailable === window.__ssk.archive.frameCount, null, { timeout: 30000 });
  await page.evaluate(() => window.__ssk.archive.complete);
  console.log(`# streaming: opened with ${early.received} bytes and ${early.available} of ${early.count} frames; showed frame ${mid.frame} with ${mid.available} in`);
  assert.deepEqual(consoleErrors, [], "no console error");
});

test("screenshots and the ground-truth overlay", async () => {
  const expected = readExpected(row);
  await page.goto(`${base}?src=/vectors/${row.path}&autoplay=0`);
  await page.waitForFunction(() => window.__ssk.state === "ready" || window.__ssk.state === "error", null, { timeout: 60000 });
  const rest = await page.evaluate(() => Array.from(window.__ssk.archive.rig.vertices));
  const D = bboxDiagonal(rest);
  // screenshot mid-animation
  await page.evaluate(() => window.__ssk.showFrame(50));
  await page.waitForTimeout(300);
  await page.screenshot({ path: join(results, "viewer.png") });

  // ground-truth overlay: the expected frames as raw .f32 with their frame list
  const maxErr = await page.evaluate(async ({ path, frames }) => {
    const bytes = new Uint8Array(await (await fetch(`/vectors/${path.replace(/\.ssk$/, ".expected.f32")}`)).arrayBuffer());
    document.getElementById("gtframes").value = frames.join(",");
    window.__ssk.loadGroundTruth("expected.f32", bytes);
    window.__ssk.showFrame(frames[3]);
    return window.__ssk.gtMaxError;
  }, { path: row.path, frames: row.frames });
  assert.ok(maxErr !== undefined && maxErr <= 1e-5 * D * 2, `overlay max error ${maxErr}`);

  // an .npz ground truth through the file input: the expected frames with a known error
  // added (x + 0.5 (i mod 100) / 99 for vertex i), so the error map has a known maximum
  const per = expected.length / row.frames.length, n = per / 3;
  const truth = Float32Array.from(expected);
  for (let k = 0; k < row.frames.length; k++) {
    for (let i = 0; i < n; i++) truth[k * per + 3 * i] += 0.5 * (i % 100) / 99;
  }
  const npz = join(mkdtempSync(join(tmpdir(), "ssk-gt-")), "truth.npz");
  // laid out as the project's own .npz: int32 faces (stored first) beside float32 positions
  writeFileSync(npz, zipSync({
    "faces.npy": npy(new Int32Array([0, 1, 2]), [1, 3], "<i4"),
    "positions.npy": npy(truth, [row.frames.length, n, 3]),
  }));
  await page.setInputFiles("#gt", npz);
  await page.waitForFunction(() => window.__ssk.gtMaxError > 0.1);
  const shifted = await page.evaluate(() => window.__ssk.gtMaxError);
  assert.ok(Math.abs(shifted - 0.5) <= 1e-3, `npz overlay max error ${shifted}, expected 0.5`);
  await page.waitForTimeout(300);
  await page.screenshot({ path: join(results, "viewer-overlay.png") });
  rmSync(dirname(npz), { recursive: true, force: true });
  assert.deepEqual(consoleErrors, [], "no console error");
});

/** A .npy file (format 1.0) of little-endian float32 values. */
function npy(data, shape, descr = "<f4") {
  let header = `{'descr': '${descr}', 'fortran_order': False, 'shape': (${shape.join(", ")}), }`;
  header += " ".repeat(63 - ((10 + header.length) % 64)) + "\n";
  const out = new Uint8Array(10 + header.length + data.byteLength);
  out.set([0x93, ...Buffer.from("NUMPY"), 1, 0, header.length & 0xff, header.length >> 8]);
  out.set(Buffer.from(header, "latin1"), 10);
  out.set(new Uint8Array(data.buffer, data.byteOffset, data.byteLength), 10 + header.length);
  return out;
}

test("?src= reads a 5 MB archive by range requests and shows a middle frame after fetching its block", async () => {
  const bytes = new Uint8Array(readFileSync(join(bigDir, "big.ssk")));
  const local = await openArchive(bytes);
  const mid = local.frameCount >> 1, b = local.blockOf(mid);
  await page.goto(`${base}?src=/big/big.ssk&autoplay=0`);
  await page.waitForFunction(() => window.__ssk.state === "ready" || window.__ssk.state === "error", null, { timeout: 60000 });
  assert.equal(await page.evaluate(() => window.__ssk.state), "ready", consoleErrors.join("\n"));
  await page.waitForFunction(() => window.__ssk.frame === 0);           // block 0 fetched and shown
  const opened = await page.evaluate(() => window.__ssk.archive.bytesReceived);
  const asked = await page.evaluate((f) => {
    window.__ssk.showFrame(f);
    return { loading: window.__ssk.loading, text: document.getElementById("loading").textContent, frame: window.__ssk.frame };
  }, mid);
  assert.ok(asked.loading && asked.frame === 0, JSON.stringify(asked));
  assert.match(asked.text, new RegExp(`loading block ${b} \\(\\d+ bytes\\) for frame ${mid}`));
  await page.waitForFunction((f) => window.__ssk.frame === f && !window.__ssk.loading, mid, { timeout: 30000 });
  const got = await page.evaluate((f) => ({
    received: window.__ssk.archive.bytesReceived, requests: window.__ssk.archive.requests,
    cpu: Array.from(window.__ssk.archive.positions(f)), readback: Array.from(window.__ssk.gpuReadback()),
    m: Array.from(window.__ssk.archive.boneMatrices(f)), arrived: document.getElementById("s-arrived").textContent,
  }), mid);
  const [start, end] = [local.stream.blockOffsets[b], local.stream.blockOffsets[b + 1]];
  assert.equal(got.received - opened, end - start, "the middle frame cost its block's bytes");
  assert.ok(got.received < bytes.length / 20, `${got.received} of ${bytes.length} bytes received`);
  const want = local.positions(mid);
  assert.deepEqual(got.cpu, Array.from(want), "the decoder's positions are the local decoder's");
  const D = bboxDiagonal(local.rig.vertices);
  const r = frameError(got.readback, want, D, largestTranslation(got.m));
  assert.ok(r.err <= r.tau, `GPU read-back error ${r.err} > tau_f ${r.tau}`);
  assert.match(got.arrived, new RegExp(`^${got.received} of ${bytes.length} bytes`));
  console.log(`# ?src= by range requests: ${bytes.length} bytes, ${local.stream.blockCount} blocks; opened with ${opened} bytes ` +
    `(block 0 included), frame ${mid} after ${got.received} bytes in ${got.requests} requests`);
  assert.deepEqual(consoleErrors, [], "no console error");
});
