// `npm run viewer [-- FILE.ssk] [--port N]`: bundles the viewer with esbuild and serves it, the
// draco wasm decoder and tests/vectors/ from 127.0.0.1 (nothing from a CDN), answering range
// requests (tools/range-server.mjs), so that `?src=` reads an archive block by block. A path
// under /slow/ is the same file sent whole (no range support) 512 bytes every 25 ms, to watch
// (and test) playing while the archive downloads.
import { createServer } from "node:http";
import { existsSync, readFileSync, statSync } from "node:fs";
import { dirname, extname, join, resolve, sep, basename } from "node:path";
import { fileURLToPath } from "node:url";
import * as esbuild from "esbuild";
import { sendFile } from "../tools/range-server.mjs";

const here = dirname(fileURLToPath(import.meta.url));
const pkg = resolve(here, "..");
const vectors = resolve(pkg, "..", "..", "tests", "vectors");
const args = process.argv.slice(2);
let port = Number(process.env.PORT ?? 8642);
let file;
for (let i = 0; i < args.length; i++) {
  if (args[i] === "--port") port = Number(args[++i]);
  else file = resolve(process.env.INIT_CWD ?? process.cwd(), args[i]);   // npm runs scripts in the package folder
}

export async function build() {
  await esbuild.build({
    entryPoints: [join(here, "main.ts")],
    bundle: true,
    format: "esm",
    platform: "browser",
    target: "es2022",
    outfile: join(here, "dist", "main.js"),
    sourcemap: true,
    minify: true,
    external: ["fs", "path"],       // draco3d 1.5.7's Node-only branch, never taken in a browser
    logLevel: "warning",
  });
}

const TYPES = { ".html": "text/html; charset=utf-8", ".js": "text/javascript", ".map": "application/json",
  ".wasm": "application/wasm", ".ssk": "application/octet-stream", ".f32": "application/octet-stream",
  ".npz": "application/octet-stream", ".tsv": "text/plain; charset=utf-8" };

function route(url, files) {
  const path = decodeURIComponent(new URL(url, "http://x").pathname);
  if (files[path]) return files[path];
  if (path === "/" || path === "/index.html") return join(here, "index.html");
  if (path === "/main.js" || path === "/main.js.map") return join(here, "dist", path.slice(1));
  if (path === "/draco_decoder.wasm") return join(pkg, "node_modules", "draco3d", "draco_decoder.wasm");
  if (file && path === "/file/" + basename(file)) return file;
  if (path.startsWith("/vectors/")) {
    const p = resolve(vectors, "." + path.slice("/vectors".length));
    if (p.startsWith(vectors + sep)) return p;
  }
  return undefined;
}

/** Send `p` in pieces of 512 bytes every 25 ms (the /slow/ prefix: a download in progress). */
function trickle(p, res) {
  const data = readFileSync(p);
  let at = 0;
  const timer = setInterval(() => {
    if (res.destroyed || at >= data.length) { clearInterval(timer); res.end(); return; }
    res.write(data.subarray(at, at + 512));
    at += 512;
  }, 25);
}

/** Serve the viewer on 127.0.0.1:`listenPort` (0: any free port); `files` ({ "/path": file })
 * adds files to serve. */
export function serve(listenPort = port, files = {}) {
  const server = createServer((req, res) => {
    const slow = (req.url ?? "").startsWith("/slow/");
    const p = route(slow ? req.url.slice("/slow".length) : req.url ?? "/", files);
    if (!p || !existsSync(p) || !statSync(p).isFile()) {
      res.writeHead(404, { "content-type": "text/plain" });
      res.end("not found\n");
      return;
    }
    const type = TYPES[extname(p)] ?? "application/octet-stream";
    if (!slow) { sendFile(req, res, p, { type }); return; }
    res.writeHead(200, { "content-type": type, "content-length": statSync(p).size, "cache-control": "no-store" });
    trickle(p, res);
  });
  return new Promise((ok) => server.listen(listenPort, "127.0.0.1", () => ok(server)));
}

if (process.argv[1] && resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  await build();
  const server = await serve();
  const at = `http://127.0.0.1:${server.address().port}/`;
  const src = file ? `file/${basename(file)}` : "vectors/valid/worm-100.ssk";
  console.log(`stretchskin viewer: ${at}?src=/${src}`);
}
