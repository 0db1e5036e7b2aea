// Viewer frame rate with GPU skinning in headless Chromium (software WebGL: a lower bound for
// any machine with a GPU). Not a test. For each configuration it opens the viewer on
// worm-100, checks the skinned positions of frame 50 against the CPU path, then renders
// back to back (each frame posed from the archive, rendered and synchronised by a 1-pixel
// read-back) and reads the requestAnimationFrame rate during playback; for comparison it also
// times posing alone (no rendering) and rendering the same mesh unskinned.
//   node bench/viewer_fps.mjs [FILE.ssk under tests/vectors]
import { build, serve } from "../viewer/serve.mjs";
import { launch, webglRenderer } from "../test/browser/chromium.mjs";

const vector = process.argv[2] ?? "valid/worm-100.ssk";
const configs = [
  { name: "1280x720 msaa", width: 1280, height: 720, aa: 1 },
  { name: "1280x720 no-aa", width: 1280, height: 720, aa: 0 },
  { name: "640x360 no-aa", width: 640, height: 360, aa: 0 },
];
await build();
const server = await serve(0);
const base = `http://127.0.0.1:${server.address().port}/`;
console.log(`${"config".padEnd(16)} ${"canvas".padStart(9)} ${"b2b fps".padStart(8)} ${"rAF fps".padStart(8)} ${"pose-only fps".padStart(14)} ${"unskinned fps".padStart(14)} ${"max |gpu-cpu|".padStart(14)}  renderer`);
for (const c of configs) {
  const b = await launch({ width: c.width, height: c.height });
  try {
    await b.page.goto(`${base}?src=/vectors/${vector}&aa=${c.aa}`);
    await b.page.waitForFunction(() => window.__ssk.state !== "loading" && window.__ssk.state !== "idle", null, { timeout: 60000 });
    await b.page.waitForTimeout(3000);
    const raf = await b.page.evaluate(() => window.__ssk.fps);
    const r = await b.page.evaluate(() => {
      const s = window.__ssk;
      s.setPlaying(false);
      s.showFrame(50);
      const g = s.player.gpuPositions(), p = s.archive.positions(50);
      let d = 0;
      for (let i = 0; i < g.length; i++) d = Math.max(d, Math.abs(g[i] - p[i]));
      s.bench(20);                                          // warm-up
      const full = s.bench(200);
      const pose = s.bench(2000, { render: false });
      // the same geometry and material as a plain (unskinned) mesh: what the rasteriser costs
      const T = s.THREE, mesh = s.player.mesh, parent = mesh.parent;
      const still = new T.Mesh(mesh.geometry, mesh.material);
      still.frustumCulled = false;
      parent.remove(mesh); parent.add(still);
      s.bench(20, { pose: false });
      const unskinned = s.bench(200, { pose: false });
      parent.remove(still); parent.add(mesh);
      const canvas = document.querySelector("canvas");
      return { full, pose, unskinned, d, canvas: `${canvas.width}x${canvas.height}` };
    });
    const gl = await webglRenderer(b.page);
    if (b.errors.length) throw new Error(b.errors.join("\n"));
    console.log(`${c.name.padEnd(16)} ${r.canvas.padStart(9)} ${r.full.fps.toFixed(1).padStart(8)} ${raf.toFixed(1).padStart(8)} ${r.pose.fps.toFixed(0).padStart(14)} ${r.unskinned.fps.toFixed(1).padStart(14)} ${r.d.toExponential(2).padStart(14)}  ${gl.replace(/\s+/g, " ").slice(0, 60)}`);
  } finally {
    await b.close();
  }
}
server.close();
