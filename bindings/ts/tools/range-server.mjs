// Serving files over HTTP with single-range requests (RFC 9110 section 14): `Range: bytes=a-b`,
// `bytes=a-` and `bytes=-n` get 206 with Content-Range, a range beyond the file 416, anything
// else (no Range, several ranges) the whole file with 200. Used by the viewer's server
// (viewer/serve.mjs), the remote-access tests and bench/remote_bytes.mjs, which count what it
// sends. Test modes imitate servers that break range access: `ignoreRange` (200 and the whole
// file), `bodyDelta` (a 206 whose body, sent without Content-Length, is that many bytes longer
// or shorter than the range its Content-Range names).
import { createServer } from "node:http";
import { createReadStream, statSync } from "node:fs";

const RANGE = /^bytes=(\d*)-(\d*)$/;

/** The range `[start, end)` that `header` asks of a file of `size` bytes; null for the whole
 * file; "unsatisfiable" for a range that starts beyond it. */
export function parseRange(header, size) {
  const m = header ? RANGE.exec(header.trim()) : null;
  if (!m || (m[1] === "" && m[2] === "")) return null;
  if (m[1] === "") {                               // the last n bytes
    const n = Number(m[2]);
    return n === 0 ? "unsatisfiable" : [Math.max(0, size - n), size];
  }
  const start = Number(m[1]), last = m[2] === "" ? size - 1 : Math.min(Number(m[2]), size - 1);
  if (start >= size || last < start) return "unsatisfiable";
  return [start, last + 1];
}

/**
 * Answer `req` with the file at `path` (`type` its Content-Type); `stats` counts what is sent:
 * `bytes` (bodies), `requests`, `ranges` ([start, end) of each 206, or "all" for a 200).
 */
export function sendFile(req, res, path, { type = "application/octet-stream", stats, ignoreRange = false, bodyDelta = 0 } = {}) {
  const size = statSync(path).size;
  const range = ignoreRange ? null : parseRange(req.headers.range, size);
  const head = { "content-type": type, "accept-ranges": ignoreRange ? "none" : "bytes", "cache-control": "no-store",
    "access-control-allow-origin": "*", "access-control-expose-headers": "content-range, content-length, etag" };
  if (stats) stats.requests++;
  if (range === "unsatisfiable") {
    res.writeHead(416, { ...head, "content-range": `bytes */${size}` });
    res.end();
    return;
  }
  let [start, end] = range ?? [0, size];
  if (range) {
    res.writeHead(206, { ...head, "content-range": `bytes ${start}-${end - 1}/${size}`,
      ...(bodyDelta ? {} : { "content-length": end - start }) });
    end = Math.max(start, Math.min(size, end + bodyDelta));
  } else {
    res.writeHead(200, { ...head, "content-length": size });
  }
  stats?.ranges.push(range ? [start, end] : "all");
  if (req.method === "HEAD" || end === start) { res.end(); return; }
  const stream = createReadStream(path, { start, end: end - 1 });
  stream.on("data", (c) => { if (stats) stats.bytes += c.length; });
  res.on("close", () => stream.destroy());
  stream.pipe(res);
}

/**
 * A server on 127.0.0.1 (port 0: any free one) that serves `files` ({ "/name": path }) with
 * {@link sendFile}; `opts` go to sendFile. Gives { url(name), stats, wireBytes(), close() }:
 * `wireBytes()` is what its sockets have written so far, headers included.
 */
export async function rangeServer(files, opts = {}) {
  const stats = { bytes: 0, requests: 0, ranges: [] };
  const sockets = new Set();
  let closedBytes = 0;
  const server = createServer((req, res) => {
    const path = files[decodeURIComponent(new URL(req.url, "http://x").pathname)];
    if (!path) { res.writeHead(404); res.end(); return; }
    sendFile(req, res, path, { ...opts, stats });
  });
  server.on("connection", (s) => {
    sockets.add(s);
    s.on("close", () => { closedBytes += s.bytesWritten; sockets.delete(s); });
  });
  await new Promise((ok) => server.listen(opts.port ?? 0, "127.0.0.1", ok));
  const base = `http://127.0.0.1:${server.address().port}`;
  return {
    server, stats,
    url: (name) => `${base}${name}`,
    wireBytes: () => closedBytes + [...sockets].reduce((a, s) => a + s.bytesWritten, 0),
    close: () => new Promise((ok) => { server.closeAllConnections(); server.close(ok); }),
  };
}
